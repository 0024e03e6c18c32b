"""The global system's lean plant and the vectorised references against the general forms.

* :func:`casroll.codegen.global_plant.global_plant`: ``x'``, the contact forces and the
  speeds against :attr:`GlobalSystem.xdot`, ``contact_forces`` and ``S1 nu`` (the general
  kinematics and dynamics: differentiation, a 10 x 10 and an 8 x 8 solve) at random
  consistent states in every chart assignment of the ball's atlas, the quaternions off unit
  length as in RK4's stages, under random wrenches: 1e-12 relative;
* the simulator's step on it against the step on the general dynamics (every output);
* :meth:`GlobalTracker.reference_chunk` (a reference's ``many`` and the per-time loop)
  against :meth:`GlobalTracker.reference_inputs` per time; the tumble's closed-form
  ``many`` against its rotation matrices and twists; ``quat_from_matrices``,
  ``quat_rotations`` against their one-matrix forms: the same numbers;
* a long run's chunk compiled as one library against the MX chunk: bitwise.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from casroll.codegen.global_plant import global_plant_function
from casroll.control.global_law import GLOBAL_REF, GlobalTracker
from casroll.model.attitude import (
    quat_from_matrices,
    quat_from_matrix,
    quat_rotation,
    quat_rotations,
)
from casroll.model.system import paper_system
from casroll.sim.global_sim import AUTO_COMPILE_STEPS, GlobalSimulator, tumble_motion


@pytest.fixture(scope="module")
def sim():
    return GlobalSimulator(paper_system(name="gplant"), dt=1e-3, compiled="no")


def _states(g, rng, n):
    """Consistent states at random attitudes, contacts and speeds, the quaternions then
    scaled off unit length by up to 1e-3."""
    X = g.state_layout
    out = []
    while len(out) < n:
        uc = [
            [*(0.02 * rng.normal(size=2)), rng.uniform(0.3, 2.8), rng.uniform(-3, 3),
             rng.uniform(-3, 3)]
            for _ in range(2)
        ]  # fmt: skip
        x = g.consistent_state(
            0.1 * rng.normal(size=3), rng.normal(size=4), *uc, rng.normal(size=10)
        )
        for b in (1, 2, 3):
            x[X[f"Q{b}"]] *= 1 + 1e-3 * rng.normal()
        out.append(x)
    return out


@pytest.mark.parametrize("charts", [(0, 0, 0, 0), (0, 1, 0, 1)])
def test_lean_plant_equals_the_general_dynamics(sim, charts):
    g = sim.system_for(charts)
    P = global_plant_function(g)
    X = g.state_layout
    rng = np.random.default_rng(sum(charts) + 7)
    for x in _states(g, rng, 3):
        tau = 5.0 * rng.normal(size=g.layout.ntau)
        xd, lam, xi = (np.array(a, float).ravel() for a in P(x, tau))
        xd_g = np.array(g.xdot(x, tau), float).ravel()
        lam_g = np.array(g.contact_forces(x, tau)[0], float).ravel()
        xi_g = np.array(g.S1(x[X["q"]], x[X["U"]]), float) @ x[X["nu"]]
        assert np.abs(xd - xd_g).max() <= 1e-12 * np.abs(xd_g).max()
        assert np.abs(lam - lam_g).max() <= 1e-12 * np.abs(lam_g).max()
        assert np.abs(xi - xi_g).max() <= 1e-12 * np.abs(xi_g).max()
    # the lean form is the cheaper one (the general x' alone has 11.4k instructions)
    assert P.n_instructions() < 0.4 * g.xdot.n_instructions()


def test_lean_step_equals_the_general_step(sim):
    charts = (0, 1, 0, 0)
    g = sim.system_for(charts)
    lean, general = sim.step_function(charts), sim.step_function(charts, plant="general")
    rng = np.random.default_rng(3)
    for x in _states(g, rng, 2):
        x = g.normalize(x)
        tau = 5.0 * rng.normal(size=g.layout.ntau)
        for name, a, b in zip(lean.name_out(), lean(x, tau, 2e-3), general(x, tau, 2e-3),
                              strict=True):  # fmt: skip
            a, b = np.array(a, float), np.array(b, float)
            assert np.abs(a - b).max() <= 1e-12 * max(1.0, np.abs(b).max()), name
    with pytest.raises(ValueError, match="plant must be one of"):
        sim.step_function(charts, plant="rpy")


def test_reference_chunks_equal_the_per_time_reference(sim):
    _, _, ref = tumble_motion(sim, pitch_rate=math.pi / 2)
    ts = np.arange(0, 40) * 0.05
    rows = [GlobalTracker(ref).reference_inputs(t) for t in ts]
    per_time = [np.array([r[i] for r in rows]) for i in range(3)]
    Qb = GLOBAL_REF["Q2"]
    for tracker in (GlobalTracker(ref), GlobalTracker(ref.outputs)):  # many / a loop
        for a, b in zip(tracker.reference_chunk(ts), per_time, strict=True):
            assert a.shape == b.shape
            if a.shape[1] == GLOBAL_REF.size:  # the attitude: the same rotation
                assert np.abs(quat_rotations(a[:, Qb]) - quat_rotations(b[:, Qb])).max() < 1e-15
                a, b = np.delete(a, np.r_[Qb], axis=1), np.delete(b, np.r_[Qb], axis=1)
            assert np.abs(a - b).max() <= 1e-14 * np.abs(b).max()
    # the closed form of many() against the reference's matrices (poses, twists)
    r = ref.many(ts)
    assert np.abs(r.R2 - np.array([ref.poses(t)["object"][1] for t in ts])).max() < 1e-14
    assert np.abs(r.nu - np.array([ref._nu(t) for t in ts])).max() < 1e-14
    assert np.abs(quat_rotations(r.Q2) - r.R2).max() < 1e-15
    rng = np.random.default_rng(5)
    Q = rng.normal(size=(50, 4))
    R = quat_rotations(Q)
    assert np.array_equal(R, np.array([quat_rotation(q) for q in Q]))
    assert np.array_equal(quat_from_matrices(R), np.array([quat_from_matrix(r) for r in R]))
    with pytest.raises(ValueError, match="matrix 3 is not a rotation"):
        quat_from_matrices(np.concatenate([R[:3], 2 * R[3:4]]))


def test_the_compiled_chunk_equals_the_mx_chunk():
    """A long run's chunk (the step and the law as one compiled library, the loop in C)
    against a short run's (CasADi's MX machine over the compiled step): bitwise, here
    with no law (the law's fusion is the same construction)."""
    sim = GlobalSimulator(paper_system(name="gplant_c"), dt=1e-3, compiled="yes")
    x0, _, _ = tumble_motion(sim)
    charts = (0, 0, 0, 0)
    mx, fused = sim.chunk(charts, None, 10), sim.chunk(charts, None, AUTO_COMPILE_STEPS)
    assert mx is not fused and fused.function.name().startswith("global_loop_free_n")
    outs = []
    for C in (mx, fused):
        C.in_np[0][:] = x0
        C.in_np[-1][:] = sim.dt
        C.call()
        outs.append([a.copy() for a in C.out_np])
    for a, b in zip(*outs, strict=True):
        assert np.array_equal(a, b, equal_nan=True)
