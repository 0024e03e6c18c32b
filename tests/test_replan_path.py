"""The re-plan window's object path (Replanner.path_at): the measured pose at the window's
start, the task's path from ``recovery_time`` on, joined by the quintic blend whose value,
slope and curvature match both ends (closed form: 10 s^3 - 15 s^4 + 6 s^5), checked by
finite differences."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from casroll.ocp.replan import Replanner


def _path(t):
    t = float(t)
    return np.array([0.1 * t, np.sin(t), 0.2, 0.0, 0.3 * t**2, -t])


def test_window_path_blends_from_the_measurement_back_onto_the_path():
    T = 0.5
    rp = SimpleNamespace(problem=SimpleNamespace(object_path=_path), recovery_time=T)
    t_r = 0.7
    off = np.array([2e-3, -1e-3, 5e-4, 1e-3, 0.0, -2e-3])
    measured = _path(t_r) + off
    tau = np.linspace(0.0, 1.0, 201)
    P = Replanner.path_at(rp, t_r, measured, tau)
    base = np.array([_path(t_r + s) for s in tau]).T
    dev = P - base  # = off * (1 - b(tau / T))
    assert np.allclose(P[:, 0], measured, atol=1e-15)
    assert np.allclose(dev[:, tau >= T], 0.0, atol=1e-15)
    s = np.clip(tau / T, 0, 1)
    b = 10 * s**3 - 15 * s**4 + 6 * s**5
    assert np.allclose(dev, off[:, None] * (1 - b)[None, :], atol=1e-15)
    # value, slope and curvature continuous at both ends (finite differences)
    h = 1e-4
    for t0 in (0.0, T):
        f = (
            Replanner.path_at(rp, t_r, measured, [t0 - h, t0, t0 + h])
            - np.array([_path(t_r + t0 + d) for d in (-h, 0.0, h)]).T
        )
        slope_right = (f[:, 2] - f[:, 1]) / h
        curv_right = (f[:, 2] - 2 * f[:, 1] + f[:, 0]) / h**2 if t0 > 0 else None
        assert np.abs(slope_right).max() < 1e-5 * np.abs(off).max() / T * 10
        if curv_right is not None:
            assert np.abs(curv_right).max() < 1e-2 * np.abs(off).max() / T**2
    # half-way the blend is exactly half
    mid = Replanner.path_at(rp, t_r, measured, [T / 2]) - _path(t_r + T / 2)[:, None]
    assert np.allclose(mid[:, 0], off / 2, atol=1e-15)


def test_sample_path_is_the_path_at_each_time():
    """ocp.problem.sample_path: vectorised through PosePath.sample, the same numbers as
    calling the path per time (the planner's bounds and the re-plan windows use it)."""
    from casroll.ocp.problem import PosePath, _ConstantPose, sample_path

    path = PosePath((0.0, 0.1, 0.2, 0.0, 0.1, -0.3), (0.05, 0.1, 0.25, 0.2, 0.1, 0.3), 0.2, 1.1)
    t = np.linspace(-0.5, 2.0, 97)
    per_time = np.stack([path(s) for s in t], axis=1)
    assert np.array_equal(sample_path(path, t), per_time)
    assert sample_path(path, 0.5).shape == (6, 1)
    assert np.array_equal(sample_path(_path, t), np.stack([_path(s) for s in t], axis=1))
    c = _ConstantPose((1.0, 2.0, 3.0, 0.1, 0.2, 0.3))
    assert np.array_equal(sample_path(c, t), np.repeat(np.array(c.pose)[:, None], t.size, 1))
