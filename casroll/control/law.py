"""Input-output linearising control of the two-arm system (paper Sec. VI), with grasp force.

Outputs ``y = h(q, U)`` (as many as independent velocities ``nu``: 10, plus one posture
output per degree of redundancy of the arms): output I ``[X2, Phi2, U1, U3]`` (contact
loci on the effectors), output II ``[X2, Phi2, U2, U4]`` (contact loci on the object), or
any 10-vector of ``(q, U)`` (:class:`Output`); a redundant arm appends its posture outputs
(:meth:`~casroll.arms.urdf.URDFArm.posture_output`). Since ``h`` does not depend on ``nu``,
``Lg h = 0`` and::

    y'' = Lf^2 h(x) + Lg Lf h(x) tau,      D = Lg Lf h  (ny x ntau, 10 x 12 for the paper)

Vectors are named by the tracker's :attr:`Tracker.layout` (:mod:`casroll.model.layout`), the
law parameters too: ``params = [Kp (ny), Kd (ny), fn_min, mu, cone_margin]``.

Control law
-----------
``D`` has two more columns than rows: its 2-D null space moves no output and only changes
the contact (internal) forces. The law resolves the redundancy in three steps, all in
closed form (no iterative solver: the law is a plain SX expression and can be compiled):

1. Motion: ``tau0 = D^T (D D^T)^-1 (v - Lf^2 h)`` (minimum norm), with the linear outer loop
   ``v = yd'' + Kd (yd' - y') + Kp (yd - y)``.
2. Internal forces: ``lambda(tau) = lambda0 + Lambda (tau - tau0)`` is affine in ``tau``.
   The internal forces span ``null(grasp map)`` (2-D). Basis: the *squeeze* ``e_s`` (the
   arms push along the line between the contacts with 1 N, equal and opposite) and the
   *twist* ``e_t`` (the internal force with the most normal moment at contact 1,
   orthogonalised against ``e_s``). The twist amount cancels the normal moments in the
   least-squares sense (least torsion).
3. The squeeze amount ``s`` is the *smallest* that keeps both contacts in compression with
   ``fn >= fn_min`` and inside the design cone ``|Ft| <= mu_d fn``, ``mu_d = cone_margin
   mu`` (the design margin: 0.9 by default, a cone inside the real one). Per contact the cone is
   a quadratic inequality ``a s^2 + b s + c <= 0`` in ``s``, solved exactly: when the
   squeeze line lies inside the cone (``a < 0``) it holds for all large ``s``; when it
   lies outside (``a > 0``: contacts below the equator of a ball, say) only on a bounded
   interval. ``s`` may be negative: the law then squeezes less than the minimum-norm part
   did -- the least internal force that satisfies the constraints. When the intervals do
   not intersect no internal force can satisfy both cones; the law then takes the
   least-bad squeeze (the ``s >= `` normal-force bounds that minimises the worst cone
   violation, by a fixed 40-step golden-section search) and reports ``cone_ok = 0``.
   ``cone_ok = 1`` is also checked on the forces themselves: both normal forces
   ``>= fn_min`` and both inside the cone (to 1e-9 relative), so a contact that pulls or
   slips is never reported "ok" (e.g. NaN parameters, or an object normal that points
   into the body, which ``Simulator.run`` refuses up front).

The torques that realise an internal force ``e`` are ``tau_e`` with ``D tau_e = 0`` and
``Lambda tau_e = e`` (an exact least-squares solve, (ny + 8) x ntau).

Lean formulation (the default; ``Tracker(..., lean=False)`` builds the reference one)
-------------------------------------------------------------------------------------
The same law, evaluated without the expensive intermediate quantities (no
``Meff^-1``, no ``D``, ``Lambda`` or ``(A A^T)^-1``): 7.9k SX instructions instead of 39k
for the paper's model (3.2k of them the fallback squeeze of step 3).
With ``Jh = dh/d(q, U) [S1; S2]`` (the identity for output I) and the feedback-linearised
``nu'_0 = Jh^-1 (v - Jh' nu)``, the generalised force that realises it is the inverse
dynamics ``a = M q''_0 + V + G`` at ``q''_0 = S1 nu'_0 + S1' nu`` (Newton-Euler for rigid
bodies). Every ``tau`` with ``S1^T E tau = S1^T a`` (i.e. ``D tau = v - Lf^2 h``) satisfies
``E tau = a + A^T lambda`` with the object rows ``A_obj^T lambda = -a_obj``, so ``tau`` is
a function of ``lambda``: ``tau(lambda) = E_arm^-1 (a + A^T lambda)_arm``. The step-1
minimum-norm ``tau0`` is then ``tau(lambda0)`` with ``lambda0 = lambda_p + [e_s e_t] c``,
``lambda_p`` the least-squares solution of the object's 6 equations (6x6 Cholesky) and
``c`` a 2x2 least-squares problem; steps 2 and 3 are shared with the reference
formulation. ``closed_loop`` solves ``S1^T M S1 nu' = S1^T (E tau - M S1' nu - V - G)``
(nnu x nnu Cholesky, one right-hand side). Both formulations agree to round-off.

Twist form (the default with non-redundant arms; ``Tracker(..., twist=False)`` keeps
the generalised coordinates above)
-------------------------------------------------------------------------------------
The same lean law evaluated from each body's world twist, with the closed forms the plant uses
(:mod:`casroll.codegen.plant`): the surfaces' closed-form frames and curvature forms
(:attr:`~casroll.model.geometry.Surface.closed_form`, ``constant_curvature``) and the
rolling rates of :meth:`~casroll.model.contact.Contact.rolling_rates_sym` give the
effectors' twists, their rates at ``nu' = 0`` and ``G = d omega / d U1'``; at ``nu' =
nu'_0`` every body's twist rate follows without differentiating the kinematics, and
its Newton-Euler wrench in world axes (inertias applied in closed form: isotropic, or
symmetric about a body axis) replaces ``a``. The object's balance ``f_1 + f_2 = Fo``,
``r_1 x f_1 + r_2 x f_2 + m_1 n_1 + m_2 n_2 = To`` is solved by a particular solution
in closed form (its moment along the contact line ``d`` fixes the normal moments, the
rest the force ``f_1 = Q x d / |d|^2``) instead of the 6x6 Cholesky: the minimum-norm
``tau0`` is the same over the whole affine set ``lam_p + null``. The squeeze and twist
directions are in closed form too (the twist: normal moments ``(n_2.d, -n_1.d)`` with
the forces that cancel their moment off ``d``; its sign that of its ``M1z`` component,
as the projection above). A free effector's torque is ``(f, W^T t)`` of its world
wrench (:class:`~casroll.model.effector.RigidEffector`); a joint arm's ``theta' = J^-1
(v, w)``, ``theta'' = J^-1 ((v', w') - J' theta')``, its own inverse dynamics and the
contact wrench through ``J^T``. Paper's law: 1877 SX instructions in the generated core
(21 divisions, 8 square roots) against 3916 (175, 18); 15 angles, each sin and cos once,
in both; two UR5s 10.3k (117 divisions) against 14.0k (415), most of it the arms' mass
matrices and bias forces. Equal to the generalised form to ~1e-15 relative
(``tests/test_law_arith.py``). With free effectors ``closed_loop`` is the forward
dynamics in twist coordinates as the plant forms it (:mod:`casroll.codegen.plant`: the
bodies' spatial inertias about ``X2``, the rolling blocks eliminated in closed form, an
``L D L^T`` factor of the 6x6 Schur complement) at ``tau_a`` and per unit squeeze along
``t_s``, instead of ``nu'_0 + Meff^-1 S1^T (E tau - a)``: 3.3k instead of 4.5k SX
instructions in its generated core, equal to round-off (it still integrates the torques
the law computed, not the outer loop's ``nu'_0``).

Gains from a damping ratio ``zeta`` and a 2 % settling time ``ts``:
``wn = 4 / (zeta ts)``, ``Kp = wn^2``, ``Kd = 2 zeta wn`` (paper: 0.65, 0.5 s).
"""

from __future__ import annotations

import inspect
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from casroll.base.defaults import DEFAULTS
from casroll.control.squeeze import internal_basis, internal_force, least_bad_squeeze, unit_force
from casroll.model.effector import RigidEffector
from casroll.model.layout import ARM_POSE, LAMBDA, Layout
from casroll.model.rigid import RigidBody, W_inv, W_rpy, rot_rpy, skew
from casroll.model.symbolic import gram, ldl_solve, reduced_solve, spd_solve
from casroll.model.system import NNU, TwoArmSystem

#: Former names, importable here as before (the squeeze's Functions moved to
#: casroll.control.squeeze, the Gram matrix to casroll.model.symbolic).
_gram, _unit, least_bad_squeeze = gram, unit_force, least_bad_squeeze

__all__ = [
    "NY",
    "N_PARAMS",
    "OUTPUT_I",
    "OUTPUT_II",
    "Gains",
    "LeanLaw",
    "Output",
    "Tracker",
]

log = logging.getLogger(__name__)

#: Outputs and law parameters of the paper's set-up (other systems: ``Tracker.layout``).
NY = NNU
#: ``[Kp (10), Kd (10), fn_min, mu, cone_margin]`` for the paper's set-up.
N_PARAMS = 2 * NY + 3


def _finite(v) -> bool:
    """``v`` is a real number (not a bool) and finite."""
    return (
        isinstance(v, (int, float, np.floating, np.integer))
        and not isinstance(v, bool)
        and (math.isfinite(v))
    )


def _world_inertia(body: RigidBody, R) -> Callable[[ca.SX], ca.SX]:
    """``w -> R I R^T w``: the body's central inertia in world axes applied to a vector,
    in the fewest operations its form allows: ``k w`` for an isotropic ``I = k 1``,
    ``a w + (b - a) e (e . w)`` for an inertia symmetric about a body axis (``e`` that
    column of ``R``), else ``R (I (R^T w))``."""
    I = np.asarray(body.inertia, float)
    dg = np.diag(I)
    if np.array_equal(I, np.diag(dg)):
        for j in range(3):
            o = [i for i in range(3) if i != j]
            if dg[o[0]] == dg[o[1]]:
                a, b = float(dg[o[0]]), float(dg[j])
                if a == b:
                    return lambda w: a * w
                e = R[:, j]
                return lambda w: a * w + (b - a) * ca.dot(e, w) * e
    Ib = ca.DM(I)
    return lambda w: R @ (Ib @ (R.T @ w))


def _newton_euler(body: RigidBody, Ic, c, vd, wd, w, gravity) -> tuple[ca.SX, ca.SX]:
    """``(F, T)``: the wrench (world axes, about the frame origin) that gives a body whose
    centre of mass is at ``c`` from its origin the twist rate ``(vd, wd)`` at angular
    velocity ``w`` (``vd`` the origin's acceleration); ``Ic`` applies its central inertia
    in world axes (:func:`_world_inertia`)."""
    F = body.mass * (vd + ca.cross(wd, c) + ca.cross(w, ca.cross(w, c)) - gravity)
    return F, Ic(wd) + ca.cross(w, Ic(w)) + ca.cross(c, F)


def _spatial_inertia(m: float, Ic: ca.SX, cp) -> ca.SX:
    """6x6 inertia of a body of mass ``m``, central inertia ``Ic`` (world axes, a matrix),
    about a point from which its centre of mass is at ``cp`` (twist ``(v, omega)``)."""
    C = skew(cp)
    return ca.blockcat([[m * ca.SX.eye(3), -m * C], [m * C, Ic - m * C @ C]])


def _inertia_matrix(body: RigidBody, R) -> ca.SX:
    Ic = _world_inertia(body, R)
    return ca.horzcat(*(Ic(ca.DM.eye(3)[:, j]) for j in range(3)))


def _twist_forward(sys_, L, c_, obj, grav, tau_a, t_s) -> tuple[ca.SX, ca.SX]:
    """``(n_a, n_s)``: the state's ``nu'`` under the torques ``tau_a`` and the rate of
    change per unit squeeze along ``t_s`` (free effectors), by the forward dynamics in
    twist coordinates ``xi = (V_o, U1', U3')`` as :mod:`casroll.codegen.plant` forms it
    (the same mass matrix, bias and input wrenches; the effectors' 2x2 rolling blocks
    eliminated in closed form, an ``L D L^T`` factor of the 6x6 Schur complement)."""
    R2, w2, w2d, P2 = obj
    ob = sys_.obj_body
    co = R2 @ ca.DM(ob.com)
    Io = _world_inertia(ob, R2)
    Fo0, To0 = _newton_euler(ob, Io, co, ca.SX.zeros(3), w2d, w2, grav)
    S = _spatial_inertia(ob.mass, _inertia_matrix(ob, R2), co)
    fo_bias = -ca.vertcat(Fo0, To0)
    fo_a, fo_s = fo_bias, ca.SX.zeros(6)
    blocks = []
    for k, c in enumerate(c_):
        body = sys_.arms[k].body
        R = c["Ra"]
        cb = R @ ca.DM(body.com)
        Icf = _world_inertia(body, R)
        F0, T0 = _newton_euler(body, Icf, cb, c["vd"], c["wd"], c["w"], grav)
        Ic = _inertia_matrix(body, R)
        th = c["th"]
        Winv_t = W_inv(th[ARM_POSE["Phi"]]).T
        rows = L.tau[f"arm{k + 1}"]
        d = c["pa"] - sys_.object_pose(sys_.sym.q)[0]
        r, G, m = c["r"], c["G"], body.mass
        S = S + _spatial_inertia(m, Ic, cb + d)
        H = skew(r - cb) @ G
        top = m * H
        bot = Ic @ G + m * skew(cb) @ H
        cross = ca.vertcat(top, skew(d) @ top + bot)
        uu = (skew(r) @ G).T @ top + G.T @ bot
        parts = []
        for tk, bias in ((tau_a[rows], True), (t_s[rows], False)):
            fv = tk[ARM_POSE["X"]] - (F0 if bias else 0)
            fw = Winv_t @ tk[ARM_POSE["Phi"]] - (T0 if bias else 0)
            parts.append((ca.vertcat(fv, ca.cross(d, fv) + fw), G.T @ (fw - ca.cross(r, fv))))
        fo_a, fo_s = fo_a + parts[0][0], fo_s + parts[1][0]
        blocks.append((cross, uu, parts[0][1], parts[1][1]))
    A = S
    ra, rs = fo_a, fo_s
    Dinv = []
    for cross, uu, ru_a, ru_s in blocks:
        a_, b_, d_ = uu[0, 0], uu[0, 1], uu[1, 1]
        k_ = 1 / (a_ * d_ - b_ * b_)
        Di = ca.vertcat(ca.horzcat(d_ * k_, -b_ * k_), ca.horzcat(-b_ * k_, a_ * k_))
        Dinv.append(Di)
        CD = cross @ Di
        A = A - CD @ cross.T
        ra, rs = ra - CD @ ru_a, rs - CD @ ru_s
    outs = []
    for rhs, j in ((ra, 2), (rs, 3)):
        y = ldl_solve(A, rhs)
        nud = ca.SX(L.nnu, 1)
        nud[L.nu["X2d"]] = y[0:3]  # index-ok: the object's twist rate [v'; w']
        nud[L.nu["Phi2d"]] = W_inv(P2) @ y[3:6]  # index-ok: its angular part
        for k, u in enumerate(("U1d", "U3d")):
            cross = blocks[k][0]
            nud[L.nu[u]] = Dinv[k] @ (blocks[k][j] - cross.T @ y)
        outs.append(nud)
    return outs[0], outs[1]


def _adj3(S: ca.SX) -> tuple[ca.SX, ca.SX]:
    """``(adj(S), 1 / det(S))`` of a symmetric 3x3 ``S``: ``S^-1 = adj(S) / det(S)``."""
    a, b, c, d, e, f = S[0, 0], S[0, 1], S[0, 2], S[1, 1], S[1, 2], S[2, 2]
    A11, A12, A13 = d * f - e * e, c * e - b * f, b * e - c * d
    A22, A23, A33 = a * f - c * c, b * c - a * e, a * d - b * b
    adj = ca.vertcat(
        ca.horzcat(A11, A12, A13), ca.horzcat(A12, A22, A23), ca.horzcat(A13, A23, A33)
    )
    return adj, 1 / (a * A11 + b * A12 + c * A13)


@dataclass(frozen=True)
class Output:
    """A task output ``y = h(q, U)`` (10 components).

    Parameters
    ----------
    name : str
    h : callable
        ``h(q, U, layout) -> SX (10,)`` for SX ``q``, ``U`` with the system's layout
        (:class:`casroll.model.layout.Layout`; a callable of ``(q, U)`` alone is accepted too,
        with the paper's indices).
    labels : tuple of str
        A label (with unit) per component, for plots and reports.
    """

    name: str
    h: Callable[..., ca.SX]
    labels: tuple[str, ...]

    def evaluate(self, q, U, layout: Layout) -> ca.SX:
        """``h`` at SX ``q``, ``U`` of a system with ``layout``."""
        try:
            n = len(inspect.signature(self.h).parameters)
        except (TypeError, ValueError):  # pragma: no cover - builtins
            n = 3
        return self.h(q, U, layout) if n >= 3 else self.h(q, U)


_OBJ = ("x2 [m]", "y2 [m]", "z2 [m]", "roll2 [rad]", "pitch2 [rad]", "yaw2 [rad]")

#: Output I: object pose and the contact points on the effectors (paper eq. 58).
OUTPUT_I = Output(
    "I",
    lambda q, U, L: ca.vertcat(q[L.q["object"]], U[L.U["U1"]], U[L.U["U3"]]),
    (*_OBJ, "u1", "v1", "u3", "v3"),
)
#: Output II: object pose and the contact points on the object (paper eq. 59).
OUTPUT_II = Output(
    "II",
    lambda q, U, L: ca.vertcat(q[L.q["object"]], U[L.U["U2"]], U[L.U["U4"]]),
    (*_OBJ, "u2", "v2", "u4", "v4"),
)


@dataclass(frozen=True)
class Gains:
    """Outer-loop gains ``Kp``, ``Kd`` (one per output) from damping and 2 % settling time."""

    zeta: float = DEFAULTS["control"]["zeta"]
    settling_time: float = DEFAULTS["control"]["settling_time"]

    def __post_init__(self) -> None:
        if not all(_finite(v) and v > 0 for v in (self.zeta, self.settling_time)):
            raise ValueError(
                f"Gains: damping and settling time must be positive finite numbers, got "
                f"zeta={self.zeta!r}, settling_time={self.settling_time!r}"
            )

    @property
    def wn(self) -> float:
        """Natural frequency [rad/s], ``4 / (zeta ts)``."""
        return 4.0 / (self.zeta * self.settling_time)

    @property
    def kp(self) -> np.ndarray:
        """``Kp`` for the paper's 10 outputs (:meth:`vectors` for others)."""
        return self.vectors(NY)[0]

    @property
    def kd(self) -> np.ndarray:
        return self.vectors(NY)[1]

    def vectors(self, ny: int) -> tuple[np.ndarray, np.ndarray]:
        """``(Kp, Kd)`` for ``ny`` outputs."""
        return np.full(ny, self.wn**2), np.full(ny, 2.0 * self.zeta * self.wn)

    @property
    def overshoot(self) -> float:
        """Step overshoot of the designed error dynamics (fraction)."""
        z = self.zeta
        return math.exp(-math.pi * z / math.sqrt(1 - z * z)) if z < 1 else 0.0


class _ParamsMethod:
    """``Tracker.params(...)`` for the paper's 10 outputs, ``tracker.params(...)`` for the
    tracker's own layout."""

    def __get__(self, obj, owner):
        ny = NY if obj is None else obj.layout.ny

        def params(
            gains: Gains | None = None,
            fn_min: float = DEFAULTS["control"]["fn_min"],
            mu: float = DEFAULTS["control"]["mu"],
            cone_margin: float = DEFAULTS["control"]["cone_margin"],
        ) -> np.ndarray:
            """The law's parameter vector ``[Kp (ny), Kd (ny), fn_min [N], mu, cone_margin]``.

            The law keeps ``fn >= fn_min`` and ``|Ft| <= cone_margin mu fn``: a design
            margin inside the real cone (``cone_margin = 1`` puts the squeeze exactly on
            it). Names and slices: ``Tracker.layout.params``. ``ValueError`` (naming the
            parameter and its range) unless ``fn_min`` is finite and ``>= 0``, ``mu``
            finite and ``> 0`` and ``0 < cone_margin <= 1``.
            """
            gains = Gains() if gains is None else gains
            if not isinstance(gains, Gains):
                raise ValueError(f"gains must be a Gains, got {type(gains).__name__}")
            for name, v, ok, rng in (
                ("fn_min", fn_min, lambda v: v >= 0, "a finite number >= 0 [N]"),
                ("mu", mu, lambda v: v > 0, "a finite number > 0"),
                ("cone_margin", cone_margin, lambda v: 0 < v <= 1, "a number in (0, 1]"),
            ):
                if not (_finite(v) and ok(v)):
                    raise ValueError(
                        f"Tracker.params: {name} must be {rng}, got {v!r} (need fn_min >= 0, "
                        f"mu > 0 and 0 < cone_margin <= 1, all finite)"
                    )
            kp, kd = gains.vectors(ny)
            return np.concatenate([kp, kd, [fn_min, mu, cone_margin]])

        return params


@dataclass(frozen=True, eq=False)
class LeanLaw:
    """SX of the lean formulation (module docstring), in the inputs ``ins = [x, yd,
    yd_dot, yd_ddot, params]``. ``tau``, ``lambda`` and the closed-loop ``nu'`` are affine in
    the squeeze ``s_sq``: ``tau = tau_a + s_sq t_s``, ``lam = lam_a + s_sq e_s``,
    ``nu' = n_a + s_sq n_s``; ``s_sq = if_else(cone_ok, s_feas, least_bad_squeeze(
    *fallback))`` with ``fallback = [lam_a, e_s, s_lo, scale, mu_d]``."""

    ins: tuple
    v: ca.SX
    tau_a: ca.SX
    t_s: ca.SX
    lam_a: ca.SX
    e_s: ca.SX
    qdot: ca.SX
    Udot: ca.SX
    n_a: ca.SX
    n_s: ca.SX
    s_feas: ca.SX
    cone_ok: ca.SX
    s_sq: ca.SX
    fallback: tuple
    mu_d: ca.SX

    def __getitem__(self, key: str):  # the former dict access
        return getattr(self, key)


@dataclass(frozen=True, eq=False)
class Tracker:
    """Feedback-linearising tracker of an :class:`Output` for a :class:`TwoArmSystem`.

    Named Functions (sizes from :attr:`layout`; the paper's: ``x`` 38, ``yd*`` 10 each,
    ``params`` 23 = ``[Kp, Kd, fn_min, mu, cone_margin]``, ``tau`` 12):

    * ``output``: ``x -> (y, ydot)``
    * ``lie``: ``x -> (Lfh[ny], LgLfh[ny x ntau], Lf2h[ny])``
    * ``law``: ``(x, yd, yd_dot, yd_ddot, params) -> (tau, lambda[8], cone_ok)``
    * ``closed_loop``: ``(x, yd, yd_dot, yd_ddot, params) -> xdot``
    """

    system: TwoArmSystem
    output: Output = OUTPUT_I
    #: A warning is logged when cond(D) exceeds this.
    cond_warn: float = 1e6
    #: A ValueError is raised (in :meth:`check_decoupling`) beyond this.
    cond_max: float = 1e10
    #: Build ``law`` and ``closed_loop`` from the lean formulation (module docstring):
    #: the same law to round-off with ~5x fewer SX instructions (the default; ``False``
    #: builds the reference formulation, kept as an independent check).
    lean: bool = True
    #: With non-redundant arms (free effectors as in the paper, or joint arms), evaluate
    #: the lean law in twist coordinates with the surfaces' closed forms (module
    #: docstring; the same law to round-off, half the operations for the paper's model).
    #: ``False`` keeps the generalised-coordinate lean formulation, the reference the
    #: tests compare it with.
    twist: bool = True

    params = _ParamsMethod()

    # ------------------------------------------------------------------ layout
    @cached_property
    def layout(self) -> Layout:
        """The system's layout with the outputs (task outputs, then posture) named."""
        labels = list(self.output.labels)
        for k, arm in enumerate(self.system.arms):
            if arm.redundancy:
                labels += list(arm.posture_labels(k + 1))
        names = [str(lab).split()[0] for lab in labels]
        units = [lab.split("[", 1)[1].rstrip("]") if "[" in lab else "" for lab in labels]
        return self.system.layout.with_outputs(names, units)

    @property
    def labels(self) -> tuple[str, ...]:
        """Labels of all outputs (task and posture)."""
        return self.layout.y.labels

    # ------------------------------------------------------------------ symbolic
    def _h(self) -> ca.SX:
        """The output expression ``h(q, U)`` (ny): the task outputs, then the posture
        outputs of redundant arms; validated."""
        sys_ = self.system
        s, L = sys_.sym, sys_.layout
        h = self.output.evaluate(s.q, s.U, L)
        if h.shape != (10, 1):
            raise ValueError(
                f"output {self.output.name!r}: h(q, U) must be a 10-vector, got {h.shape}"
            )
        if ca.depends_on(h, s.nu):
            raise ValueError(f"output {self.output.name!r}: h may depend on q and U only")
        extra = [
            arm.posture_output(sys_.arm_coordinates(s.q, k + 1))
            for k, arm in enumerate(sys_.arms)
            if arm.redundancy
        ]
        return ca.vertcat(h, *extra)

    @cached_property
    def _expr(self) -> dict[str, ca.SX]:
        sys_ = self.system
        s, L = sys_.sym, sys_.layout
        x, nu, tau = s.x, s.nu, s.tau
        h = self._h()
        f = sys_.f(x)
        g3 = sys_.g(x)[L.x["nu"], :]
        Lfh = ca.jtimes(h, x, f)
        LgLfh = ca.jacobian(Lfh, nu) @ g3
        Lf2h = ca.jtimes(Lfh, x, f)
        # Affine contact-force map lambda(tau) = lam_free + Lam tau.
        lam_fn = sys_.contact_forces
        lam_tau = lam_fn(x, tau)[0]
        Lam = ca.jacobian(lam_tau, tau)
        lam_free = lam_fn(x, ca.SX.zeros(L.ntau))[0]
        return {
            "h": h,
            "Lfh": Lfh,
            "D": LgLfh,
            "Lf2h": Lf2h,
            "Lam": Lam,
            "lam_free": lam_free,
        }

    def _internal_basis(self) -> tuple[ca.SX, ca.SX]:
        """Squeeze and twist directions (:func:`casroll.control.squeeze.internal_basis`)."""
        return internal_basis(self.system)

    def _params_sym(self):
        """The parameter symbol and its named parts ``(p, kp, kd, fn_min, mu_d)``."""
        P = self.layout.params
        p = ca.SX.sym("params", P.size)
        mu_d = p[P.index("cone_margin")] * p[P.index("mu")]
        return p, p[P["Kp"]], p[P["Kd"]], p[P.index("fn_min")], mu_d

    def _ref_sym(self):
        ny = self.layout.ny
        return ca.SX.sym("yd", ny), ca.SX.sym("yd_dot", ny), ca.SX.sym("yd_ddot", ny)

    @cached_property
    def _law_expr(self) -> dict[str, ca.SX]:
        if self.lean:
            return self._lean_law_expr()
        sys_ = self.system
        s, L = sys_.sym, self.layout
        x = s.x
        e = self._expr
        yd, yd1, yd2 = self._ref_sym()
        p, kp, kd, fn_min, mu = self._params_sym()
        y, y1 = e["h"], e["Lfh"]
        v = yd2 + kd * (yd1 - y1) + kp * (yd - y)
        D = e["D"]
        tau0 = D.T @ ca.solve(D @ D.T, v - e["Lf2h"])
        lam0 = e["lam_free"] + e["Lam"] @ tau0
        e_s, e_t = self._internal_basis()
        force = self._internal_force(lam0, e_s, e_t, fn_min, mu)
        lam_int, cone_ok = force["z_t"] * e_t + force["s_sq"] * e_s, force["cone_ok"]
        # Torques realising the internal force: D tau_e = 0, Lam tau_e = lam_int.
        C = ca.vertcat(D, e["Lam"])
        rhs = ca.vertcat(ca.SX.zeros(L.ny), lam_int)
        tau_e = ca.solve(C.T @ C, C.T @ rhs)
        tau = tau0 + tau_e
        lam = lam0 + lam_int
        return {
            "yd": yd,
            "yd1": yd1,
            "yd2": yd2,
            "p": p,
            "tau": tau,
            "lam": lam,
            "cone_ok": cone_ok,
            "v": v,
            "x": x,
        }

    def _internal_force(self, lam0, e_s, e_t, fn_min, mu) -> dict:
        """Steps 2 and 3 (:func:`casroll.control.squeeze.internal_force`)."""
        return internal_force(lam0, e_s, e_t, fn_min, mu)

    # ------------------------------------------------------------------ lean formulation
    def _inverse_dynamics(self, qd, qdd) -> tuple[ca.SX, list]:
        """``(a[nq], Einv)``: generalised forces ``M qdd + V + G`` along ``(q, qd, qdd)``.

        ``qd`` must be the motion's ``q'`` (``S1 nu``). Each body by its own inverse
        dynamics (:meth:`Arm.inverse_dynamics`; the object by Newton-Euler). ``Einv[k]`` is
        arm ``k``'s input map (``None``: the identity), whose solve maps its generalised
        force to its ``tau``.
        """
        sys_ = self.system
        q = sys_.sym.q
        _, P2 = sys_.object_pose(q)
        _, P2d = sys_.object_pose(qd)
        X2dd, P2dd = sys_.object_pose(qdd)
        parts, Einv = [], []
        for k, arm in ((1, sys_.arm1), (2, sys_.arm2)):
            th, thd, thdd = (sys_.arm_coordinates(v, k) for v in (q, qd, qdd))
            parts.append(arm.inverse_dynamics(th, thd, thdd, sys_.gravity))
            Einv.append(arm.input_map(th))
        obj = sys_.obj_body.newton_euler(P2, P2d, X2dd, P2dd, sys_.gravity)
        return ca.vertcat(parts[0], obj, parts[1]), Einv

    @cached_property
    def lean_terms(self) -> LeanLaw:
        """SX of the lean formulation (:class:`LeanLaw`): in twist coordinates when
        :attr:`twist` and no arm is redundant, else in generalised coordinates."""
        if self.twist and all(arm.redundancy == 0 for arm in self.system.arms):
            return self._twist_terms()
        return self._generalised_terms()

    def _generalised_terms(self) -> LeanLaw:
        sys_ = self.system
        s, L = sys_.sym, self.layout
        x, q, U, nu = s.x, s.q, s.U, s.nu
        kin, M, E = sys_.kinematics, sys_.dynamics.M, sys_.dynamics.E
        qdot, Udot, A, S1 = kin.qdot, kin.Udot, kin.A, kin.S1
        yd, yd1, yd2 = self._ref_sym()
        p, kp, kd, fn_min, mu = self._params_sym()
        h = self._h()
        qU, qUd = ca.vertcat(q, U), ca.vertcat(qdot, Udot)
        y1 = ca.jtimes(h, qU, qUd)  # = Lfh = Jh nu
        v = yd2 + kd * (yd1 - y1) + kp * (yd - h)
        # Step 1: nu' realising y'' = v and the generalised force a of that motion.
        nud0 = ca.solve(ca.jacobian(y1, nu), v - ca.jtimes(y1, qU, qUd))
        qdd0 = ca.jtimes(qdot, x, ca.vertcat(qdot, Udot, nud0))  # S1 nu' + S1' nu
        a, Einv = self._inverse_dynamics(qdot, qdd0)
        arm_rows = [L.q["arm1"], L.q["arm2"]]

        def arm_tau(f):  # E_arm^-1 f_arm: tau of the arm rows of generalised forces
            blocks = [f[r, :] for r in arm_rows]
            return ca.vertcat(
                *[b if Ei is None else ca.solve(Ei, b) for b, Ei in zip(blocks, Einv, strict=True)]
            )

        # Object rows: A2^T lam = -a_obj, with null(A2^T) = null(grasp map) = the internal
        # forces: least-squares lam_p and the twist direction e_t (the projection of the
        # unit normal moment at contact 1, as in _internal_basis) from one 6x6 Cholesky.
        obj = L.q["object"]
        A2 = A[:, obj]
        sol = spd_solve(gram(A2), ca.horzcat(a[obj], A2[LAMBDA.index("M1z"), :].T))
        lam_p = -A2 @ sol[:, 0]
        e_s, _ = self._internal_basis()
        e_t = unit_force(LAMBDA.index("M1z")) - A2 @ sol[:, 1]
        e_t = e_t - ca.dot(e_t, e_s) / ca.dot(e_s, e_s) * e_s
        e_t = e_t / ca.norm_2(e_t)
        Nb = ca.horzcat(e_s, e_t)
        T = arm_tau(A.T @ Nb)  # ntau x 2: tau(lam_p + Nb z) = tau_p + T z
        tau_p = arm_tau(a + A.T @ lam_p)
        lam0 = lam_p - Nb @ ca.solve(T.T @ T, T.T @ tau_p)  # minimum-norm tau0
        force = self._internal_force(lam0, e_s, e_t, fn_min, mu)
        lam_a = force["lam_a"]
        tau_a, t_s = arm_tau(a + A.T @ lam_a), T[:, 0]
        # Closed loop: the forward dynamics S1^T M S1 nu' = S1^T (E tau - M S1' nu - V - G),
        # written as nu' = nud0 + Meff^-1 S1^T (E tau - a) (exact for any tau: the inverse
        # dynamics a is affine in q'' = S1 nu' + S1' nu).
        n = reduced_solve(S1, M, ca.horzcat(E @ tau_a - a, E @ t_s))
        return LeanLaw(
            ins=(x, yd, yd1, yd2, p),
            v=v,
            tau_a=tau_a,
            t_s=t_s,
            lam_a=lam_a,
            e_s=e_s,
            qdot=qdot,
            Udot=Udot,
            n_a=nud0 + n[:, 0],
            n_s=n[:, 1],
            s_feas=force["s_feas"],
            cone_ok=force["cone_ok"],
            s_sq=force["s_sq"],
            fallback=force["fallback"],
            mu_d=mu,
        )

    def _twist_terms(self) -> LeanLaw:
        """The lean law with free effectors, in twist coordinates (module docstring)."""
        sys_ = self.system
        s, L = sys_.sym, self.layout
        x, q, U, nu = s.x, s.q, s.U, s.nu
        yd, yd1, yd2 = self._ref_sym()
        p, kp, kd, fn_min, mu = self._params_sym()
        grav = ca.DM(sys_.gravity)
        X2, P2 = sys_.object_pose(q)
        X2d, P2d = nu[L.nu["X2d"]], nu[L.nu["Phi2d"]]
        R2, W2 = rot_rpy(P2), W_rpy(P2)
        w2 = W2 @ P2d
        w2d = ca.jtimes(w2, P2, P2d)  # the object's angular acceleration at Phi2'' = 0
        # Kinematics from the surfaces' closed forms: per contact the frame C (object's
        # chart), the contact point pc, the effector's twist (v, w), its rate at nu' = 0
        # (vd, wd) and G = d w / d U1' (as in casroll.codegen.plant).
        qdot = ca.SX(L.nq, 1)
        qdot[L.q["X2"]], qdot[L.q["Phi2"]] = X2d, P2d
        c_ = []
        for k in range(2):
            Uc = U[L.U[f"contact{k + 1}"]]
            th = sys_.arm_coordinates(q, k + 1)
            pa, Ra = sys_.arms[k].effector_pose(th)
            so = sys_.obj.symbolic(Uc[2], Uc[3], closed_form=True)
            C, pc = R2 @ so["frame"], X2 + R2 @ so["p"]
            Ukd = nu[L.nu["U1d" if k == 0 else "U3d"]]
            rr = sys_.contacts[k].rolling_rates_sym(Uc, Ukd, closed_form=True)
            r2, r = pc - X2, pc - pa
            wr = C @ rr.omega
            w = w2 + wr
            v = X2d + ca.cross(w2, r2) - ca.cross(w, r)
            wd = w2d + ca.cross(w2, wr) + C @ (ca.cross(rr.frame_rate, rr.omega) + rr.omega_rate)
            Ct = C[:, 0:2] @ rr.tangent
            vd = ca.cross(w2d, r2) + ca.cross(w2, ca.cross(w2, r2) + Ct)
            vd = vd - ca.cross(wd, r) - ca.cross(w, ca.cross(w, r) + Ct)
            arm = sys_.arms[k]
            free = type(arm) is RigidEffector
            qdot[L.q[f"arm{k + 1}"]] = arm.coordinate_rates(th, v, w)
            if free:  # its torque is (f, W^T t) of a world wrench (f, t)
                J = None
                Wk = W_rpy(th[ARM_POSE["Phi"]])
            elif hasattr(arm, "twist_rate"):  # the arm's own J and J' theta' (a recursion)
                J, Wk = arm.twist_rate(th, qdot[L.q[f"arm{k + 1}"]])
            else:  # a joint arm: its Jacobian J(theta) and J' theta' (at theta'' = 0)
                ws = ca.SX.sym("thd", arm.n)
                tw = ca.vertcat(*arm.effector_twist(th, ws))
                thd = qdot[L.q[f"arm{k + 1}"]]
                J = ca.jacobian(tw, ws)
                Wk = ca.substitute(ca.jtimes(tw, th, thd), ws, thd)  # J' theta'
            c_.append(
                {
                    "C": C,
                    "pc": pc,
                    "r2": r2,
                    "r": r,
                    "w": w,
                    "vd": vd,
                    "wd": wd,
                    "Ra": Ra,
                    "pa": pa,
                    "G": ca.jacobian(wr, Ukd),
                    "Udot": rr.Udot,
                    "W": Wk,
                    "J": J,
                    "th": th,
                }
            )
        Udot = ca.vertcat(c_[0]["Udot"], c_[1]["Udot"])
        h = self._h()
        qU, qUd = ca.vertcat(q, U), ca.vertcat(qdot, Udot)
        y1 = ca.jtimes(h, qU, qUd)  # = Lfh = Jh nu
        v = yd2 + kd * (yd1 - y1) + kp * (yd - h)
        nud0 = ca.solve(ca.jacobian(y1, nu), v - ca.jtimes(y1, qU, qUd))
        # Step 1: each body's twist rate at nu' = nud0 and its Newton-Euler wrench (world
        # axes; the effectors' about their origins, the object's about X2).
        X2dd, alpha = nud0[L.nu["X2d"]], W2 @ nud0[L.nu["Phi2d"]]
        ob = sys_.obj_body
        co = R2 @ ca.DM(ob.com)
        Fo, To = _newton_euler(ob, _world_inertia(ob, R2), co, X2dd, w2d + alpha, w2, grav)
        a = ca.SX(L.nq, 1)
        a[L.q["X2"]], a[L.q["Phi2"]] = Fo, W2.T @ To
        for k, c in enumerate(c_):
            Gu = c["G"] @ nud0[L.nu["U1d" if k == 0 else "U3d"]]
            wk = c["wd"] + alpha + Gu
            vk = c["vd"] + X2dd + ca.cross(alpha, c["r2"]) - ca.cross(alpha + Gu, c["r"])
            arm = sys_.arms[k]
            if c["J"] is None:  # a free effector: its Newton-Euler wrench about its origin
                body = arm.body
                cb = c["Ra"] @ ca.DM(body.com)
                c["F"], c["T"] = _newton_euler(
                    body, _world_inertia(body, c["Ra"]), cb, vk, wk, c["w"], grav
                )
                a[L.q[f"arm{k + 1}"]] = ca.vertcat(c["F"], c["W"].T @ c["T"])
            else:  # a joint arm: theta'' = J^-1 (twist' - J' theta'), its inverse dynamics
                thd = qdot[L.q[f"arm{k + 1}"]]
                thdd = ca.solve(c["J"], ca.vertcat(vk, wk) - c["W"])
                a[L.q[f"arm{k + 1}"]] = arm.inverse_dynamics(c["th"], thd, thdd, sys_.gravity)
                c["a"], c["E"] = a[L.q[f"arm{k + 1}"]], arm.input_map(c["th"])
        # Object rows: the contact forces (world axes: f_k at pc_k and normal moments m_k
        # n_k on the object) balance its wrench, f_1 + f_2 = Fo and r2_1 x f_1 + r2_2 x f_2
        # + m_1 n_1 + m_2 n_2 = To. With d = pc_1 - pc_2 and f_2 = Fo - f_1 the moments
        # read d x f_1 + m_1 n_1 + m_2 n_2 = Mo = To - r2_2 x Fo: its part along d fixes
        # (m_1, m_2) ~ (n_1.d, n_2.d), the rest f_1 = Q x d / |d|^2. Any particular
        # solution serves (the minimum-norm tau0 below is the same over lam + null), so
        # no Gram matrix is solved.
        n1, n2 = c_[0]["C"][:, 2], c_[1]["C"][:, 2]
        d = c_[0]["pc"] - c_[1]["pc"]
        dd_inv = 1 / ca.dot(d, d)
        a1, a2 = ca.dot(n1, d), ca.dot(n2, d)
        Mo = To - ca.cross(c_[1]["r2"], Fo)
        km = ca.dot(Mo, d) / (a1 * a1 + a2 * a2)
        mp1, mp2 = km * a1, km * a2
        fp1 = ca.cross(Mo - mp1 * n1 - mp2 * n2, d) * dd_inv
        fp2 = Fo - fp1
        # The internal forces (null space of the grasp map), world axes: the squeeze (u at
        # contact 1, -u at 2, u = -d / |d|) and the twist (moments (n_2.d, -n_1.d) with
        # the forces +-f_t, f_t = d x (m_1 n_1 + m_2 n_2) / |d|^2, that cancel their moment
        # off d), normalised, its sign that of its M1z component (the projection of the
        # unit normal moment at contact 1, as in the generalised formulation); the two
        # are orthogonal in lambda coordinates (f_t . u = 0).
        u = -d * ca.sqrt(dd_inv)
        ft = ca.cross(d, a2 * n1 - a1 * n2) * dd_inv
        kt = a2 / ca.sqrt(a2 * a2 * (2 * ca.dot(ft, ft) + a1 * a1 + a2 * a2))
        ft, mt1, mt2 = kt * ft, kt * a2, -kt * a1

        def to_lam(f1, m1, f2, m2):  # world forces -> lambda coordinates
            return ca.vertcat(c_[0]["C"].T @ f1, m1, c_[1]["C"].T @ f2, m2)

        e_s = to_lam(u, 0, -u, 0)
        e_t = to_lam(ft, mt1, -ft, mt2)

        def arm_tau(f1, m1, f2, m2, wrench=False):  # E^-1 (a + A^T lam) of the arms
            parts = []
            for c, f, m in ((c_[0], f1, m1), (c_[1], f2, m2)):
                tq = ca.cross(c["r"], f) + c["C"][:, 2] * m
                if c["J"] is None:
                    if wrench:
                        f, tq = f + c["F"], tq + c["T"]
                    parts.append(ca.vertcat(f, c["W"].T @ tq))
                    continue
                gf = c["J"].T @ ca.vertcat(f, tq)  # generalised force of the contact wrench
                if wrench:
                    gf = gf + c["a"]
                parts.append(gf if c["E"] is None else ca.solve(c["E"], gf))
            return ca.vertcat(*parts)

        t_s = arm_tau(u, 0, -u, 0)
        T = ca.horzcat(t_s, arm_tau(ft, mt1, -ft, mt2))  # tau(lam_p + Nb z) = tau_p + T z
        tau_p = arm_tau(fp1, mp1, fp2, mp2, wrench=True)
        TT = gram(T)
        k_ = 1 / (TT[0, 0] * TT[1, 1] - TT[0, 1] ** 2)
        Ttp = T.T @ tau_p
        cc = ca.vertcat(
            TT[1, 1] * Ttp[0] - TT[0, 1] * Ttp[1], TT[0, 0] * Ttp[1] - TT[0, 1] * Ttp[0]
        )
        cc = cc * k_  # (T^T T)^-1 T^T tau_p: the minimum-norm tau0 = tau_p - T cc
        f0 = fp1 - u * cc[0] - ft * cc[1]
        lam0 = to_lam(f0, mp1 - mt1 * cc[1], Fo - f0, mp2 - mt2 * cc[1])
        force = self._internal_force(lam0, e_s, e_t, fn_min, mu)
        tau_a = tau_p - T @ cc + force["z_t"] * T[:, 1]  # tau(lam_a), lam_a = lam0 + z_t e_t
        if all(c["J"] is None for c in c_):  # the closed loop's forward dynamics, twists
            n_a, n_s = _twist_forward(sys_, L, c_, (R2, w2, w2d, P2), grav, tau_a, t_s)
        else:  # as in the generalised formulation
            kin, M, E = sys_.kinematics, sys_.dynamics.M, sys_.dynamics.E
            n = reduced_solve(kin.S1, M, ca.horzcat(E @ tau_a - a, E @ t_s))
            n_a, n_s = nud0 + n[:, 0], n[:, 1]
        return LeanLaw(
            ins=(x, yd, yd1, yd2, p),
            v=v,
            tau_a=tau_a,
            t_s=t_s,
            lam_a=force["lam_a"],
            e_s=e_s,
            qdot=qdot,
            Udot=Udot,
            n_a=n_a,
            n_s=n_s,
            s_feas=force["s_feas"],
            cone_ok=force["cone_ok"],
            s_sq=force["s_sq"],
            fallback=force["fallback"],
            mu_d=mu,
        )

    @property
    def _lean(self) -> LeanLaw:
        """Deprecated alias of :attr:`lean_terms`."""
        return self.lean_terms

    def _lean_law_expr(self) -> dict[str, ca.SX]:
        L = self.lean_terms
        x, yd, yd1, yd2, p = L.ins
        return {
            "yd": yd,
            "yd1": yd1,
            "yd2": yd2,
            "p": p,
            "tau": L.tau_a + L.s_sq * L.t_s,
            "lam": L.lam_a + L.s_sq * L.e_s,
            "cone_ok": L.cone_ok,
            "v": L.v,
            "x": x,
        }

    # ------------------------------------------------------------------ Functions
    def _name(self, label: str) -> str:
        return f"{self.system.name}_out{self.output.name}_{label}"

    @cached_property
    def output_fn(self) -> ca.Function:
        """``x -> (y, ydot)``."""
        x = self.system.sym.x
        e = self._expr
        return ca.Function(self._name("output"), [x], [e["h"], e["Lfh"]], ["x"], ["y", "ydot"])

    @cached_property
    def lie(self) -> ca.Function:
        """``x -> (Lfh, LgLfh, Lf2h)``: Lie derivatives (ny, ny x ntau, ny)."""
        x = self.system.sym.x
        e = self._expr
        return ca.Function(
            self._name("lie"),
            [x],
            [e["Lfh"], e["D"], e["Lf2h"]],
            ["x"],
            ["Lfh", "LgLfh", "Lf2h"],
        )

    @cached_property
    def law(self) -> ca.Function:
        """``(x, yd, yd_dot, yd_ddot, params) -> (tau, lambda, cone_ok)``."""
        L = self._law_expr
        return ca.Function(
            self._name("law"),
            [L["x"], L["yd"], L["yd1"], L["yd2"], L["p"]],
            [L["tau"], L["lam"], L["cone_ok"]],
            ["x", "yd", "yd_dot", "yd_ddot", "params"],
            ["tau", "lambda", "cone_ok"],
        )

    @cached_property
    def closed_loop(self) -> ca.Function:
        """``(x, yd, yd_dot, yd_ddot, params) -> xdot``: the closed-loop vector field."""
        L = self._law_expr
        if self.lean:
            lean = self.lean_terms
            xdot = ca.vertcat(lean.qdot, lean.Udot, lean.n_a + lean.s_sq * lean.n_s)
        else:
            xdot = self.system.xdot(L["x"], L["tau"])
        return ca.Function(
            self._name("closed_loop"),
            [L["x"], L["yd"], L["yd1"], L["yd2"], L["p"]],
            [xdot],
            ["x", "yd", "yd_dot", "yd_ddot", "params"],
            ["xdot"],
        )

    # ------------------------------------------------------------------ helpers
    def condition_number(self, x) -> float:
        """2-norm condition number of the decoupling matrix ``Lg Lf h`` at ``x``."""
        D = np.array(self.lie(x)[1])
        sv = np.linalg.svd(D, compute_uv=False)
        return float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf

    def check_decoupling(self, x, t: float | None = None, cond: float | None = None) -> float:
        """Condition number of ``Lg Lf h``; warns past ``cond_warn``, raises past ``cond_max``.
        ``cond``: its value at ``x`` if already evaluated (e.g. in compiled code)."""
        c = self.condition_number(x) if cond is None else float(cond)
        when = "" if t is None else f" at t = {t:.4g} s"
        if not c < self.cond_max:
            raise ValueError(
                f"decoupling matrix Lg Lf h is rank-deficient{when} (cond = {c:.3g}): output "
                f"{self.output.name} cannot be controlled here. Typical causes: a contact at "
                f"a chart singularity (sphere pole: keep u in (0, pi)), or an output that "
                f"does not determine nu."
            )
        if c > self.cond_warn:
            log.warning("decoupling matrix badly conditioned%s: cond(Lg Lf h) = %.3g", when, c)
        return c
