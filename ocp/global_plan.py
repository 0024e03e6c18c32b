"""Collocation over the global (quaternion) system: reorienting a ball by rolling alone.

A planner beside the roll-pitch-yaw one (:mod:`ocp.solve`, unchanged) for
:class:`~casroll.model.global_system.GlobalSystem`: the same direct collocation
(:class:`~ocp.collocation.Transcription`, Radau IIA, the node states shared with the last
collocation points), the same treatment of the dynamics as :mod:`ocp.model` (the
accelerations ``a = nu'`` read off the ``nu`` polynomial, the contact forces ``lambda``
free, tied together by the object's Newton-Euler equations; the effectors' wrenches by
inverse dynamics), and the plan written as a :class:`~ocp.plan.Plan`.

Point function (``z`` the 41 global states, ``zp`` the derivative of their polynomial)::

    a     = zp[nu]
    res   = zp[q, U] - [Sq nu; S2 nu]                        31  rolling kinematics
    g     = [ (M xi' + V + G + A^T lam)[object] / W          6   object Newton-Euler  = 0
              (mu^2 fn_k^2 - |Ft_k|^2) / W^2                  2   friction cones      >= 0
              w1 (world), C3^T w3 (tangential)                5   plates not turning   = 0 ]
    g_end = tau / tau_max                                    12  in [-1, 1]
    L     = w_force sum_k (fn_k / W)^2 + w_effort |tau / tau_scale|^2
            + sum_i w_accel a_i^2 + w_roll (|U1'|^2 + |U3'|^2) / (r^2 rad/s)^2

with ``xi' = S1 a + S1' nu``, ``tau = [F1, T1, F3, T3]`` the effector wrenches (world force
through each plate frame's origin, world torque) from the effector rows of
``M xi' + V + G + A^T lam = E tau``, ``W = m |g|`` and ``tau_scale = (W, W, W, W l, W l,
W l)`` per effector (``l = 0.1`` m). "Plates not turning": effector 1's angular velocity
and the tangential part of effector 2's are zero (with no spin at the contacts the normal
part of effector 2's follows: five independent rows, not six).

**Unit quaternions**: ``|Q|^2 = 1`` is imposed at the first node only (the initial state);
the flow keeps it (``Q' . Q = 0``) and the collocation polynomial keeps it to its
truncation error, which :func:`ocp.jobs_reorient.planner_unit_drift` reports. No projection
is needed because ``R(Q)`` is exact at any scale
(:func:`~casroll.model.attitude.quat_rotation`):
a drifted ``Q`` is still an exact attitude. Imposing ``|Q| = 1`` at every point as well
would duplicate a condition the defects already hold (a rank-deficient Jacobian).

**Charts**: one chart of the object's atlas per plan, chosen before the solve by a first
pass: the rolling path of the initial guess (below) is evaluated in every chart of the
sphere's atlas and the chart whose least regularity along it is largest is used for both
object contacts; the plan keeps the contacts at regularity ``>= reg_min`` in it (bounds on
``u2``, ``u4``; the sphere's charts have regularity ``sin u``). A path that comes near the
poles of every chart is refused (chart switches as phase boundaries are not built).

**Goal**: the object's attitude at ``T``: three components of ``Q2(T)`` fixed to the goal's
(the three smallest of the goal quaternion, signed as the guess arrives; the fourth follows
from ``|Q| = 1`` to the drift), the object's position back at its start, the plates'
contact points at their targets, everything at rest.

**Initial guess** (:func:`rolling_path`): a sequence of straight rolls of the ball between
the non-turning plates about the fixed centre -- each a rotation about an axis in the
plates' plane, so the contact moves in a straight line on each plate -- found by a small
NLP: their product is the goal rotation, their sum returns the contacts to their targets,
each partial sum keeps the contacts ``edge_margin`` inside the plates (several random
starts). Each roll is a minimum-jerk move; the states along it follow in closed form
(consistent to round-off).
"""

from __future__ import annotations

import logging
import math
import re
import time
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from casroll.control.global_law import GlobalReference, GlobalReferences
from casroll.model.atlas import Atlas, atlas_for
from casroll.model.attitude import quat_from_matrix, quat_rotation, quat_rotations
from casroll.model.global_system import GlobalSystem
from casroll.model.layout import LAMBDA
from casroll.model.system import TwoArmSystem

from . import checks
from .collocation import Collocation, Transcription
from .compiled import evaluated_blocks
from .diagnostics import PlanError
from .plan import Plan
from .solve import ipopt_options

__all__ = [
    "GlobalPlanProblem",
    "GlobalPlanner",
    "PlanReference",
    "RollingPath",
    "axis_angle_matrix",
    "plan_reorientation",
    "rolling_path",
    "track_plan",
    "wrench_at",
]

log = logging.getLogger("ocp.global_plan")

#: The NLP parameters of the point function.
P_NAMES = ("mu", "w_force", "w_effort", "w_accel", "w_roll")
_WRENCH_LENGTH = 0.1  # m, the torque scale of the effort term


def axis_angle_matrix(axis, angle: float) -> np.ndarray:
    """The rotation (3x3) by ``angle`` [rad] about the unit vector along ``axis``."""
    a = np.asarray(axis, float).reshape(3)
    n = float(np.linalg.norm(a))
    if not (math.isfinite(n) and n > 0):
        raise ValueError(f"a rotation axis must be a non-zero 3-vector, got {axis!r}")
    a = a / n
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * K @ K


def _rodrigues(th) -> np.ndarray:
    n = float(np.linalg.norm(th))
    return axis_angle_matrix(th, n) if n > 0 else np.eye(3)


# ---------------------------------------------------------------------- the guess
@dataclass(frozen=True)
class RollingPath:
    """Straight rolls of a ball about its fixed centre between two non-turning parallel
    plates (the guess of :class:`GlobalPlanner`; :func:`rolling_path` finds one).

    ``rolls`` (K, 3): each roll's world rotation vector (perpendicular to ``normal``, the
    plates' normal at contact 1); ``times`` (K + 1,): the rolls' start and end times [s];
    each roll is a minimum-jerk move. ``R0``: the ball's start attitude; ``radius`` [m].
    """

    rolls: np.ndarray
    times: np.ndarray
    R0: np.ndarray
    normal: np.ndarray
    radius: float

    def _roll(self, t: float) -> tuple[int, float, float]:
        k = int(np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.rolls) - 1))
        T = self.times[k + 1] - self.times[k]
        s = float(np.clip((t - self.times[k]) / T, 0.0, 1.0))
        return k, 10 * s**3 - 15 * s**4 + 6 * s**5, (30 * s**2 - 60 * s**3 + 30 * s**4) / T

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(R, S, w)`` at ``t``: the ball's attitude, the rotation vectors rolled so far
        (their sum: the plate contacts have moved by ``r S x n``) and the world angular
        velocity."""
        k, s, sd = self._roll(t)
        R = np.array(self.R0, float)
        for j in range(k):
            R = _rodrigues(self.rolls[j]) @ R
        R = _rodrigues(s * self.rolls[k]) @ R
        S = self.rolls[:k].sum(axis=0) + s * self.rolls[k]
        return R, S, sd * self.rolls[k]

    @property
    def T(self) -> float:
        return float(self.times[-1])

    @property
    def final(self) -> np.ndarray:
        return self.at(self.T)[0]


def _qmul(a, b):
    return ca.vertcat(
        a[0] * b[0] - ca.dot(a[1:], b[1:]), a[0] * b[1:] + b[0] * a[1:] + ca.cross(a[1:], b[1:])
    )


def _qexp(th):
    n = ca.sqrt(ca.sumsqr(th) + 1e-24)
    return ca.vertcat(ca.cos(n / 2), ca.sin(n / 2) / n * th)


def rolling_path(
    R_goal,
    radius: float,
    normal=(0.0, 1.0, 0.0),
    R0=None,
    shift=(0.0, 0.0),
    half_width: float = 0.085,
    rolls: int = 12,
    speed: float = 1.5,
    trials: int = 20,
    seed: int = 0,
) -> RollingPath:
    """Straight rolls (:class:`RollingPath`) that turn the ball from ``R0`` (default the
    identity) to ``R_goal`` with the plate contacts moving by ``shift`` (in the plates'
    plane, along the two tangent axes ``e1 = normal x z`` or ``x``, ``e2 = normal x e1``)
    and every partial sum within ``half_width`` [m] of the start in both axes.

    A small NLP in the ``2 rolls`` components (least sum of squared roll angles), from
    ``trials`` random starts; the rolls take ``|angle| / speed`` seconds each (at least
    0.5 s). ``ValueError`` when none of the starts finds such rolls (more ``rolls``, a
    wider plate or another goal).
    """
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    e1 = np.cross(n, [0.0, 0.0, 1.0])
    if np.linalg.norm(e1) < 1e-6:
        e1 = np.cross(n, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    R0 = np.eye(3) if R0 is None else np.asarray(R0, float)
    Rg = np.asarray(R_goal, float)
    qg = quat_from_matrix(Rg @ R0.T)  # the rotation to make, world frame
    K = int(rolls)
    th = ca.SX.sym("th", 2, K)
    Q = ca.DM([1.0, 0.0, 0.0, 0.0])
    S = ca.SX.zeros(3)
    g, lb, ub = [], [], []
    for k in range(K):
        t3 = th[0, k] * ca.DM(e1) + th[1, k] * ca.DM(e2)
        Q = _qmul(_qexp(t3), Q)
        S = S + t3
        d = radius * ca.cross(S, ca.DM(n))  # the plates' displacement, contact 1
        g += [ca.dot(d, ca.DM(e1)), ca.dot(d, ca.DM(e2))]
        lb += [-half_width] * 2
        ub += [half_width] * 2
    d = radius * ca.cross(S, ca.DM(n))
    g += [ca.dot(d, ca.DM(e1)) + shift[0], ca.dot(d, ca.DM(e2)) + shift[1]]
    lb += [0.0, 0.0]
    ub += [0.0, 0.0]
    qc = ca.DM([qg[0], -qg[1], -qg[2], -qg[3]])
    g.append(_qmul(qc, Q)[1:])  # the vector part of the error: Q = +-qg (one rotation)
    lb += [0.0] * 3
    ub += [0.0] * 3
    solver = ca.nlpsol(
        "rolling_path",
        "ipopt",
        {"x": ca.vec(th), "f": ca.sumsqr(th), "g": ca.vertcat(*g)},
        {
            "ipopt.print_level": 0,
            "print_time": False,
            "ipopt.sb": "yes",
            "ipopt.max_iter": 400,
            "ipopt.tol": 1e-10,
            "ipopt.constr_viol_tol": 1e-11,
        },
    )
    rng = np.random.default_rng(seed)
    best = None
    for _ in range(int(trials)):
        sol = solver(x0=rng.normal(0.0, 1.0, 2 * K), lbg=lb, ubg=ub)
        if solver.stats()["return_status"] != "Solve_Succeeded":
            continue
        f = float(sol["f"])
        if best is None or f < best[0]:
            best = (f, np.array(sol["x"], float).reshape(K, 2))
    if best is None:
        raise ValueError(
            f"no rolling path of {K} straight rolls found that turns the ball to the goal "
            f"with the contacts within {half_width:g} m of their start ({trials} starts): "
            f"allow more rolls, wider plates, or another goal"
        )
    comps = best[1]
    vecs = comps[:, :1] * e1[None, :] + comps[:, 1:] * e2[None, :]
    vecs = vecs[np.linalg.norm(vecs, axis=1) > 1e-9]
    dur = np.maximum(np.linalg.norm(vecs, axis=1) / float(speed), 0.5)
    return RollingPath(vecs, np.concatenate([[0.0], np.cumsum(dur)]), R0, n, float(radius))


# ---------------------------------------------------------------------- the problem
@dataclass(frozen=True, eq=False)
class GlobalPlanProblem:
    """Reorient the object between two plates by rolling (module doc).

    Parameters
    ----------
    system : TwoArmSystem
        The RPY system with free plane effectors (the paper's set-up); its global variant
        is planned (:meth:`~casroll.model.global_system.GlobalSystem.of`).
    rotation : (3, 3)
        The object's rotation to make, world frame (``R2(T) = rotation R2(0)``).
    X2_0, U1_0, U3_0 : start position of the object [m], the plates' start contact points [m]
    U1_T, U3_T : the plates' contact targets [m] (default: the start points)
    T : float or None
        Horizon [s]; ``None``: the guess path's duration (``|angle| / speed`` per roll).
    intervals_per_roll : int
        ``N = intervals_per_roll * rolls`` collocation intervals.
    mu, fn_min : friction coefficient, least normal force [N]
    weights : dict of ``P_NAMES`` (``w_force``, ``w_effort``, ``w_accel``, ``w_roll``)
    tau_max : (12,) bounds on the plate wrenches [N, N m]
    edge_margin : float
        The plan keeps the plate contacts this far [m] inside the plates' edges.
    reg_min : float
        Least regularity of the object's chart along the plan.
    rolls, speed, seed : the guess path's (:func:`rolling_path`; 4 and 8 more rolls are
        tried when ``rolls`` find no path)
    hold_centre : bool
        Keep the object's centre at its start all along (a kinematic plate-ball problem,
        with ``w_force = w_effort = 0``; module doc: the minimum-effort rolling of Jurdjevic's).
    rest : bool
        Start and end at rest (``nu = 0``); ``False`` leaves the speeds free at both ends
        (with ``hold_centre`` and only ``w_roll``: the kinematic plate-ball problem, whose
        speeds are its controls).
    """

    system: TwoArmSystem
    rotation: np.ndarray
    X2_0: tuple = (0.0, 0.0, 0.5)
    U1_0: tuple = (0.0, 0.0)
    U3_0: tuple = (0.0, 0.0)
    U1_T: tuple | None = None
    U3_T: tuple | None = None
    T: float | None = None
    intervals_per_roll: int = 6
    mu: float = 0.5
    fn_min: float = 1.0
    weights: dict = field(default_factory=dict)
    tau_max: tuple = (100.0,) * 3 + (20.0,) * 3 + (100.0,) * 3 + (20.0,) * 3
    edge_margin: float = 0.015
    reg_min: float = 0.3
    rolls: int = 12
    speed: float = 1.5
    seed: int = 0
    hold_centre: bool = False
    rest: bool = True
    name: str = "reorient"

    def __post_init__(self) -> None:
        R = np.asarray(self.rotation, float)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)):
            raise ValueError(f"GlobalPlanProblem: rotation must be a 3x3 matrix, got {R.shape}")
        if np.abs(R.T @ R - np.eye(3)).max() > 1e-9 or np.linalg.det(R) < 0:
            raise ValueError("GlobalPlanProblem: rotation is not a rotation matrix")
        object.__setattr__(self, "rotation", R)
        w = {"w_force": 1.0, "w_effort": 0.1, "w_accel": 1e-3, "w_roll": 0.0}
        unknown = set(self.weights) - set(w)
        if unknown:
            raise ValueError(
                f"GlobalPlanProblem: unknown weights {sorted(unknown)}; use {sorted(w)}"
            )
        w.update(self.weights)
        for k, v in w.items():
            if not (math.isfinite(float(v)) and float(v) >= 0):
                raise ValueError(f"GlobalPlanProblem: weight {k} must be >= 0, got {v!r}")
        object.__setattr__(self, "weights", {k: float(v) for k, v in w.items()})
        for k in ("mu", "speed"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"GlobalPlanProblem: {k} must be a positive number, got {v!r}")
        if not (0 < self.reg_min < 1):
            raise ValueError(f"GlobalPlanProblem: reg_min must be in (0, 1), got {self.reg_min}")
        if self.T is not None and not (math.isfinite(self.T) and self.T > 0):
            raise ValueError(f"GlobalPlanProblem: T must be a positive time, got {self.T!r}")
        eff = (self.system.effector1, self.system.effector2)
        if any(e.name != "plane" for e in eff) or self.system.obj.name != "sphere":
            raise ValueError(
                "GlobalPlanProblem: reorientation by rolling is built for a ball (the "
                "built-in sphere) between two plane effectors"
            )

    @cached_property
    def radius(self) -> float:
        return float(self.system.obj.params["radius"])

    @cached_property
    def half_width(self) -> float:
        """Half the usable plate width [m]: the plate's half size less ``edge_margin``."""
        dom = self.system.effector1.domain
        half = 0.1 if dom is None else 0.5 * min(b - a for a, b in dom)
        h = half - self.edge_margin
        if h <= 0:
            raise ValueError(
                f"GlobalPlanProblem: edge_margin {self.edge_margin:g} m leaves no room on the "
                f"plates ({2 * half:g} m wide)"
            )
        return float(h)

    @property
    def targets(self) -> tuple[np.ndarray, np.ndarray]:
        """The plates' contact targets ``(U1_T, U3_T)`` [m]."""
        a = self.U1_0 if self.U1_T is None else self.U1_T
        b = self.U3_0 if self.U3_T is None else self.U3_T
        return np.asarray(a, float), np.asarray(b, float)

    @cached_property
    def path(self) -> RollingPath:
        """The guess path (:func:`rolling_path`), the plates' shift from ``U1_0`` to the
        target in their own axes."""
        g = GlobalSystem.of(self.system)
        x0 = self._start(g)
        Ra = quat_rotation(x0[g.state_layout["Q1"]])
        n = Ra[:, 2] * -1.0  # the object's outward normal at contact 1 (world)
        e1 = np.cross(n, [0.0, 0.0, 1.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(n, e1)
        # plate 1's contact moves by -Ra^T (r S x n) (first two components): find the
        # world shift of the plate point in (e1, e2)
        dU = self.targets[0] - np.asarray(self.U1_0, float)
        world = Ra[:, :2] @ dU  # index-ok: a plate point's (u, v) axes
        err = None
        for rolls in (self.rolls, self.rolls + 4, self.rolls + 8):  # more rolls if need be
            try:
                return rolling_path(
                    self.rotation,
                    self.radius,
                    normal=n,
                    R0=quat_rotation(x0[g.state_layout["Q2"]]),
                    shift=(float(world @ e1), float(world @ e2)),
                    half_width=self.half_width,
                    rolls=rolls,
                    speed=self.speed,
                    seed=self.seed,
                )
            except ValueError as e:
                err = e
        raise err

    def _start(self, g: GlobalSystem) -> np.ndarray:
        from casroll.scenario.tasks import EQUATOR_U

        U = np.array(EQUATOR_U)
        L = g.layout.U
        U[L["U1"]], U[L["U3"]] = self.U1_0, self.U3_0
        return g.consistent_state(self.X2_0, [1.0, 0.0, 0.0, 0.0], U[L["contact1"]],
                                  U[L["contact2"]])  # fmt: skip


# ---------------------------------------------------------------------- the planner
@dataclass(frozen=True, eq=False)
class GlobalPlanner:
    """Builds and solves the collocation NLP of a :class:`GlobalPlanProblem`.

    ``evaluation``: ``"auto"``, ``"compiled"`` or ``"vm"`` as :class:`ocp.solve.GraspPlanner`;
    ``object_chart``: the object's chart (an index into its atlas) instead of the one the
    first pass chooses.
    """

    problem: GlobalPlanProblem
    collocation: Collocation = field(default_factory=Collocation)
    max_iter: int = 400
    tol: float = 1e-8
    evaluation: str = "auto"
    quiet: bool = True
    ipopt_options: dict = field(default_factory=dict)
    object_chart: int | None = None

    # ------------------------------------------------------------------ charts
    @cached_property
    def atlas(self) -> Atlas:
        return atlas_for(self.problem.system.obj)

    @cached_property
    def chart(self) -> int:
        """The object's chart (both contacts): the most regular along the guess path."""
        pb = self.problem
        path = pb.path
        ts = np.linspace(0.0, path.T, 400)
        worst = []
        for i in range(len(self.atlas.charts)):
            w = 1.0
            for t in ts:
                R = path.at(t)[0]
                for sgn in (1.0, -1.0):
                    p = R.T @ (sgn * pb.radius * path.normal)
                    w = min(w, self.atlas.regularity(i, *self.atlas.locate(i, p)))
            worst.append(w)
        best = int(np.argmax(worst)) if self.object_chart is None else int(self.object_chart)
        if worst[best] < pb.reg_min:
            raise PlanError(
                f"the rolling path comes within regularity {worst[best]:.3g} of a pole of "
                f"every chart of the object's atlas (least {pb.reg_min:g}): chart switches "
                f"inside a plan are not built; try another seed or more rolls",
                None,
                "chart",
                [],
                [],
            )
        object.__setattr__(self, "_chart_regularity", tuple(worst))
        return best

    @cached_property
    def gsys(self) -> GlobalSystem:
        """The global system in the plan's chart."""
        sysr = self.problem.system
        c = self.atlas.charts[self.chart]
        return GlobalSystem.of(sysr, obj_charts=(c, c), name=f"{sysr.name}_gplan{self.chart}")

    @property
    def layout(self):
        return self.gsys.layout

    @cached_property
    def force_scale(self) -> float:
        """``W`` [N]: the object's weight ``m |g|`` (``m`` times 9.81 m/s^2 without gravity)."""
        g = float(np.linalg.norm(self.gsys.gravity))
        return float(self.gsys.obj_body.mass * (g if g > 0 else 9.81))

    # ------------------------------------------------------------------ point
    @cached_property
    def point(self) -> ca.Function:
        g, pb = self.gsys, self.problem
        L, X, Sp = g.layout, g.state_layout, g.speeds
        s, kin, dyn = g.sym, g.kinematics, g.dynamics
        z = s.x
        zp = ca.SX.sym("zp", L.nx)
        lam = ca.SX.sym("lam", LAMBDA.size)
        t, r, p = ca.SX.sym("t"), ca.SX.sym("r", 0), ca.SX.sym("p", len(P_NAMES))
        mu, w_force, w_effort, w_accel, w_roll = (p[i] for i in range(len(P_NAMES)))
        a = zp[X["nu"]]
        nu = s.nu
        qU = slice(X["q"].start, X["U"].stop)
        # substitute the symbols of the system's expressions (q, U, nu) by z's parts
        res = zp[qU] - ca.vertcat(kin.Sq @ nu, kin.S2 @ nu)
        xid = kin.S1 @ a + dyn.S1dnu
        rows = dyn.M @ xid + dyn.V + dyn.G + kin.A.T @ lam
        W = self.force_scale
        ne = rows[Sp["body2"]] / W
        fn = -lam[LAMBDA.indices(("F1z", "F2z"))]
        ft2 = ca.vertcat(ca.sumsqr(lam[LAMBDA["Ft1"]]), ca.sumsqr(lam[LAMBDA["Ft2"]]))
        cones = (mu**2 * fn**2 - ft2) / W**2
        xi = kin.S1 @ nu
        poses = g.poses(s.q)
        R1, R3 = quat_rotation(poses[0][1]), quat_rotation(poses[2][1])
        w1 = R1 @ xi[Sp["w1"]]
        w3 = R3 @ xi[Sp["w3"]]
        C3 = g.contact_frames(s.q, s.U, 1).C_eff
        still = ca.vertcat(w1, C3[:, 0].T @ w3, C3[:, 1].T @ w3)
        taus = []
        for b, R in ((1, R1), (3, R3)):
            rb = rows[Sp[f"body{b}"]]
            taus += [rb[0:3], R @ rb[3:6]]  # index-ok: a body's (force, moment) rows
        tau = ca.vertcat(*taus)
        scale = ca.DM([W] * 3 + [W * _WRENCH_LENGTH] * 3 + [W] * 3 + [W * _WRENCH_LENGTH] * 3)
        w_ref = pb.radius * 1.0  # m/s: the plate speed of a 1 rad/s roll
        Ud = ca.vertcat(nu[L.nu["U1d"]], nu[L.nu["U3d"]])
        cost = (
            w_force * ca.sumsqr(fn / W)
            + w_effort * ca.sumsqr(tau / scale)
            + w_accel * ca.sumsqr(a)
            + w_roll * ca.sumsqr(Ud) / w_ref**2
        )
        gpath = ca.vertcat(ne, cones, still)
        return ca.Function(
            f"{g.name}_point",
            [z, zp, lam, t, r, p],
            [res, cost, gpath, tau / ca.DM(pb.tau_max)],
            ["z", "zp", "lam", "t", "r", "p"],
            ["res", "L", "g", "tau"],
        )

    @cached_property
    def wrench(self) -> ca.Function:
        """``(z, zp, lam) -> tau (12)``: the plates' wrenches of a point."""
        P = self.point
        z, zp, lam = (ca.SX.sym(n, P.size1_in(i)) for i, n in enumerate(("z", "zp", "lam")))
        out = P(z, zp, lam, 0, ca.DM.zeros(0, 1), ca.DM.zeros(len(P_NAMES)))[3]
        return ca.Function("wrench", [z, zp, lam], [out * ca.DM(self.problem.tau_max)])

    @cached_property
    def N(self) -> int:
        return int(self.problem.intervals_per_roll * len(self.problem.path.rolls))

    @cached_property
    def T(self) -> float:
        pb = self.problem
        return float(pb.path.T if pb.T is None else pb.T)

    @cached_property
    def transcription(self) -> Transcription:
        return Transcription(self.point, self.N, self.collocation, no_curvature_end=True)

    @cached_property
    def blocks(self) -> dict:
        name = re.sub(r"\W", "_", f"{self.gsys.name}_reorient")
        functions, mode, _ = evaluated_blocks(
            self.transcription.blocks, name, self.evaluation, self.quiet
        )
        object.__setattr__(self, "evaluation_used", mode)
        return functions

    # ------------------------------------------------------------------ guess
    def guess_state(self, t: float) -> np.ndarray:
        """The state of the guess path at ``t`` (consistent, plates not turning)."""
        pb, g = self.problem, self.gsys
        L, X = g.layout, g.state_layout
        path = pb.path
        x0 = self.start
        R, S, w = path.at(t)
        n, r = path.normal, pb.radius
        out = np.array(x0, float)
        Uc = []
        for k, (b, sgn, blk) in enumerate(((1, 1.0, "U1"), (3, -1.0, "U3"))):
            Ra = quat_rotation(x0[X[f"Q{b}"]])
            d = r * np.cross(S, sgn * n)  # the plate's displacement
            Ue = x0[X[blk]] - (Ra.T @ d)[:2]  # index-ok: a plate point's (u, v)
            p = R.T @ (sgn * r * n)
            u, v = self.atlas.locate(self.chart, p)
            srf = g.obj1
            Fo = np.array(srf.frame(u, v))
            Fe = np.array(g.effector1.frame(*Ue)) if k == 0 else np.array(g.effector2.frame(*Ue))
            M = Fo.T @ R.T @ Ra @ Fe
            psi = math.atan2(-M[1, 0], M[0, 0])
            Uc.append([Ue[0], Ue[1], u, v, psi])
        xs = g.consistent_state(x0[X["X2"]], quat_from_matrix(R, sign_of=x0[X["Q2"]]), *Uc)
        out[X["q"]], out[X["U"]] = xs[X["q"]], xs[X["U"]]
        # speeds
        nu = np.zeros(L.nnu)
        nu[L.nu["w2"]] = R.T @ w
        for b, sgn, blk in ((1, 1.0, "U1d"), (3, -1.0, "U3d")):
            Ra = quat_rotation(x0[X[f"Q{b}"]])
            nu[L.nu[blk]] = -(Ra.T @ (r * np.cross(w, sgn * n)))[:2]  # index-ok: (u, v)
        out[X["nu"]] = nu
        return out

    @cached_property
    def start(self) -> np.ndarray:
        """The initial state (at rest) in the plan's chart."""
        g0 = GlobalSystem.of(self.problem.system)
        x0 = self.problem._start(g0)
        if self.chart == 0:
            return x0
        X = g0.state_layout
        out = np.array(x0)
        for blk, psi in (("U2", "psi1"), ("U4", "psi2")):
            u, v = x0[X[blk]]
            uj, vj, pj, _ = self.atlas.switch(0, self.chart, u, v, float(x0[X[psi]][0]))
            out[X[blk]] = (uj, vj)
            out[X[psi]] = pj
        return out

    def guess_states(self, times) -> np.ndarray:
        """:meth:`GlobalPlanner.guess_state` at ``times`` (any order), continuous in time: the
        object's quaternion on one sheet (``Q`` and ``-Q`` are one attitude), ``v`` and ``psi``
        unwrapped."""
        times = np.asarray(times, float)
        order = np.argsort(times, kind="stable")
        Xs = np.array([self.guess_state(t) for t in times[order]])
        X = self.gsys.state_layout
        q = X["Q2"]
        for k in range(1, len(Xs)):
            if Xs[k, q] @ Xs[k - 1, q] < 0:
                Xs[k, q] *= -1.0
        for blk in ("U2", "U4", "psi1", "psi2"):
            sl = X[blk]
            first = sl.start + (1 if blk in ("U2", "U4") else 0)
            for c in range(first, sl.stop):
                Xs[:, c] = np.unwrap(Xs[:, c])
                Xs[:, c] += 2 * math.pi * round((self.start[c] - Xs[0, c]) / (2 * math.pi))
        out = np.empty_like(Xs)
        out[order] = Xs
        return out

    @cached_property
    def initial_guess(self) -> np.ndarray:
        tr, T = self.transcription, self.T
        tn, tc = tr.t_nodes(T), tr.t_colloc(T)
        scale = self.problem.path.T / T
        tt = np.concatenate([tn, tc])
        Xs = self.guess_states(tt * scale)
        Xs[:, self.gsys.state_layout["nu"]] *= scale
        Xn, Xc = Xs[: tn.size], Xs[tn.size :]
        object.__setattr__(self, "_guess_end", Xn[-1])
        # forces: least change from a squeeze that balances the object's Newton-Euler rows
        zp = np.zeros_like(Xc)
        W = np.array([self._lam_guess(x, zpk) for x, zpk in zip(Xc, zp, strict=True)])
        return tr.pack(Xn.T, Xc.T, W.T)

    def _lam_guess(self, x, zp) -> np.ndarray:
        if not hasattr(self, "_ne_fn"):
            P = self.point
            z, zps, lam = (ca.SX.sym(n, P.size1_in(i)) for i, n in enumerate(("z", "zp", "lam")))
            pr = ca.DM([self.problem.mu, 0, 0, 0, 0])
            ne = P(z, zps, lam, 0, ca.DM.zeros(0, 1), pr)[2][0:6]  # index-ok: the NE rows
            f = ca.Function("ne", [z, zps, lam], [ne, ca.jacobian(ne, lam)])
            object.__setattr__(self, "_ne_fn", f)
        W = self.force_scale
        nom = np.zeros(8)
        nom[LAMBDA.indices(("F1z", "F2z"))] = -1.2 * W / self.problem.mu
        r0, J = (np.array(a, float) for a in self._ne_fn(x, zp, nom))
        return nom - J.T @ np.linalg.solve(J @ J.T, r0.ravel())

    # ------------------------------------------------------------------ bounds
    def _bounds(self) -> tuple[np.ndarray, ...]:
        pb, g, tr = self.problem, self.gsys, self.transcription
        L, X = g.layout, g.state_layout
        N, d = tr.N, tr.d
        lo = np.full((L.nx, N + 1), -np.inf)
        hi = np.full((L.nx, N + 1), np.inf)
        loc = np.full((L.nx, N * d), -np.inf)
        hic = np.full((L.nx, N * d), np.inf)
        h = pb.half_width
        for arr_lo, arr_hi in ((lo, hi), (loc, hic)):
            for blk, c in (("U1", pb.U1_0), ("U3", pb.U3_0)):
                arr_lo[X[blk]] = np.asarray(c)[:, None] - h
                arr_hi[X[blk]] = np.asarray(c)[:, None] + h
            umin = math.asin(pb.reg_min)
            for blk in ("U2", "U4"):
                i = X[blk].start
                arr_lo[i], arr_hi[i] = umin, math.pi - umin
            for b in (1, 2, 3):
                arr_lo[X[f"Q{b}"]], arr_hi[X[f"Q{b}"]] = -1.5, 1.5
            x2 = np.asarray(pb.X2_0)[:, None]
            box = 1e-9 if pb.hold_centre else 0.05
            arr_lo[X["X2"]], arr_hi[X["X2"]] = x2 - box, x2 + box
        x0 = self.start
        lo[:, 0] = hi[:, 0] = x0
        if not pb.rest:
            lo[X["nu"], 0], hi[X["nu"], 0] = -np.inf, np.inf
        # the goal at T
        R2T = pb.rotation @ quat_rotation(x0[X["Q2"]])
        self.initial_guess  # noqa: B018  (sets the guess' end state)
        qg = quat_from_matrix(R2T, sign_of=self._guess_end[X["Q2"]])
        iq = X["Q2"].start
        keep = int(np.argmax(np.abs(qg)))
        for j in range(4):
            if j != keep:
                lo[iq + j, N] = hi[iq + j, N] = qg[j]
        lo[X["X2"], N] = hi[X["X2"], N] = np.asarray(pb.X2_0)
        if pb.rest:
            lo[X["nu"], N] = hi[X["nu"], N] = 0.0
        U1T, U3T = self.targets
        lo[X["U1"], N] = hi[X["U1"], N] = U1T
        lo[X["U3"], N] = hi[X["U3"], N] = U3T
        # the last collocation point of the last interval is the end node (Radau, shared)
        if tr.shared:
            loc[:, -1] = np.maximum(loc[:, -1], lo[:, N])
            hic[:, -1] = np.minimum(hic[:, -1], hi[:, N])
        lw = np.full((LAMBDA.size, N * d), -np.inf)
        hw = np.full((LAMBDA.size, N * d), np.inf)
        hw[LAMBDA.indices(("F1z", "F2z"))] = -pb.fn_min
        lbx = tr.pack(lo, loc, lw, merge="max")
        ubx = tr.pack(hi, hic, hw, merge="min")
        # g: defects 0, NE 0, cones >= 0, still 0, wrench in [-1, 1]
        nres = tr.nres
        per = [np.zeros(nres * d)]
        per_hi = [np.zeros(nres * d)]
        lg = np.concatenate([np.zeros(6), np.zeros(2), np.zeros(5)])
        ug = np.concatenate([np.zeros(6), np.full(2, np.inf), np.zeros(5)])
        per += [np.tile(lg, d), -np.ones(12)]
        per_hi += [np.tile(ug, d), np.ones(12)]
        lbg = np.tile(np.concatenate(per), N)
        ubg = np.tile(np.concatenate(per_hi), N)
        return lbx, ubx, lbg, ubg

    @cached_property
    def targets(self) -> tuple[np.ndarray, np.ndarray]:
        """The plates' contact targets at ``T``: the problem's; with ``U1_T`` given and
        ``U3_T`` not, plate 2's is where the guess path leaves it (the mirror image of
        plate 1's move about the ball's centre)."""
        pb = self.problem
        U1T, U3T = pb.targets
        if pb.U1_T is not None and pb.U3_T is None:
            self.initial_guess  # noqa: B018  (sets the guess' end state)
            U3T = np.array(self._guess_end[self.gsys.state_layout["U3"]])
        return U1T, U3T

    @property
    def parameters(self) -> np.ndarray:
        w = self.problem.weights
        return np.array([self.problem.mu] + [w[k] for k in P_NAMES[1:]], float)

    # ------------------------------------------------------------------ solve
    def solve(self) -> Plan:
        """Solve; returns a :class:`~ocp.plan.Plan` (the global layout in its meta) or
        raises :class:`~ocp.diagnostics.PlanError`."""
        tr = self.transcription
        tic = time.perf_counter()
        nlp = tr.nlp(self.T, len(P_NAMES), self.blocks)
        ip = ipopt_options(self.max_iter, self.tol)
        ip.update(self.ipopt_options)
        opts = {"ipopt": ip, "print_time": False, "no_nlp_grad": True, **nlp["derivatives"]}
        opts.update(calc_f=False, calc_g=False, calc_lam_x=False, calc_lam_p=False)
        S = checks.nlpsol(f"{self.problem.name}_global", nlp["nlp"], opts)
        lbx, ubx, lbg, ubg = self._bounds()
        x0 = np.clip(self.initial_guess, lbx, ubx)
        setup = time.perf_counter() - tic
        tic = time.perf_counter()
        cpu = time.process_time()
        with checks.interrupt_guard() as ctrl_c:
            sol = S(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, p=self.parameters)
        if ctrl_c.interrupted:
            raise KeyboardInterrupt(f"planning {self.problem.name!r} interrupted")
        wall, cpu = time.perf_counter() - tic, time.process_time() - cpu
        st = S.stats()
        status = st.get("return_status", "unknown")
        plan = self._plan(sol, status, st, wall, cpu, setup)
        if status != "Solve_Succeeded":
            g = np.array(sol["g"], float).ravel()
            viol = np.maximum(lbg - g, g - ubg)
            i = int(np.argmax(viol))
            loc = tr.locate(i)
            raise PlanError(
                f"planning {self.problem.name!r} failed: IPOPT returned {status} after "
                f"{plan.meta['iterations']} iterations (largest violation {viol[i]:.3g}, "
                f"{loc['block']} row {loc['row']} of interval {loc['interval']})",
                plan,
                status,
                [],
                [],
            )
        return plan

    def _plan(self, sol, status, st, wall, cpu, setup) -> Plan:
        tr, g = self.transcription, self.gsys
        V = np.array(sol["x"], float).ravel()
        Xn, Xc, Wc = tr.unpack(V)
        N, d = tr.N, tr.d
        c = self.collocation
        h = self.T / N
        a = np.zeros((N * d, g.layout.nnu))
        tau = np.zeros((N * d, 12))
        X = g.state_layout
        for k in range(N):
            Xall = np.column_stack([Xn[:, k], Xc[:, k * d : (k + 1) * d]])
            for rr in range(d):
                zp = Xall @ c.C[:, rr] / h
                m = k * d + rr
                a[m] = zp[X["nu"]]
                tau[m] = np.array(self.wrench(Xc[:, m], zp, Wc[:, m]), float).ravel()
        meta = {
            "scheme": c.scheme,
            "degree": c.d,
            "N": N,
            "T": self.T,
            "success": status == "Solve_Succeeded",
            "status": status,
            "iterations": int(st.get("iter_count", -1)),
            "cost": float(sol["f"]),
            "solve_wall_s": wall,
            "solve_cpu_s": cpu,
            "setup_s": setup,
            "evaluation": self.evaluation_used,
            "chart": self.chart,
            "chart_regularity": list(self._chart_regularity),
            "layout": g.layout.describe(),
            "global": True,
            "problem": {
                "name": self.problem.name,
                "rotation": self.problem.rotation.tolist(),
                "mu": self.problem.mu,
                "fn_min": self.problem.fn_min,
                "weights": self.problem.weights,
                "rolls": len(self.problem.path.rolls),
            },
        }
        return Plan(
            t=tr.t_nodes(self.T),
            t_colloc=tr.t_colloc(self.T),
            X=Xn.T,
            Xc=Xc.T,
            a=a,
            lam=Wc.T,
            tau=tau,
            V=V,
            lam_x=np.array(sol["lam_x"], float).ravel(),
            lam_g=np.array(sol["lam_g"], float).ravel(),
            meta=meta,
        )


def plan_reorientation(problem: GlobalPlanProblem, **kw) -> tuple[Plan, GlobalPlanner]:
    """Plan ``problem``; returns ``(plan, planner)`` (keywords: :class:`GlobalPlanner`)."""
    planner = GlobalPlanner(problem, **kw)
    return planner.solve(), planner


# ---------------------------------------------------------------------- tracking
@dataclass(frozen=True, eq=False)
class PlanReference:
    """A global plan as the reference of :class:`~casroll.control.global_law.GlobalTracker`:
    ``t -> GlobalReference`` from the plan's state polynomial (``nu'`` its derivative);
    held at the end state after ``T``."""

    plan: Plan
    layout: object  # the global state layout (Vector) of the plan

    def __call__(self, t: float) -> GlobalReference:
        X = self.layout
        T = self.plan.T
        tt = min(max(float(t), 0.0), T)
        x = self.plan.state([tt])[0]
        xd = self.plan.state([tt], 1)[0] if t < T else np.zeros_like(x)
        return GlobalReference(
            X2=x[X["X2"]],
            R2=quat_rotation(x[X["Q2"]]),
            U1=x[X["U1"]],
            U3=x[X["U3"]],
            nu=x[X["nu"]],
            nud=xd[X["nu"]],
        )

    def many(self, ts) -> GlobalReferences:
        """The reference at the times ``ts`` (K,), each field stacked along a first axis
        (``X2`` (K, 3), ``R2`` (K, 3, 3), ..., ``Q2`` (K, 4) the plan's quaternions): the
        state polynomial evaluated once for all of them (what a chunk of the closed loop
        samples, :meth:`~casroll.control.global_law.GlobalTracker.reference_chunk`); the
        same numbers as a call per time (the attitude as the plan's quaternion rather than
        through ``R2``: the same rotation to round-off)."""
        X = self.layout
        T = self.plan.T
        t = np.asarray(ts, float).ravel()
        tt = np.minimum(np.maximum(t, 0.0), T)
        x = self.plan.state(tt)
        xd = self.plan.state(tt, 1)
        xd[t >= T] = 0.0
        R2 = quat_rotations(x[:, X["Q2"]])
        return GlobalReferences(
            X2=x[:, X["X2"]],
            R2=R2,
            U1=x[:, X["U1"]],
            U3=x[:, X["U3"]],
            nu=x[:, X["nu"]],
            nud=xd[:, X["nu"]],
            Q2=x[:, X["Q2"]],
        )


def track_plan(
    plan: Plan,
    planner: GlobalPlanner,
    dt: float = 2e-3,
    settle: float = 0.5,
    kp: float = 150.0,
    kd: float = 20.0,
    fn_min: float = 1.0,
    cone_margin: float = 0.9,
    tolerances=None,
):
    """Track ``plan`` with :class:`~casroll.control.global_law.GlobalTracker` (the
    ``"cone"`` squeeze, designed for ``cone_margin`` times the problem's ``mu``, so that
    the forces stay strictly inside the true cone) in
    :class:`~casroll.sim.global_sim.GlobalSimulator` from the plan's start, for ``T +
    settle`` seconds; returns ``(run, tracker)``."""
    from casroll.control.global_law import GlobalTracker
    from casroll.sim.global_sim import GlobalSimulator  # sim is below ocp

    pb = planner.problem
    sim = GlobalSimulator(pb.system, dt=dt, tolerances=tolerances)
    ref = PlanReference(plan, planner.gsys.state_layout)  # vectorised per chunk (many)
    if not 0 < cone_margin <= 1:
        raise ValueError(f"track_plan: cone_margin must be in (0, 1], got {cone_margin!r}")
    law = GlobalTracker(ref, kp=kp, kd=kd, squeeze="cone", fn_min=fn_min,
                        mu=cone_margin * pb.mu)  # fmt: skip
    c = int(plan.meta.get("chart", planner.chart))  # the chart the plan was made in
    run = sim.run(plan.X[0], plan.T + settle, law, charts=(0, c, 0, c))
    return run, law


def wrench_at(plan: Plan, t: float) -> np.ndarray:
    """The plan's plate wrenches (12) at ``t`` [s] by the polynomial of degree ``d - 1``
    through the interval's collocation points (as :meth:`~ocp.plan.Plan.forces`); an open-loop law
    for :class:`~casroll.sim.global_sim.GlobalSimulator` replays a plan with it."""
    c = plan.collocation
    k, s, _ = plan._locate(t)
    taus = plan.tau.reshape(plan.N, c.d, -1)
    return np.einsum("mj,mjn->mn", c.point_basis(s), taus[k])[0]
