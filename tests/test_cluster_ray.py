"""`twin robustness --cluster` on a real Ray head: started on loopback inside a network namespace
of its own (only ``lo``, so nothing outside this machine, nor outside the namespace, can reach
it) and a PID namespace (its processes end with the test), then the same study run locally:
the JSON of both runs is the same but for the run folder. Needs the extra ``softtwin[cluster]``
and ``unshare`` with the right to make namespaces (root in CI); skipped otherwise."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")
pytestmark = pytest.mark.slow

STUDY = ["--draws", "4", "--json", "--no-rrd", "--set", "experiment.duration_s=1.2"]


def _can_unshare() -> bool:
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return False
    cmd = ["unshare", "--net", "--pid", "--fork", "--mount-proc", "true"]
    return subprocess.run(cmd, capture_output=True, check=False).returncode == 0


def test_a_study_through_a_loopback_ray_head_is_the_local_study(tmp_path: Path):
    if not _can_unshare():
        pytest.skip("no unshare --net --pid here (needs root or user namespaces)")
    ray_bin = Path(sys.executable).with_name("ray")
    py = sys.executable
    port = 6391
    study = " ".join(STUDY)
    script = f"""
set -e
ip link set lo up
export RAY_USAGE_STATS_ENABLED=0
"{ray_bin}" start --head --node-ip-address=127.0.0.1 --port={port} --num-cpus=2 \\
    --include-dashboard=false --disable-usage-stats > "{tmp_path}/start.log" 2>&1
ss -ltn > "{tmp_path}/listen.txt" 2>/dev/null || true
"{py}" -m twin.cli robustness --cluster 127.0.0.1:{port} {study} --out "{tmp_path}/ray" \\
    > "{tmp_path}/ray.json" 2> "{tmp_path}/ray.err"
"{ray_bin}" stop --force > /dev/null 2>&1 || true
"""
    cmd = ["unshare", "--net", "--pid", "--fork", "--mount-proc", "bash", "-c", script]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=400, check=False)
    err = "".join(
        f"\n--- {name}:\n" + (tmp_path / name).read_text()[-3000:]
        for name in ("start.log", "ray.err")
        if (tmp_path / name).exists()
    )
    assert res.returncode == 0, res.stderr + err  # a failed `ray start` shows its own log
    listen = (tmp_path / "listen.txt").read_text()
    for line in listen.splitlines()[1:]:  # every listening socket is on loopback
        local = line.split()[3]
        assert "127.0.0.1" in local or local.startswith("[::1]"), line
    local = subprocess.run(
        [py, "-m", "twin.cli", "robustness", *STUDY, "--out", str(tmp_path / "local")],
        capture_output=True,
        text=True,
        timeout=400,
        check=True,
    )
    a, b = json.loads((tmp_path / "ray.json").read_text()), json.loads(local.stdout)
    assert a.pop("run_folder") != b.pop("run_folder")
    assert a == b
    assert len(a["rows"]) == 4 * 4  # 4 draws x 4 controllers, all through the cluster
