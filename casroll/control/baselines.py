"""Standard arm controllers to compare casroll's law against: gravity compensation and a
computed-torque joint-space PD, for one arm or for the two arms of a system.

For an arm in its own coordinates ``theta`` (``M theta'' + V + G = E tau``, the terms of
:class:`casroll.model.effector.Arm`: joint angles and torques for
:class:`~casroll.arms.urdf.URDFArm` and :class:`~casroll.arms.joint.JointArm`, the pose and
its generalised forces for the free effector)::

    gravity compensation   tau = E^-1 G(theta)
    computed torque (PD)   tau = E^-1 [ M(theta) (theta_ref'' + Kd e' + Kp e) + V + G ],
                           e = theta_ref - theta

On the arm alone (no contact) the first leaves it weightless -- its kinetic energy stays
constant, ``dK/dt = theta'^T (E tau - G) = 0`` -- and the second makes every joint's error
obey ``e'' + Kd e' + Kp e = 0`` exactly (the model is the plant). ``Kp``, ``Kd`` are
per-coordinate gains (vectors, [1/s^2] and [1/s]); :func:`pd_gains` makes them from a
natural frequency and a damping ratio.

The system versions take the system's state ``x`` (its layout: the arms' coordinates are
the ``q`` blocks ``arm1``, ``arm2`` of ``x``, their rates the same blocks of
``q' = S1(q, U) nu``) and return the whole input vector ``tau`` (blocks ``arm1``, ``arm2``
of ``system.layout.tau``); joint references, gains and the result are laid out like
``tau``. Both ignore the contact forces: they are the baselines a user runs "instead of"
the law on the same scene (``docs/baselines.md``, ``examples/11_baselines.py``).

Every controller is a named ``casadi.Function`` (SX): embed it in a closed loop
(``system.xdot(x, tau(x, ...))``), differentiate it, map it or compile it like the law.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from casroll.model.effector import Arm

__all__ = [
    "computed_torque",
    "gravity_compensation",
    "pd_gains",
    "system_computed_torque",
    "system_gravity_compensation",
]

#: The arm blocks of the system's ``q`` and ``tau``, arm 1 first.
_ARMS = ("arm1", "arm2")


def pd_gains(n: int, omega: float, zeta: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """``(Kp, Kd)`` (``n`` each) placing every joint's error poles at natural frequency
    ``omega`` [rad/s] with damping ratio ``zeta``: ``Kp = omega^2``, ``Kd = 2 zeta omega``."""
    if not (isinstance(n, (int, np.integer)) and n >= 1):
        raise ValueError(f"pd_gains: n must be a positive integer, got {n!r}")
    for what, v in (("omega [rad/s]", omega), ("zeta", zeta)):
        if not (isinstance(v, (int, float, np.floating)) and math.isfinite(v) and v > 0):
            raise ValueError(f"pd_gains: {what} must be a positive finite number, got {v!r}")
    return np.full(n, float(omega) ** 2), np.full(n, 2.0 * float(zeta) * float(omega))


def _gravity(gravity) -> tuple[float, float, float]:
    g = np.asarray(gravity, dtype=float)
    if g.shape != (3,) or not np.all(np.isfinite(g)):
        raise ValueError(f"gravity must be 3 finite numbers [m/s^2], got {gravity!r}")
    return tuple(float(v) for v in g)


def _arm(arm) -> Arm:
    if not isinstance(arm, Arm):
        raise TypeError(
            f"expected an arm (casroll.model.effector.Arm: URDFArm, JointArm, "
            f"RigidEffector), got {type(arm).__name__}"
        )
    return arm


def _to_input(arm: Arm, theta, generalised) -> ca.SX:
    """``E^-1 generalised`` (the arm's inputs giving the generalised force)."""
    E = arm.input_map(theta)
    return generalised if E is None else ca.solve(E, generalised)


def _gc_expr(arm: Arm, theta, gravity) -> ca.SX:
    G = arm.terms(theta, ca.SX.zeros(arm.n), gravity)[2]
    return _to_input(arm, theta, G)


def _ct_expr(arm: Arm, theta, thetad, ref, refd, refdd, kp, kd, gravity) -> ca.SX:
    M, V, G = arm.terms(theta, thetad, gravity)
    v = refdd + kd * (refd - thetad) + kp * (ref - theta)
    return _to_input(arm, theta, M @ v + V + G)


def gravity_compensation(arm, gravity=(0.0, 0.0, -9.81)) -> ca.Function:
    """``<arm>_gravity_compensation``: ``theta (n) -> tau (n)``, ``tau = E^-1 G(theta)``
    for ``gravity`` [m/s^2] in the world."""
    arm, g = _arm(arm), _gravity(gravity)
    th = ca.SX.sym("theta", arm.n)
    return ca.Function(
        f"{arm.name}_gravity_compensation", [th], [_gc_expr(arm, th, g)], ["theta"], ["tau"]
    )


def computed_torque(arm, gravity=(0.0, 0.0, -9.81)) -> ca.Function:
    """``<arm>_computed_torque``: ``(theta, thetad, theta_ref, thetad_ref, thetadd_ref,
    Kp, Kd) -> tau`` (every argument ``n``), the computed-torque PD of the module
    docstring (inverse dynamics of the commanded acceleration, with the arm's own model)."""
    arm, g = _arm(arm), _gravity(gravity)
    names = ["theta", "thetad", "theta_ref", "thetad_ref", "thetadd_ref", "Kp", "Kd"]
    ins = [ca.SX.sym(k, arm.n) for k in names]
    return ca.Function(f"{arm.name}_computed_torque", ins, [_ct_expr(arm, *ins, g)], names, ["tau"])


def _system_arms(system):
    """``(x, [(arm, theta, thetad, tau slice)] for arm 1 and 2)`` of a system's state."""
    L, s = system.layout, system.sym
    qd = system.kinematics.S1 @ s.nu  # the arms' coordinate rates along the constraints
    out = []
    for k, arm in enumerate(system.arms):
        blk = _ARMS[k]
        out.append((arm, s.q[L.q[blk]], qd[L.q[blk]], L.tau[blk]))
    return s.x, out


def system_gravity_compensation(system) -> ca.Function:
    """``<system>_gravity_compensation``: ``x (nx) -> tau (ntau)``, each arm's
    :func:`gravity_compensation` at its coordinates in ``x`` (the system's gravity), in the
    blocks ``arm1``, ``arm2`` of ``system.layout.tau``."""
    x, arms = _system_arms(system)
    tau = ca.SX.zeros(system.layout.ntau, 1)
    for arm, th, _thd, blk in arms:
        tau[blk] = _gc_expr(arm, th, system.gravity)
    return ca.Function(f"{system.name}_gravity_compensation", [x], [tau], ["x"], ["tau"])


def system_computed_torque(system) -> ca.Function:
    """``<system>_computed_torque``: ``(x, theta_ref, thetad_ref, thetadd_ref, Kp, Kd) ->
    tau`` (all but ``x`` laid out like ``system.layout.tau``: blocks ``arm1``, ``arm2``):
    each arm's :func:`computed_torque` at its coordinates in ``x`` and their rates
    ``(S1 nu)``, tracking its block of the joint reference. The contact forces are not
    compensated (a baseline, module docstring)."""
    x, arms = _system_arms(system)
    n = system.layout.ntau
    names = ["theta_ref", "thetad_ref", "thetadd_ref", "Kp", "Kd"]
    ins = [ca.SX.sym(k, n) for k in names]
    tau = ca.SX.zeros(n, 1)
    for arm, th, thd, blk in arms:
        tau[blk] = _ct_expr(arm, th, thd, *(v[blk] for v in ins), system.gravity)
    return ca.Function(f"{system.name}_computed_torque", [x, *ins], [tau], ["x", *names], ["tau"])
