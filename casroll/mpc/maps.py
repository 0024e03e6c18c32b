"""The law's forces and torques as affine maps of the commanded output acceleration.

Under casroll's law the outputs obey ``y'' = v`` with ``v = yd'' + Kd (yd' - y') + Kp (yd -
y)``; passing ``(yd, yd', yd'') = (y, y', v)`` commands any ``v``. At a state ``x`` the
lean law's forces and torques before the squeeze (the minimum-norm motion part plus the
least-torsion twist, :mod:`casroll.control.law` steps 1-2) are affine in ``v``, and the squeeze
``s`` adds ``s e_s`` / ``s t_s``::

    lambda(v, s) = lam_c + Lv v + s e_s        (8)
    tau(v, s)    = tau_c + Tv v + s t_s        (12)

:func:`affine_maps` builds ``x -> (lam_c, Lv, e_s, tau_c, Tv, t_s)`` by differentiating the
law's own SX (``Tracker._lean``) with respect to ``yd''`` at ``Kp = Kd = 0`` -- exact, since
the expressions are affine in ``v``. The law's torques for a given ``v`` are these maps at
the law's squeeze: ``law(x, y, y', v) = (tau(v, s*), lambda(v, s*))``.

The object's mass and inertia enter the maps only through its Newton-Euler rows of the
inverse dynamics. :class:`ParametricTracker` is the tracker with those rows on a symbolic
body (:class:`casroll.sim.plants.ParametricPlant`'s, ``theta = [m, Ixx, Iyy, Izz, Ixy, Ixz,
Iyz]``), and :func:`parametric_affine_maps` the maps with ``theta`` as an input: one
Function (and one compiled library) for every object mass, equal to :func:`affine_maps` of
the model with that mass to round-off.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca

from casroll.control.law import N_PARAMS, NY, LeanLaw, Tracker
from casroll.sim.plants import N_THETA, ParametricPlant, theta_of

__all__ = ["MAP_OUTPUTS", "ParametricTracker", "affine_maps", "parametric_affine_maps"]

#: Output names of :func:`affine_maps` (in order).
MAP_OUTPUTS = ("lam_c", "Lv", "e_s", "tau_c", "Tv", "t_s")


def affine_maps(tracker: Tracker) -> ca.Function:
    """``x (38) -> (lam_c[8], Lv[8x10], e_s[8], tau_c[12], Tv[12x10], t_s[12])``.

    ``tracker`` must use the lean formulation (the default). The Function is named
    ``<system>_out<output>_affine_maps``.
    """
    if not tracker.lean:
        raise ValueError("affine_maps needs a lean Tracker (Tracker(..., lean=True))")
    x = tracker.lean_terms.ins[0]
    outs = _maps(tracker.lean_terms)
    return ca.Function(tracker._name("affine_maps"), [x], outs, ["x"], list(MAP_OUTPUTS))


@dataclass(frozen=True, eq=False)
class ParametricTracker(Tracker):
    """The :class:`~casroll.control.law.Tracker` of ``system`` with the object's mass
    properties the SX symbol :attr:`theta` (7) instead of the model's numbers: its lean
    terms (``lean_terms``: the law's forces and torques) depend on ``theta`` through the
    object's Newton-Euler rows, the only place the object's mass and inertia enter them.
    (The closed-loop rates ``n_a``, ``n_s`` keep the model's mass matrix: use the law's
    forces and torques only.) The lean law in generalised coordinates (``twist=False``:
    the object's rows come from ``_inverse_dynamics``, overridden here); at ``theta`` =
    :attr:`theta_model` the terms equal the tracker's to round-off."""

    @cached_property
    def theta(self) -> ca.SX:
        """The input ``theta = [m, Ixx, Iyy, Izz, Ixy, Ixz, Iyz]`` (kg, kg m^2)."""
        return ca.SX.sym("theta", N_THETA)

    @property
    def theta_model(self):
        """``theta`` of the system's own object."""
        return theta_of(self.system.obj_body)

    def _inverse_dynamics(self, qd, qdd):
        a, Einv = super()._inverse_dynamics(qd, qdd)
        sys_ = self.system
        _, P2 = sys_.object_pose(sys_.sym.q)
        _, P2d = sys_.object_pose(qd)
        X2dd, P2dd = sys_.object_pose(qdd)
        ne = ParametricPlant(sys_)._object_newton_euler
        a = ca.SX(a)
        a[sys_.layout.q["object"]] = ne(P2, P2d, X2dd, P2dd, self.theta)
        return a, Einv

    @classmethod
    def of(cls, tracker: Tracker) -> ParametricTracker:
        """The parametric twin of ``tracker`` (same system, output and limits; lean)."""
        if isinstance(tracker, cls):
            return tracker
        return cls(
            tracker.system,
            tracker.output,
            tracker.cond_warn,
            tracker.cond_max,
            lean=True,
            twist=False,
        )


def parametric_affine_maps(tracker: Tracker) -> ca.Function:
    """``(x (38), theta (7)) -> (lam_c, Lv, e_s, tau_c, Tv, t_s)``: :func:`affine_maps` with
    the object's mass properties an input (:class:`ParametricTracker`), named
    ``<system>_out<output>_affine_maps_theta``."""
    pt = ParametricTracker.of(tracker)
    x = pt.lean_terms.ins[0]
    outs = _maps(pt.lean_terms)
    return ca.Function(
        pt._name("affine_maps_theta"), [x, pt.theta], outs, ["x", "theta"], list(MAP_OUTPUTS)
    )


def _maps(L: LeanLaw) -> list:
    """The maps' SX (:data:`MAP_OUTPUTS`) of the lean terms ``L``."""
    _, yd, yd1, yd2, p = L.ins
    # Kp = Kd = 0: v = yd'' exactly; fn_min and mu do not enter steps 1-2.
    p0 = ca.DM.zeros(N_PARAMS)
    lam_a = ca.substitute(L.lam_a, p, p0)
    tau_a = ca.substitute(L.tau_a, p, p0)
    for name, e in (("lambda", lam_a), ("tau", tau_a)):
        if ca.depends_on(e, ca.vertcat(yd, yd1)):  # pragma: no cover - a law change
            raise RuntimeError(f"affine_maps: {name} still depends on yd, yd' at Kp = Kd = 0")
    Lv, Tv = ca.jacobian(lam_a, yd2), ca.jacobian(tau_a, yd2)
    zero = ca.DM.zeros(NY)
    lam_c = ca.substitute(lam_a, yd2, zero)
    tau_c = ca.substitute(tau_a, yd2, zero)
    return ca.cse([lam_c, Lv, L.e_s, tau_c, Tv, L.t_s])
