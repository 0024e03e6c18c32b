"""Checks on every state of a closed-loop run, and the error a failed run raises.

:meth:`RunChecks.check` takes a chunk of states (nx, K), however produced (the RK4
rollout Function -- the simulator's or a compiled one --, CVODES, a plant other than the
model), evaluates one mapped ``casadi.Function`` on all of them -- the consistency
residuals of :attr:`TwoArmSystem.residuals` per contact (gap, normal, psi, slip, spin),
the chart regularity of the four contact points, the bodies' ``|cos(pitch)|`` and the
squeeze's compression of each contact -- plus the surfaces' domains and a joint arm's
singularity measures, and raises :class:`SimulationError` at the *earliest* state that
fails, naming the time, the quantity, its value, the tolerance and the likely cause (time
step too large for the gains, a motion too fast for the step, a chart singularity,
integration drift). A contact past a plane effector's plate (its domain) by more than
``Tolerances.plate_overhang`` stops the run too (a contact off its effector is a lost
grasp); past the plate by 1e-3 of its width it warns, once per contact -- all it does
with ``plate_overhang = inf`` (``checks.plate_overhang`` of a configuration: any length
longer than the plate, e.g. 1 m).

:meth:`RunChecks.check_grasp` refuses an initial state where squeezing along the line
between the contacts does not press on both (an object normal that points into the body
fails here), both contacts at one point, or a contact outside its surface's domain (off
a plane effector's plate by more than ``plate_overhang``).
The checks of the input before a run are in :mod:`casroll.control.preflight`.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from functools import cached_property

import casadi as ca
import numpy as np

from casroll.base.defaults import DEFAULTS
from casroll.codegen.loader import DirectFunction
from casroll.control.law import Tracker
from casroll.control.preflight import finite_positive
from casroll.model.layout import Layout
from casroll.model.rigid import W_rpy
from casroll.model.solids import builtin_kind
from casroll.model.system import TwoArmSystem

__all__ = [
    "CHART_MIN",
    "CHUNK",
    "PITCH_MIN",
    "RunChecks",
    "SimulationError",
    "Tolerances",
    "max_condition",
    "plate_edges",
    "plate_margins",
]

log = logging.getLogger(__name__)

#: A contact whose chart regularity measure falls below this stops the simulation.
CHART_MIN = 1e-3
#: ``|cos(pitch)|`` of a body below this stops the simulation (roll-pitch-yaw singularity).
PITCH_MIN = 1e-3
#: |sin| of a joint arm's elbow or wrist angle below this stops the simulation.
ARM_MIN = 2e-2
#: A normal residual above this (and above ``Tolerances.normal``) means a chart's normal
#: flipped (a contact crossed a pole).
NORMAL_FLIP = 1e-3
#: The squeeze must compress each contact by at least this (N per N of squeeze).
SQUEEZE_MIN = 1e-3
#: A body turning, or a contact coordinate moving, more than this per step [rad, chart
#: units] is named as a likely cause of a residual failure (a motion too fast for dt).
FAST_STEP = 0.02
#: Steps per rollout chunk of the Simulator. Every state of a chunk is checked; the
#: decoupling matrix's condition number (an SVD) at each chunk's last state -- and the
#: sweep's compiled loop checks it at the same states of its runs.
CHUNK = 100

_CHECKS = DEFAULTS["checks"]
RESIDUALS = ("gap", "normal", "psi", "slip", "spin")
_UNITS = {"gap": "m", "normal": "", "psi": "", "slip": "m/s", "spin": "rad/s"}
_WHAT = {
    "gap": "distance between the contact points",
    "normal": "|n_effector + n_object|",
    "psi": "psi mismatch",
    "slip": "slip velocity",
    "spin": "relative spin",
}
#: Rows of U holding U1, U2, U3, U4 (two each); in the state offset by the U block.
_U_LAYOUT = Layout.build(((), ()), ((), ()), ("",) * 10).U
_U_IN_U = np.array(_U_LAYOUT.indices(("u1", "v1", "u2", "v2", "u3", "v3", "u4", "v4")))
_CONTACT_POINTS = (
    "U1 (effector 1)",
    "U2 (object, contact 1)",
    "U3 (effector 2)",
    "U4 (object, contact 2)",
)
#: Names of the coordinates of U1 .. U4, in the order of ``_U_IN_U``.
_UV_NAMES = ("u1", "v1", "u2", "v2", "u3", "v3", "u4", "v4")
#: The effector contacts: label, surface attribute, coordinate names.
_EFFECTOR_CONTACTS = (
    (_CONTACT_POINTS[0], "effector1", ("u1", "v1")),
    (_CONTACT_POINTS[2], "effector2", ("u3", "v3")),
)


def _is_plate(surface) -> bool:
    """A plane with a bounded domain: a plate's face (the chart stays regular past it)."""
    dom = surface.domain
    return (
        builtin_kind(surface) == "plane"
        and dom is not None
        and all(math.isfinite(float(b)) for pair in dom for b in pair)
    )


def plate_edges(system: TwoArmSystem) -> dict[str, list[list[float]]]:
    """The plate of each plane effector of ``system``: contact label (``"U1 (effector
    1)"``, ``"U3 (effector 2)"``) -> ``[[u_lo, u_hi], [v_lo, v_hi]]`` [m], its surface's
    domain (``paper_system``'s ``plate``); effectors without a plate are left out."""
    out = {}
    for label, attr, _ in _EFFECTOR_CONTACTS:
        srf = getattr(system, attr)
        if _is_plate(srf):
            out[label] = [[float(b) for b in pair] for pair in srf.domain]
    return out


def plate_margins(edges: dict, U, t) -> dict[str, dict]:
    """How close each effector contact of ``edges`` (:func:`plate_edges`) came to its
    plate's edge along contact coordinates ``U`` at times ``t`` (K,): ``U`` is (K, 10) (the
    state's ``U`` block) or a mapping of coordinate names (``"u1"``, ``"v1"``, ...) to
    (K,) arrays.

    Per contact label: ``coordinate`` (e.g. ``"v3"``), its ``value_m`` and the
    ``edge_m`` it came closest to (or went furthest past), at ``t_s``, and
    ``margin_mm``, the distance inside that edge [mm] (negative: off the plate).
    """
    if not isinstance(U, Mapping):
        U = np.atleast_2d(np.asarray(U, float))
        U = {n: U[:, _U_LAYOUT.index(n)] for _, _, names in _EFFECTOR_CONTACTS for n in names}
    t = np.atleast_1d(np.asarray(t, float))
    out = {}
    for label, _, names in _EFFECTOR_CONTACTS:
        if label not in edges:
            continue
        best = None
        for name, (lo, hi) in zip(names, edges[label], strict=True):
            c = np.asarray(U[name], float)
            inside = np.minimum(c - lo, hi - c)
            k = int(np.argmin(inside))
            if best is None or inside[k] < best[0]:
                edge = lo if c[k] - lo < hi - c[k] else hi
                best = (float(inside[k]), name, float(c[k]), float(edge), float(t[k]))
        m, name, value, edge, tk = best
        out[label] = {
            "coordinate": name,
            "value_m": value,
            "edge_m": edge,
            "t_s": tk,
            "margin_mm": 1e3 * m,
        }
    return out


class SimulationError(RuntimeError):
    """A simulation could not be completed correctly (a failed computation, CLI exit 1).

    Raised when a state of the run fails a check: a consistency residual beyond its
    tolerance, a chart or roll-pitch-yaw singularity, an arm singularity, a squeeze that
    no longer compresses a contact, a rank-deficient decoupling matrix, a non-finite
    state, or the integrator failed. The message names the time and the cause.
    """


@dataclass(frozen=True)
class Tolerances:
    """Tolerances of the run checks (defaults: ``DEFAULTS['checks']``).

    ``gap`` [m], ``normal`` [-], ``psi`` [-], ``slip`` [m/s], ``spin`` [rad/s]: the largest
    per-contact Euclidean norm of each residual of :attr:`TwoArmSystem.residuals` allowed
    at any state of the run. ``rk4_error_warn``: the RK4 error estimate on the designed
    error dynamics (:func:`casroll.control.preflight.rk4_error`) above which the run warns;
    ``zoh_error_warn``: the same for sampled-data control
    (:func:`casroll.control.preflight.zoh_gain_check`). ``plate_overhang`` [m]: how far a
    contact may pass its plane effector's plate edge (the surface's domain) before the
    run stops with :class:`SimulationError` (an initial state that far off is refused,
    ``ValueError``); ``math.inf`` only warns (once per contact, ``meta['warnings']``).
    """

    gap: float = _CHECKS["gap"]
    normal: float = _CHECKS["normal"]
    psi: float = _CHECKS["psi"]
    slip: float = _CHECKS["slip"]
    spin: float = _CHECKS["spin"]
    rk4_error_warn: float = _CHECKS["rk4_error_warn"]
    zoh_error_warn: float = _CHECKS["zoh_error_warn"]
    plate_overhang: float = _CHECKS["plate_overhang"]

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "plate_overhang" and isinstance(v, (int, float)) and v == math.inf:
                object.__setattr__(self, f.name, math.inf)  # the opt-out: only warn
                continue
            object.__setattr__(self, f.name, finite_positive(f"tolerance {f.name}", v))

    def as_dict(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


# ---------------------------------------------------------------------- state checks
#: Rows of the state checks: residual norms (10), chart (4), object pitch (1), squeeze (2),
#: then the arms' measures (``_ARMS`` on).
_CHART = slice(10, 14)
_PITCH = slice(14, 15)
_SQUEEZE = 15
_ARMS = 17


def _squeeze_rows(system: TwoArmSystem, x) -> list:
    """The squeeze's compression of each contact (2): the object's outward normal there
    against the direction away from the other contact."""
    L = system.layout.x
    q, U = x[L["q"]], x[L["U"]]
    geo = [system.contact_frames(q, U, k) for k in range(2)]
    d = geo[1].p_obj - geo[0].p_obj
    d = d / ca.norm_2(d)
    return [-ca.dot(geo[0].C_obj[:, 2], d), ca.dot(geo[1].C_obj[:, 2], d)]


def _state_check_function(system: TwoArmSystem) -> ca.Function:
    """``x -> c``: per-contact residual norms (2 each of gap, normal, psi, slip, spin),
    chart regularity (4), the object's ``|cos(pitch)|`` (1), the squeeze's compression of
    each contact (2) -- the 17 rows the checks read -- then the arms' own singularity
    measures (``singularity_measures``' ``arm1`` and ``arm2``, checked by
    ``Arm.check_path``). One Function, evaluated mapped on every chunk (compiled with the
    simulator's rollout, or in the SX virtual machine)."""
    x = ca.SX.sym("x", system.layout.nx)
    gap, nrm, psi, slip, spin = system.residuals(x)
    rows = []
    for r, n in ((gap, 3), (nrm, 3), (psi, 2), (slip, 3)):
        rows += [ca.norm_2(r[0:n]), ca.norm_2(r[n : 2 * n])]
    rows += [ca.fabs(spin[0]), ca.fabs(spin[1])]
    chart, pitch, _, arm1, arm2 = system.singularity_measures(x)
    out = ca.vertcat(*rows, chart, pitch, *_squeeze_rows(system, x), arm1, arm2)
    return ca.Function(f"{system.name}_state_checks", [x], [ca.cse(out)], ["x"], ["checks"])


#: A decoupling matrix whose condition number is bounded below this fraction of the
#: tracker's ``cond_warn`` is cleared without an SVD (:func:`_condition_bounds`).
COND_CLEAR = 1e-2


def _condition_bounds(D: np.ndarray, clear: float) -> np.ndarray:
    """Per matrix of ``D`` (m, r, c), r <= c: an upper bound on its 2-norm condition number
    where that bound is below ``clear``, NaN elsewhere (to be computed exactly).

    With the Gram matrix ``G = D D^T``, ``cond(D)^2 = cond_2(G) <= tr(G) tr(G^-1)``. The
    bound is used only below ``clear`` (at most 1e4 for the default ``cond_warn``), where
    ``G`` is conditioned to 1e8 at worst and ``G^-1`` accurate to a relative 1e-7: the
    bound is doubled to cover that; a singular or non-finite ``G`` goes to the SVD."""
    D = np.asarray(D, float)
    if D.shape[1] > D.shape[2]:
        D = D.transpose(0, 2, 1)
    out = np.full(D.shape[0], np.nan)
    if D.shape[0] == 0 or not np.all(np.isfinite(D)):
        return out
    G = D @ D.transpose(0, 2, 1)
    try:
        Gi = np.linalg.inv(G)
    except np.linalg.LinAlgError:
        return out
    tr, tri = np.trace(G, axis1=1, axis2=2), np.trace(Gi, axis1=1, axis2=2)
    with np.errstate(invalid="ignore", over="ignore"):
        bound = 2.0 * np.sqrt(tr * tri)
    ok = np.isfinite(bound) & (tri > 0) & (bound < clear)
    out[ok] = bound[ok]
    return out


def max_condition(D) -> float:
    """``max_k cond_2(D[k])`` of matrices ``D`` (K, m, n); inf if one is non-finite or
    rank-deficient. The value is that of ``numpy.linalg.svd`` on the maximising matrix:
    eigenvalues of the Gram matrices bound each condition number cheaply (with a generous
    bound on their rounding error), and only the matrices whose upper bound reaches the
    largest lower bound go through the SVD (typically one)."""
    D = np.asarray(D, float)
    if D.shape[0] == 0:
        return -math.inf
    if not np.all(np.isfinite(D)):
        return math.inf
    if D.shape[1] > D.shape[2]:
        D = D.transpose(0, 2, 1)
    m, n = D.shape[1:]
    cand = np.ones(D.shape[0], bool)
    if D.shape[0] > 2:
        lam = np.linalg.eigvalsh(D @ D.transpose(0, 2, 1))  # s^2, ascending
        lo, hi = lam[:, 0], lam[:, -1]
        err = 100.0 * m * (m + n) * np.finfo(float).eps * np.abs(hi)  # |error of an eigenvalue|
        with np.errstate(divide="ignore", invalid="ignore"):
            upper = np.where(lo - err > 0, np.sqrt((hi + err) / (lo - err)), np.inf)
            lower = np.sqrt(np.maximum(hi - err, 0.0) / (lo + err))
        cand = ~(upper < np.nanmax(lower))
    sv = np.linalg.svd(D[cand], compute_uv=False)
    with np.errstate(divide="ignore", invalid="ignore"):
        return float(np.max(sv[:, 0] / sv[:, -1]))


@dataclass(eq=False)
class RunChecks:
    """The checks of one simulator on chunks of states (see the module docstring).

    Parameters
    ----------
    system : the simulated system (the plant under model error).
    tracker : the tracker whose decoupling matrix is checked.
    tolerances : Tolerances.
    dt : the step between two checked states (the RK4 step or the control period), for
        the likely-cause diagnosis.
    evaluate : see the attribute.
    """

    system: TwoArmSystem
    tracker: Tracker
    tolerances: Tolerances = field(default_factory=Tolerances)
    dt: float = DEFAULTS["simulate"]["dt"]
    #: ``evaluate(role, K)``: the simulator's ``state_checks`` (:attr:`function`) and
    #: ``decoupling`` (``x -> Lg Lf h``) mapped over ``K`` states (compiled or SX,
    #: returning numpy arrays); ``None``: this object's own SX Functions.
    evaluate: Callable | None = None
    #: Set by the simulator before a run: the RK4 error estimate (None for CVODES).
    rk4_info: dict | None = None
    _maps: dict = field(default_factory=dict, repr=False)
    #: Largest value of each residual over every state checked since :meth:`reset`.
    max_seen: dict = field(default_factory=dict)
    #: Warnings of the run (a contact past a plane effector's plate), since :meth:`reset`.
    events: list = field(default_factory=list)

    @cached_property
    def function(self) -> ca.Function:
        """The per-state check Function ``x -> c`` (``_state_check_function``)."""
        return _state_check_function(self.system)

    @cached_property
    def _domains(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds (4, 2) of U1, U2, U3, U4 from the surfaces' domains."""
        sys_ = self.system
        lo, hi = np.full((4, 2), -np.inf), np.full((4, 2), np.inf)
        for i, srf in enumerate((sys_.effector1, sys_.obj, sys_.effector2, sys_.obj)):
            if srf.domain is not None:
                for j in range(2):
                    lo[i, j], hi[i, j] = (float(b) for b in srf.domain[j])
        return lo, hi

    @cached_property
    def _soft(self) -> np.ndarray:
        """(4,) True for surfaces whose chart stays regular past its domain (a plane: the
        domain is the plate's face) -- leaving it warns instead of stopping the run."""
        sys_ = self.system
        surfaces = (sys_.effector1, sys_.obj, sys_.effector2, sys_.obj)
        return np.array([builtin_kind(srf) == "plane" for srf in surfaces])

    @cached_property
    def _uv_rows(self) -> np.ndarray:
        """Rows of U1, U2, U3, U4 (u, v each) in the state."""
        return self.system.layout.x["U"].start + _U_IN_U

    @cached_property
    def _bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds (4, 2, 1) of the contact coordinates, a plane's plate
        widened by 1e-3 of its width."""
        lo, hi = self._domains
        slack = np.where(self._soft[:, None], 1e-3 * np.nan_to_num(hi - lo, posinf=0.0), 0.0)
        return (lo - slack)[:, :, None], (hi + slack)[:, :, None]

    def _outside(self, X) -> np.ndarray:
        """(4, K) True where a contact point lies outside its surface's domain (a plane's
        plate: by more than 1e-3 of its width, 0.2 mm on the paper's plate)."""
        lo, hi = self._bounds
        uv = X[self._uv_rows].reshape(4, 2, -1)
        return ((uv < lo) | (uv > hi)).any(axis=1)

    @cached_property
    def _plate_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds (4, 2, 1) past which a contact is off its plate: a plane's
        plate widened by ``tolerances.plate_overhang``; unbounded elsewhere."""
        lo, hi = self._domains
        over = self.tolerances.plate_overhang
        soft = self._soft[:, None]
        lo = np.where(soft, lo - over, -np.inf)
        hi = np.where(soft, hi + over, np.inf)
        return lo[:, :, None], hi[:, :, None]

    def _off_plate(self, X) -> np.ndarray:
        """(4, K) True where a contact point lies off its plate by more than
        ``tolerances.plate_overhang`` (never with ``plate_overhang = inf``)."""
        lo, hi = self._plate_limits
        uv = X[self._uv_rows].reshape(4, 2, -1)
        return ((uv < lo) | (uv > hi)).any(axis=1)

    def _plate_message(self, x, i: int, when: str) -> str:
        """One line: which coordinate of contact ``i`` is off its plate, by how much."""
        uv = x[self._uv_rows].reshape(4, 2)[i]
        lo, hi = self._domains
        over = np.maximum(lo[i] - uv, uv - hi[i])  # > 0 past an edge
        j = int(np.argmax(over))
        name = _UV_NAMES[2 * i + j]
        edge = lo[i, j] if uv[j] < lo[i, j] else hi[i, j]
        tol = self.tolerances.plate_overhang
        return (
            f"contact {_CONTACT_POINTS[i]} {when}: {name} = {uv[j]:.4g} m is "
            f"{1e3 * over[j]:.3g} mm past the plate's edge {name} = {edge:+.4g} m (more than "
            f"checks.plate_overhang = {tol:g} m); a contact off its effector is a lost "
            f"grasp. Keep the contacts on the plate (plan with a margin, plan.edge_margin; a "
            f"gentler reference; a larger model.plate_size), or let the run go on with a "
            f"warning: checks.plate_overhang = 1 (Tolerances(plate_overhang=math.inf))."
        )

    def _warn_soft(self, X, t, when: str | None = None, outside=None) -> None:
        """Log (once per contact and run) a contact past a plane's plate; record it.
        ``outside``: :meth:`_outside` of ``X`` if already evaluated."""
        out = (self._outside(X) if outside is None else outside) & self._soft[:, None]
        if not out.any():
            return
        for i in np.nonzero(out.any(axis=1))[0]:
            if any(e["contact"] == _CONTACT_POINTS[i] for e in self.events):
                continue
            k = int(np.argmax(out[i]))
            msg = self._domain_message(X[:, k], i, when or f"left at t = {t[k]:.4g} s")
            log.warning("%s The model continues the plane beyond it.", msg.split(" Keep")[0])
            self.events.append(
                {"contact": _CONTACT_POINTS[i], "t": float(t[k]), "event": "left the plate"}
            )

    def _domain_message(self, x, i: int, when: str) -> str:
        u = x[self._uv_rows].reshape(4, 2)[i]
        srf = (self.system.effector1, self.system.obj, self.system.effector2, self.system.obj)[i]
        hint = (
            " (a plane effector's domain is its plate's face: model.plate_size / paper_system's "
            "plate)"
            if self._soft[i]
            else ""
        )
        return (
            f"contact coordinates {_CONTACT_POINTS[i]} {when}: (u, v) = ({u[0]:.4g}, "
            f"{u[1]:.4g}) is outside the domain {srf.domain} of its surface{hint}. Keep the "
            f"contact on the surface (or give the surface a larger domain)."
        )

    def _mapped(self, K: int):
        if K not in self._maps:
            if len(self._maps) > 16:  # chunk lengths vary only at a run's end
                self._maps.clear()
            # buffer(): no conversions
            self._maps[K] = DirectFunction(self.function.map(K)).matrices
        return self._maps[K]

    def _rows(self, X) -> np.ndarray:
        """The check rows (17 + the arms' measures, K) of the states ``X`` (nx, K)."""
        K = X.shape[1]
        fn = self._mapped(K) if self.evaluate is None else self.evaluate("state_checks", K)
        return fn(X)[0].reshape(-1, K)

    def _condition(self, x) -> float | None:
        """cond(Lg Lf h) at ``x`` from the simulator's (compiled) ``decoupling``; None:
        the tracker evaluates it."""
        return self._conditions(np.asarray(x, float).reshape(self._nx, 1))[0]

    def _conditions(self, X) -> list[float | None]:
        """cond(Lg Lf h) at each column of ``X`` (nx, m), or a bound on it far below the
        tracker's ``cond_warn`` (where the check decides nothing): one mapped evaluation
        of the simulator's (compiled) ``decoupling``, then :func:`_condition_bounds` and
        an SVD of the matrices it does not clear; None each: the tracker evaluates it."""
        m = X.shape[1]
        if self.evaluate is None:
            return [None] * m
        ny = self.tracker.layout.ny
        D = self.evaluate("decoupling", m)(X)[0].reshape(ny, m, -1).transpose(1, 0, 2)
        out = _condition_bounds(D, COND_CLEAR * self.tracker.cond_warn)
        todo = np.nonzero(np.isnan(out))[0]
        if todo.size:
            sv = np.linalg.svd(D[todo], compute_uv=False)
            with np.errstate(divide="ignore", invalid="ignore"):
                exact = np.where(sv[:, -1] > 0, sv[:, 0] / sv[:, -1], math.inf)
            out[todo] = np.where(np.isnan(exact), math.inf, exact)  # non-finite D: inf
        return out.tolist()

    def reset(self) -> None:
        self.max_seen = dict.fromkeys(RESIDUALS, 0.0)
        self.events = []

    # ---------------------------------------------------------------- before the run
    def check_grasp(self, x0) -> None:
        """Refuse a state where squeezing along the contacts' line fails to compress one."""
        x0 = np.asarray(x0, float)
        off = self._off_plate(x0[:, None])[:, 0]
        if off.any():
            raise ValueError(
                self._plate_message(
                    x0, int(np.argmax(off)), "is off its plate at the initial state"
                )
            )
        self._warn_soft(x0[:, None], [0.0], "at the initial state")
        outside = self._outside(x0[:, None])[:, 0] & ~self._soft
        if outside.any():
            raise ValueError(
                self._domain_message(x0, int(np.argmax(outside)), "at the initial state")
            )
        c = np.ravel(np.array(self.function(x0)))
        Lx = self.system.layout.x
        q, U = x0[Lx["q"]], x0[Lx["U"]]
        p = [np.ravel(np.array(self._contact_point(q, U)[k])) for k in range(2)]
        if np.linalg.norm(p[1] - p[0]) < 1e-9 * (1 + np.linalg.norm(p[0])):
            raise ValueError(
                f"at the initial state both contacts are at the same point of the object "
                f"({p[0].round(6).tolist()} m): choose contact coordinates on opposite sides"
            )
        for k in range(2):
            if not c[_SQUEEZE + k] > SQUEEZE_MIN:
                raise ValueError(
                    f"at the initial state, pushing the effectors towards each other does not "
                    f"press on contact {k + 1}: the object's outward normal there must point "
                    f"away from the other contact (cosine {c[_SQUEEZE + k]:+.3g}, must be > 0). "
                    f"Either the object surface's normal points into the body (check "
                    f"flip_normal and the chart's domain: n = x_u x x_v / |.| must point out "
                    f"of the object, e.g. u in (0, pi) on a sphere) or both contacts are on the "
                    f"same side of the object."
                )

    @cached_property
    def _contact_point(self) -> ca.Function:
        L = self.system.layout
        q, U = ca.SX.sym("q", L.nq), ca.SX.sym("U", L.nU)
        geo = [self.system.contact_frames(q, U, k) for k in range(2)]
        return ca.Function("contact_points", [q, U], [geo[0].p_obj, geo[1].p_obj])

    # ---------------------------------------------------------------- during the run
    def check(self, X, t, prev=None, ends=None) -> None:
        """Check every column of ``X`` (nx, K) at times ``t`` (K,); raise at the first
        failure. ``prev``: the state before ``X[:, 0]`` (an arm's step across a singularity
        is seen against it). ``ends``: the columns that end a chunk, where the decoupling
        matrix is checked too (default: the last); a batch of chunks is checked as each
        chunk on its own would be, in order, with the same result."""
        X = np.asarray(X, float).reshape(self._nx, -1)
        t = np.atleast_1d(np.asarray(t, float))
        K = X.shape[1]
        finite = np.all(np.isfinite(X), axis=0)
        n_ok = K if finite.all() else int(np.argmin(finite))
        ends = [K - 1] if ends is None else [int(e) for e in ends]
        if n_ok:
            # a chunk that diverges has its decoupling checked at its last finite state
            fin = [e for e in ends if e < n_ok]
            if n_ok < K and (not fin or fin[-1] != n_ok - 1):
                fin.append(n_ok - 1)
            self._check_finite(X[:, :n_ok], t[:n_ok], prev, fin)
        if n_ok < X.shape[1]:
            hint = "".join(self._arm_hints(X[:, n_ok - 1])) if n_ok else ""
            raise SimulationError(
                f"simulation diverged (non-finite state) by t = {t[n_ok]:.4g} s{hint}"
            )

    def _arm_hints(self, x):
        sys_ = self.system
        sm = sys_.singularity_measures(x)
        for k, names in enumerate(sys_.arm_measure_names):
            values = np.ravel(np.array(sm[3 + k]))
            text = ", ".join(f"{n} {v:.3g}" for n, v in zip(names, values, strict=True))
            yield f"; just before, arm {k + 1} had {text}"

    @cached_property
    def _nx(self) -> int:
        return self.system.layout.nx

    @cached_property
    def _arm_sizes(self) -> tuple[int, int]:
        return tuple(len(names) for names in self.system.arm_measure_names)

    @cached_property
    def _arm_blocks(self) -> tuple[slice, slice]:
        Lx = self.system.layout.x
        return Lx["arm1"], Lx["arm2"]

    def _arm_failures(self, X, t, prev, C) -> tuple[int, str] | None:
        """The earliest arm failure (:meth:`Arm.check_path`: a singularity, a joint limit,
        a step across a singularity) as ``(index, message)``, or None. ``C``: the check
        rows of ``X`` (the arms' measures from row ``_ARMS`` on)."""
        first, row = None, _ARMS
        for k, arm in enumerate(self.system.arms):
            blk = self._arm_blocks[k]
            n = self._arm_sizes[k]
            measures, row = C[row : row + n].T, row + n
            try:
                arm.check_path(X[blk, :].T, measures, t, None if prev is None else prev[blk])
            except ValueError as err:
                i = getattr(err, "index", None) or 0
                if first is None or i < first[0]:
                    first = (i, f"arm {k + 1}: {err}")
        return first

    @cached_property
    def _limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(10, 1) tolerances of the residual rows and (5, 1) minima of chart and pitch."""
        tol = self.tolerances
        upper = np.repeat([getattr(tol, n) for n in RESIDUALS], 2)[:, None]
        lower = np.array([CHART_MIN] * 4 + [PITCH_MIN])[:, None]
        return upper, lower

    def _check_finite(self, X, t, prev=None, ends=None) -> None:
        """Check the finite states ``X`` and the decoupling at ``ends`` (default the last
        state): all at once when nothing fails, else chunk by chunk (the states of a
        chunk, then its last state's decoupling) for the first failure."""
        ends = [X.shape[1] - 1] if ends is None else ends
        C = self._rows(X)
        outside = self._outside(X)
        off = self._off_plate(X)
        peaks = C[:10].reshape(5, -1).max(axis=1)  # per residual, both contacts
        for n, v in zip(RESIDUALS, peaks.tolist(), strict=True):
            self.max_seen[n] = max(self.max_seen.get(n, 0.0), v)
        upper, lower = self._limits
        fine = (
            not (C[:10] > upper).any()
            and not (C[10:15] < lower).any()
            and not (C[_SQUEEZE : _SQUEEZE + 2] <= SQUEEZE_MIN).any()
            and not outside.any()
            and not off.any()
        )
        conds = self._conditions(X[:, ends])
        if fine and self._arm_failures(X, t, prev, C) is None:
            for e, c in zip(ends, conds, strict=True):
                self._check_decoupling(X[:, e], t[e], c)
            return
        start = 0
        for e, c in zip(ends, conds, strict=True):  # the earliest failure, named
            seg = slice(start, e + 1)
            before = prev if start == 0 else X[:, start - 1]
            self._diagnose(X[:, seg], t[seg], C[:, seg], outside[:, seg], before, off[:, seg])
            self._check_decoupling(X[:, e], t[e], c)
            start = e + 1
        if start < X.shape[1]:
            rest, before = slice(start, None), prev if start == 0 else X[:, start - 1]
            self._diagnose(X[:, rest], t[rest], C[:, rest], outside[:, rest], before, off[:, rest])

    def _check_decoupling(self, x, tk: float, cond: float | None) -> None:
        try:
            self.tracker.check_decoupling(x, tk, cond=cond)
        except ValueError as err:
            raise SimulationError(str(err)) from None

    def _diagnose(self, X, t, C, outside, prev, off=None) -> None:
        """Raise at the earliest state of ``X`` that fails a check (rows ``C``); only warn
        for a contact past a plane's plate by less than ``plate_overhang``. ``off``:
        :meth:`_off_plate` of ``X`` if already evaluated."""
        off = self._off_plate(X) if off is None else off
        tol = self.tolerances
        K = X.shape[1]
        res = {n: C[2 * i : 2 * i + 2] for i, n in enumerate(RESIDUALS)}
        chart, pitch, squeeze = C[_CHART], C[_PITCH], C[_SQUEEZE : _SQUEEZE + 2]
        bad = {
            "chart": (chart < CHART_MIN).any(axis=0),
            "pitch": (pitch < PITCH_MIN).any(axis=0),
            "squeeze": (squeeze <= SQUEEZE_MIN).any(axis=0),
            "residual": np.zeros(K, bool),
            "domain": (outside & ~self._soft[:, None]).any(axis=0),
            "plate": off.any(axis=0),
        }
        for n in RESIDUALS:
            bad["residual"] |= (res[n] > getattr(tol, n)).any(axis=0)
        # a contact that goes off its plate by more than plate_overhang is an error below
        self._warn_soft(X, t, outside=outside & ~off.any(axis=1)[:, None])
        arm = self._arm_failures(X, t, prev, C)
        firsts = [int(np.argmax(b)) for b in bad.values() if b.any()]
        if arm is not None:
            firsts.append(arm[0])
        if firsts:
            k = min(firsts)
            if bad["chart"][k]:
                i = int(np.argmin(chart[:, k]))
                raise SimulationError(
                    f"contact coordinates {_CONTACT_POINTS[i]} reached a singular point of "
                    f"their chart at t = {t[k]:.4g} s (regularity {chart[i, k]:.2g}); e.g. a "
                    f"sphere pole. Keep the reference away from it or use another chart."
                )
            if res["normal"][:, k].max() > max(NORMAL_FLIP, tol.normal):
                raise SimulationError(
                    f"contact normals stopped being opposed at t = {t[k]:.4g} s (residual "
                    f"{res['normal'][:, k].max():.2g}): a contact passed through a singular "
                    f"point of its chart (e.g. over a sphere pole, where the chart's normal "
                    f"flips). Keep the reference away from it or use another chart."
                )
            if arm is not None and arm[0] == k:
                raise SimulationError(arm[1])
            if bad["pitch"][k]:
                raise SimulationError(
                    f"object reached pitch +-pi/2 (roll-pitch-yaw singularity) at t = {t[k]:.4g} s"
                )
            if bad["domain"][k]:
                i = int(np.argmax(self._outside(X[:, k : k + 1])[:, 0] & ~self._soft))
                raise SimulationError(self._domain_message(X[:, k], i, f"left at t = {t[k]:.4g} s"))
            if bad["plate"][k]:
                i = int(np.argmax(off[:, k]))
                raise SimulationError(
                    self._plate_message(X[:, k], i, f"went off its plate at t = {t[k]:.4g} s")
                )
            if bad["residual"][k]:
                raise SimulationError(self._residual_message(X[:, k], t[k], res, k))
            c = int(np.argmin(squeeze[:, k]))
            raise SimulationError(
                f"at t = {t[k]:.4g} s pushing the effectors towards each other stopped "
                f"pressing on contact {c + 1} (compression {squeeze[c, k]:.3g} per N of "
                f"squeeze): the contacts rolled to where the law's squeeze cannot hold the "
                f"object. Keep the contacts on opposite sides of the object."
            )

    def _residual_message(self, x, tk, res, k) -> str:
        tol = self.tolerances
        over = {n: res[n][:, k] / getattr(tol, n) for n in RESIDUALS}
        worst = max(RESIDUALS, key=lambda n: over[n].max())
        c = int(np.argmax(over[worst]))
        unit = f" {_UNITS[worst]}" if _UNITS[worst] else ""
        also = [n for n in RESIDUALS if n != worst and over[n].max() > 1]
        more = f"; also over tolerance: {', '.join(also)}" if also else ""
        return (
            f"contact constraints violated at t = {tk:.4g} s: {worst} ({_WHAT[worst]}) at "
            f"contact {c + 1} is {res[worst][c, k]:.3g}{unit} > {getattr(tol, worst):g}"
            f"{unit} (checks.{worst}){more}. Likely cause: {self.likely_cause(x)}."
        )

    def _fast_motion(self, x) -> str:
        """What moves more than FAST_STEP per step at ``x`` ('' if nothing does)."""
        sys_, dt = self.system, self.dt
        L = sys_.layout
        q, U, nu = x[L.x["q"]], x[L.x["U"]], x[L.x["nu"]]
        qd = np.array(sys_.S1(q, U)) @ nu
        Ud = np.array(sys_.S2(q, U)) @ nu
        worst = []
        bodies = [("effector 1", 1), ("the object", None), ("effector 2", 2)]
        for label, k in bodies:
            if k is None:
                P, Pd = q[L.q["Phi2"]], qd[L.q["Phi2"]]
                w = float(np.linalg.norm(np.array(W_rpy(ca.DM(P))) @ Pd))
            else:
                arm, blk = sys_.arms[k - 1], L.q[f"arm{k}"]
                wv = arm.effector_twist(ca.DM(q[blk]), ca.DM(qd[blk]))[1]
                w = float(np.linalg.norm(np.array(ca.evalf(wv))))
            worst.append((w * dt, f"{label} turns {w * dt:.2g} rad per step ({w:.3g} rad/s)"))
        for label in ("U1", "U2", "U3", "U4"):
            r = float(np.linalg.norm(Ud[L.U[label]]))
            worst.append((r * dt, f"contact coordinates {label} move {r * dt:.2g} per step"))
        worst.sort(key=lambda a: -a[0])
        return " and ".join(m for v, m in worst[:2] if v > FAST_STEP)

    def likely_cause(self, x) -> str:
        """Why a state drifted off the constraints (best guess from the numbers)."""
        dt = self.dt
        info = self.rk4_info
        if info is not None:
            zoh = info.get("step") == "control period"
            limit = self.tolerances.zoh_error_warn if zoh else self.tolerances.rk4_error_warn
            if info["error"] > limit:
                what = "control period" if zoh else "time step dt ="
                return (
                    f"the {what} {dt:g} s is too large for the gains (|lambda| dt = "
                    f"{info['lambda_dt']:.3g}, error estimate {info['error']:.2g} on the "
                    f"designed error dynamics): use {'a period' if zoh else 'dt'} <= "
                    f"{info['dt_accurate']:.2g} s or a longer settling time"
                )
        causes = []
        fast = self._fast_motion(x)
        if fast:
            causes.append(
                f"a motion too fast for the step dt = {dt:g} s: {fast}, e.g. from an initial "
                f"state far from the reference, a large step in it, or a small body rolling "
                f"far; use a smaller dt or a smoother reference"
            )
        chart = np.ravel(np.array(self.function(x)))[_CHART]
        i = int(np.argmin(chart))
        if chart[i] < 0.05:
            causes.append(
                f"contact coordinates {_CONTACT_POINTS[i]} are near a singular point of "
                f"their chart (regularity {chart[i]:.2g})"
            )
        if not causes:
            if info is None:
                causes.append(
                    "integration error of the adaptive integrator (tighten its tolerances) "
                    "or a motion through a badly conditioned state"
                )
            else:
                causes.append(
                    "integration drift (RK4 does not project the state onto the "
                    "constraints); use a smaller dt or method='cvodes'"
                )
        return "; or ".join(causes)
