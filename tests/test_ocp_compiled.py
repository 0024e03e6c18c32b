"""The planner's compiled per-interval Functions (issue 12): same numbers as the SX VM,
cached, a logged VM fallback, and repeated solves from new initial states.

The compiled C of each per-interval Function is checked against the SX Function it was
generated from on random inputs (1e-12); the plans of both evaluation paths against each
other (same iterations, same cost); the re-plan from a perturbed state against a cold
plan of the problem that starts there (an independent solve from the default guess).
"""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose

from casroll.model.system import paper_system
from ocp import GraspPlanner, grasp_adaptation_problem, static_hold_problem


@pytest.fixture(scope="module")
def system():
    return paper_system()


@pytest.fixture(scope="module")
def planner(system):
    """The default structure (paper model, object path, Radau 3): one compile per cache."""
    pl = GraspPlanner(grasp_adaptation_problem(system, N=8), quiet=True)
    pl.setup()
    return pl


def _random_inputs(F, rng):
    args = []
    for i in range(F.n_in()):
        name, shape = F.name_in(i), F.size_in(i)
        if name == "h":
            args.append(np.array([[0.05 + 0.05 * rng.random()]]))
        elif name in ("zi", "x0", "x1", "Xc"):
            # States near the start, where the charts and RPY angles are regular.
            args.append(0.3 * rng.standard_normal(shape))
        else:
            args.append(rng.standard_normal(shape))
    return args


def test_compiled_blocks_equal_the_sx_functions(planner):
    """Every compiled per-interval Function equals its SX original to 1e-12 (relative)."""
    assert planner.evaluation_used == "compiled"
    rng = np.random.default_rng(12)
    sx = planner.transcription.blocks
    for role, F in planner.blocks.items():
        assert F.is_a("External") and not sx[role].is_a("External")
        assert F.name() == sx[role].name()
        for _ in range(5):
            args = _random_inputs(sx[role], rng)
            want = [np.array(v).ravel() for v in sx[role].call(args)]
            got = [np.array(v).ravel() for v in F.call(args)]
            for w, g in zip(want, got, strict=True):
                assert np.all(np.isfinite(w)) and w.size > 0
                scale = max(1.0, float(np.max(np.abs(w))))
                assert np.max(np.abs(g - w)) <= 1e-12 * scale, role


def test_second_planner_loads_from_the_cache(system, planner, caplog):
    """Another N and other weights: the same Functions, loaded without compiling."""
    pb = grasp_adaptation_problem(system, N=12, mu=0.6)
    with caplog.at_level(logging.INFO):
        other = GraspPlanner(pb)
        other.blocks  # noqa: B018
    assert other.evaluation_used == "compiled" and other._compiled.cache_hit
    assert not any("compiling" in r.message for r in caplog.records)


def test_compiled_and_vm_plans_agree(system, planner):
    """Both evaluation paths reach the same optimum on the same iterations."""
    pb = planner.problem
    vm = GraspPlanner(pb, quiet=True, evaluation="vm")
    assert vm.evaluation_used == "vm"
    a, b = planner.solve(), vm.solve()
    assert a.meta["evaluation"] == "compiled" and b.meta["evaluation"] == "vm"
    assert a.meta["iterations"] == b.meta["iterations"]
    assert_allclose(a.cost, b.cost, rtol=1e-9)
    assert_allclose(a.V, b.V, rtol=0, atol=1e-7 * (1 + np.max(np.abs(b.V))))


def test_no_compiler_falls_back_to_the_vm_with_a_warning(system, monkeypatch, tmp_path, caplog):
    """Without a working compiler (and a cold cache) the planner logs why and uses the VM."""
    monkeypatch.setenv("CASROLL_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    pl = GraspPlanner(static_hold_problem(system, T=1.0, N=3), quiet=True)
    with caplog.at_level(logging.WARNING, logger="ocp.solve"):
        blocks = pl.blocks
    assert pl.evaluation_used == "vm (no compiled code)"
    assert all(not F.is_a("External") for F in blocks.values())
    msgs = [r.message for r in caplog.records if r.levelno == logging.WARNING]
    assert any("SX virtual machine" in m and "no-such-cc" in m for m in msgs)


def test_evaluation_is_validated(system):
    with pytest.raises(ValueError, match="evaluation must be one of"):
        GraspPlanner(static_hold_problem(system, T=1.0, N=3), evaluation="jit")


def test_replan_from_a_new_initial_state_matches_a_cold_plan(system, planner):
    """MPC use: the same planner re-solved from a perturbed start (both contacts 0.02 rad
    lower on the ball, warm start from the previous plan) reaches the optimum that a new
    planner of the problem starting there finds from its default guess."""
    first = planner.solve()
    pb = planner.problem
    U0 = np.array(pb.U0)
    U0[system.layout.U.indices(["u2", "u4"])] += 0.02
    moved = replace(pb, U0=tuple(U0))
    x0 = moved.initial_state
    again = planner.replan(x0, first)
    assert again.meta["initial_state"] == "given" and again.meta["warm_solver"]
    assert_allclose(again.X[0], x0, rtol=0, atol=1e-12)
    ref = GraspPlanner(moved, quiet=True).solve()
    assert_allclose(again.cost, ref.cost, rtol=1e-6)
    assert abs(again.cost - first.cost) > 1e-4 * first.cost  # it did re-plan
    U = system.layout.x["U"]
    assert np.max(np.abs(again.X[:, U] - first.X[:, U])) > 0.01
    # The planner's own problem is untouched: a plain solve starts at its state again.
    assert_allclose(planner.solve(warm_start=first).X[0], pb.initial_state, atol=1e-12)


def test_initial_state_is_checked(planner):
    x0 = planner.problem.initial_state
    with pytest.raises(ValueError, match="38 finite numbers"):
        planner.solve(initial_state=x0[:10])  # index-ok: too short a state, not a block
    bad = x0.copy()
    bad[0] += 0.01  # effector 1 moved off the ball
    with pytest.raises(ValueError, match="contact points are apart"):
        planner.solve(initial_state=bad)
    Lx = planner.problem.system.layout.x
    off = planner.problem.system.consistent_state(
        x0[Lx["X2"]] + [0.0, 0.0, 0.01], x0[Lx["Phi2"]], x0[Lx["contact1"]], x0[Lx["contact2"]]
    )
    with pytest.raises(ValueError, match="object path's start"):
        planner.solve(initial_state=off)
