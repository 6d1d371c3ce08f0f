"""The ``--cluster`` paths of ``twin sweep``, ``twin tune`` and ``twin calibrate`` without Ray:
the Ray dispatch (``cluster._map_ray``) replaced by a stand-in that runs each task in this
process on a pickled copy of its function and part and returns a pickled copy of its result
(what a Ray worker gets and sends back). Each study's JSON must equal its local run's, but for
the run folder and the wall time: the chunking, the reassembly in order and the picklability
of every task are what is checked. The real Ray round trip is tests/test_cluster_ray.py's."""

from __future__ import annotations

import contextlib
import io
import json
import pickle
import types
from pathlib import Path

import pytest

from twin.cli.main import main
from twin.experiments import cluster

SHORT = ["--set", "experiment.duration_s=0.6", "--set", "experiment.settle_s=0.3"]
VOLATILE = ("run_folder", "figure", "file", "config", "calibration", "wall_time_s", "seconds")


@pytest.fixture
def fake_ray(monkeypatch):
    tasks: list[str] = []

    def map_ray(fn, parts, address):
        assert address == "auto"
        for part in parts:
            tasks.append(fn.__name__)
            f, p = pickle.loads(pickle.dumps(fn)), pickle.loads(pickle.dumps(part))
            yield pickle.loads(pickle.dumps(f(p)))

    ray = types.SimpleNamespace(is_initialized=lambda: True)  # ray_session: nothing to start
    monkeypatch.setattr(cluster, "_ray", lambda: ray)
    monkeypatch.setattr(cluster, "_map_ray", map_ray)
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    return tasks


def _json(argv: list[str], out: Path) -> dict:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main([*argv, "--json", "--out", str(out)]) == 0
    res = json.loads(buf.getvalue())
    for key in VOLATILE:
        res.pop(key, None)
    return res


def _local_and_cluster(argv: list[str], tmp_path: Path, fake_ray, env=None) -> tuple[dict, dict]:
    """The local run's JSON, then the cluster run's (``--cluster auto``, or with ``env`` a
    monkeypatch: the Ray convention RAY_ADDRESS=auto instead of the flag)."""
    local = _json(argv, tmp_path / "local")
    assert fake_ray == []  # the local run never reaches the cluster path
    if env is not None:
        env.setenv("RAY_ADDRESS", "auto")
        return local, _json(argv, tmp_path / "cluster")
    return local, _json([*argv, "--cluster", "auto"], tmp_path / "cluster")


def test_sweep_on_the_cluster_path_is_the_local_sweep(tmp_path, fake_ray, monkeypatch):
    argv = ["sweep", "--param", "initial", "--values", "25", "35", "--no-rrd", *SHORT]
    local, remote = _local_and_cluster(argv, tmp_path, fake_ray, env=monkeypatch)
    assert fake_ray == ["_run_jobs"] * 2  # one task per deactuation
    assert remote == local and len(local["metrics"]) == 2


def test_tune_on_the_cluster_path_is_the_local_tune(tmp_path, fake_ray):
    argv = ["tune", "--twins", "2", "--iterations", "10", *SHORT]
    local, remote = _local_and_cluster(argv, tmp_path, fake_ray)
    # open loop, the 3 x 3 grid at once, then one task per twin per evaluation
    assert fake_ray.count("_true_rows") == 2 * (1 + local["evaluations"] + 1)
    assert remote == local and len(local["per_twin"]) == 2


@pytest.mark.slow
def test_calibrate_on_the_cluster_path_is_the_local_calibration(tmp_path, fake_ray):
    assert main(["identify", "--cycles", "3", "--orders", "2", "--no-rrd", "--json",
                 "--out", str(tmp_path / "log")]) == 0  # fmt: skip
    log = tmp_path / "log" / "timeseries.csv"
    argv = ["calibrate", "--data", str(log), "--params",
            "body.youngs_modulus_pa,body.damping_beta_s", "--starts", "2", "--max-nfev", "3",
            "--no-rrd"]  # fmt: skip
    local, remote = _local_and_cluster(argv, tmp_path, fake_ray)
    # each start a task, its Jacobians' columns and the consider runs tasks of their own
    assert fake_ray.count("_solve_part") == 2 and set(fake_ray) == {"_solve_part", "_replay_part"}
    # each start has its own cache of replays there: at least as many run, the same results
    assert remote.pop("twin_runs") >= local.pop("twin_runs") > 0
    assert remote == local
    full = [
        json.loads((tmp_path / w / "calibration.json").read_text()) for w in ("local", "cluster")
    ]
    for f in full:
        for key in ("seconds", "twin_runs", "periods"):
            f["counters"].pop(key)
        f.pop("twin_runs", None)
        for key in VOLATILE:
            f.pop(key, None)
    assert len(full[0]["starts"]) == 2
    assert full[1] == full[0]  # per start: z0, cost, evaluations; residual/Jacobian calls
