"""The fast paths a new user meets (issue 27): the compiled law by default, cache keys
free of install paths, one simulator build for a mass sweep.

No timing is asserted here: what is checked is *which* path runs and that the paths give
the same numbers (the compiled law against the SX virtual machine on random consistent
states, both the feasible squeeze and the least-bad fallback).
"""

from __future__ import annotations

import logging
import math
import re
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from casroll.codegen import CompilerError, compiled_law, resolve_compiler
from casroll.control.law import OUTPUT_I, Tracker
from casroll.model.system import paper_system


def _has_compiler() -> bool:
    try:
        resolve_compiler(None)
    except CompilerError:
        return False
    return True


needs_cc = pytest.mark.skipif(not _has_compiler(), reason="no C compiler")


@pytest.fixture(scope="module")
def tracker():
    return Tracker(paper_system(), OUTPUT_I)


def _states(system, n: int, seed: int) -> np.ndarray:
    """``n`` consistent states near the paper's grasp with random velocities."""
    rng = np.random.default_rng(seed)
    h = 0.5 * math.pi
    xs = []
    for _ in range(n):
        u = rng.uniform(-0.3, 0.3, 6)
        xs.append(
            system.consistent_state(
                rng.normal(0.0, 0.2, 3),
                rng.uniform(-0.6, 0.6, 3),
                [*rng.uniform(-0.08, 0.08, 2), h + u[0], h + u[1], h + u[2]],
                [*rng.uniform(-0.08, 0.08, 2), h + u[3], -h + u[4], -h + u[5]],
                rng.normal(0.0, 0.3, 10),
            )
        )
    return np.array(xs)


def _close(a, b, tol: float = 1e-12) -> None:
    a, b = np.asarray(a, float).ravel(), np.asarray(b, float).ravel()
    np.testing.assert_allclose(a, b, rtol=tol, atol=tol * max(1.0, float(np.max(np.abs(b)))))


@needs_cc
def test_the_default_law_is_compiled_and_equals_the_vm(tracker):
    law = compiled_law(tracker)
    assert law.path == "compiled"
    assert law.function.class_name() == "External"  # generated C, not the SX Function
    vm = compiled_law(tracker, "vm")
    assert vm.path == "vm" and vm.function is tracker.law
    rng = np.random.default_rng(3)
    seen_ok = set()
    for k, x in enumerate(_states(tracker.system, 12, seed=11)):
        y, y1 = (np.array(a).ravel() for a in tracker.output_fn(x))
        yd = y + rng.normal(0.0, 0.01, y.size)
        yd1 = y1 + rng.normal(0.0, 0.05, y.size)
        yd2 = rng.normal(0.0, 0.5, y.size)
        # every third state with a small friction coefficient: the least-bad squeeze
        p = tracker.params(mu=0.05 if k % 3 == 0 else 0.8)
        want = [np.array(o).ravel() for o in tracker.law(x, yd, yd1, yd2, p)]  # SX VM
        tau, lam, ok = law(x, yd, yd1, yd2, p)
        _close(tau, want[0])
        _close(lam, want[1])
        assert ok == want[2][0]
        for got, w in zip(vm(x, yd, yd1, yd2, p), want, strict=True):
            _close(got, w)
        seen_ok.add(ok)
    assert seen_ok == {0.0, 1.0}  # both branches of the squeeze were compared


@needs_cc
def test_a_second_call_loads_the_cached_law(tracker, tmp_path, caplog):
    with caplog.at_level(logging.INFO, logger="casroll.codegen"):
        first = compiled_law(tracker, cache_dir=tmp_path)
    assert "compiling the control law of paper_outI" in caplog.text
    # the cold build states its measured time, and that it is cached
    assert re.search(r"law_paper_outI: built in [0-9.]+ s .*compiler CPU.*cached in", caplog.text)
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="casroll.codegen"):
        again = compiled_law(tracker, cache_dir=tmp_path)
    assert "compil" not in caplog.text  # nothing built
    assert again.source == first.source


def test_without_a_compiler_auto_falls_back_to_the_vm(tracker, tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    with caplog.at_level(logging.WARNING, logger="casroll.codegen"):
        law = compiled_law(tracker, cache_dir=tmp_path / "cache")
    assert law.path == "vm" and law.function is tracker.law
    assert "virtual machine" in caplog.text and "no-such-cc" in caplog.text
    with pytest.raises(CompilerError, match="no-such-cc"):
        compiled_law(tracker, "compiled", cache_dir=tmp_path / "cache")


def test_bad_arguments_are_clear_errors(tracker):
    with pytest.raises(ValueError, match="evaluation must be one of auto, compiled, vm"):
        compiled_law(tracker, "fast")
    with pytest.raises(TypeError, match="need a Tracker"):
        compiled_law(tracker.law)
    vm = compiled_law(tracker, "vm")
    x = _states(tracker.system, 1, seed=1)[0]
    with pytest.raises(ValueError, match="needs 38x1 values"):
        short = x[:-1]  # index-ok: a state one entry short, not a block
        vm(short, np.zeros(10), np.zeros(10), np.zeros(10), tracker.params())


def test_tracker_law_stays_the_sx_function_for_graphs(tracker):
    # other code embeds tracker.law in SX/MX graphs: it is untouched by the fast path
    assert isinstance(tracker.law, ca.Function) and tracker.law.class_name() == "SXFunction"
    mx = [ca.MX.sym(n, tracker.law.size1_in(i)) for i, n in enumerate(tracker.law.name_in())]
    assert tracker.law(*mx)[0].shape == (12, 1)


# ---------------------------------------------------------------- the MPC step's cache key
def _fake_casadi(root, header: bytes = b"/* daqp api */\n"):
    (root / "include" / "daqp").mkdir(parents=True)
    (root / "include" / "daqp" / "api.h").write_bytes(header)
    (root / "include" / "daqp" / "types.h").write_bytes(b"typedef double c_float;\n")
    (root / "libdaqpstat.a").write_bytes(b"!<arch>\nnot really an archive\n")
    return root


def test_the_mpc_step_key_holds_no_install_path(tmp_path, monkeypatch):
    from casroll.mpc import step

    monkeypatch.setenv("CASROLL_CACHE", str(tmp_path / "cache"))
    z = ca.SX.sym("x")
    F = ca.Function("mpc_step_stub", [z], [2 * z])
    a = _fake_casadi(tmp_path / "venv_a" / "casadi")
    b = _fake_casadi(tmp_path / "other" / "site-packages" / "casadi")
    da, db = step.solver_dependencies("daqp", a), step.solver_dependencies("daqp", b)
    assert step.step_key(F, "daqp", da) == step.step_key(F, "daqp", db)
    # the compiler sees the same (content-addressed) copy: same flags, same library key
    assert (da.flags, da.link) == (db.flags, db.link)
    assert str(a) not in da.flags + da.link and str(b) not in db.flags + db.link
    copy = Path(da.link).parent
    assert (copy / "include" / "daqp" / "api.h").read_bytes() == b"/* daqp api */\n"
    # the default is the imported CasADi's folder, whatever its path
    monkeypatch.setattr(step, "_casadi_dir", lambda: b)
    assert step.solver_dependencies("daqp") == db
    # a header that differs is another key, and another copy
    c = _fake_casadi(tmp_path / "venv_c" / "casadi", header=b"/* daqp api, patched */\n")
    dc = step.solver_dependencies("daqp", c)
    assert step.step_key(F, "daqp", dc) != step.step_key(F, "daqp", da)
    assert dc.flags != da.flags
    # qrqp compiles against nothing of CasADi's folder
    assert step.solver_dependencies("qrqp", a).link == ""
    with pytest.raises(FileNotFoundError, match="use solver='qrqp'"):
        step.solver_dependencies("daqp", tmp_path / "empty")


# ---------------------------------------------------------------- Simulator.run's fixed cost
def test_the_plates_are_found_once_per_simulator(tracker, monkeypatch):
    from casroll.scenario.tasks import centering_task
    from casroll.sim import simulator as simmod

    calls = []
    real = simmod.plate_edges
    monkeypatch.setattr(simmod, "plate_edges", lambda s: calls.append(s) or real(s))
    task = centering_task(tracker.system)
    sim = simmod.Simulator(tracker, dt=1e-3, compiled=False)
    a = sim.run(task.x0, task.reference, 0.01)
    b = sim.run(task.x0, task.reference, 0.01)
    assert len(calls) == 1  # formerly once per run: a symbolic comparison of the charts
    assert a.meta["plates"] == b.meta["plates"] == real(tracker.system)
    a.meta["plates"]["U1 (effector 1)"][0][0] = 99.0  # one result's meta is its own
    assert sim.run(task.x0, task.reference, 0.01).meta["plates"] == real(tracker.system)
