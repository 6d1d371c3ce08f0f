"""The ``--cluster`` studies on a real Ray head: started on loopback inside a network namespace
of its own (only ``lo``, so nothing outside this machine, nor outside the namespace, can reach
it) and a PID namespace (its processes end with the module's fixture), once for the module:
``twin robustness`` and ``sweep`` run through it, then each the same study locally; the JSON
of both runs is the same but for the run folder and the wall time.
Needs the extra ``softtwin[cluster]`` and ``unshare`` with the right to make namespaces (root
in CI); skipped otherwise."""

from __future__ import annotations

import contextlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")
pytestmark = pytest.mark.slow

STUDY = ["--draws", "4", "--json", "--no-rrd", "--set", "experiment.duration_s=1.2"]
SHORT = ["--set", "experiment.duration_s=0.6", "--set", "experiment.settle_s=0.3"]
# the smallest study that still shows the job runner's path (robustness above shows the
# batched chunks'): 2 sweep values. `tune` and `calibrate` send the same tasks through the same
# map_chunks; their equality with the local run is tests/test_cluster_paths.py's (each task
# pickled and run as Ray would, without a head): a real head for them too cost CI minutes.
STUDIES = {
    "sweep": ["sweep", "--param", "initial", "--values", "25", "35", "--no-rrd", *SHORT],
}  # fmt: skip
VOLATILE = ("run_folder", "figure", "file", "config", "calibration", "wall_time_s", "seconds")


def _can_unshare() -> bool:
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return False
    cmd = ["unshare", "--net", "--pid", "--fork", "--mount-proc", "true"]
    return subprocess.run(cmd, capture_output=True, check=False).returncode == 0


def _argv(name: str) -> list[str]:
    return list(STUDIES[name])


@pytest.fixture(scope="module")
def through_ray(tmp_path_factory) -> Path:
    """A folder with each study's JSON run through a loopback Ray head (one head for all)."""
    if not _can_unshare():
        pytest.skip("no unshare --net --pid here (needs root or user namespaces)")
    tmp = tmp_path_factory.mktemp("ray")
    py = sys.executable
    ray_bin = Path(sys.executable).with_name("ray")
    port = 6391
    addr = f"127.0.0.1:{port}"
    study = " ".join(STUDY)
    runs = "\n".join(
        f'"{py}" -m twin.cli {" ".join(_argv(n))} --json'
        f' --cluster {addr} --out "{tmp}/{n}" > "{tmp}/{n}.json" 2> "{tmp}/{n}.err"'
        for n in STUDIES
    )
    # Ray's session folder (/tmp/ray) is this test's folder inside the namespace: its logs stay
    # with the test and nothing of it is left in the host's /tmp. `ray start` waits a fixed 30 s
    # for its raylet to register; on a loaded CI machine that can pass, so it is tried 3 times.
    script = f"""
set -e
ip link set lo up
mkdir -p /tmp/ray "{tmp}/session"
mount --bind "{tmp}/session" /tmp/ray 2>> "{tmp}/start.log" \\
    || echo "no bind mount here: Ray's session folder is the host's /tmp/ray" >> "{tmp}/start.log"
export RAY_USAGE_STATS_ENABLED=0
started=0
for attempt in 1 2 3; do
    if "{ray_bin}" start --head --node-ip-address=127.0.0.1 --port={port} --num-cpus=2 \\
        --object-store-memory=200000000 --include-dashboard=false --disable-usage-stats \\
        >> "{tmp}/start.log" 2>&1; then started=1; break; fi
    "{ray_bin}" stop --force > /dev/null 2>&1 || true
    sleep 5
done
[ "$started" = 1 ]
ss -ltn > "{tmp}/listen.txt" 2>/dev/null || true
"{py}" -m twin.cli robustness --cluster {addr} {study} --out "{tmp}/ray" \\
    > "{tmp}/ray.json" 2> "{tmp}/ray.err"
{runs}
"{ray_bin}" stop --force > /dev/null 2>&1 || true
"""
    cmd = ["unshare", "--net", "--pid", "--fork", "--mount-proc", "bash", "-c", script]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=900, check=False)
    err = "".join(
        f"\n--- {name}:\n" + (tmp / name).read_text()[-3000:]
        for name in ("start.log", "ray.err", *(f"{n}.err" for n in STUDIES))
        if (tmp / name).exists()
    ) + "".join(
        f"\n--- {log.name}:\n" + log.read_text(errors="replace")[-2000:]
        for log in sorted((tmp / "session").glob("session_*/logs/*"))
        if log.name in ("gcs_server.out", "raylet.out", "raylet.err") and log.is_file()
    )
    assert res.returncode == 0, res.stderr + err  # a failed `ray start` shows its own log
    return tmp


def test_a_study_through_a_loopback_ray_head_is_the_local_study(through_ray: Path):
    tmp_path = through_ray
    listen = (tmp_path / "listen.txt").read_text()
    for line in listen.splitlines()[1:]:  # every listening socket is on loopback
        local = line.split()[3]
        assert "127.0.0.1" in local or local.startswith("[::1]"), line
    py = sys.executable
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


def _strip(d: dict) -> dict:
    """Without what differs by design: folders, times, and calibrate's twin runs (on the
    cluster each start is a task with its own cache of replays: at least as many run)."""
    for key in (*VOLATILE, "twin_runs"):
        d.pop(key, None)
    for key in ("seconds", "twin_runs", "periods"):
        d.get("counters", {}).pop(key, None)
    return d


def test_a_sweep_through_the_ray_head_is_the_local_sweep(through_ray: Path):
    from twin.cli.main import main

    assert "on the Ray cluster 127.0.0.1:6391" in (through_ray / "sweep.err").read_text()
    for name in STUDIES:
        out = through_ray / f"{name}_local"
        with open(through_ray / f"{name}_local.json", "w") as f:
            with contextlib.redirect_stdout(f):
                assert main([*_argv(name), "--json", "--out", str(out)]) == 0, name
        ray_res = _strip(json.loads((through_ray / f"{name}.json").read_text()))
        local = _strip(json.loads((through_ray / f"{name}_local.json").read_text()))
        assert ray_res == local, name
