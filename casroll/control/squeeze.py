"""The internal-force distribution of the law (steps 2 and 3 of :mod:`casroll.control.law`).

The internal forces span the null space of the grasp map (2-D): :func:`internal_basis`
gives its squeeze ``e_s`` (the arms push along the line between the contacts with 1 N,
equal and opposite) and twist ``e_t`` (the internal force with the most normal moment at
contact 1, orthogonalised against ``e_s``) directions. :func:`internal_force` cancels the
normal moments with the twist (least torsion) and takes the smallest squeeze that keeps
both contacts in compression with ``fn >= fn_min`` inside the design cone ``|Ft| <= mu
fn`` -- per contact a quadratic inequality in the squeeze, solved exactly --, or, when no
squeeze fits both cones, the least-bad one (:func:`least_bad_squeeze`, a fixed
golden-section search) with ``cone_ok = 0``. All closed-form SX (compilable).
"""

from __future__ import annotations

import functools
import math

import casadi as ca

from casroll.model.layout import LAMBDA
from casroll.model.rigid import skew
from casroll.model.system import TwoArmSystem

__all__ = ["internal_basis", "internal_force", "least_bad_squeeze", "unit_force"]


def unit_force(i: int) -> ca.DM:
    """The unit vector ``e_i`` in lambda coordinates (8)."""
    e = ca.DM.zeros(LAMBDA.size)
    e[i] = 1.0
    return e


def internal_basis(system: TwoArmSystem) -> tuple[ca.SX, ca.SX]:
    """Squeeze and twist directions (8 each) in lambda coordinates (SX in ``x``)."""
    geo = system.kinematics.contacts
    d = geo[1].p_obj - geo[0].p_obj
    d = d / ca.norm_2(d)
    # Squeeze: arm 1 pushes the object along +d at contact 1, arm 2 along -d.
    e_s = ca.vertcat(geo[0].C_obj.T @ d, 0, geo[1].C_obj.T @ (-d), 0)
    # Null space projector of the grasp map (6x8) from the object's Newton-Euler.
    Gcols = []
    for k in range(2):
        C = geo[k].C_obj
        r = geo[k].p_obj - geo[k].X2
        Fm = ca.vertcat(C, skew(r) @ C)  # 6x3: force and moment
        Mz = ca.vertcat(ca.SX.zeros(3, 1), C[:, 2])
        Gcols += [Fm, Mz]
    Gm = ca.horzcat(*Gcols)
    P = ca.SX.eye(LAMBDA.size) - Gm.T @ ca.solve(Gm @ Gm.T, Gm)
    e_t = P @ unit_force(LAMBDA.index("M1z"))
    e_t = e_t - ca.dot(e_t, e_s) / ca.dot(e_s, e_s) * e_s
    e_t = e_t / ca.norm_2(e_t)
    return e_s, e_t


def internal_force(lam0, e_s, e_t, fn_min, mu) -> dict:
    """Steps 2 and 3 of the law on the step-1 forces ``lam0`` (8): twist, then squeeze.

    ``mu`` is the design friction coefficient ``cone_margin mu``. Returns a dict of
    SX: the internal force is ``z_t e_t + s_sq e_s``; ``lam_a`` (8) is ``lam0`` plus the
    twist, ``s_feas`` the squeeze when ``cone_ok``, and ``s_sq = if_else(cone_ok,
    s_feas, least_bad_squeeze(*fallback))``.
    """
    # Twist: cancel normal moments in the least-squares sense.
    im = LAMBDA.indices(("M1z", "M2z"))
    z_t = -(e_t[im[0]] * lam0[im[0]] + e_t[im[1]] * lam0[im[1]]) / (
        e_t[im[0]] ** 2 + e_t[im[1]] ** 2 + 1e-12
    )
    lam_a = lam0 + z_t * e_t
    lower, upper = [], []
    for k in (1, 2):
        it, iz = LAMBDA[f"Ft{k}"], LAMBDA.index(f"F{k}z")
        fa, fb = -lam_a[iz], -e_s[iz]  # normal (compressive) force
        ta, tb = lam_a[it], e_s[it]
        # fn >= fn_min (fb > 0: the squeeze compresses both contacts).
        lower.append((fn_min - fa) / fb)
        # |Ft| <= mu fn  <=>  a s^2 + b s + c <= 0  (with fn >= 0).
        a = ca.dot(tb, tb) - mu**2 * fb**2
        b = 2 * (ca.dot(ta, tb) - mu**2 * fa * fb)
        c = ca.dot(ta, ta) - mu**2 * fa**2
        disc = b**2 - 4 * a * c
        sq = ca.sqrt(ca.fmax(disc, 0))
        r1, r2 = (-b - sq) / (2 * a), (-b + sq) / (2 * a)
        lin = ca.fabs(a) < 1e-12 * (ca.dot(tb, tb) + mu**2 * fb**2)
        # a < 0 (squeeze line inside the cone): s >= larger root (any s if disc < 0).
        # a > 0 (line outside the cone): s in [smaller, larger root] (none if disc < 0).
        lo = ca.if_else(
            lin,
            ca.if_else(b < 0, -c / b, -ca.inf),
            ca.if_else(disc < 0, -ca.inf, ca.fmax(r1, r2)),
        )
        lo = ca.if_else(ca.logic_and(a > 0, ca.logic_not(lin)), ca.fmin(r1, r2), lo)
        hi = ca.if_else(
            ca.logic_and(a > 0, ca.logic_not(lin)),
            ca.if_else(disc < 0, -ca.inf, ca.fmax(r1, r2)),
            ca.if_else(ca.logic_and(lin, b > 0), -c / b, ca.inf),
        )
        lower.append(lo)
        upper.append(hi)
    s_feas = ca.fmax(ca.fmax(lower[0], lower[1]), ca.fmax(lower[2], lower[3]))
    # cone_ok: the intervals intersect *and* the forces they give are right: both
    # contacts push with fn >= fn_min and stay in the cone (to round-off). The second
    # part guards the interval algebra's assumption that the squeeze compresses both
    # contacts (fb > 0; false e.g. for an object normal that points into the body)
    # and NaN parameters: a contact with fn < fn_min is never "ok".
    lam_f = lam_a + s_feas * e_s
    tol = 1e-9 * (ca.norm_2(lam_f) + fn_min + 1.0)
    direct = 1
    for k in (1, 2):
        fn_k = -lam_f[LAMBDA.index(f"F{k}z")]
        ft_k = ca.norm_2(lam_f[LAMBDA[f"Ft{k}"]])
        direct = ca.logic_and(direct, ca.logic_and(fn_k >= fn_min - tol, ft_k <= mu * fn_k + tol))
    cone_ok = ca.logic_and(s_feas <= ca.fmin(upper[0], upper[1]), direct)
    # No internal force satisfies both cones: take the least-bad squeeze instead,
    # argmin_s max_k (|Ft_k| - mu fn_k) over s >= the normal-force bounds (convex in
    # s; golden-section search with a fixed number of steps keeps the law closed-form).
    s_lo = ca.fmax(lower[0], lower[2])
    scale = ca.norm_2(lam_a) + fn_min + 1.0
    fallback = (lam_a, e_s, s_lo, scale, mu)
    s_sq = ca.if_else(cone_ok, s_feas, least_bad_squeeze()(*fallback))
    return {
        "z_t": z_t,
        "lam_a": lam_a,
        "s_feas": s_feas,
        "cone_ok": cone_ok,
        "s_sq": s_sq,
        "fallback": fallback,
    }


@functools.cache
def least_bad_squeeze() -> ca.Function:
    """``(lam_a[8], e_s[8], s_lo, scale, mu) -> s``: the squeeze when no ``s`` fits both cones.

    ``argmin_s max_k (|Ft_k| - mu fn_k)`` of ``lam_a + s e_s`` over ``s >= s_lo`` (convex in
    ``s``) by a golden-section search with a fixed number of steps (40) on
    ``[s_lo, s_lo + 10 scale]``, which keeps the law closed-form. A separate Function so that
    generated code can evaluate it only when needed (``casroll.codegen``).
    """
    lam_a, e_s = ca.SX.sym("lam_a", LAMBDA.size), ca.SX.sym("e_s", LAMBDA.size)
    s_lo, scale, mu = ca.SX.sym("s_lo"), ca.SX.sym("scale"), ca.SX.sym("mu")
    t1, t2 = LAMBDA["Ft1"], LAMBDA["Ft2"]
    z1, z2 = LAMBDA.index("F1z"), LAMBDA.index("F2z")

    def worst(sv):
        lam_s = lam_a + sv * e_s
        return ca.fmax(ca.norm_2(lam_s[t1]) + mu * lam_s[z1], ca.norm_2(lam_s[t2]) + mu * lam_s[z2])

    a_, b_ = s_lo, s_lo + 10 * scale
    gr = 0.5 * (math.sqrt(5.0) - 1.0)
    for _ in range(40):
        c_, d_ = b_ - gr * (b_ - a_), a_ + gr * (b_ - a_)
        left = worst(c_) < worst(d_)
        a_, b_ = ca.if_else(left, a_, c_), ca.if_else(left, d_, b_)
    return ca.Function(
        "least_bad_squeeze",
        [lam_a, e_s, s_lo, scale, mu],
        [0.5 * (a_ + b_)],
        ["lam_a", "e_s", "s_lo", "scale", "mu"],
        ["s"],
    )
