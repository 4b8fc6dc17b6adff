"""The RTI's KKT step (controllers/common/rti.py) against HPIPM on the same QPs: the
tricopter NMPC with tilt bounds that the steps make active, and the field robot's NMHE
with its parameter bounds; the generated C and CasADi's own evaluation agree; a QP the
active-set steps cannot settle goes to HPIPM."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import controllers.common.rti as rti
from controllers.common.compiled import LazyCompiled
from controllers.field_robot.control import FieldNMHE
from controllers.tricopter.model import load_params
from controllers.tricopter.nmpc import NmpcSettings, TricopterNMPC
from controllers.tricopter.references import reference


def _nmpc(qp: str) -> TricopterNMPC:
    return TricopterNMPC(NmpcSettings(qp=qp), load_params(), reference("payload_drop"))


def test_kkt_matches_hpipm_on_the_nmpc_with_active_bounds() -> None:
    """Start 2 m beside the reference: the NMPC plans at its 20 deg tilt bound."""
    kkt, hp = _nmpc("kkt"), _nmpc("hpipm")
    x = np.array([2.0, -2.0, 1.0, 0.0, 0.0, 0.0])
    rates, est = np.zeros(3), np.array([1.899, 0.0, 0.0])
    hit = 0
    for k in range(30):
        u1, i1 = kkt.make_step(0.01 * k, x, rates, est)
        u2, i2 = hp.make_step(0.01 * k, x, rates, est)
        assert i1["status"] == i2["status"] == "success"
        np.testing.assert_allclose(u1, u2, rtol=1e-5, atol=1e-5)  # HPIPM: to its tolerance
        hit += int(np.sum(kkt.ocp._active_lo | kkt.ocp._active_hi))  # bounds held this step
        x = x + 0.01 * np.concatenate((x[3:], [0.0, 0.0, 0.0]))
    assert hit > 0  # bounds were active, so the active-set steps were exercised
    assert kkt.ocp.steps["kkt"] > 0 and hp.ocp.steps == {"kkt": 0, "hpipm": 30}


def test_kkt_matches_hpipm_on_the_field_nmhe() -> None:
    rng = np.random.default_rng(3)
    a, b = FieldNMHE(qp="kkt"), FieldNMHE(qp="hpipm")
    x = np.zeros(3)
    for k in range(60):
        r = 0.08 * np.sin(0.1 * k)
        z = np.array([x[0], x[1], 1.0, 0.9 * r]) + rng.normal(0, [0.03, 0.03, 0.05, 0.0175])
        xa, ia = a.make_step(z, r)
        xb, _ = b.make_step(z, r)
        np.testing.assert_allclose(xa, xb, atol=1e-5)
        x = x + 0.2 * np.array([0.95 * np.cos(x[2]), 0.95 * np.sin(x[2]), 0.9 * r])
    assert a.ocp.steps["kkt"] > 30 and ia["status"] == "success"
    # every RTI solved at least one KKT system; the HPIPM variant solves none
    assert a.ocp.kkt_solves >= a.ocp.steps["kkt"] and b.ocp.kkt_solves == 0


def test_generated_c_and_casadi_agree_bit_for_bit(monkeypatch: pytest.MonkeyPatch,
                                                 tmp_path) -> None:
    """HILBENCH_NO_CODEGEN keeps CasADi's evaluation (the path without gcc); with gcc the C
    is built in a thread (here into an empty cache, so the switch happens mid-run) and
    gives the same numbers to the last bit, before and after the switch."""
    compiled = FieldNMHE()
    compiled.ocp.wait_compiled()
    monkeypatch.setenv("HILBENCH_NO_CODEGEN", "1")
    plain = FieldNMHE()
    assert not plain.ocp._kkt_fun.compiled
    monkeypatch.delenv("HILBENCH_NO_CODEGEN")
    fresh = FieldNMHE()
    fresh.ocp._kkt_fun = LazyCompiled(fresh.ocp._kkt_fun.fn, build_dir=tmp_path)
    switched = []
    z0 = np.array([0.0, 0.0, 1.0, 0.0])
    for k in range(40):
        z = z0 + np.array([0.2 * k, 0.01 * np.sin(k), 0.0, 0.002 * np.cos(k)])
        r = 0.05 * np.sin(0.2 * k)
        ref = plain.make_step(z, r)[0]
        np.testing.assert_array_equal(compiled.make_step(z, r)[0], ref)
        np.testing.assert_array_equal(fresh.make_step(z, r)[0], ref)
        switched.append(fresh.ocp._kkt_fun.compiled)
        if k == 25:
            assert fresh.ocp.wait_compiled(timeout=600)
    assert switched[-1] and list(tmp_path.glob("*.so"))


def test_a_qp_the_steps_cannot_settle_goes_to_hpipm(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(rti.ShootingOCP, "ACTIVE_SET_STEPS", 1)
    nmpc = _nmpc("kkt")
    x = np.array([2.0, -2.0, 1.0, 0.0, 0.0, 0.0])
    u, info = nmpc.make_step(0.0, x, np.zeros(3), np.array([1.899, 0.0, 0.0]))
    assert info["status"] == "success" and nmpc.ocp.steps["hpipm"] == 1, nmpc.ocp.steps
    assert nmpc.ocp.kkt_solves == 1  # the one step it was allowed, counted
    ref = _nmpc("hpipm").make_step(0.0, x, np.zeros(3), np.array([1.899, 0.0, 0.0]))[0]
    np.testing.assert_allclose(u, ref, atol=1e-9)


def test_one_build_per_library_the_others_pick_it_up(tmp_path) -> None:
    """A build lock held by another process: this one starts no gcc, evaluates in CasADi,
    and uses the library once that process has put it in place."""
    from controllers.common import compiled as cc

    fn = FieldNMHE(qp="kkt").ocp._kkt_fun.fn
    probe = cc.LazyCompiled(fn, build_dir=tmp_path)  # builds it: learn its name
    assert probe.wait(timeout=600)
    so = next(tmp_path.glob("*.so"))
    so.rename(tmp_path / "elsewhere.so")
    cc._lock(so).touch()  # "another process is building it"
    lazy = cc.LazyCompiled(fn, build_dir=tmp_path)
    assert not lazy.compiled and not [d for d in tmp_path.iterdir() if d.is_dir()]  # no gcc
    (tmp_path / "elsewhere.so").rename(so)  # that build lands
    assert lazy.wait(timeout=30) and lazy.compiled


def test_a_function_called_now_and_then_picks_up_its_library(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The look for a library another process builds goes by the clock, not by a count of
    calls (the QR step, called only for the rare held later state, kept CasADi for good):
    the first call after the look is due takes the C, and wait(0) a library already there."""
    import shutil

    import casadi as ca

    from controllers.common import compiled as cc

    x = ca.SX.sym("x", 2)
    f = ca.Function("fourfold", [x], [4 * x])
    if cc.compile_function(f, build_dir=tmp_path / "elsewhere") is None:
        pytest.skip("no gcc: nothing to pick up")
    so_built = next((tmp_path / "elsewhere").glob("fourfold_*.so"))
    so = tmp_path / so_built.name  # the same content hash
    cc._lock(so).touch()  # "another process is building it"
    monkeypatch.setattr(cc, "POLL_S", 3600.0)
    lazy, waiting = cc.LazyCompiled(f, build_dir=tmp_path), cc.LazyCompiled(f, tmp_path)
    assert list(lazy(np.array([1.0, 2.0]))) == [4.0, 8.0] and not lazy.compiled
    shutil.copy(so_built, so)  # it lands
    assert list(lazy(np.array([1.0, 2.0]))) == [4.0, 8.0] and not lazy.compiled  # not due
    lazy._next_poll = 0.0  # (the look is due: an hour on)
    assert list(lazy(np.array([3.0, 2.0]))) == [12.0, 8.0] and lazy.compiled
    assert lazy._calls == 2  # the third call already through the C
    assert not waiting.compiled and waiting.wait(timeout=0.0) and waiting.compiled


def test_a_build_lands_after_the_process_that_asked_for_it_exits(tmp_path) -> None:
    """A controller shorter than gcc (a short run, a killed controller) leaves neither a
    stale lock nor a half-built folder: the build finishes on its own and the next process
    finds the library."""
    import subprocess
    import sys
    import time

    code = ("import casadi as ca, sys; from pathlib import Path; "
            "from controllers.common.compiled import LazyCompiled; x = ca.SX.sym('x', 3); "
            "f = ca.Function('twice', [x], [2 * x]); "
            "lazy = LazyCompiled(f, build_dir=Path(sys.argv[1])); "
            "sys.exit(0 if not lazy.compiled else 3)")
    root = Path(__file__).resolve().parents[2]
    done = subprocess.run([sys.executable, "-c", code, str(tmp_path)], cwd=root, timeout=120)
    assert done.returncode == 0  # it exited before its library was there
    end = time.monotonic() + 120
    while time.monotonic() < end and (not list(tmp_path.glob("*.so"))
                                      or list(tmp_path.glob("*.building"))):
        time.sleep(0.2)
    assert len(list(tmp_path.glob("twice_*.so"))) == 1
    assert not list(tmp_path.glob("*.building")) and not [d for d in tmp_path.iterdir()
                                                          if d.is_dir()]


def test_a_build_folder_that_cannot_be_written_keeps_casadi(tmp_path) -> None:
    import casadi as ca

    from controllers.common.compiled import LazyCompiled, compile_function

    blocked = tmp_path / "file"
    blocked.write_text("not a folder")
    x = ca.SX.sym("x", 2)
    f = ca.Function("thrice", [x], [3 * x])
    lazy = LazyCompiled(f, build_dir=blocked / "build")
    assert not lazy.compiled and list(lazy(np.array([1.0, 2.0]))) == [3.0, 6.0]
    assert compile_function(f, build_dir=blocked / "build") is None
