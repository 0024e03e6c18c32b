"""A first law for the global (quaternion) system, tracking chart-free outputs.

:class:`GlobalTracker` is the paper's output I (object pose and the effectors' contact
points) written for :class:`~casroll.model.global_system.GlobalSystem`, with outputs that
do not depend on the object's chart, so they stay smooth when a contact switches chart:

* the object's position ``X2`` (3) and its attitude, as the body-frame rotation vector
  ``e_R = log(R2^T R_ref)`` of the attitude error (3; no angle chart, no singular pose);
* each effector's contact point ``U1``, ``U3`` in the effector's own chart (2 + 2): for
  an effector whose atlas is one chart (a plane, a cylinder: the built-ins) these never
  switch either.

Their rates are exactly the independent speeds ``nu = [X2', w2 (body), U1', U3']``, so the
law is a computed acceleration in ``nu``::

    nu'_des = nu'_ref + Kd (nu_ref - nu) + Kp e
    e = [X2_ref - X2, e_R, U1_ref - U1, U3_ref - U3]

(the reference's body rates and accelerations turned into the current body frame by
``R2^T R_ref``), realised by the wrench ``tau`` (12) that solves, with the dynamics
``nu' = f3 + g3 tau`` and the contact forces ``lambda = lambda0 + Lambda tau``,

    g3 tau = nu'_des - f3,    fn1 + fn2 = 2 fn_target,    M1z = 0

(10 + 2 equations: the two left over directions of the 12 inputs are the internal squeeze
along the line between the contacts and the internal twist about it; the squeeze is set by
the sum of the normal forces, the twist by contact 1's normal moment; or, with
``squeeze="cone"``, the RPY law's internal forces). It is a sampled-data law for
:class:`~casroll.sim.global_sim.GlobalSimulator`.

The law as one SX Function per chart assignment, :func:`global_law_function` (about 1.6k
SX instructions with the ``"target"`` squeeze, 4.7k with ``"cone"``, 3.2k of them its
fallback search, for the paper's set-up), is what a call evaluates by default, as generated
C once the simulator has compiled it (:class:`GlobalTracker`'s ``evaluation``); it is built in
twist coordinates as the RPY lean law (:mod:`casroll.control.law`), without the system's
``f3``, ``g3`` and ``Lambda``. The numeric law (:meth:`GlobalTracker.python`: numpy solves on
those four matrices of the system) stays as the independent formulation it is checked
against (to round-off). One Function per chart assignment, rather than the chart as an
input: an assignment is a different surface expression, and the atlas has few
(four for a ball between two plates), so one library holds them all.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import casadi as ca
import numpy as np

from casroll.control.law import _newton_euler, _world_inertia
from casroll.control.squeeze import internal_basis, internal_force
from casroll.model.attitude import (
    quat_conj,
    quat_from_matrices,
    quat_from_matrix,
    quat_multiply,
    quat_rotation,
)
from casroll.model.global_system import GlobalSystem, _closed_form_contacts
from casroll.model.layout import LAMBDA, Vector, vector
from casroll.model.symbolic import gram

__all__ = [
    "EVALUATIONS",
    "GLOBAL_PARAMS",
    "GLOBAL_REF",
    "SQUEEZES",
    "GlobalReference",
    "GlobalReferences",
    "GlobalTracker",
    "global_law_function",
    "rotation_vector",
]

#: The choices of :class:`GlobalTracker`'s ``squeeze``.
SQUEEZES = ("target", "cone")
#: The choices of :class:`GlobalTracker`'s ``evaluation``.
EVALUATIONS = ("auto", "compiled", "vm", "python")
#: The reference input ``yd`` of :func:`global_law_function` (11): the object's position,
#: its attitude as a quaternion (any scale), the effectors' contact points.
GLOBAL_REF: Vector = vector(
    "yd",
    [
        ("X2", ("x2", "y2", "z2"), ("m",) * 3),
        ("Q2", ("qw2", "qx2", "qy2", "qz2"), ("",) * 4),
        ("U1", ("u1", "v1"), ("",) * 2),
        ("U3", ("u3", "v3"), ("",) * 2),
    ],
)
#: The parameter input of :func:`global_law_function` (5).
GLOBAL_PARAMS: Vector = vector(
    "params",
    [
        ("kp", ("kp",), ("1/s^2",)),
        ("kd", ("kd",), ("1/s",)),
        ("fn_target", ("fn_target",), ("N",)),
        ("fn_min", ("fn_min",), ("N",)),
        ("mu", ("mu",), ("",)),
    ],
)


def rotation_vector(R: np.ndarray) -> np.ndarray:
    """``log(R)`` (3,): the axis times the angle in ``[0, pi]`` of a rotation matrix."""
    w, *v = quat_from_matrix(np.asarray(R, float), sign_of=[1.0, 0.0, 0.0, 0.0])
    v = np.array(v)
    s = float(np.linalg.norm(v))
    if s < 1e-300:
        return np.zeros(3)
    return 2.0 * math.atan2(s, w) * v / s


@dataclass(frozen=True)
class GlobalReference:
    """The outputs' reference at one time: ``X2`` (3), ``R2`` (3x3) the object's attitude,
    ``U1``, ``U3`` (2 each) the effectors' contact points; ``nu`` (10) and ``nud`` (10)
    their rates and accelerations in the layout of ``nu`` (the reference's own body frame
    for the angular parts)."""

    X2: np.ndarray
    R2: np.ndarray
    U1: np.ndarray
    U3: np.ndarray
    nu: np.ndarray
    nud: np.ndarray


@dataclass(frozen=True)
class GlobalReferences(GlobalReference):
    """The outputs' reference at K times, as a reference's ``many(ts)`` gives it
    (:meth:`GlobalTracker.reference_chunk`): every field of :class:`GlobalReference`
    stacked along a first axis (``X2`` (K, 3), ``R2`` (K, 3, 3), ...), and optionally
    ``Q2`` (K, 4) the attitudes as quaternions (any scale), which the law then takes
    instead of converting ``R2`` (where the reference has them: a plan's state)."""

    Q2: np.ndarray | None = None


_REF_FIELDS = ("X2", "R2", "U1", "U3", "nu", "nud", "Q2")
_REF_SHAPES = {"X2": (3,), "R2": (3, 3), "U1": (2,), "U3": (2,), "nu": (10,), "nud": (10,),
               "Q2": (4,)}  # fmt: skip


class GlobalTracker:
    """The computed-acceleration law on the chart-free outputs (module doc).

    Parameters
    ----------
    reference : callable ``t -> GlobalReference``
        With a method ``many(ts)`` as well (the stacked outputs at many times), a chunk
        of the closed loop samples it once (:meth:`reference_chunk`).
    kp, kd : float
        Gains [1/s^2], [1/s] of every output (e.g. ``wn^2`` and ``2 zeta wn``).
    fn_target : float
        ``squeeze="target"``: each contact's normal force the squeeze aims at [N] (their
        sum is ``2 fn_target``).
    squeeze : ``"target"`` or ``"cone"``
        ``"cone"``: the internal forces of the RPY law
        (:func:`~casroll.control.squeeze.internal_force` on
        :func:`~casroll.control.squeeze.internal_basis`): the twist cancels the normal
        moments, the squeeze is the smallest that keeps both contacts at
        ``fn >= fn_min`` inside the cone ``|Ft| <= mu fn``, or the least-bad one
        (``cone_failures`` records the times it had to be).
    fn_min, mu : float
        The ``"cone"`` squeeze's least normal force [N] and design friction coefficient.
    evaluation : ``"auto"``, ``"compiled"``, ``"vm"`` or ``"python"``
        How a call is evaluated. The first three evaluate :func:`global_law_function`
        (one SX Function per chart assignment): ``"auto"`` (the default) and
        ``"compiled"`` as generated C once the simulator has compiled and bound it
        (:class:`~casroll.sim.global_sim.GlobalSimulator` does so before a run, through
        :func:`casroll.codegen.compile_functions`; ``"auto"`` falls back to the SX virtual
        machine, with a warning, when there is no C compiler, ``"compiled"`` raises
        instead); ``"vm"`` on CasADi's virtual machine; ``"python"`` the numeric law
        (numpy solves on ``f3``, ``g3``, ``lambda0``, ``Lambda`` of the system, the
        reference the Function is checked against). All four give the same wrench to
        round-off.
    """

    def __init__(
        self,
        reference: Callable[[float], GlobalReference],
        kp: float = 150.0,
        kd: float = 20.0,
        fn_target: float = 20.0,
        squeeze: str = "target",
        fn_min: float = 1.0,
        mu: float = 0.5,
        evaluation: str = "auto",
    ) -> None:
        for label, v in (("kp", kp), ("kd", kd), ("fn_target", fn_target), ("fn_min", fn_min),
                         ("mu", mu)):  # fmt: skip
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"GlobalTracker: {label} must be a positive number, got {v!r}")
        if squeeze not in ("target", "cone"):
            raise ValueError(f"GlobalTracker: squeeze must be 'target' or 'cone', got {squeeze!r}")
        if evaluation not in EVALUATIONS:
            raise ValueError(
                f"GlobalTracker: evaluation must be one of {EVALUATIONS}, got {evaluation!r}"
            )
        self.evaluation = evaluation
        self.reference = reference
        self.kp, self.kd, self.fn_target = float(kp), float(kd), float(fn_target)
        self.squeeze, self.fn_min, self.mu = squeeze, float(fn_min), float(mu)
        #: Times [s] at which the "cone" squeeze found no force inside both cones.
        self.cone_failures: list[float] = []
        self._terms: dict[str, ca.Function] = {}
        self._internal: dict[str, ca.Function] = {}
        self._functions: dict[str, ca.Function] = {}
        self._bound: dict[str, Callable] = {}
        #: Where the bound evaluators come from (a compiled library's path), or None.
        self.source: str | None = None

    # ------------------------------------------------------------------ the SX law
    @property
    def params(self) -> np.ndarray:
        """The ``params`` input of :func:`global_law_function` (:data:`GLOBAL_PARAMS`)."""
        return np.array([self.kp, self.kd, self.fn_target, self.fn_min, self.mu])

    def law_function(self, g: GlobalSystem) -> ca.Function:
        """:func:`global_law_function` of ``g`` with this tracker's squeeze (cached)."""
        if g.name not in self._functions:
            self._functions[g.name] = global_law_function(g, self.squeeze)
        return self._functions[g.name]

    def bind(self, evaluators: Mapping[str, Callable], source: str | None = None) -> None:
        """Evaluate the law of the systems named in ``evaluators`` (``g.name ->``
        a callable with the inputs and outputs of :meth:`law_function`, e.g. a compiled
        library's :meth:`~casroll.codegen.loader.CompiledLibrary.fast`) from now on."""
        self._bound.update(evaluators)
        self.source = source

    def bound(self, g: GlobalSystem) -> bool:
        """Whether the law of ``g`` is bound (:meth:`bind`)."""
        return g.name in self._bound

    def evaluator(self, g: GlobalSystem) -> Callable | None:
        """The evaluator bound for ``g`` (:meth:`bind`), or None."""
        return self._bound.get(g.name)

    @property
    def path(self) -> str:
        """``"compiled"`` when evaluators are bound (and the evaluation is not
        ``"vm"``/``"python"``), else the evaluation used: ``"vm"`` or ``"python"``."""
        if self.evaluation in ("vm", "python"):
            return self.evaluation
        return "compiled" if self._bound else "vm"

    def reference_inputs(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(yd (11), yd_dot (10), yd_ddot (10))`` of :meth:`law_function` at ``t``."""
        r = self.reference(t)
        yd = np.empty(GLOBAL_REF.size)
        yd[GLOBAL_REF["X2"]] = r.X2
        yd[GLOBAL_REF["Q2"]] = quat_from_matrix(r.R2)
        yd[GLOBAL_REF["U1"]] = r.U1
        yd[GLOBAL_REF["U3"]] = r.U3
        return yd, np.asarray(r.nu, float), np.asarray(r.nud, float)

    def reference_chunk(self, ts) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(yd (K, 11), yd_dot (K, 10), yd_ddot (K, 10))``: :meth:`reference_inputs` at
        the times ``ts`` (K,), one row per time, for a whole chunk of the closed loop.

        A reference with a method ``many(ts)`` (a :class:`GlobalReferences`: the fields
        stacked along a first axis of length K) is evaluated once for all the times
        (vectorised); another is called per time. The attitudes are turned into
        quaternions at once (:func:`~casroll.model.attitude.quat_from_matrices`), unless
        ``many`` gives them (``Q2``)."""
        ts = np.asarray(ts, float).ravel()
        K = ts.size
        many = getattr(self.reference, "many", None)
        if many is not None:
            r = many(ts)
            got = {f: getattr(r, f, None) for f in _REF_FIELDS}
        else:
            rs = [self.reference(t) for t in ts]
            got = {f: [getattr(r, f) for r in rs] for f in _REF_FIELDS[:-1]}
            got["Q2"] = None
        if got["Q2"] is not None:  # the attitude as quaternions: R2 is not needed
            got.pop("R2")
        else:
            got.pop("Q2")
        for f, a in got.items():
            a = got[f] = np.asarray(a, float)
            if a.shape != (K, *_REF_SHAPES[f]):
                raise ValueError(
                    f"GlobalTracker: the reference's {f} at {K} times has shape {a.shape}; "
                    f"it must be {(K, *_REF_SHAPES[f])}"
                )
        yd = np.empty((K, GLOBAL_REF.size))
        yd[:, GLOBAL_REF["X2"]] = got["X2"]
        yd[:, GLOBAL_REF["Q2"]] = got["Q2"] if "Q2" in got else quat_from_matrices(got["R2"])
        U1, U3, nu, nud = (got[f] for f in ("U1", "U3", "nu", "nud"))
        yd[:, GLOBAL_REF["U1"]] = U1
        yd[:, GLOBAL_REF["U3"]] = U3
        return yd, nu, nud

    def terms(self, g: GlobalSystem) -> ca.Function:
        """``x -> (f3 (10), g3 (10 x 12), lambda0 (8), Lambda (8 x 12))`` of a system:
        ``nu' = f3 + g3 tau`` and ``lambda = lambda0 + Lambda tau`` (cached per system)."""
        if g.name not in self._terms:
            s, d = g.sym, g.dynamics
            lam0 = ca.substitute(d.lam, s.tau, ca.DM.zeros(s.tau.shape))
            Lam = ca.jacobian(d.lam, s.tau)
            self._terms[g.name] = ca.Function(
                f"{g.name}_law_terms",
                [s.x],
                [d.f3, d.g3, lam0, Lam],
                ["x"],
                ["f3", "g3", "lambda0", "Lambda"],
            )
        return self._terms[g.name]

    def errors(self, t: float, x: np.ndarray, g: GlobalSystem) -> tuple[np.ndarray, np.ndarray]:
        """``(e (10), e_dot (10))``: the output errors (reference minus state) and the
        speed errors, in the layout of ``nu`` (attitude in the body frame)."""
        L, X = g.layout, g.state_layout
        r = self.reference(t)
        R2 = quat_rotation(x[X["Q2"]])
        Rb = R2.T @ r.R2  # the reference's body frame in the current one
        e = np.zeros(L.nnu)
        e[L.nu["X2d"]] = r.X2 - x[X["X2"]]
        e[L.nu["w2"]] = rotation_vector(Rb)
        e[L.nu["U1d"]] = r.U1 - x[X["U1"]]
        e[L.nu["U3d"]] = r.U3 - x[X["U3"]]
        nu_ref = np.array(r.nu, float)
        nu_ref[L.nu["w2"]] = Rb @ r.nu[L.nu["w2"]]
        return e, nu_ref - x[X["nu"]]

    def __call__(self, t: float, x: np.ndarray, g: GlobalSystem) -> np.ndarray:
        """The wrench ``tau`` (12) at ``(t, x)`` for the system ``g`` (the law of
        :class:`~casroll.sim.global_sim.GlobalSimulator`), evaluated as
        :attr:`evaluation` says."""
        if self.evaluation == "python":
            return self.python(t, x, g)
        ev = None if self.evaluation == "vm" else self._bound.get(g.name)
        if ev is None:
            if self.evaluation == "compiled":
                raise ValueError(
                    f"GlobalTracker: evaluation='compiled' but no compiled law is bound for "
                    f"{g.name!r}; run it in GlobalSimulator (which compiles it) or bind one"
                )
            F = self.law_function(g)

            def ev(*args, F=F):
                return tuple(np.array(a, float).ravel() for a in F(*args))

        yd, yd1, yd2 = self.reference_inputs(t)
        tau, _, ok = ev(np.asarray(x, float), yd, yd1, yd2, self.params)
        if self.squeeze == "cone" and not float(np.ravel(ok)[0]):
            self.cone_failures.append(float(t))
        return np.array(tau, float).ravel()

    def python(self, t: float, x: np.ndarray, g: GlobalSystem) -> np.ndarray:
        """The numeric law: ``tau`` from numpy solves on :meth:`terms` (module doc)."""
        L = g.layout
        e, ed = self.errors(t, x, g)
        r = self.reference(t)
        R2 = quat_rotation(x[g.state_layout["Q2"]])
        nud_ref = np.array(r.nud, float)
        nud_ref[L.nu["w2"]] = R2.T @ r.R2 @ r.nud[L.nu["w2"]]
        nud_des = nud_ref + self.kd * ed + self.kp * e
        f3, g3, lam0, Lam = (np.array(a, float) for a in self.terms(g)(x))
        f3, lam0 = f3.ravel(), lam0.ravel()
        if self.squeeze == "cone":
            return self._cone(t, x, g, nud_des - f3, g3, lam0, Lam)
        i1, i2, m1 = L.lam.index("F1z"), L.lam.index("F2z"), L.lam.index("M1z")
        M = np.vstack([g3, Lam[i1] + Lam[i2], Lam[m1]])
        rhs = np.concatenate(
            [nud_des - f3, [-2.0 * self.fn_target - lam0[i1] - lam0[i2], -lam0[m1]]]
        )
        return np.linalg.solve(M, rhs)

    def internal(self, g: GlobalSystem) -> ca.Function:
        """``(x, lam_p (8), fn_min, mu) -> (z_t, s_sq, cone_ok, e_s (8), e_t (8))``: the
        RPY law's twist and squeeze on forces ``lam_p`` (cached per system)."""
        if g.name not in self._internal:
            s = g.sym
            lam_p = ca.SX.sym("lam_p", g.layout.nlam)
            fn_min, mu = ca.SX.sym("fn_min"), ca.SX.sym("mu")
            e_s, e_t = internal_basis(g)  # reads only g.kinematics.contacts
            r = internal_force(lam_p, e_s, e_t, fn_min, mu)
            self._internal[g.name] = ca.Function(
                f"{g.name}_internal",
                [s.x, lam_p, fn_min, mu],
                [r["z_t"], r["s_sq"], r["cone_ok"], e_s, e_t],
                ["x", "lam_p", "fn_min", "mu"],
                ["z_t", "s_sq", "cone_ok", "e_s", "e_t"],
            )
        return self._internal[g.name]

    def _cone(self, t, x, g, rhs, g3, lam0, Lam) -> np.ndarray:
        """The minimum-norm wrench for ``g3 tau = rhs`` plus the internal force of
        :meth:`internal` through the two null-space directions of ``g3``."""
        tau_p, *_ = np.linalg.lstsq(g3, rhs, rcond=None)
        N = np.linalg.svd(g3)[2][-2:].T  # 12 x 2: squeeze and twist inputs
        lam_p = lam0 + Lam @ tau_p
        z_t, s_sq, ok, e_s, e_t = (
            np.array(a, float).ravel() for a in self.internal(g)(x, lam_p, self.fn_min, self.mu)
        )
        want = z_t[0] * e_t + s_sq[0] * e_s
        LN = Lam @ N
        z, *_ = np.linalg.lstsq(LN, want, rcond=None)
        miss = float(np.abs(LN @ z - want).max())
        if miss > 1e-8 * (1.0 + float(np.abs(want).max())):
            raise ValueError(
                f"GlobalTracker: the inputs' null space does not reach the internal forces "
                f"(miss {miss:.3g} N at t = {t:.4g} s)"
            )
        if not ok[0]:
            self.cone_failures.append(float(t))
        return tau_p + N @ z


def _sx_rotation_vector(Qe: ca.SX) -> ca.SX:
    """``log`` of the rotation of a unit quaternion ``Qe`` (SX): the axis times the angle
    in ``[0, pi]`` (the hemisphere ``w >= 0``, as :func:`rotation_vector`), no branch:
    ``2 atan2(s, |w|) / s`` is ``0`` at ``s = 0``, where the vector part is zero too."""
    w, v = Qe[0], Qe[1:4]  # index-ok: a quaternion's scalar and vector parts
    s = ca.norm_2(v)
    k = 2 * ca.atan2(s, ca.fabs(w)) / ca.fmax(s, 1e-300)
    return ca.if_else(w < 0, -k, k) * v


def global_law_function(g: GlobalSystem, squeeze: str = "target") -> ca.Function:
    """The law of :class:`GlobalTracker` for the system ``g`` as one SX Function.

    ``(x (41), yd (11), yd_dot (10), yd_ddot (10), params (5)) -> (tau (12), lambda (8),
    cone_ok)``, named ``<g.name>_global_law_<squeeze>``: ``yd`` the reference outputs
    (:data:`GLOBAL_REF`: ``X2``, the attitude ``Q2`` as a quaternion, ``U1``, ``U3``),
    ``yd_dot`` and ``yd_ddot`` the reference's ``nu`` and ``nu'`` (angular parts in the
    reference's body frame), ``params`` :data:`GLOBAL_PARAMS` (``kp, kd, fn_target,
    fn_min, mu``); ``lambda`` the contact forces the wrench gives, ``cone_ok`` 1 where the
    ``"cone"`` squeeze found forces inside both cones (``"target"``: 1).

    The same law as the numeric one of :class:`GlobalTracker` (module doc), evaluated in
    twist coordinates as the RPY lean law (:mod:`casroll.control.law`, twist form): the
    outputs' rates are ``nu``, so the computed acceleration ``nu'_des`` is the motion;
    each body's twist rate at ``nu' = nu'_des`` follows from the surfaces' closed forms
    and the rolling rates (:meth:`~casroll.model.contact.Contact.rolling_rates_sym`), its
    Newton-Euler wrench in world axes; the object's balance by the closed-form particular
    solution; the minimum-norm wrench (``g3 tau = nu'_des - f3``) by a 2x2 projection on
    the internal forces; then the squeeze and twist (``"cone"``:
    :func:`~casroll.control.squeeze.internal_force`; ``"target"``: the normal forces sum
    to ``2 fn_target`` and contact 1's normal moment is zero, a 2x2 solve). A free
    effector's input is its world wrench, so no attitude map appears; the object's world
    angular acceleration at ``w2' = 0`` is zero (``d/dt (R2 w2) = R2 w2'``). One Function
    per chart assignment (``g`` is built for one); no angle of an attitude appears.
    """
    if squeeze not in SQUEEZES:
        raise ValueError(f"global_law_function: squeeze must be one of {SQUEEZES}, got {squeeze!r}")
    s, L = g.sym, g.layout
    x, q, U, nu = s.x, s.q, s.U, s.nu
    yd = ca.SX.sym("yd", GLOBAL_REF.size)
    yd1, yd2 = ca.SX.sym("yd_dot", L.nnu), ca.SX.sym("yd_ddot", L.nnu)
    p = ca.SX.sym("params", GLOBAL_PARAMS.size)
    P = GLOBAL_PARAMS
    kp, kd = p[P.index("kp")], p[P.index("kd")]
    fn_target, fn_min, mu = p[P.index("fn_target")], p[P.index("fn_min")], p[P.index("mu")]
    grav = ca.DM(g.gravity)
    (_, _), (X2, Q2), (_, _) = g.poses(q)
    R2 = quat_rotation(Q2)
    w2 = R2 @ nu[L.nu["w2"]]
    # Outputs and the computed acceleration (GlobalTracker.errors / __call__).
    Qr = yd[GLOBAL_REF["Q2"]]
    Qe = quat_multiply(quat_conj(Q2), Qr) / (ca.norm_2(Q2) * ca.norm_2(Qr))
    Rb = quat_rotation(Qe)  # the reference's body frame in the current one: R2^T R_ref
    e = ca.SX.zeros(L.nnu)
    e[L.nu["X2d"]] = yd[GLOBAL_REF["X2"]] - X2
    e[L.nu["w2"]] = _sx_rotation_vector(Qe)
    e[L.nu["U1d"]] = yd[GLOBAL_REF["U1"]] - U[L.U["U1"]]
    e[L.nu["U3d"]] = yd[GLOBAL_REF["U3"]] - U[L.U["U3"]]
    nu_ref, nud_ref = ca.SX(yd1), ca.SX(yd2)
    nu_ref[L.nu["w2"]] = Rb @ yd1[L.nu["w2"]]
    nud_ref[L.nu["w2"]] = Rb @ yd2[L.nu["w2"]]
    nud0 = nud_ref + kd * (nu_ref - nu) + kp * e
    # Kinematics from the closed forms, per contact (as the RPY lean law's twist form).
    c_ = _closed_form_contacts(g, q, U, nu, X2, R2, w2)
    # Step 1: each body's twist rate at nu' = nud0 and its Newton-Euler wrench (world).
    X2dd, alpha = nud0[L.nu["X2d"]], R2 @ nud0[L.nu["w2"]]
    ob = g.obj_body
    co = R2 @ ca.DM(ob.com)
    Fo, To = _newton_euler(ob, _world_inertia(ob, R2), co, X2dd, alpha, w2, grav)
    for c in c_:
        Gu = c["G"] @ nud0[c["Ukd"]]
        wk = c["wd"] + alpha + Gu
        vk = c["vd"] + X2dd + ca.cross(alpha, c["r2"]) - ca.cross(alpha + Gu, c["r"])
        body = c["body"]
        cb = c["Ra"] @ ca.DM(body.com)
        c["F"], c["T"] = _newton_euler(
            body, _world_inertia(body, c["Ra"]), cb, vk, wk, c["w"], grav
        )
    # The object's balance by a particular solution, the internal forces in closed form
    # (the RPY lean law's twist form, whose comments derive them).
    n1, n2 = c_[0]["C"][:, 2], c_[1]["C"][:, 2]
    d = c_[0]["pc"] - c_[1]["pc"]
    dd_inv = 1 / ca.dot(d, d)
    a1, a2 = ca.dot(n1, d), ca.dot(n2, d)
    Mo = To - ca.cross(c_[1]["r2"], Fo)
    km = ca.dot(Mo, d) / (a1 * a1 + a2 * a2)
    mp1, mp2 = km * a1, km * a2
    fp1 = ca.cross(Mo - mp1 * n1 - mp2 * n2, d) * dd_inv
    fp2 = Fo - fp1
    u = -d * ca.sqrt(dd_inv)
    ft = ca.cross(d, a2 * n1 - a1 * n2) * dd_inv
    kt = a2 / ca.sqrt(a2 * a2 * (2 * ca.dot(ft, ft) + a1 * a1 + a2 * a2))
    ft, mt1, mt2 = kt * ft, kt * a2, -kt * a1

    def to_lam(f1, m1, f2, m2):  # world forces on the object -> lambda coordinates
        return ca.vertcat(c_[0]["C"].T @ f1, m1, c_[1]["C"].T @ f2, m2)

    def arm_tau(f1, m1, f2, m2, wrench=False):  # the effectors' world wrenches
        parts = []
        for c, f, m in ((c_[0], f1, m1), (c_[1], f2, m2)):
            tq = ca.cross(c["r"], f) + c["C"][:, 2] * m
            if wrench:
                f, tq = f + c["F"], tq + c["T"]
            parts.append(ca.vertcat(f, tq))
        return ca.vertcat(*parts)

    e_s = to_lam(u, 0, -u, 0)
    e_t = to_lam(ft, mt1, -ft, mt2)
    T = ca.horzcat(arm_tau(u, 0, -u, 0), arm_tau(ft, mt1, -ft, mt2))
    tau_p = arm_tau(fp1, mp1, fp2, mp2, wrench=True)
    lam_p = to_lam(fp1, mp1, fp2, mp2)
    if squeeze == "cone":
        TT = gram(T)
        k_ = 1 / (TT[0, 0] * TT[1, 1] - TT[0, 1] ** 2)
        Ttp = T.T @ tau_p
        cc = k_ * ca.vertcat(
            TT[1, 1] * Ttp[0] - TT[0, 1] * Ttp[1], TT[0, 0] * Ttp[1] - TT[0, 1] * Ttp[0]
        )  # the minimum-norm wrench is tau_p - T cc (GlobalTracker's lstsq)
        lam0 = lam_p - cc[0] * e_s - cc[1] * e_t
        force = internal_force(lam0, e_s, e_t, fn_min, mu)
        zs, zt = force["s_sq"] - cc[0], force["z_t"] - cc[1]
        cone_ok = force["cone_ok"]
    else:  # fn1 + fn2 = 2 fn_target and M1z = 0 on lam_p + zs e_s + zt e_t
        i1, i2, m1 = LAMBDA.index("F1z"), LAMBDA.index("F2z"), LAMBDA.index("M1z")
        a11, a12 = e_s[i1] + e_s[i2], e_t[i1] + e_t[i2]
        a21, a22 = e_s[m1], e_t[m1]
        b1 = -2 * fn_target - lam_p[i1] - lam_p[i2]
        b2 = -lam_p[m1]
        det = a11 * a22 - a12 * a21
        zs, zt = (a22 * b1 - a12 * b2) / det, (a11 * b2 - a21 * b1) / det
        cone_ok = ca.SX(1.0)
    tau = tau_p + T[:, 0] * zs + T[:, 1] * zt
    lam = lam_p + zs * e_s + zt * e_t
    return ca.Function(
        f"{g.name}_global_law_{squeeze}",
        [x, yd, yd1, yd2, p],
        [tau, lam, cone_ok],
        ["x", "yd", "yd_dot", "yd_ddot", "params"],
        ["tau", "lambda", "cone_ok"],
    )
