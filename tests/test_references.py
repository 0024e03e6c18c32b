"""Reference trajectories (casroll.control.references) against closed forms and finite differences.

The law feeds ``y_ref''`` forward, so a wrong derivative of a reference would not show in
the error-dynamics tests (they use the reference's own ``y''``): it is checked here.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose

from casroll.control.references import Quintic, Sampled


@pytest.fixture
def quintic():
    return Quintic.make([0.0, 1.0, -2.0], [1.0, -0.5, -2.0], t0=[0.2, 0.0, 0.1], t1=[1.2, 0.5, 0.1])


def test_quintic_end_conditions_and_midpoint(quintic):
    start, goal = np.array(quintic.start), np.array(quintic.goal)
    for t in (-1.0, 0.0):
        y, yd, ydd = quintic.at(t)
        assert_allclose(y[:2], start[:2])  # index-ok: a 2-output quintic
        assert_allclose(yd, 0.0)
        assert_allclose(ydd, 0.0)
    y, yd, ydd = quintic.at(5.0)
    assert_allclose(y, goal)
    assert_allclose(yd, 0.0)
    assert_allclose(ydd, 0.0)
    # Minimum jerk at mid-move: half-way, peak speed 15/8 of the mean, no acceleration.
    y, yd, ydd = quintic.at(0.7)
    assert_allclose(y[0], 0.5, rtol=1e-14)  # index-ok: a 2-output quintic
    assert_allclose(yd[0], 15 / 8 * 1.0 / 1.0, rtol=1e-14)
    assert_allclose(ydd[0], 0.0, atol=1e-12)
    # The step (t1 = t0) is the goal from t0 on.
    assert quintic.at(0.0999)[0][2] == -2.0 and quintic.at(0.1)[0][2] == -2.0


def test_quintic_derivatives_are_those_of_its_values(quintic):
    """Five-point central differences (error O(h^4)) of y and of y'."""
    h = 1e-4
    w = np.array([1.0, -8.0, 0.0, 8.0, -1.0]) / (12 * h)
    for t in np.linspace(0.01, 1.19, 37):
        if min(abs(t - 0.2), abs(t - 0.5), abs(t - 1.2)) < 3 * h:
            continue  # a kink of the second derivative at the ends of a move
        vals = [quintic.at(t + k * h) for k in (-2, -1, 0, 1, 2)]
        y_fd = w @ np.array([v[0] for v in vals])
        yd_fd = w @ np.array([v[1] for v in vals])
        _, yd, ydd = vals[2]
        assert_allclose(yd, y_fd, rtol=0, atol=1e-9)
        assert_allclose(ydd, yd_fd, rtol=0, atol=1e-7)


def test_quintic_symbolic_equals_numeric(quintic):
    t = ca.SX.sym("t")
    f = ca.Function("ref", [t], list(quintic.sym(t)))
    for tk in np.linspace(-0.1, 1.3, 29):
        for a, b in zip(f(tk), quintic.at(tk), strict=True):
            assert_allclose(np.array(a).ravel(), b, rtol=1e-14, atol=1e-14)
    assert_allclose(quintic.sample([0.3, 0.9])[:3, 1], quintic.at(0.9)[0])


def test_sampled_reference_is_exact_for_cubics():
    """Cubic Hermite interpolation reproduces a cubic and its derivative; y'' (linear
    interpolation) is then exact too. Also on the grid's end points (t = 0 used to give
    y' = y'' = 0 there, dropping the feedforward of the first RK4 stage)."""
    c = np.array([0.3, -1.2, 0.7, 2.0])  # y = c0 + c1 t + c2 t^2 + c3 t^3

    def poly(t):
        return (
            c[0] + c[1] * t + c[2] * t**2 + c[3] * t**3,
            c[1] + 2 * c[2] * t + 3 * c[3] * t**2,
            2 * c[2] + 6 * c[3] * t,
        )

    grid = np.array([0.0, 0.13, 0.4, 0.45, 1.0])
    ref = Sampled(grid, *(np.array(v)[None, :] for v in poly(grid)))
    for t in np.linspace(0.0, 1.0, 41):
        for got, want in zip(ref.at(t), poly(t), strict=True):
            assert_allclose(got, [want], rtol=1e-13, atol=1e-13)
    # Outside the grid it holds the end value at rest.
    y, yd, ydd = ref.at(2.0)
    assert_allclose(y, [poly(1.0)[0]]) and assert_allclose(yd, [0.0]) and assert_allclose(
        ydd, [0.0]
    )
