"""MPC with integral action (ki != 0): the QP's predictions and the anti-windup.

Every QP test elsewhere runs with ``ki = 0``, where the integral state drops out of the
prediction. Here:

* the sensitivities ``d v_k / d delta_b`` (:attr:`MpcQP._sensitivity`) and the free
  response equal central differences of our own horizon prediction (the double
  integrators with the integral of their error, the PD+I outer loop and the blocked
  corrections, written out below) with a different ``ki`` per output;
* the QP's constraint rows are the constraint functions along that prediction: for random
  affine maps and random decisions ``w``, ``A w - uba`` equals ``Cv v_k(delta) + cs s_k +
  c0 - slack - ub`` with ``v_k`` predicted here;
* the controller's integral: one period with a feasible QP whose force and torque rows
  hold at the tracker's command commands ``r'' + Kd (r' - y') + Kp (r - y) + Ki xi`` (to
  the squeeze regularisation's 1e-8) and advances ``xi`` by ``dt (r - y)``;
  through an infeasible QP (the torque bounds cannot hold a 60 N squeeze) ``xi`` stays --
  on the Python path, on the whole-period step (the virtual machine) and on its compiled
  C (daqp linked in).
"""

from __future__ import annotations

import numpy as np
import pytest

from casroll import paper_system
from casroll.control.law import NY, Gains, Tracker
from casroll.mpc import IntegralAction, MpcController, MpcQP
from casroll.mpc.qp import MAP_SHAPES
from casroll.mpc.step import FastStep
from casroll.scenario.tasks import centering_task

G = Gains()
P = Tracker.params()
KI = np.linspace(0.5, 2.0, NY) * G.kp / 0.5  # a different Ki per output, Ki < Kp Kd


def predict(qp: MpcQP, y, y1, xi, R, delta_blocks):
    """The commands ``v_k`` (N, 10) along the horizon with block corrections
    ``delta_blocks`` (n_blocks, 10): our own writing of the module docstring's model."""
    kp, kd, ki = (np.array(g) for g in (qp.kp, qp.kd, qp.ki))
    block = np.repeat(np.arange(len(qp.blocks)), qp.blocks)
    y, y1, xi = (np.array(a, float).copy() for a in (y, y1, xi))
    out = []
    for k in range(qp.N):
        r, r1, r2 = R[:NY, k], R[NY : 2 * NY, k], R[2 * NY :, k]
        v = r2 + kd * (r1 - y1) + kp * (r - y) + ki * xi + delta_blocks[block[k]]
        out.append(v)
        xi = xi + qp.h * (r - y)
        y, y1 = y + qp.h * y1 + 0.5 * qp.h**2 * v, y1 + qp.h * v
    return np.array(out)


@pytest.fixture(scope="module")
def horizon():
    qp = MpcQP(7, 0.02, G.kp, G.kd, KI, blocks=(1, 1, 2, 3), every_step=True, v_max=30.0)
    rng = np.random.default_rng(7)
    y, y1, xi = rng.normal(0, 0.1, NY), rng.normal(0, 0.3, NY), rng.normal(0, 0.05, NY)
    R = rng.normal(0, 0.5, (3 * NY, qp.N))
    return qp, rng, (y, y1, xi, R)


def test_sensitivities_are_finite_differences_of_the_prediction(horizon):
    qp, rng, (y, y1, xi, R) = horizon
    assert min(qp.ki) > 0
    nb = qp.n_blocks
    base = rng.normal(0, 1.0, (nb, NY))
    free = predict(qp, y, y1, xi, R, 0 * base)
    assert np.abs(qp.free_response(y, y1, xi, R) - free).max() < 1e-12
    alpha = qp._sensitivity  # (N, nb, 10)
    eps = 1e-4
    for b in range(nb):
        for j in range(NY):
            dp, dm = base.copy(), base.copy()
            dp[b, j] += eps
            dm[b, j] -= eps
            fd = (predict(qp, y, y1, xi, R, dp) - predict(qp, y, y1, xi, R, dm)) / (2 * eps)
            assert np.abs(fd[:, j] - alpha[:, b, j]).max() < 1e-8, (b, j)
            others = np.delete(fd, j, axis=1)  # the outputs are decoupled
            assert np.abs(others).max() < 1e-8
    # The integral matters: with ki = 0 the later steps' sensitivities differ.
    no_i = MpcQP(qp.N, qp.h, qp.kp, qp.kd, 0.0, blocks=qp.blocks)._sensitivity
    assert np.abs(no_i - alpha).max() > 1e-3


def test_constraint_rows_follow_the_prediction(horizon):
    """Random affine maps and decisions: the QP's rows are the forces, torques and
    commands along our prediction, each against its bound."""
    qp, rng, (y, y1, xi, R) = horizon
    maps = [rng.normal(0, 1.0, sh) for sh in MAP_SHAPES]
    lam_c, Lv, e_s, tau_c, Tv, t_s = maps
    s_ref = 3.0
    d = qp.data(maps, y, y1, xi, R, s_ref)
    Wl, ubf = qp._rows
    tmax = np.array(qp.tau_max)
    nf, nb, ns = Wl.shape[0], qp.n_blocks, qp.n_steps
    for _ in range(3):
        w = rng.normal(0, 1.0, qp.n_var)
        w[-2:] = np.abs(w[-2:])
        delta, s, sf, st = w[: NY * nb].reshape(nb, NY), w[NY * nb : NY * nb + ns], w[-2], w[-1]
        v = predict(qp, y, y1, xi, R, delta)
        got = (d["a"] @ w - d["uba"]).reshape(ns, -1)
        for i, k in enumerate(qp.steps):
            lam = lam_c.ravel() + Lv @ v[k] + s[i] * e_s.ravel()
            tau = tau_c.ravel() + Tv @ v[k] + s[i] * t_s.ravel()
            want = np.concatenate(
                [
                    Wl @ lam - sf - ubf,
                    tau / tmax - st - 1.0,
                    -tau / tmax - st - 1.0,
                    v[k] - np.array(qp.v_max),
                ]
            )
            assert np.abs(got[i] - want).max() < 1e-10 * (1 + np.abs(want).max()), (i, k)
            low = (d["a"] @ w - d["lba"]).reshape(ns, -1)[i, nf + 24 :]
            assert np.abs(low - (v[k] + np.array(qp.v_max))).max() < 1e-10
    # the squeeze's regularisation and the exact penalty
    assert np.allclose(d["g"][NY * nb : NY * nb + ns], -2 * qp.eps_s * s_ref)
    assert np.array_equal(d["g"][-2:], [qp.rho, qp.rho])


# ---------------------------------------------------------------- the controller
@pytest.fixture(scope="module")
def plant_setting():
    system = paper_system()
    task = centering_task(system, offset1=(0.01, -0.005), offset3=(-0.005, 0.01), lift=0.02)
    tr = Tracker(system, task.output)
    return task, tr


def _qp(feasible: bool) -> MpcQP:
    """A QP no constraint of which binds at the start (generous friction and bounds), or
    one that cannot be met (a 60 N squeeze with 30 N of force; scaled as in
    ``tests/test_mpc_step.py`` -- rho 100, eps_s 1e-3 -- so that daqp's least-violating
    solution passes the step's KKT check: KKT residual 2e-14 here, 7e-6 > 1e-6 at the
    default scaling, where the period is redone on the Python path)."""
    if feasible:
        return MpcQP(3, 0.01, G.kp, G.kd, KI, mu=2.0, fn_min=P[20], tau_max=1e3)
    return MpcQP(
        3, 0.01, G.kp, G.kd, KI, mu=P[21], fn_min=60.0, tau_max=30.0, rho=100.0, eps_s=1e-3
    )


def _controller(task, tr, feasible: bool, path: str):
    qp = _qp(feasible)
    ia = IntegralAction(KI, 50.0)
    mc = MpcController(
        tr, task.reference, qp, P, integral=ia, compiled=False, fast=path != "python"
    )
    if path == "vm step":
        mc.__dict__["_step"] = FastStep(qp, tr, compiled=False)
    return mc, ia


def _took(mc, path):
    """The period ran on ``path``: the step accepted its solution (its warm start armed),
    the Python path never ran (it keeps its own warm start) -- or the other way round."""
    if path == "python":
        return mc._step is None and mc._warm is not None
    return mc._step._buf[2]["warm"][0] == 1.0 and mc._warm is None


XI0 = np.linspace(-0.01, 0.01, NY)  # within the clamp 50 / Ki
T0, DT = 0.05, 0.01


@pytest.mark.parametrize("path", ["python", "vm step"])
def test_feasible_period_commands_pid_and_integrates(plant_setting, path):
    task, tr = plant_setting
    mc, ia = _controller(task, tr, True, path)
    ia.xi = XI0.copy()
    x = task.x0.copy()
    cmd = mc(T0, x, DT)
    assert _took(mc, path)
    assert not (cmd.qp_violated or cmd.qp_failed)
    y, y1 = (np.array(o).ravel() for o in tr.output_fn(x))
    r, r1, r2 = task.reference.at(T0)
    pid = r2 + G.kd * (r1 - y1) + G.kp * (r - y) + KI * XI0
    # only the squeeze's 1e-8 regularisation moves the command (measured 1e-8 relative)
    assert np.abs(cmd.v - pid).max() < 1e-6 * (1 + np.abs(pid).max())
    assert np.abs(KI * XI0).max() > 1e-2  # the integral term is in it
    assert np.abs(ia.xi - (XI0 + DT * (r - y))).max() < 1e-15
    assert np.abs(r - y).max() > 1e-3  # and the error moved it


@pytest.mark.parametrize("path", ["python", "vm step", "compiled step"])
def test_integral_frozen_through_an_infeasible_qp(plant_setting, path):
    task, tr = plant_setting
    mc, ia = _controller(task, tr, False, path)
    ia.xi = XI0.copy()
    x = task.x0.copy()
    cmd = mc(T0, x, DT)
    assert _took(mc, path)
    if path == "compiled step":
        assert mc._step.library is not None  # the C library, not the virtual machine
    assert cmd.qp_violated and not cmd.qp_failed and mc.infeasible_steps == 1
    assert np.array_equal(ia.xi, XI0)
    y = np.array(tr.output_fn(x)[0]).ravel()
    assert np.abs(task.reference.at(T0)[0] - y).max() > 1e-3  # it would have moved
