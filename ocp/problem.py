"""What to plan: the grasp-planning problem, apart from how it is transcribed.

A :class:`GraspPlanProblem` says *what* is wanted -- horizon, initial configuration, object
path or goal, friction, force and torque limits, cost weights -- and nothing about
collocation (see :mod:`ocp.collocation` and :mod:`ocp.solve`).

Cost (minimised; ``W = m |g|`` the object's weight [N], ``l`` a length scale [m])::

    J = int_0^T [ w_force  sum_k (fn_k / W)^2                 internal (squeeze) force
                + w_moment sum_k (Mz_k / (W l))^2             normal (twist) moments
                + sum_i w_accel[i] a_i^2                      regularisation of a = nu'
                + w_turn ((v2' + v4') / 2)^2 ] dt             turning both contacts together

``fn_k = -F_kz`` is the compressive normal force at contact ``k``. Minimising the squared
normal forces is the internal-force measure: the load part of the contact forces is fixed by
the object's motion, so what is left to choose is how hard the arms squeeze. ``v2, v4``
are the second chart coordinate of the two object contact points; on the default sphere
chart they are the azimuths about the object's z axis, and turning both by the same angle
is a flat direction of the force cost when the object is held level.

Constraints: the rolling kinematics, the object's Newton-Euler equations, friction cones
``mu^2 fn_k^2 - F_kx^2 - F_ky^2 >= 0`` with ``fn_k >= fn_min``, optional torsion cones
``mu_t^2 fn_k^2 - Mz_k^2 >= 0``, arm force bounds ``|tau_i| <= tau_max[i]``, bounds on
``U``, the initial configuration, and the goal (an object pose path, or a goal pose at
``T``; final contact locations on the object free or fixed; at rest at ``T``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from casroll.base.defaults import DEFAULTS
from casroll.control.references import Quintic
from casroll.model.identity import model_definition, model_hash
from casroll.model.layout import Layout
from casroll.model.system import NNU, TwoArmSystem
from casroll.scenario.tasks import EQUATOR_U, START_X2

from .checks import real
from .terms import check_terms

_C = DEFAULTS["control"]

__all__ = [
    "DEFAULT_TAU_MAX",
    "FREE_EFFECTOR_TAU_MAX",
    "PAPER_HALF_WIDTH",
    "GraspPlanProblem",
    "PosePath",
    "Weights",
    "default_tau_max",
    "effector_bounds",
    "grasp_adaptation_problem",
    "plate_bounds",
    "sample_path",
    "static_hold_problem",
]

HALF_PI = 0.5 * math.pi
#: The contact coordinates' layout (the same in every system).
_U_LAYOUT = Layout.build(((), ()), ((), ()), ("",) * 10).U
#: Names of the contact coordinates U (10): ``_U_LAYOUT.names``.
U_NAMES = _U_LAYOUT.names

#: Default bounds for a free effector: 100 N on the forces, 20 N m on the RPY torques.
FREE_EFFECTOR_TAU_MAX = (100.0,) * 3 + (20.0,) * 3
#: The paper's set-up (two free effectors).
DEFAULT_TAU_MAX = FREE_EFFECTOR_TAU_MAX * 2


def default_tau_max(system: TwoArmSystem) -> tuple[float, ...]:
    """The arms' own torque limits (``Arm.torque_limits``: the URDF's joint efforts), or
    :data:`FREE_EFFECTOR_TAU_MAX` for an arm without any (a free effector)."""
    out: list[float] = []
    for arm in system.arms:
        lim = getattr(arm, "torque_limits", None)
        if lim is None:
            if arm.n != len(FREE_EFFECTOR_TAU_MAX):
                raise ValueError(
                    f"arm {arm.name!r} has no torque limits; give GraspPlanProblem.tau_max"
                )
            lim = FREE_EFFECTOR_TAU_MAX
        out += [float(v) for v in lim]
    return tuple(out)


def _vec(value, n: int, what: str) -> tuple[float, ...]:
    arr = np.broadcast_to(np.asarray(value, dtype=float), (n,))
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} must be finite, got {value!r}")
    return tuple(float(v) for v in arr)


@dataclass(frozen=True)
class Weights:
    """Cost weights (see the module docstring).

    Parameters
    ----------
    force : float
        On ``sum_k (fn_k / W)^2`` [1/s].
    moment : float
        On ``sum_k (Mz_k / (W l))^2`` [1/s].
    accel : float or (nnu,)
        On ``a_i^2`` (``a = nu' = [X2'', Phi2'', U1'', U3'', s'']`` in m/s^2 and rad/s^2);
        a vector of 10 equal values is extended to the self-motion rates of redundant arms.
    turn : float
        On ``((v2' + v4') / 2)^2`` [s/rad^2].
    length : float
        The length scale ``l`` [m] of the moment term.
    """

    force: float = 1.0
    moment: float = 1.0
    accel: tuple = (0.1,) * NNU
    turn: float = 0.1
    length: float = 0.1

    def __post_init__(self) -> None:
        object.__setattr__(self, "accel", _vec(self.accel, NNU, "Weights.accel"))
        for name in ("force", "moment", "turn"):
            real(f"Weights.{name}", getattr(self, name), 0.0)
        if min(self.accel) < 0:
            raise ValueError(f"Weights.accel must be >= 0, got {self.accel}")
        real("Weights.length [m]", self.length, 0.0, open_lo=True)

    def accel_for(self, nnu: int) -> np.ndarray:
        """``accel`` for ``nnu`` independent velocities."""
        a = np.asarray(self.accel, float)
        if a.size == nnu:
            return a
        if np.all(a == a[0]):
            return np.full(nnu, a[0])
        raise ValueError(f"Weights.accel has {a.size} entries, the system {nnu} velocities")

    def as_dict(self) -> dict:
        return {
            "force": self.force,
            "moment": self.moment,
            "accel": list(self.accel),
            "turn": self.turn,
            "length": self.length,
        }


@dataclass(frozen=True)
class PosePath:
    """An object pose path ``t -> [X2 (3), Phi2 (3)]`` by quintic moves (min-jerk).

    Each of the 6 components moves from ``start`` to ``goal`` on ``[t0, t1]`` and holds
    before and after. Calling the path gives the pose (6,) at ``t`` [s].
    """

    start: tuple
    goal: tuple
    t0: float = 0.0
    t1: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", _vec(self.start, 6, "PosePath.start"))
        object.__setattr__(self, "goal", _vec(self.goal, 6, "PosePath.goal"))
        if not self.t1 > self.t0:
            raise ValueError(f"PosePath: need t1 > t0, got t0={self.t0}, t1={self.t1}")

    @property
    def quintic(self) -> Quintic:
        return Quintic.make(self.start, self.goal, self.t0, self.t1)

    def __call__(self, t: float) -> np.ndarray:
        return self.quintic.at(float(t))[0]

    def sample(self, t) -> np.ndarray:
        """The pose at each time of ``t``: array (6, len(t)) (vectorised; the same values
        as calling the path at each time)."""
        return self.quintic.sample(t)[:6]

    def derivatives(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(pose, pose', pose'')`` (6 each) at ``t``."""
        return self.quintic.at(float(t))

    def as_dict(self) -> dict:
        return {
            "type": "quintic",
            "start": list(self.start),
            "goal": list(self.goal),
            "t0": self.t0,
            "t1": self.t1,
        }


@dataclass(frozen=True, eq=False)
class GraspPlanProblem:
    """A contact-trajectory planning problem for a :class:`TwoArmSystem`.

    Parameters
    ----------
    system : TwoArmSystem
        The model planned with.
    T : float
        Horizon [s].
    N : int
        Number of (uniform) intervals of the time grid.
    X2_0, Phi2_0 : (3,)
        Initial object position [m] and roll-pitch-yaw angles [rad].
    U0 : (10,)
        Initial contact coordinates ``[U1, U2, psi1, U3, U4, psi2]`` (``casroll.model.system``).
        The initial state is ``system.consistent_state(X2_0, Phi2_0, U0[contact1],
        U0[contact2])`` at rest.
    object_path : callable ``t -> (6,)``, optional
        Object pose ``[X2, Phi2]`` imposed at every collocation point (e.g. a
        :class:`PosePath`). Leave it out to plan the object's path too -- but then the
        optimum may well drop the object and catch it (falling needs no squeeze): with
        the paper set-up, the default weights and a goal 0.2 m away the ball sinks 8 cm
        on the way, with ``accel`` weights 1e-3 it falls 34 cm.
    goal_pose : (6,), optional
        Object pose at ``T`` (used when there is no ``object_path``).
    goal_contacts : (4,), optional
        ``[u2, v2, u4, v4]`` at ``T`` (the contact points on the object); ``None``: free.
    final_rest : bool
        Require ``nu(T) = 0``.
    mu : float
        Coulomb friction coefficient at both contacts.
    fn_min : float
        Least normal force [N].
    mu_torsion : float, optional
        Torsional friction coefficient [m] (``|Mz| <= mu_torsion fn``); none by default.
    tau_max : float or (ntau,), optional
        Bounds ``|tau_i| <= tau_max[i]`` on the arms' inputs [N, N m]; default
        :func:`default_tau_max` (the joint-torque limits of URDF arms).
    U_lower, U_upper : float or (10,), optional
        Bounds on the contact coordinates along the whole plan (default: none, except that
        object contact points on a sphere are kept 0.05 rad away from its chart poles).
    weights : Weights
    name : str
    costs : tuple of ocp.terms.CostTerm
        Extra running cost terms, functions of the named point (:mod:`ocp.terms`).
    constraints : tuple of ocp.terms.Constraint
        Extra constraints at every collocation point, functions of the named point.
    """

    system: TwoArmSystem
    T: float
    N: int = 40
    X2_0: tuple = START_X2
    Phi2_0: tuple = (0.0, 0.0, 0.0)
    U0: tuple = EQUATOR_U
    object_path: Callable[[float], np.ndarray] | None = None
    goal_pose: tuple | None = None
    goal_contacts: tuple | None = None
    final_rest: bool = True
    mu: float = _C["mu"]
    fn_min: float = _C["fn_min"]
    mu_torsion: float | None = None
    tau_max: tuple | None = None
    U_lower: tuple | None = None
    U_upper: tuple | None = None
    weights: Weights = field(default_factory=Weights)
    name: str = "grasp_plan"
    costs: tuple = ()
    constraints: tuple = ()

    def __post_init__(self) -> None:
        real("GraspPlanProblem: horizon T", self.T, 0.0, open_lo=True)
        if not (isinstance(self.N, (int, np.integer)) and self.N >= 1):
            raise ValueError(f"GraspPlanProblem: N must be a positive integer, got {self.N!r}")
        real("GraspPlanProblem: mu", self.mu, 0.0, open_lo=True)
        real("GraspPlanProblem: fn_min [N]", self.fn_min, 0.0)
        if self.mu_torsion is not None:
            real("GraspPlanProblem: mu_torsion (or None)", self.mu_torsion, 0.0, open_lo=True)
        object.__setattr__(self, "X2_0", _vec(self.X2_0, 3, "X2_0"))
        object.__setattr__(self, "Phi2_0", _vec(self.Phi2_0, 3, "Phi2_0"))
        L = self.layout
        object.__setattr__(self, "U0", _vec(self.U0, L.nU, "U0"))
        tm = default_tau_max(self.system) if self.tau_max is None else self.tau_max
        tm = _vec(tm, L.ntau, "tau_max")
        if min(tm) <= 0:
            raise ValueError(f"GraspPlanProblem: tau_max must be positive, got {tm}")
        object.__setattr__(self, "tau_max", tm)
        if self.goal_pose is not None:
            object.__setattr__(self, "goal_pose", _vec(self.goal_pose, 6, "goal_pose"))
        if self.goal_contacts is not None:
            object.__setattr__(self, "goal_contacts", _vec(self.goal_contacts, 4, "goal_contacts"))
        for name in ("U_lower", "U_upper"):
            val = getattr(self, name)
            if val is not None:
                arr = np.broadcast_to(np.asarray(val, dtype=float), (L.nU,))
                if np.any(np.isnan(arr)):
                    raise ValueError(f"GraspPlanProblem: {name} has NaN entries: {val!r}")
                object.__setattr__(self, name, tuple(float(v) for v in arr))
        self._check_start_in_bounds()
        if self.object_path is not None:
            p0 = np.asarray(self.object_path(0.0), dtype=float).ravel()
            if p0.shape != (6,):
                raise ValueError(f"object_path(t) must return 6 values, got shape {p0.shape}")
            start = np.concatenate([self.X2_0, self.Phi2_0])
            if np.max(np.abs(p0 - start)) > 1e-9:
                raise ValueError(
                    f"object_path(0) = {p0} differs from the initial object pose {start}"
                )
        self.initial_state  # noqa: B018  (validates the initial configuration early)
        for what in ("costs", "constraints"):
            val = getattr(self, what)
            if not isinstance(val, (tuple, list)):
                raise ValueError(f"GraspPlanProblem: {what} must be a tuple of terms, got {val!r}")
            object.__setattr__(self, what, tuple(val))
        check_terms(self)  # shapes, names, bounds and finiteness of the user's terms

    def _check_start_in_bounds(self) -> None:
        """The initial contact coordinates must lie inside the planner's own ``U`` bounds.

        An error, not a warning: the start is imposed as an equality at t = 0 while the
        bounds hold at every other node and collocation point, so a start outside them
        makes the contacts jump inside within the first interval -- a "solved" plan
        whose first interval is unphysical, by an amount that depends on N.
        """
        lo, hi = self.U_bounds()
        U0 = np.asarray(self.U0)
        pole = self.system.obj.name == "sphere"
        for i in np.flatnonzero((lo - 1e-12 > U0) | (hi + 1e-12 < U0)):
            at = lo[i] if U0[i] < lo[i] else hi[i]
            poles = pole and U_NAMES[i] in ("u2", "u4") and at in (0.05, math.pi - 0.05)
            raise ValueError(
                f"GraspPlanProblem: the initial contact coordinate {U_NAMES[i]} = {U0[i]:.6g} "
                f"is outside the planner's bounds [{lo[i]:.6g}, {hi[i]:.6g}]"
                f"{' (kept 0.05 rad off the sphere chart poles)' if poles else ''}"
                f": move the start (U0) inside or widen U_lower/U_upper"
            )

    # ------------------------------------------------------------------ derived
    @property
    def layout(self) -> Layout:
        return self.system.layout

    @property
    def initial_state(self) -> np.ndarray:
        """Consistent initial state ``x0`` (nx,) at rest."""
        U, L = np.asarray(self.U0), self.layout.U
        return self.system.consistent_state(
            self.X2_0, self.Phi2_0, U[L["contact1"]], U[L["contact2"]]
        )

    @property
    def weight(self) -> float:
        """Object weight ``m |g|`` [N]."""
        return float(self.system.obj_body.mass * np.linalg.norm(self.system.gravity))

    def U_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds (10 each) on ``U`` along the plan."""
        n = self.layout.nU
        lo = np.full(n, -np.inf) if self.U_lower is None else np.array(self.U_lower)
        hi = np.full(n, np.inf) if self.U_upper is None else np.array(self.U_upper)
        if self.system.obj.name == "sphere":
            for i in self.layout.U.indices(("u2", "u4")):  # off the chart poles u = 0, pi
                lo[i] = max(lo[i], 0.05)
                hi[i] = min(hi[i], math.pi - 0.05)
        if np.any(lo > hi):
            raise ValueError(f"GraspPlanProblem: U bounds are empty: lower {lo} > upper {hi}")
        return lo, hi

    def path_samples(self, t) -> np.ndarray:
        """Object path at times ``t`` (K,): array (6, K); zeros without a path."""
        if self.object_path is None:
            return np.zeros((6, np.size(t)))
        return sample_path(self.object_path, t)

    def describe(self) -> dict:
        """A JSON-able summary (stored with every plan)."""
        path = self.object_path
        if path is None:
            path_d = None
        elif hasattr(path, "as_dict"):
            path_d = path.as_dict()
        else:
            path_d = {"type": type(path).__name__}
        return {
            "name": self.name,
            "system": self.system.name,
            "object_mass": self.system.obj_body.mass,
            "model": model_definition(self.system),
            "model_hash": model_hash(self.system),
            "T": self.T,
            "N": int(self.N),
            "X2_0": list(self.X2_0),
            "Phi2_0": list(self.Phi2_0),
            "U0": list(self.U0),
            "object_path": path_d,
            "goal_pose": None if self.goal_pose is None else list(self.goal_pose),
            "goal_contacts": None if self.goal_contacts is None else list(self.goal_contacts),
            "final_rest": self.final_rest,
            "mu": self.mu,
            "fn_min": self.fn_min,
            "mu_torsion": self.mu_torsion,
            "tau_max": list(self.tau_max),
            "U_bounds": [
                [float(v) if np.isfinite(v) else None for v in b] for b in self.U_bounds()
            ],
            "weights": self.weights.as_dict(),
            "user_costs": [
                {"name": c.name, "weight": c.weight, **({"at": c.at} if c.at is not None else {})}
                for c in self.costs
            ],
            "user_constraints": [
                {
                    "name": c.name,
                    "lower": list(c.lower),
                    "upper": list(c.upper),
                    **({"at": c.at} if c.at is not None else {}),
                }
                for c in self.constraints
            ],
        }


# ---------------------------------------------------------------------- factories
#: Half the width [m] of the paper's effector plates: the grasp adaptation's bound on the
#: effector contacts of an effector without a plate of its own (not a plane with a domain).
PAPER_HALF_WIDTH = 0.1


def _margin(edge_margin: float, half: float, what: str) -> float:
    """``edge_margin`` checked against the half width ``half`` [m] it is taken from."""
    real("edge_margin [m]", edge_margin, 0.0)
    if not edge_margin < half:
        raise ValueError(
            f"edge_margin = {edge_margin:g} m leaves no room on "
            f"{what} ({2 * half:g} m wide): use a margin below {half:g} m"
        )
    return float(edge_margin)


def effector_bounds(half_width: float, margin: float = 0.0) -> tuple[tuple, tuple]:
    """``U_lower, U_upper`` keeping the contacts on flat effectors ``2 half_width`` wide,
    ``margin`` [m] inside their edges.

    ``U1 = (u1, v1)`` and ``U3 = (u3, v3)`` are plane coordinates [m] on the effectors; the
    other coordinates are left free.
    """
    real("effector_bounds: half_width [m]", half_width, 0.0, open_lo=True)
    h = float(half_width) - _margin(margin, float(half_width), "the effectors")
    U = _U_LAYOUT
    lo, hi = np.full(U.size, -np.inf), np.full(U.size, np.inf)
    idx = U.indices(("u1", "v1", "u3", "v3"))
    lo[idx], hi[idx] = -h, h
    return tuple(lo), tuple(hi)


def plate_bounds(
    system: TwoArmSystem, margin: float = DEFAULTS["plan"]["edge_margin"]
) -> tuple[tuple, tuple]:
    """``U_lower, U_upper`` keeping each effector contact ``margin`` [m] inside its plate.

    A plane effector's plate is its surface's ``domain`` (``paper_system``'s ``plate``,
    ``model.plate_size``: +-0.1 m on the paper's); an effector without one (a cylinder, a
    torus, a plane without a domain) keeps ``+-PAPER_HALF_WIDTH`` on its chart
    coordinates, without the margin (the grasp adaptation's bound before the margin).
    The tracked contact under model error wanders off the plan by millimetres
    (``DEFAULTS['plan']['edge_margin']``), and a contact past the plate's edge stops a
    run (:class:`casroll.sim.checks.Tolerances`' ``plate_overhang``).
    """
    from casroll.model.solids import builtin_kind

    lo, hi = np.full(_U_LAYOUT.size, -np.inf), np.full(_U_LAYOUT.size, np.inf)
    for k, block in ((1, ("u1", "v1")), (2, ("u3", "v3"))):
        eff = getattr(system, f"effector{k}")
        idx = _U_LAYOUT.indices(block)
        dom = eff.domain
        plate = (
            builtin_kind(eff) == "plane"
            and dom is not None
            and all(np.isfinite(b).all() for b in dom)
        )
        if not plate:
            lo[idx], hi[idx] = -PAPER_HALF_WIDTH, PAPER_HALF_WIDTH
            continue
        for i, (a, b) in zip(idx, dom, strict=True):
            m = _margin(margin, 0.5 * (float(b) - float(a)), f"effector {k}'s plate")
            lo[i], hi[i] = float(a) + m, float(b) - m
    return tuple(lo), tuple(hi)


def grasp_adaptation_problem(
    system: TwoArmSystem,
    shift: float = DEFAULTS["grasp_adaptation"]["shift"],
    move_time: float = DEFAULTS["grasp_adaptation"]["move_time"],
    T: float = DEFAULTS["plan"]["T"],
    N: int = DEFAULTS["plan"]["N"],
    mu: float = _C["mu"],
    fn_min: float = _C["fn_min"],
    effector_half_width: float | str | None = "plate",
    edge_margin: float = DEFAULTS["plan"]["edge_margin"],
    **kw,
) -> GraspPlanProblem:
    """Grasp adaptation: the contacts start on the equator and roll where the squeeze is
    least while the object moves ``shift`` [m] along world x (a quintic over ``move_time``
    s, then held until ``T``); final contact locations free, at rest at ``T``.

    ``effector_half_width`` keeps the contact points on the effector plates,
    ``edge_margin`` [m] inside their edges: ``"plate"`` (default) each plane effector's
    own plate (:func:`plate_bounds`; the paper set-up's plates are 0.2 m wide), a number
    [m] square plates ``2 effector_half_width`` wide (:func:`effector_bounds`), ``None``
    lets them roll anywhere on the planes (no margin). Explicit ``U_lower``/``U_upper``
    replace these bounds.
    """
    X2 = np.array(START_X2)
    start = np.concatenate([X2, np.zeros(3)])
    path = PosePath(start, start + np.array([shift, 0, 0, 0, 0, 0]), 0.0, move_time)
    if effector_half_width is not None and "U_lower" not in kw and "U_upper" not in kw:
        if isinstance(effector_half_width, str):
            if effector_half_width != "plate":
                raise ValueError(
                    f"grasp_adaptation_problem: effector_half_width must be 'plate', a "
                    f"half width [m] or None, got {effector_half_width!r}"
                )
            kw["U_lower"], kw["U_upper"] = plate_bounds(system, edge_margin)
        else:
            kw["U_lower"], kw["U_upper"] = effector_bounds(effector_half_width, edge_margin)
    return GraspPlanProblem(
        system=system,
        T=T,
        N=N,
        X2_0=tuple(X2),
        U0=EQUATOR_U,
        object_path=path,
        mu=mu,
        fn_min=fn_min,
        name=kw.pop("name", "grasp_adaptation"),
        **kw,
    )


def static_hold_problem(
    system: TwoArmSystem,
    T: float = 4.0,
    N: int = 20,
    mu: float = _C["mu"],
    fn_min: float = _C["fn_min"],
    alpha_max: float | None = None,
    **kw,
) -> GraspPlanProblem:
    """The object held still at ``(0, 0, 0.5)``; contacts start on the equator and may roll.

    ``alpha_max`` [rad], if given, bounds how far below the equator the object contact
    points may go (``u2, u4 <= pi/2 + alpha_max`` on the sphere chart).
    """
    X2 = START_X2
    pose = np.concatenate([X2, np.zeros(3)])
    upper = None
    if alpha_max is not None:
        upper = np.full(_U_LAYOUT.size, np.inf)
        upper[_U_LAYOUT.indices(("u2", "u4"))] = HALF_PI + alpha_max
    return GraspPlanProblem(
        system=system,
        T=T,
        N=N,
        X2_0=X2,
        U0=EQUATOR_U,
        object_path=_ConstantPose(tuple(pose)),
        mu=mu,
        fn_min=fn_min,
        U_upper=kw.pop("U_upper", None if upper is None else tuple(upper)),
        name=kw.pop("name", "static_hold"),
        **kw,
    )


def sample_path(path, t) -> np.ndarray:
    """An object path ``t -> pose (6)`` at the times ``t``: array (6, len(t)); vectorised
    through the path's own ``sample(t)`` when it has one (:class:`PosePath`), else one
    call per time (any callable)."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    if hasattr(path, "sample"):
        return np.asarray(path.sample(t), float).reshape(6, t.size)
    return np.stack([np.asarray(path(tk), float).ravel() for tk in t], axis=1)


@dataclass(frozen=True)
class _ConstantPose:
    pose: tuple

    def __call__(self, t: float) -> np.ndarray:
        return np.array(self.pose, dtype=float)

    def sample(self, t) -> np.ndarray:
        return np.repeat(np.array(self.pose, dtype=float)[:, None], np.size(t), axis=1)

    def derivatives(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return np.array(self.pose, dtype=float), np.zeros(6), np.zeros(6)

    def as_dict(self) -> dict:
        return {"type": "constant", "pose": list(self.pose)}
