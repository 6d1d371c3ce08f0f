"""The Rerun viewer: open a recording, serve it on loopback, take a headless screenshot.

No Rerun import here (``twin.viz`` has them all): the viewer binary ships in the rerun-sdk
wheel and runs as a subprocess. Servers and viewers bind 127.0.0.1 only.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import urllib.parse
from pathlib import Path

TIME = "time"  # the timeline every recording uses (twin.viz.TIME)


# --- viewer --------------------------------------------------------------------------------------
def free_loopback_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def viewer_binary() -> Path:
    """The viewer executable bundled in the rerun-sdk wheel (package ``rerun_cli``)."""
    import rerun_cli

    exe = Path(rerun_cli.__file__).parent / ("rerun.exe" if sys.platform == "win32" else "rerun")
    if not exe.exists():
        found = shutil.which("rerun")
        if found is None:
            raise FileNotFoundError(f"no Rerun viewer at {exe} nor on PATH")
        exe = Path(found)
    return exe


def web_viewer_url(web_port: int, grpc_url: str) -> str:
    return f"http://127.0.0.1:{web_port}/?url={urllib.parse.quote(grpc_url, safe='')}"


def _start_web_viewer(source: str) -> tuple[subprocess.Popen, str]:
    """Serve the web viewer for ``source`` (a gRPC URL, or a file it then also serves over gRPC)
    on 127.0.0.1 only, with the bundled binary (``rr.serve_web_viewer`` binds 0.0.0.0)."""
    web_port = free_loopback_port()
    args = [str(viewer_binary()), source, "--serve-web", "--bind", "127.0.0.1",
            "--web-viewer-port", str(web_port)]  # fmt: skip
    grpc_url = source
    if not source.startswith("rerun"):
        grpc_port = free_loopback_port()
        args += ["--port", str(grpc_port)]
        grpc_url = f"rerun+http://127.0.0.1:{grpc_port}/proxy"
    proc = subprocess.Popen(args, env={**os.environ, "RUST_LOG": "warn"})
    return proc, web_viewer_url(web_port, grpc_url)


def resolve_recording(target: Path) -> Path:
    """A run folder's ``run.rrd``, or the .rrd file itself; FileNotFoundError (one line) if not."""
    target = Path(target)
    if target.is_dir():
        if not (target / "run.rrd").is_file():
            raise FileNotFoundError(f"{target} has no run.rrd (was it recorded with --rrd?)")
        return target / "run.rrd"
    if not target.is_file():
        raise FileNotFoundError(f"{target}: no such run folder or .rrd file")
    if target.suffix != ".rrd":
        raise FileNotFoundError(f"{target} is not a .rrd recording")
    return target


def view(target: Path, serve: bool = False) -> int:
    """``twin view``: open a run folder or .rrd in the bundled viewer, or (``serve``) host a
    web viewer on 127.0.0.1 and print its URL. Returns an exit code."""
    try:
        rrd, exe = resolve_recording(target), viewer_binary()
    except FileNotFoundError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if not serve:
        return subprocess.call([str(exe), str(rrd), "--bind", "127.0.0.1"])
    proc, url = _start_web_viewer(str(rrd))
    print(f"web viewer: {url}  (Ctrl-C to stop)", flush=True)
    with _sigterm_as_interrupt():
        try:
            return proc.wait()
        except KeyboardInterrupt:  # Ctrl-C, or SIGTERM (turned into it above)
            return 0
        finally:
            end_child(proc)


@contextlib.contextmanager
def _sigterm_as_interrupt():
    """SIGTERM and SIGINT raise KeyboardInterrupt here (main thread): ``finally`` ends the child."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_term(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    # SIGINT too: a process started from a background job inherits SIGINT ignored, and Python
    # then installs no KeyboardInterrupt handler of its own
    old = {sig: signal.signal(sig, on_term) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def end_child(proc: subprocess.Popen, timeout_s: float = 3.0) -> None:
    """Terminate ``proc`` and reap it; kill it if it does not end within ``timeout_s``."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=timeout_s)


VULKAN_ICD_DIRS = ("/usr/share/vulkan/icd.d", "/etc/vulkan/icd.d", "/usr/local/share/vulkan/icd.d")


def vulkan_available() -> bool:
    """The headless viewer renders with Vulkan: is any Vulkan driver (ICD) installed?"""
    dirs = [*VULKAN_ICD_DIRS, *os.environ.get("VK_ICD_FILENAMES", "").split(os.pathsep)]
    return any(Path(d).is_dir() and any(Path(d).glob("*.json")) for d in dirs if d)
