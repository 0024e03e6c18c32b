"""The sweep's parametric true plant against TwoArmSystem and Newton's law for the ball."""

from __future__ import annotations

import numpy as np
import pytest

from casroll import paper_system
from casroll.model.rigid import RigidBody, rot_rpy
from casroll.scenario.tasks import centering_task
from casroll.sim.plants import ParametricPlant, theta_of


@pytest.fixture(scope="module")
def state():
    s = paper_system()
    x = centering_task(s).x0.copy()
    rng = np.random.default_rng(3)
    x[s.layout.x["nu"]] = 0.3 * rng.standard_normal(10)  # moving: Coriolis terms matter
    return s, x, 10 * rng.standard_normal(12)


def test_equals_the_system_with_the_same_or_another_body(state):
    s, x, tau = state
    pp = ParametricPlant(s)
    for body in (
        s.obj_body,
        RigidBody.solid_sphere(2.7, 0.1),
        RigidBody(1.6, ((0.01, 0.001, 0.0), (0.001, 0.007, 0.0005), (0.0, 0.0005, 0.009))),
    ):
        true = paper_system(obj_body=body)
        xd, lam = (np.array(v).ravel() for v in pp.dynamics(x, tau, theta_of(body), np.zeros(6)))
        np.testing.assert_allclose(xd, np.array(true.xdot(x, tau)).ravel(), atol=1e-10)
        np.testing.assert_allclose(
            lam, np.array(true.contact_forces(x, tau)[0]).ravel(), atol=1e-10
        )


def test_push_obeys_newtons_law_for_the_ball(state):
    """m X2'' = m g + F + the two contact forces (world frame), with and without a push."""
    s, x, tau = state
    pp = ParametricPlant(s)
    th = theta_of(RigidBody.solid_sphere(2.4, 0.1))
    R2 = np.array(rot_rpy(x[s.layout.x["Phi2"]]))
    for F in (np.zeros(3), np.array([3.0, -7.0, 12.0])):
        w = np.concatenate([F, [0.4, -0.2, 0.3]])
        xd, lam = (np.array(v).ravel() for v in pp.dynamics(x, tau, th, w))
        f = np.zeros(3)
        for k, i in ((0, 20), (1, 25)):
            frame = s.obj.evaluate(x[i], x[i + 1])["frame"]
            f += R2 @ frame @ lam[4 * k : 4 * k + 3]
        np.testing.assert_allclose(
            th[0] * xd[28:31], th[0] * np.array(s.gravity) + F + f, atol=1e-9
        )
    # the push changes the motion (it is not silently ignored)
    a = np.array(pp.xdot(x, tau, th, np.zeros(6))).ravel()
    b = np.array(pp.xdot(x, tau, th, np.array([0, 0, 0, 0, 0, 0.5]))).ravel()
    assert np.abs(a - b).max() > 1e-3
