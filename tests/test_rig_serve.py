"""`twin view --serve` ends its viewer child on SIGTERM and on SIGINT (a service manager, a
closed terminal or Ctrl-C): the child's PID is gone and its port no longer accepts connections."""

from __future__ import annotations

import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil  # comes with rerun-sdk
import pytest
from test_rig_support import ROOT, env

pytestmark = pytest.mark.slow  # a live viewer and a virtual rig in other processes


def _port_open(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_view_serve_ends_its_viewer_on_signal(tmp_path: Path, sig) -> None:
    from twin import viz

    t = np.arange(20) * 0.02
    rrd = viz.record_series(tmp_path / "x.rrd", {"angle": (t, np.sin(t))}, {"angle": "deg"}, "x")
    proc = subprocess.Popen([sys.executable, "-m", "twin.cli", "view", "--serve", str(rrd)],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            env=env(), cwd=ROOT)  # fmt: skip
    children: list[psutil.Process] = []
    try:
        line = proc.stdout.readline()
        m = re.search(r"http://127\.0\.0\.1:(\d+)/", line)
        assert m, line
        port = int(m.group(1))
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not _port_open(port):
            time.sleep(0.1)
        assert _port_open(port), "web viewer never listened"
        children = psutil.Process(proc.pid).children(recursive=True)
        assert children
        proc.send_signal(sig)
        assert proc.wait(60) == 0  # generous: a loaded CI machine; the viewer is killed after 3 s
        gone = [c for c in children if not c.is_running() or c.status() == psutil.STATUS_ZOMBIE]
        assert gone == children, [c.pid for c in children if c not in gone]
        assert not _port_open(port)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
        for c in children:  # only what this test started, by PID
            if c.is_running():
                c.kill()
        proc.stdout.close()
