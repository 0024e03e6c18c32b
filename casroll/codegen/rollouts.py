"""Integrator Functions of a closed loop: one RK4 step and rollouts of many steps.

The one RK4 step builder (:func:`rk4_step_function`, SX for the simulator's virtual
machine, MX for generated code that calls the closed loop) and the chunked rollout
(:func:`rollout_function`): ``(x0, R0, R1, R2, params) -> X``, ``N`` steps of a
``mapaccum``, the Function the simulator evaluates per chunk.
"""

from __future__ import annotations

import casadi as ca

from casroll.control import N_PARAMS, NY
from casroll.system import NX

__all__ = ["rk4_step_function", "rollout_function", "zoh_step_function"]

_NAMES_STEP = ["x", "r0", "r1", "r2", "params"]


def rk4_step_function(field: ca.Function, dt: float, name: str, sym=ca.SX) -> ca.Function:
    """``(x, r0, r1, r2, params) -> x_next``: one classical RK4 step of a closed loop.

    ``field`` is ``(x, yd, yd_dot, yd_ddot, params) -> xdot``; ``r0, r1, r2`` are the
    stacked references ``[yd; yd'; yd'']`` (30) at ``t``, ``t + dt/2`` and ``t + dt``.
    ``sym`` is ``casadi.SX`` (expanded) or ``casadi.MX`` (calls ``field``, for codegen).
    """
    x = sym.sym("x", NX)
    r = [sym.sym(f"r{i}", 3 * NY) for i in range(3)]
    p = sym.sym("params", N_PARAMS)
    h = float(dt)

    def f(xx, rr):
        return field(xx, rr[0:NY], rr[NY : 2 * NY], rr[2 * NY :], p)

    k1 = f(x, r[0])
    k2 = f(x + h / 2 * k1, r[1])
    k3 = f(x + h / 2 * k2, r[1])
    k4 = f(x + h * k3, r[2])
    xn = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function(name, [x, *r, p], [xn], _NAMES_STEP, ["x_next"])


def zoh_step_function(
    law: ca.Function,
    plant: ca.Function,
    period: float,
    substeps: int,
    name: str,
    sym=ca.SX,
) -> ca.Function:
    """``(x, r, params) -> x_next``: one control period of sampled-data control.

    The law runs once, at the start of the period, on the state and the reference
    ``r = [yd; yd'; yd'']`` (30) sampled then; its torques are held (zero-order hold)
    while the plant ``(x, tau) -> xdot`` is integrated over the period by ``substeps``
    classical RK4 steps of ``period / substeps`` -- a digital controller on a
    continuous robot.
    """
    x = sym.sym("x", NX)
    r = sym.sym("r", 3 * NY)
    p = sym.sym("params", N_PARAMS)
    n = int(substeps)
    if not (period > 0 and n >= 1):
        raise ValueError(f"need period > 0 and substeps >= 1, got {period}, {substeps}")
    tau = law(x, r[0:NY], r[NY : 2 * NY], r[2 * NY :], p)[0]
    h = float(period) / n
    xs = x
    for _ in range(n):
        k1 = plant(xs, tau)
        k2 = plant(xs + h / 2 * k1, tau)
        k3 = plant(xs + h / 2 * k2, tau)
        k4 = plant(xs + h * k3, tau)
        xs = xs + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function(name, [x, r, p], [xs], ["x", "r", "params"], ["x_next"])


def rollout_function(
    step: ca.Function, n_steps: int, name: str, acc_name: str | None = None
) -> ca.Function:
    """``(x0, R0, R1, R2 [30 x N each], params[22]) -> X[38 x N]``: ``N`` steps of ``step``.

    ``step`` is ``(x, r0, r1, r2, params) -> x_next`` (:func:`rk4_step_function`) or
    ``(x, r, params) -> x_next`` (:func:`zoh_step_function`; the rollout then takes one
    ``R``); column ``k`` of ``Ri`` is its ``ri`` of step ``k`` and column ``k`` of ``X``
    the state after it. A ``mapaccum`` named ``acc_name`` (default ``<name>_steps``): one
    call evaluates all steps (the generated code loops in C).
    """
    N = int(n_steps)
    if N < 1:
        raise ValueError(f"a rollout needs n_steps >= 1, got {n_steps}")
    x = ca.MX.sym("x", NX)
    p = ca.MX.sym("params", N_PARAMS)
    acc = step.mapaccum(acc_name or f"{name}_steps", N, [0], [0])
    n_ref = step.n_in() - 2
    R = [ca.MX.sym(f"R{i}", 3 * NY, N) for i in range(n_ref)]
    return ca.Function(
        name,
        [x, *R, p],
        [acc(x, *R, ca.repmat(p, 1, N))],
        ["x0", *[f"R{i}" for i in range(n_ref)], "params"],
        ["X"],
    )
