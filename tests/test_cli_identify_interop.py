"""``twin identify --data`` on a log of a known ARX system: header chamber, rest check, input delay,
``--columns``, the MATLAB export and ``ArxModel.to_control`` (exact recovery, noise-free data)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from controllers.arx_model import ArxModel
from twin.cli.main import main

DT = 0.02
A_TRUE = (1.5, -0.7)  # y(k+1) = 1.5 y(k) - 0.7 y(k-1) + B0 v(k) + B1 v(k-1): poles |z| = 0.84
B_TRUE = (2e-6, 1e-6)  # [rad/Pa]


def _system(n: int = 600, rest: int = 10, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.uniform(0.0, 30e3, n // 10), 10)[:n]  # [Pa], steps every 10 samples
    u[:rest] = 0.0
    y = np.zeros(n)
    for k in range(1, n - 1):
        y[k + 1] = (A_TRUE[0] * y[k] + A_TRUE[1] * y[k - 1] + B_TRUE[0] * u[k]
                    + B_TRUE[1] * u[k - 1])  # fmt: skip
    return u, y


def _write_log(path, u, y, chamber=2, names=("time_s", None, "signed_angle_deg"), header=True):
    t = DT * np.arange(u.size)
    in_name = names[1] or f"p{chamber}_kpa"
    lines = [f"# control period {DT} s; chamber {chamber}; release sample 0"] if header else []
    lines.append(f"{names[0]},p0_kpa,{in_name},{names[2]}")
    for k in range(u.size):
        lines.append(f"{float(t[k])!r},0.0,{float(u[k]) / 1e3!r},{math.degrees(y[k])!r}")
    path.write_text("\n".join(lines) + "\n")
    return path


def test_chamber_from_header_exact_recovery_and_delay(tmp_path, capsys):
    log = _write_log(tmp_path / "log.csv", *_system())
    out = tmp_path / "run"
    rc = main(["identify", "--data", str(log), "--order", "2", "--out", str(out), "--no-rrd",
               "--json"])  # fmt: skip
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    report = json.loads(cap.out)
    assert report["command_to_input_delay"] == 1  # the input is a measured chamber pressure
    model = ArxModel.load(out / "arx_model.json")
    assert model.meta["command_to_input_delay"] == 1
    np.testing.assert_allclose(model.A, A_TRUE, rtol=1e-6, atol=0)
    np.testing.assert_allclose(model.B, B_TRUE, rtol=1e-5, atol=0)
    assert (out / "identify.png").stat().st_size > 10_000
    assert json.loads((out / "status.json").read_text())["status"] == "completed"


def test_log_not_at_rest_needs_explicit_offset(tmp_path, capsys):
    u, y = _system()
    log = _write_log(tmp_path / "mid.csv", u[200:], y[200:])  # starts mid-response
    rc = main(["identify", "--data", str(log), "--order", "2", "--out", str(tmp_path / "a")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "--offset" in err
    assert not (tmp_path / "a").exists()  # refused before any run folder
    rc = main(["identify", "--data", str(log), "--order", "2", "--offset", "none", "--no-rrd",
               "--out", str(tmp_path / "b")])  # fmt: skip
    assert rc == 0, capsys.readouterr().err
    np.testing.assert_allclose(ArxModel.load(tmp_path / "b/arx_model.json").A, A_TRUE, rtol=1e-6)


def test_columns_of_another_tool_and_matlab_export(tmp_path, capsys):
    scipy_io = pytest.importorskip("scipy.io")
    u, y = _system()
    log = _write_log(tmp_path / "other.csv", u, y, names=("t_s", "u_kpa", "y_deg"), header=False)
    mat = tmp_path / "model.mat"
    rc = main(["identify", "--data", str(log), "--order", "2", "--no-rrd", "--out",
               str(tmp_path / "r"), "--columns", "time=t_s,input=u_kpa,output=y_deg",
               "--export", str(mat)])  # fmt: skip
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert "command_to_input_delay = 0" in cap.out  # u_kpa is taken as the command itself
    m = scipy_io.loadmat(mat)
    # idpoly: A(q) = 1 - 1.5 q^-1 + 0.7 q^-2, B(q) = 0 + 2e-6 q^-1 + 1e-6 q^-2, nk = 1
    np.testing.assert_allclose(m["A"].ravel(), [1.0, -A_TRUE[0], -A_TRUE[1]], rtol=1e-6)
    np.testing.assert_allclose(m["B"].ravel(), [0.0, *B_TRUE], rtol=1e-5, atol=1e-12)
    assert m["nk"].item() == 1 and m["Ts"].item() == pytest.approx(DT, rel=1e-12)
    assert (m["na"].item(), m["nb"].item()) == (2, 2)


def test_bad_columns_and_orders_are_one_line(tmp_path, capsys):
    log = _write_log(tmp_path / "log.csv", *_system())
    for extra in (["--columns", "time"], ["--columns", "time=nope"], ["--orders", "3-1"],
                  ["--order", "0"], ["--nb", "x"]):  # fmt: skip
        rc = main(["identify", "--data", str(log), "--out", str(tmp_path / "o"), *extra])
        err = capsys.readouterr().err
        assert rc == 2 and err.count("\n") == 1, (extra, err)
        assert not (tmp_path / "o").exists()


def test_to_control_is_the_known_transfer_function():
    control = pytest.importorskip("control")
    model = ArxModel(A=np.array(A_TRUE), B=np.array(B_TRUE), dt=DT)
    sys = model.to_control()
    assert sys.dt == DT
    # G(z) = (B0 z + B1) / (z^2 - 1.5 z + 0.7), written out by hand
    num, den = control.tfdata(sys)
    np.testing.assert_allclose(np.ravel(num[0][0]), B_TRUE, rtol=1e-12)
    np.testing.assert_allclose(np.ravel(den[0][0]), [1.0, -1.5, 0.7], rtol=1e-12)
    dc = (B_TRUE[0] + B_TRUE[1]) / (1 - A_TRUE[0] - A_TRUE[1])
    assert float(np.real(control.dcgain(sys))) == pytest.approx(dc, rel=1e-12)
