"""Receding-horizon re-planning (ocp.replan) and the ``casroll mpc`` command."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from casroll import paper_system
from casroll.cli.driver import main
from casroll.ocp.problem import grasp_adaptation_problem
from casroll.ocp.replan import Replanner, check_period
from casroll.ocp.solve import GraspPlanner


def test_check_period():
    assert check_period(0.1, 1e-3) == 100
    with pytest.raises(ValueError, match="not a multiple of the control period"):
        check_period(0.0105, 1e-3)
    with pytest.raises(ValueError, match="positive"):
        check_period(0.0, 1e-3)


@pytest.fixture(scope="module")
def small():
    system = paper_system()
    problem = grasp_adaptation_problem(system, shift=0.05, move_time=0.5, T=0.6, N=12)
    plan = GraspPlanner(problem, quiet=True).solve()
    return problem, plan


@pytest.mark.slow
def test_replan_warm_equals_cold(small):
    """A warm re-plan from a perturbed measured state reaches the same optimum as a cold
    solve of the same window problem, starts at the measured (projected) state, keeps its
    cones, and hands the task's object path with the re-planned contacts."""
    problem, plan = small
    # tol 1e-8 (the offline planner's): both solves at the optimum (the default, looser
    # window tol and the stop at the first iterate passing the check are tested in
    # test_replan_speed.py against this optimum)
    rp = Replanner(
        problem,
        plan,
        1e-3,
        period=0.05,
        window=0.3,
        N=6,
        max_iter=100,
        tol=1e-8,
        stop_at_check=False,
    )
    rp.reset()
    x1 = plan.state([0.05])[0].copy()
    x1[6:9] += [0.4e-3, -0.3e-3, 0.2e-3]
    ref1 = rp.replan(0.05, x1)  # cold (no previous window)
    x2 = plan.state([0.1])[0].copy()
    x2[6:9] += [-0.2e-3, 0.3e-3, 0.1e-3]
    ref2 = rp.replan(0.1, x2)  # warm from the shifted previous window
    warm = rp.last
    assert warm.meta["warm_solver"]
    rp2 = Replanner(problem, plan, 1e-3, period=0.05, window=0.3, N=6, max_iter=200, tol=1e-8)
    rp2.reset()
    rp2.replan(0.1, x2)  # cold, same window
    cold = rp2.last
    assert abs(warm.cost - cold.cost) <= 1e-6 * (1 + abs(cold.cost))
    assert np.abs(warm.X - cold.X).max() < 1e-4
    x0 = rp.consistent(x2)
    assert np.abs(warm.X[0] - x0).max() < 1e-12
    pose = problem.system.layout.x["object"]
    assert np.abs(x0[pose] - x2[pose]).max() < 1e-12  # measured pose kept
    assert warm.cone_margin().min() > -1e-6
    # the reference: the task's object path, the window's contacts, absolute time
    off = rp._offline.sample(ref2.t)
    assert np.abs(np.asarray(ref2.y)[0:6] - off[0:6]).max() < 1e-12
    assert abs(ref2.t[0] - 0.1) < 1e-12 and abs(ref1.t[0] - 0.05) < 1e-12
    assert np.abs(np.asarray(ref2.y)[6:10, 0] - x2[[20, 21, 25, 26]]).max() < 1e-9


@pytest.mark.slow
def test_failed_replan_keeps_last_plan(small, caplog):
    problem, plan = small
    rp = Replanner(problem, plan, 1e-3, period=0.05, window=0.3, N=6, max_iter=1)
    rp.reset()
    x = plan.state([0.05])[0]
    with caplog.at_level(logging.WARNING, logger="ocp.replan"):
        refs = [rp.update(0.001 * k, x) for k in range(120)]
    events = [e for _, e in refs]
    assert events.count(-1) == 2 and 1 not in events  # at t = 0.05 and 0.1: both fail
    assert all(r is rp._offline for r, _ in refs)  # the last good plan (the offline one)
    assert rp.stats.failed == 2
    assert len(rp.stats.total_s) == 2 and len(rp.stats.solve_s) == 2  # failures timed too
    assert all(a >= s for a, s in zip(rp.stats.total_s, rp.stats.solve_s, strict=True))
    d = rp.stats.as_dict()
    assert d["replan_all_in_ms_median"] >= d["replan_ms_median"] > 0
    assert len([r for r in caplog.records if "keeping the last good plan" in r.getMessage()]) == 1
    x_bad = x.copy()
    x_bad[3] = np.nan
    with pytest.raises(ValueError, match="38 finite numbers"):
        rp.consistent(x_bad)


def test_cli_mpc_bad_input(tmp_path):
    out = tmp_path / "run"
    for bad in (
        "mpc.controllers=tracker,nope",
        "mpc.replan_period=0.0105",
        "mpc.horizon=1000",
        "mpc.solver=cplex",
        "mpc.facets=2",
        "mpc.replan_tail=nope",
        "mpc.replan_reduced=nope",
        "mpc.replan_reduced_pivot_order=1",
        "mpc.replan_degree=0",
        "mpc.replan_scheme=lobatto",
        "mpc.replan_tol=-1",
    ):
        assert main(["mpc", "-q", "--out", str(out), "--set", bad]) == 2
        assert not out.exists()
    # the reduced window insisted on for a redundant arm (the Panda: neither closed-form
    # coordinates nor the arms' window, ocp.arms_window): refused before any planning
    # (URDF arms need casroll[urdf], part of the test extra)
    pytest.importorskip("adam")
    sets = ["--set", "model.arms=panda", "--set", "mpc.replan_reduced=on"]
    assert main(["mpc", "-q", "--out", str(out), *sets]) == 2
    assert not out.exists()


@pytest.mark.slow
def test_cli_mpc_quick_run(tmp_path):
    """A short scenario end to end: exit 0, the three rows, the figure."""
    import json

    out = tmp_path / "run"
    sets = [
        "plan.T=0.4",
        "plan.N=8",
        "grasp_adaptation.move_time=0.3",
        "grasp_adaptation.shift=0.03",
        "mpc.push_start=0.2",
        "mpc.replan_window=0.2",
        "mpc.replan_N=4",
    ]
    args = ["mpc", "-q", "--out", str(out)]
    for s in sets:
        args += ["--set", s]
    assert main(args) == 0
    summary = json.loads((out / "summary.json").read_text())["mpc"]
    assert [r["controller"] for r in summary["rows"]] == ["tracker", "tracker+I", "mpc+replan"]
    assert (out / "mpc_robustness.png").stat().st_size > 0
    assert "| mpc+replan |" in (out / "table.md").read_text()


def test_window_path_blends_back_onto_the_task_path(small):
    """The window's object path starts at the measured pose and is the task's path again
    from recovery_time on (the quintic blend 10 s^3 - 15 s^4 + 6 s^5 reaches 1), with
    zero slope at both ends."""
    problem, plan = small
    rp = Replanner(problem, plan, 1e-3, period=0.05, window=0.3, N=6, recovery_time=0.2)
    t_r = 0.1
    task = np.asarray(problem.object_path(t_r), float).ravel()
    measured = task + np.array([1e-3, -2e-3, 0.5e-3, 1e-3, 0.0, -1e-3])
    tau = np.array([0.0, 1e-6, 0.1, 0.2 - 1e-6, 0.2, 0.25, 0.3])
    path = rp.path_at(t_r, measured, tau)
    base = np.array([np.asarray(problem.object_path(t_r + s), float).ravel() for s in tau]).T
    off = measured - task
    assert np.abs(path[:, 0] - measured).max() < 1e-15
    assert np.abs(path[:, 4:] - base[:, 4:]).max() < 1e-15  # offset gone from 0.2 s on
    assert np.abs(path[:, 2] - (base[:, 2] + 0.5 * off)).max() < 1e-12  # half-way: 1/2
    # flat ends: the offset's weight moves by O(tau^3) near both ends
    assert np.abs(path[:, 1] - base[:, 1] - off).max() < 1e-12
    assert np.abs(path[:, 3] - base[:, 3]).max() < 1e-12
