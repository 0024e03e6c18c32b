"""Tests of casroll.control.global_law: the chart-free law of the global system.

References: the law's wrench at a chart switch computed in both charts (the outputs must
not depend on the object's chart); the exact rolling reference of the tumble
demonstration (its outputs against the state built from it); convergence of the output
errors from a perturbed start through the pitch crossing and the pole crossings, with
gravity; the closed form of the rotation vector.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from casroll.control.global_law import GlobalTracker, rotation_vector
from casroll.model.attitude import quat_rotation
from casroll.model.system import paper_system
from casroll.sim.global_sim import GlobalSimulator, tumble_motion


def test_rotation_vector_closed_form():
    rng = np.random.default_rng(2)
    for angle in (1e-9, 0.3, 2.0, math.pi - 1e-9):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        q = np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])
        assert_allclose(rotation_vector(quat_rotation(q)), angle * axis, atol=1e-9)
    assert_allclose(rotation_vector(np.eye(3)), np.zeros(3), atol=0)


@pytest.fixture(scope="module")
def tracked():
    rpy = paper_system(name="glaw")  # gravity on
    sim = GlobalSimulator(rpy, dt=4e-3)
    x0, _, ref = tumble_motion(sim, pitch_rate=math.pi / 2)  # 180 degrees in 2 s
    law = GlobalTracker(ref.outputs, kp=400.0, kd=40.0, fn_target=20.0)
    return sim, x0, ref, law


def test_reference_outputs_match_its_state(tracked):
    sim, x0, _, law = tracked
    g = sim.system_for()
    e, ed = law.errors(0.0, x0, g)
    assert np.abs(e).max() < 1e-14 and np.abs(ed).max() < 1e-13


def test_the_wrench_does_not_depend_on_the_chart(tracked):
    """At a state near the pole, the law's wrench in chart 0 and, after the switch, in
    chart 1 are the same (chart-free outputs)."""
    sim, x0, _, law = tracked
    g0 = sim.system_for()
    t = 0.05  # the reference is 30 degrees from the pole before this
    run = sim.run(x0, t, law=law)
    x = run.x[-1]
    charts = tuple(run.charts[-1])
    assert charts != (0, 0, 0, 0)
    # the same physical state in chart 0 at both contacts
    a = sim.atlases["obj"]
    L = g0.layout
    X = g0.state_layout
    y = x.copy()
    for blk, psi in (("U2", "psi1"), ("U4", "psi2")):
        u, v, p, _ = a.switch(1, 0, *x[X[blk]], x[X[psi]][0])
        y[X[blk]], y[X[psi]] = (u, v), p
    drift = sim.system_for(charts).consistency(x)  # the run's own integration drift
    for k, v in g0.consistency(y).items():
        assert v < drift[k] + 1e-13, k
    tau_switched = law(t, x, sim.system_for(charts))
    tau_chart0 = law(t, y, g0)
    assert np.abs(tau_switched - tau_chart0).max() < 1e-9 * (1 + np.abs(tau_chart0).max())
    assert L.ntau == tau_chart0.size


def test_tracks_the_tumble_from_a_perturbed_start(tracked):
    """With gravity, from speed errors of 0.05-0.5: through the pole crossings and pitch
    pi/2 the output errors decay; the attitude error ends below 1 mrad and the contact
    points within 1 mm of the reference; the normal forces stay at the target."""
    sim, x0, _, law = tracked
    g = sim.system_for()
    X, L = g.state_layout, g.layout
    x1 = x0.copy()
    x1[X["nu"]] += np.array([0.1, 0.0, -0.1, 0.5, -0.5, 0.25, 0.05, 0.0, 0.0, -0.05])
    run = sim.run(x1, 2.0, law=law)
    errs = np.array(
        [
            law.errors(t, x, sim.system_for(tuple(c)))[0]
            for t, x, c in zip(run.t, run.x, run.charts, strict=True)
        ]
    )
    late = errs[run.t > 1.5]
    assert np.linalg.norm(late[:, L.nu["w2"]], axis=1).max() < 1e-3  # rad
    assert np.abs(late[:, L.nu["U1d"]]).max() < 1e-3 and np.abs(late[:, L.nu["U3d"]]).max() < 1e-3
    assert np.abs(late).max() < 0.1 * np.abs(errs[run.t < 0.3]).max()
    fn = -run.lam[:, [L.lam.index("F1z"), L.lam.index("F2z")]]
    assert fn.min() > 19.0 and fn.max() < 21.0
    assert len(run.switches) >= 2
    tol = sim.tolerances
    for name, r in run.residuals.items():
        assert r.max() < 1e-2 * getattr(tol, name), name
    R = np.array([quat_rotation(q) for q in run.x[:, X["Q2"]]])
    assert R[:, 2, 0].min() < -0.999  # the object's body x axis passed the vertical
    # the end: the ball turned by 180 degrees about the horizontal contact line (world y),
    # the contacts back where they started on the plates
    R_goal = np.diag([-1.0, 1.0, -1.0]) @ quat_rotation(x0[X["Q2"]])
    assert np.linalg.norm(rotation_vector(R[-1].T @ R_goal)) < 1e-3
    assert np.abs(run.x[-1, X["U1"]] - x0[X["U1"]]).max() < 1e-3
    assert np.abs(run.x[-1, X["U3"]] - x0[X["U3"]]).max() < 1e-3


def test_bad_gains_are_refused(tracked):
    _, _, ref, _ = tracked
    with pytest.raises(ValueError, match="kp"):
        GlobalTracker(ref.outputs, kp=-1.0)


def test_cone_squeeze_keeps_the_forces_in_the_cones(tracked):
    """With gravity the plates hold the 2 kg ball by friction: the "cone" squeeze (the RPY
    law's internal forces) keeps |Ft| <= mu fn and fn >= fn_min at every sample, through a
    chart switch; a fixed 1 N squeeze would need |Ft| ~ 10 fn (a slipping grasp)."""
    sim, x0, ref, _ = tracked
    L = sim.layout
    ratios = {}
    for mode, kw in (("cone", {"fn_min": 1.0, "mu": 0.5}), ("target", {"fn_target": 1.0})):
        law = GlobalTracker(ref.outputs, kp=400.0, kd=40.0, squeeze=mode, **kw)
        run = sim.run(x0, 0.6, law=law)
        fn = -run.lam[:, [L.lam.index("F1z"), L.lam.index("F2z")]]
        ft = np.stack([np.linalg.norm(run.lam[:, L.lam[f"Ft{k}"]], axis=1) for k in (1, 2)], 1)
        ratios[mode] = (ft / fn).max()
        if mode == "cone":
            assert fn.min() >= 1.0 - 1e-9 and not law.cone_failures
            assert len(run.switches) == 2
    assert ratios["cone"] <= 0.5 + 1e-9 and ratios["target"] > 5.0
    with pytest.raises(ValueError, match="squeeze"):
        GlobalTracker(ref.outputs, squeeze="min-norm")
