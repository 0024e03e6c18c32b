"""The reduced re-plan window (ocp.reduced.ReducedWindow): the effectors' poses eliminated.

Checked against independent references:

* the closed-form lift against ``TwoArmSystem.consistent_state`` (numpy, the numerical
  path through ``Surface.evaluate`` and ``rpy_from_matrix``) at random contact points;
* a reduced window against the full 38-state window NLP solved from the same start (a
  second formulation of the same problem): the same solution to round-off;
* its plan check against hand-made violations of a defect, a cone and a bound;
* the refusals (arms that are not free effectors, bad options, an inconsistent start).
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from casroll import paper_system
from casroll.model.effector import RigidEffector
from casroll.model.layout import LAMBDA
from casroll.ocp.diagnostics import tau_labels
from casroll.ocp.problem import grasp_adaptation_problem
from casroll.ocp.reduced import ReducedWindow, reducible
from casroll.ocp.replan import Replanner
from casroll.ocp.solve import GraspPlanner


def _wrap(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


@pytest.fixture(scope="module")
def setup():
    system = paper_system()
    problem = grasp_adaptation_problem(system, shift=0.05, move_time=0.5, T=0.6, N=12)
    plan = GraspPlanner(problem, quiet=True).solve()
    kw = {"period": 0.05, "window": 0.3, "N": 6, "max_iter": 100, "tol": 1e-8}
    full = Replanner(problem, plan, 1e-3, reduced="off", **kw)
    # IPOPT in both (newton=False): the two formulations' iterates then stop at the same
    # point; the Newton steps against IPOPT on the reduced window: tests/test_replan_newton.py
    red = Replanner(problem, plan, 1e-3, reduced="auto", newton=False, **kw)
    return system, plan, full, red


def test_lift_is_the_contact_geometry(setup):
    system, plan, _, red = setup
    rw = red.window_nlp
    assert isinstance(rw, ReducedWindow) and reducible(system)
    L = system.layout.x
    rng = np.random.default_rng(3)
    x_plan = plan.state([0.3])[0]
    for _ in range(5):
        Uc1 = x_plan[L["contact1"]] + rng.normal(0, 0.05, 5)
        Uc2 = x_plan[L["contact2"]] + rng.normal(0, 0.05, 5)
        Phi2 = x_plan[L["Phi2"]] + rng.normal(0, 0.3, 3)
        X2 = rng.normal(0, 0.2, 3)
        x = system.consistent_state(X2, Phi2, Uc1, Uc2, nu=rng.normal(0, 1, system.layout.nnu))
        z = np.array(rw.lift(x[rw.keep])).ravel()
        d = z - x
        d[rw._angles] = _wrap(d[rw._angles])
        assert np.abs(d).max() < 1e-12
        res = system.consistency(z)
        assert res["gap"] < 1e-12 and res["normal"] < 1e-12 and res["psi"] < 1e-12


def test_reduced_window_equals_the_full_window(setup):
    system, plan, full, red = setup
    assert full.window_nlp is None
    rng = np.random.default_rng(0)
    rw = red.window_nlp
    for t in (0.05, 0.1, 0.15, 0.2):
        xm = plan.state([t])[0].copy()
        xm[system.layout.x["X2"]] += rng.normal(0, 0.5e-3, 3)
        ref_f, ref_r = full.replan(t, xm), red.replan(t, xm)
        assert red.last.meta["window_nlp"].startswith("reduced")
        assert full.last.meta["window_nlp"] == "full"
        Vf, Vr = full.last.V, red.last.V
        # the shared variables: one solution; the effector poses: the full window's
        # collocation of them against their exact values
        assert np.abs(Vf[rw.var_index] - Vr[rw.var_index]).max() < 1e-7
        arm = np.setdiff1d(np.arange(Vf.size), rw.var_index)
        assert 0 < np.abs(Vf[arm] - Vr[arm]).max() < 1e-4
        assert abs(full.last.cost - red.last.cost) < 1e-9 * abs(full.last.cost)
        assert np.abs(np.asarray(ref_f.y) - np.asarray(ref_r.y)).max() < 1e-8
        assert np.abs(full.last.tau - red.last.tau).max() < 1e-3  # N: poses differ ~1e-6
    # the effector poses handed over are consistent with the contacts at every point
    for xk in red.last.Xc[::3]:
        assert system.consistency(xk)["gap"] < 1e-12
    # the initial node is the measured (consistent) state itself
    assert np.allclose(red.last.X[0], red.consistent(xm), atol=1e-12)


def test_the_reduced_window_builds_no_full_window_blocks(setup):
    """Solved as the reduced NLP, the window's planner reads its plans (torques, the
    reference) in the reduced NLP's evaluation mode: the full window's per-interval
    Functions are never built (on a cold cache, 12 s of compiler CPU for the paper's model)."""
    _, plan, full, red = setup
    red.setup()
    for r in (full, red):  # no earlier test may have re-planned in this process (xdist)
        if r.last is None:
            r.replan(0.05, plan.state([0.05])[0])
    assert red.last is not None
    assert "blocks" not in red.planner.__dict__
    assert red.planner.evaluation_used == red.window_nlp.evaluation_used
    assert red.last.meta["evaluation"] == red.window_nlp.evaluation_used
    assert "blocks" in full.planner.__dict__  # the full window's own, for comparison


def test_reduced_check_names_the_full_rows(setup):
    """Replanner.check of a reduced window: the reduced NLP's rows and bounds, named as the
    full window's; the effector defects (not collocated there) are not checked."""
    system, plan, _, red = setup
    t = 0.05
    xm = plan.state([t])[0]
    red.reset()
    red.replan(t, xm)
    lbx, ubx = red.bounds(t, red.consistent(xm))
    V = red.last.V
    assert red.check(V, lbx, ubx) is None
    tr = red.planner.transcription  # the full window's layout
    X, Xc, W = tr.unpack(V)
    Xc2 = Xc.copy()
    Xc2[system.layout.x.index("u2"), 4] += 1e-3  # a contact coordinate, interval 3
    name, viol = red.check(tr.pack(X, Xc2, W), lbx, ubx)
    assert name.startswith("collocation defect of u2") and viol > 1e-5
    Xc3 = Xc.copy()
    Xc3[red.window_nlp.arm_states[0], 4] += 1e-3  # an effector pose: not a row here
    assert red.check(tr.pack(X, Xc3, W), lbx, ubx) is None
    W2 = W.copy()
    W2[LAMBDA.indices(("F1x",))[0], 7] += 50.0
    name, viol = red.check(tr.pack(X, Xc, W2), lbx, ubx)
    assert viol > 1.0 and "interval" in name
    lbx2 = lbx.copy()
    i = int(red.window_nlp.var_index[3])
    lbx2[i] = V[i] + 0.5  # a bound moved past the solution (the rows still hold)
    name, viol = red.check(V, lbx2, ubx)
    assert name == f"variable bound {i}" and abs(viol - 0.5) < 1e-12
    assert red.check(np.full_like(V, np.nan), lbx, ubx)[1] == np.inf


def test_inconsistent_start_is_refused(setup):
    _, plan, _, red = setup
    rw = red.window_nlp
    x = red.consistent(plan.state([0.05])[0])
    red_V = np.zeros(rw.transcription.n_var)
    red_V[: rw.keep.size] = x[rw.keep]
    x_bad = x.copy()
    x_bad[rw.arm_states[0]] += 1e-3  # effector 1 moved off its contact
    with pytest.raises(RuntimeError, match="not consistent"):
        rw.expand(red_V, x_bad)


def test_refusals():
    free = RigidEffector(body=None)
    other = SimpleNamespace(name="ur5")
    assert reducible(SimpleNamespace(arms=(free, free)))
    assert not reducible(SimpleNamespace(arms=(free, other)))
    planner = SimpleNamespace(problem=SimpleNamespace(system=SimpleNamespace(arms=(free, other))))
    with pytest.raises(ValueError, match="closed form"):
        ReducedWindow(planner)


def test_bad_reduced_option(setup):
    _, plan, full, _ = setup
    with pytest.raises(ValueError, match="reduced must be one of"):
        Replanner(full.problem, plan, 1e-3, period=0.05, window=0.3, N=6, reduced="yes")


def test_binding_torque_bound_reads_the_exact_poses(setup):
    """Where a torque bound binds, the effector poses matter: the reduced window reads the
    exact (lifted) ones, the full window its collocated ones, so the two differ by that
    collocation error, and the reduced window keeps the bound at its points with the exact
    poses while the full window, read with them, exceeds it by that error. The cap (19 N on
    arm 1's z force, 19.5 N unconstrained) is set on the rows' bounds (the rows are
    tau / tau_max), so the compiled functions of the other tests serve."""
    _, plan, proto, _ = setup
    problem = proto.problem
    i, cap = 2, 19.0
    kw = {"period": 0.05, "window": 0.3, "N": 6, "max_iter": 100, "tol": 1e-8}
    full = Replanner(problem, plan, 1e-3, reduced="off", **kw)
    red = Replanner(problem, plan, 1e-3, reduced="on", **kw)
    label = f"torque bound on {tau_labels(problem.system.layout)[i]},"
    for rp in (full, red):
        pl = rp.planner
        lbg, ubg = (b.copy() for b in pl._g_bounds)
        rows = [k for k in range(lbg.size) if pl.constraint_name(k).startswith(label)]
        assert len(rows) == pl.transcription.N
        ubg[rows], lbg[rows] = cap / problem.tau_max[i], -cap / problem.tau_max[i]
        pl.__dict__["_g_bounds"] = (lbg, ubg)
    x = plan.state([0.05])[0]
    full.replan(0.05, x)
    red.replan(0.05, x)
    a, b = full.last, red.last
    d = red.collocation.d
    enforced = np.abs(b.tau[d - 1 :: d, i])  # g_end: the last point of every interval
    assert np.sum(enforced > cap * (1 - 1e-6)) >= 1  # the bound binds
    assert np.all(enforced <= cap * (1 + 1e-6))
    iv = red.window_nlp.var_index
    # measured: 1.8e-3 (N, on forces of ~10 N) and 4.6e-5: the bound binds on poses that
    # differ by ~4e-5 between the two windows
    assert np.abs(a.V[iv] - b.V[iv]).max() < 5e-3
    assert abs(a.cost - b.cost) < 2e-4 * abs(a.cost)
    # the full window read with the exact poses: over the cap by its pose error only
    # (measured 1.6e-4 N), where the reduced window keeps it
    tr = full.planner.transcription
    X, Xc, W = tr.unpack(red.window_nlp.expand(a.V[iv], a.X[0]))
    A = full.planner.accelerations(X, Xc)
    tau = np.array(full.planner.mapped_readout("arm_forces", Xc.shape[1])(Xc, A, W)).T
    over = np.abs(tau[d - 1 :: d, i]).max() - cap
    assert 0 < over < 1e-3


def test_joint_arms_reduce_to_the_same_window():
    """PUMA-like JointArms: the lift is their closed-form IK (the arms' branch), checked
    against consistent_state (numerical check_pose path); one window equals the full
    window's (both in the SX VM here: the blocks are over the auto-compile size)."""
    from casroll.arms import scenes

    system = scenes.arms_system("puma")
    assert reducible(system)
    problem = grasp_adaptation_problem(system, shift=0.05, move_time=0.5, T=0.6, N=12)
    plan = GraspPlanner(problem, quiet=True).solve()
    kw = {"period": 0.05, "window": 0.3, "N": 6, "max_iter": 100, "tol": 1e-8}
    full = Replanner(problem, plan, 1e-3, reduced="off", **kw)
    red = Replanner(problem, plan, 1e-3, reduced="auto", **kw)
    rw = red.window_nlp
    L = system.layout.x
    x0 = plan.state([0.2])[0]
    rng = np.random.default_rng(5)
    for _ in range(3):  # near the plan: inside the arms' workspace, on their branch
        x = system.consistent_state(
            x0[L["X2"]] + rng.normal(0, 0.01, 3),
            x0[L["Phi2"]] + rng.normal(0, 0.05, 3),
            x0[L["contact1"]] + rng.normal(0, 0.02, 5),
            x0[L["contact2"]] + rng.normal(0, 0.02, 5),
        )
        z = np.array(rw.lift(x[rw.keep])).ravel()
        d = z - x
        d[rw._angles] = _wrap(d[rw._angles])
        assert np.abs(d).max() < 1e-10
    xm = plan.state([0.05])[0]
    full.replan(0.05, xm)
    red.replan(0.05, xm)
    a, b = full.last, red.last
    assert np.abs(a.V[rw.var_index] - b.V[rw.var_index]).max() < 1e-6  # measured 4e-9
    assert abs(a.cost - b.cost) < 1e-9 * abs(a.cost)
    for xk in b.Xc[::4]:
        assert system.consistency(xk)["gap"] < 1e-12
