"""Screenshot of a Rerun recording as the real viewer shows it, without a display.

    python scripts/screenshot.py REC.rrd OUT.png [--size 1600x1000] [--time 2.5]

Runs the viewer bundled in rerun-sdk headless (Vulkan, e.g. Mesa's CPU driver lavapipe), bound to
127.0.0.1, and, where ``unshare --net`` works, in a network namespace of its own with only
loopback up, so the viewer's update check cannot reach the network.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from twin import viz

NETNS_FLAG = "SOFTTWIN_SCREENSHOT_NETNS"


def _reexec_without_network(argv: list[str]) -> int | None:
    """Run this script again inside ``unshare --net`` with lo up; None if that is unavailable."""
    if os.environ.get(NETNS_FLAG) or shutil.which("unshare") is None or shutil.which("ip") is None:
        return None
    probe = subprocess.run(["unshare", "--net", "true"], capture_output=True)
    if probe.returncode != 0:
        return None
    cmd = ["unshare", "--net", "--", "sh", "-c", 'ip link set lo up && exec "$@"', "sh",
           sys.executable, str(Path(__file__).resolve()), *argv]  # fmt: skip
    return subprocess.call(cmd, env={**os.environ, NETNS_FLAG: "1"})


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rrd", type=Path)
    ap.add_argument("png", type=Path)
    ap.add_argument("--size", default="1600x1000", help="window size in points (PNG is 2x)")
    ap.add_argument("--time", type=float, default=None, help="put the time cursor here [s]")
    ap.add_argument("--no-unshare", action="store_true", help="do not isolate the network")
    args = ap.parse_args(argv)
    if not args.rrd.is_file():
        print(f"error: {args.rrd}: no such recording", file=sys.stderr)
        return 2
    if not viz.vulkan_available():
        hint = "install one, e.g. `apt-get install mesa-vulkan-drivers` (Debian/Ubuntu)"
        print(f"error: no Vulkan driver found for the headless viewer; {hint}", file=sys.stderr)
        return 3
    if not args.no_unshare:
        rc = _reexec_without_network(argv)
        if rc is not None:
            return rc
    out = viz.save_screenshot(args.rrd, args.png, size=args.size, time_s=args.time)
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
