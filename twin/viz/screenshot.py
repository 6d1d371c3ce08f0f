"""Screenshots of a recording, taken by the bundled viewer running headless on 127.0.0.1."""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

from twin.viz.record import TIME
from twin.viz.viewer import free_loopback_port, viewer_binary


def save_screenshot(rrd: Path, png: Path, *, size: str = "1600x1000", time_s: float | None = None,
                    timeout_s: float = 60.0) -> Path:  # fmt: skip
    """Open ``rrd`` in the bundled viewer headless on 127.0.0.1 and save the window as ``png``.

    Waits until everything is loaded; ``time_s`` moves the time cursor there first. Needs a
    Vulkan driver (Debian: ``mesa-vulkan-drivers``).
    """
    from rerun.experimental import ViewerClient

    rrd, png = Path(rrd).resolve(), Path(png).resolve()
    png.parent.mkdir(parents=True, exist_ok=True)
    port = free_loopback_port()
    args = [str(viewer_binary()), "--headless", "--bind", "127.0.0.1", "--port", str(port),
            "--hide-welcome-screen", "--window-size", size, str(rrd)]  # fmt: skip
    env = {**os.environ, "RUST_LOG": "error", "CI": os.environ.get("CI", "1")}  # CI: no analytics
    proc = subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        client, deadline = None, time.monotonic() + timeout_s
        while True:
            if proc.poll() is not None:
                err = proc.stderr.read().decode(errors="replace").strip().splitlines()
                raise RuntimeError(f"viewer exited with {proc.returncode}: {err[-1:]}")
            if time.monotonic() > deadline:
                raise TimeoutError(f"viewer did not load {rrd} within {timeout_s} s")
            try:
                client = client or ViewerClient(f"rerun+http://127.0.0.1:{port}/proxy")
                state = client.get_state()
                if not state.loading and any(r.timelines for r in state.recordings):
                    break
            except Exception:  # not listening yet
                pass
            time.sleep(0.2)
        if time_s is not None:
            client.set_time(TIME, duration=float(time_s), play_state="paused")
        time.sleep(0.5)  # a few frames for the plots to fit their axes
        client.save_screenshot(str(png))
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return png
