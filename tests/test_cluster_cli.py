"""`--cluster` bad input on every study that takes it: one line naming it, exit 2, no run folder
(before any design work or log read)."""

from __future__ import annotations

import socket
import sys

import pytest

from twin.cli import main


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


STUDIES = {
    "robustness": ["--draws", "2", "--no-rrd"],
    "sweep": ["--param", "b", "--values", "10", "20"],
    "compare": [],
    "tune": ["--twins", "2"],
    "calibrate": ["--data", "no_such_log.csv"],  # the address is checked before the log
}


@pytest.mark.parametrize("study", STUDIES)
def test_a_dead_cluster_address_is_one_line_and_exit_2(study, tmp_path, capsys):
    pytest.importorskip("ray")
    out = tmp_path / "run"
    addr = f"127.0.0.1:{_free_port()}"  # nothing listens there
    rc = main([study, *STUDIES[study], "--cluster", addr, "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and not out.exists()
    assert err[-1].startswith(f"twin {study}: error: --cluster ") and addr in err[-1]
    assert "designing" not in " ".join(err) and len(err) == 1  # refused before the design


@pytest.mark.parametrize("bad", ["nohostport", "host:notaport"])
def test_a_malformed_cluster_address_is_one_line_and_exit_2(bad, tmp_path, capsys):
    pytest.importorskip("ray")
    rc = main(["robustness", "--cluster", bad, "--draws", "2", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and "allowed: auto, host:port or ray://host:port" in err[-1]


def test_without_ray_cluster_says_to_install_the_extra(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray fails as if not installed
    rc = main(["robustness", "--cluster", "auto", "--draws", "2", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and "pip install softtwin[cluster]" in err[-1] and len(err) == 1


def test_cluster_with_the_rig_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch):
    from twin.experiments import cluster

    monkeypatch.setattr(cluster, "check_cluster", lambda address: None)  # as if it answered
    rc = main(["compare", "--cluster", "auto", "--rig", "/dev/null", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and "--cluster auto with --rig" in err[-1] and len(err) == 1
