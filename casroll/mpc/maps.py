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
"""

from __future__ import annotations

import casadi as ca

from casroll.control.law import N_PARAMS, NY, Tracker

__all__ = ["MAP_OUTPUTS", "affine_maps"]

#: Output names of :func:`affine_maps` (in order).
MAP_OUTPUTS = ("lam_c", "Lv", "e_s", "tau_c", "Tv", "t_s")


def affine_maps(tracker: Tracker) -> ca.Function:
    """``x (38) -> (lam_c[8], Lv[8x10], e_s[8], tau_c[12], Tv[12x10], t_s[12])``.

    ``tracker`` must use the lean formulation (the default). The Function is named
    ``<system>_out<output>_affine_maps``.
    """
    if not tracker.lean:
        raise ValueError("affine_maps needs a lean Tracker (Tracker(..., lean=True))")
    L = tracker._lean
    x, yd, yd1, yd2, p = L["ins"]
    # Kp = Kd = 0: v = yd'' exactly; fn_min and mu do not enter steps 1-2.
    p0 = ca.DM.zeros(N_PARAMS)
    lam_a = ca.substitute(L["lam_a"], p, p0)
    tau_a = ca.substitute(L["tau_a"], p, p0)
    for name, e in (("lambda", lam_a), ("tau", tau_a)):
        if ca.depends_on(e, ca.vertcat(yd, yd1)):  # pragma: no cover - a law change
            raise RuntimeError(f"affine_maps: {name} still depends on yd, yd' at Kp = Kd = 0")
    Lv, Tv = ca.jacobian(lam_a, yd2), ca.jacobian(tau_a, yd2)
    zero = ca.DM.zeros(NY)
    lam_c = ca.substitute(lam_a, yd2, zero)
    tau_c = ca.substitute(tau_a, yd2, zero)
    outs = ca.cse([lam_c, Lv, L["e_s"], tau_c, Tv, L["t_s"]])
    return ca.Function(tracker._name("affine_maps"), [x], outs, ["x"], list(MAP_OUTPUTS))
