"""Checks on every state of a closed-loop run, and the error a failed run raises.

:meth:`RunChecks.check` takes a chunk of states (38, K), however produced (the RK4
rollout Function -- the simulator's or a compiled one --, CVODES, a plant other than the
model), evaluates one mapped ``casadi.Function`` on all of them -- the consistency
residuals of :attr:`TwoArmSystem.residuals` per contact (gap, normal, psi, slip, spin),
the chart regularity of the four contact points, the bodies' ``|cos(pitch)|`` and the
squeeze's compression of each contact -- plus the surfaces' domains and a joint arm's
singularity measures, and raises :class:`SimulationError` at the *earliest* state that
fails, naming the time, the quantity, its value, the tolerance and the likely cause (time
step too large for the gains, a motion too fast for the step, a chart singularity,
integration drift). A contact past a plane effector's plate (its domain) only warns.

:meth:`RunChecks.check_grasp` refuses an initial state where squeezing along the line
between the contacts does not press on both (an object normal that points into the body
fails here), both contacts at one point, or a contact outside its surface's domain.
The checks of the input before a run are in :mod:`casroll.preflight`.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from functools import cached_property

import casadi as ca
import numpy as np

from casroll.codegen.loader import DirectFunction
from casroll.control import Tracker
from casroll.defaults import DEFAULTS
from casroll.preflight import finite_positive
from casroll.rigid import W_rpy
from casroll.solids import builtin_kind
from casroll.system import NX, TwoArmSystem

__all__ = ["CHART_MIN", "PITCH_MIN", "RunChecks", "SimulationError", "Tolerances"]

log = logging.getLogger(__name__)

#: A contact whose chart regularity measure falls below this stops the simulation.
CHART_MIN = 1e-3
#: ``|cos(pitch)|`` of a body below this stops the simulation (roll-pitch-yaw singularity).
PITCH_MIN = 1e-3
#: |sin| of a joint arm's elbow or wrist angle below this stops the simulation.
ARM_MIN = 2e-2
#: A normal residual above this means a chart's normal flipped (a contact crossed a pole).
NORMAL_FLIP = 1e-3
#: The squeeze must compress each contact by at least this (N per N of squeeze).
SQUEEZE_MIN = 1e-3
#: A body turning, or a contact coordinate moving, more than this per step [rad, chart
#: units] is named as a likely cause of a residual failure (a motion too fast for dt).
FAST_STEP = 0.02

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
#: Rows of the state holding U1, U2, U3, U4 (two each).
_U_ROWS = np.array([18, 19, 20, 21, 23, 24, 25, 26])
_CONTACT_POINTS = (
    "U1 (effector 1)",
    "U2 (object, contact 1)",
    "U3 (effector 2)",
    "U4 (object, contact 2)",
)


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
    error dynamics (:func:`casroll.preflight.rk4_error`) above which the run warns;
    ``zoh_error_warn``: the same for sampled-data control
    (:func:`casroll.preflight.zoh_gain_check`).
    """

    gap: float = _CHECKS["gap"]
    normal: float = _CHECKS["normal"]
    psi: float = _CHECKS["psi"]
    slip: float = _CHECKS["slip"]
    spin: float = _CHECKS["spin"]
    rk4_error_warn: float = _CHECKS["rk4_error_warn"]
    zoh_error_warn: float = _CHECKS["zoh_error_warn"]

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(
                self, f.name, finite_positive(f"tolerance {f.name}", getattr(self, f.name))
            )

    def as_dict(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


# ---------------------------------------------------------------------- state checks
def _squeeze_rows(system: TwoArmSystem, x) -> list:
    """The squeeze's compression of each contact (2): the object's outward normal there
    against the direction away from the other contact."""
    q, U = x[0:18], x[18:28]
    geo = [system._contact_geometry(q, U, k) for k in range(2)]
    d = geo[1]["p_obj"] - geo[0]["p_obj"]
    d = d / ca.norm_2(d)
    return [-ca.dot(geo[0]["C_obj"][:, 2], d), ca.dot(geo[1]["C_obj"][:, 2], d)]


def _state_check_function(system: TwoArmSystem) -> ca.Function:
    """``x -> c`` (19): per-contact residual norms (2 each of gap, normal, psi, slip, spin),
    chart regularity (4), ``|cos(pitch)|`` of the three bodies (3) and the squeeze's
    compression of each contact (2)."""
    x = ca.SX.sym("x", NX)
    gap, nrm, psi, slip, spin = system.residuals(x)
    rows = []
    for r, n in ((gap, 3), (nrm, 3), (psi, 2), (slip, 3)):
        rows += [ca.norm_2(r[0:n]), ca.norm_2(r[n : 2 * n])]
    rows += [ca.fabs(spin[0]), ca.fabs(spin[1])]
    chart, pitch, _ = system.singularity_measures(x)
    return ca.Function(
        f"{system.name}_state_checks",
        [x],
        [ca.vertcat(*rows, chart, pitch, *_squeeze_rows(system, x))],
        ["x"],
        ["checks"],
    )


def _rows_from(res: list, sm: list, squeeze: np.ndarray) -> np.ndarray:
    """The 19 rows of :func:`_state_check_function` from the outputs of
    ``TwoArmSystem.residuals`` and ``singularity_measures`` (K columns each)."""
    gap, nrm, psi, slip, spin = (np.asarray(a, float) for a in res)
    rows = []
    for r, n in ((gap, 3), (nrm, 3), (psi, 2), (slip, 3)):
        rows += [np.linalg.norm(r[0:n], axis=0), np.linalg.norm(r[n : 2 * n], axis=0)]
    rows += [np.abs(spin[0]), np.abs(spin[1])]
    return np.vstack([*rows, np.asarray(sm[0], float), np.asarray(sm[1], float), squeeze])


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
    #: ``evaluate(role, K)``: the simulator's mapped ``residuals`` and
    #: ``singularity_measures`` (compiled or SX, returning numpy arrays); ``None``: this
    #: object's own SX Function.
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
        """The per-state check Function ``x -> c`` (19)."""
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

    def _outside(self, X) -> np.ndarray:
        """(4, K) True where a contact point lies outside its surface's domain (a plane's
        plate: by more than 1e-3 of its width, 0.2 mm on the paper's plate)."""
        lo, hi = self._domains
        slack = np.where(self._soft[:, None], 1e-3 * np.nan_to_num(hi - lo, posinf=0.0), 0.0)
        uv = X[_U_ROWS].reshape(4, 2, -1)
        lo, hi = (lo - slack)[:, :, None], (hi + slack)[:, :, None]
        return ((uv < lo) | (uv > hi)).any(axis=1)

    def _warn_soft(self, X, t, when: str | None = None) -> None:
        """Log (once per contact and run) a contact past a plane's plate; record it."""
        out = self._outside(X) & self._soft[:, None]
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
        u = x[_U_ROWS].reshape(4, 2)[i]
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

    @cached_property
    def _squeeze_function(self) -> ca.Function:
        x = ca.SX.sym("x", NX)
        return ca.Function(
            f"{self.system.name}_squeeze", [x], [ca.vertcat(*_squeeze_rows(self.system, x))]
        )

    def _mapped(self, key: str, K: int) -> ca.Function:
        if (key, K) not in self._maps:
            if len(self._maps) > 16:  # chunk lengths vary only at a run's end
                self._maps.clear()
            fn = self.function if key == "all" else self._squeeze_function
            self._maps[key, K] = DirectFunction(fn.map(K)).matrices  # buffer(): no conversions
        return self._maps[key, K]

    def _rows(self, X) -> np.ndarray:
        """The 19 check rows (19, K) of the states ``X`` (38, K)."""
        K = X.shape[1]
        if self.evaluate is None:
            return self._mapped("all", K)(X)[0].reshape(-1, K)
        res = self.evaluate("residuals", K)(X)
        sm = self.evaluate("singularity_measures", K)(X)
        squeeze = self._mapped("squeeze", K)(X)[0].reshape(2, K)
        return _rows_from(res, sm, squeeze)

    def reset(self) -> None:
        self.max_seen = dict.fromkeys(RESIDUALS, 0.0)
        self.events = []

    # ---------------------------------------------------------------- before the run
    def check_grasp(self, x0) -> None:
        """Refuse a state where squeezing along the contacts' line fails to compress one."""
        x0 = np.asarray(x0, float)
        self._warn_soft(x0[:, None], [0.0], "at the initial state")
        outside = self._outside(x0[:, None])[:, 0] & ~self._soft
        if outside.any():
            raise ValueError(
                self._domain_message(x0, int(np.argmax(outside)), "at the initial state")
            )
        c = np.ravel(np.array(self.function(x0)))
        q, U = x0[0:18], x0[18:28]
        p = [np.ravel(np.array(self._contact_point(q, U)[k])) for k in range(2)]
        if np.linalg.norm(p[1] - p[0]) < 1e-9 * (1 + np.linalg.norm(p[0])):
            raise ValueError(
                f"at the initial state both contacts are at the same point of the object "
                f"({p[0].round(6).tolist()} m): choose contact coordinates on opposite sides"
            )
        for k in range(2):
            if not c[17 + k] > SQUEEZE_MIN:
                raise ValueError(
                    f"at the initial state, pushing the effectors towards each other does not "
                    f"press on contact {k + 1}: the object's outward normal there must point "
                    f"away from the other contact (cosine {c[17 + k]:+.3g}, must be > 0). "
                    f"Either the object surface's normal points into the body (check "
                    f"flip_normal and the chart's domain: n = x_u x x_v / |.| must point out "
                    f"of the object, e.g. u in (0, pi) on a sphere) or both contacts are on the "
                    f"same side of the object."
                )

    @cached_property
    def _contact_point(self) -> ca.Function:
        q, U = ca.SX.sym("q", 18), ca.SX.sym("U", 10)
        geo = [self.system._contact_geometry(q, U, k) for k in range(2)]
        return ca.Function("contact_points", [q, U], [geo[0]["p_obj"], geo[1]["p_obj"]])

    # ---------------------------------------------------------------- during the run
    def check(self, X, t) -> None:
        """Check every column of ``X`` (38, K) at times ``t`` (K,); raise at the first failure."""
        X = np.asarray(X, float).reshape(NX, -1)
        t = np.atleast_1d(np.asarray(t, float))
        finite = np.all(np.isfinite(X), axis=0)
        n_ok = X.shape[1] if finite.all() else int(np.argmin(finite))
        if n_ok:
            self._check_finite(X[:, :n_ok], t[:n_ok])
        if n_ok < X.shape[1]:
            hint = "".join(self._arm_hints(X[:, n_ok - 1])) if n_ok else ""
            raise SimulationError(
                f"simulation diverged (non-finite state) by t = {t[n_ok]:.4g} s{hint}"
            )

    def _arm_hints(self, x):
        for arm, o, label in ((self.system.arm1, 0, "arm 1"), (self.system.arm2, 12, "arm 2")):
            measures = getattr(arm, "singularity_measures", None)
            if measures is not None:
                reach, sin3, sin5, _ = (float(m) for m in measures(x[o : o + 3], x[o + 3 : o + 6]))
                yield (
                    f"; just before, {label} had reach margin {reach:.3g} m, |sin theta3| "
                    f"{sin3:.3g} (elbow), |sin theta5| {sin5:.3g} (wrist)"
                )

    def _arm_failures(self, X, t) -> tuple[int, str] | None:
        sys_ = self.system
        K = X.shape[1]
        first = None
        for arm, o, label in ((sys_.arm1, 0, "arm 1"), (sys_.arm2, 12, "arm 2")):
            measures = getattr(arm, "singularity_measures", None)  # e.g. a JointArm
            if measures is None:
                continue
            reach, sin3, sin5, _ = (
                np.ravel(np.array(m)) for m in measures.map(K)(X[o : o + 3], X[o + 3 : o + 6])
            )
            for values, what, lim in (
                (reach, "is out of reach", 0.0),
                (sin3, "reached its elbow singularity", ARM_MIN),
                (sin5, "reached its wrist singularity", ARM_MIN),
            ):
                bad = np.nonzero(values < lim)[0]
                if bad.size and (first is None or bad[0] < first[0]):
                    first = (int(bad[0]), f"{label} {what} at t = {t[bad[0]]:.4g} s")
        return first

    def _check_finite(self, X, t) -> None:
        tol = self.tolerances
        K = X.shape[1]
        C = self._rows(X)
        res = {n: C[2 * i : 2 * i + 2] for i, n in enumerate(RESIDUALS)}
        chart, pitch, squeeze = C[10:14], C[14:17], C[17:19]
        for n in RESIDUALS:
            self.max_seen[n] = max(self.max_seen.get(n, 0.0), float(res[n].max()))
        bad = {
            "chart": (chart < CHART_MIN).any(axis=0),
            "pitch": (pitch < PITCH_MIN).any(axis=0),
            "squeeze": (squeeze <= SQUEEZE_MIN).any(axis=0),
            "residual": np.zeros(K, bool),
            "domain": (self._outside(X) & ~self._soft[:, None]).any(axis=0),
        }
        for n in RESIDUALS:
            bad["residual"] |= (res[n] > getattr(tol, n)).any(axis=0)
        self._warn_soft(X, t)
        arm = self._arm_failures(X, t)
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
            if res["normal"][:, k].max() > NORMAL_FLIP:
                raise SimulationError(
                    f"contact normals stopped being opposed at t = {t[k]:.4g} s (residual "
                    f"{res['normal'][:, k].max():.2g}): a contact passed through a singular "
                    f"point of its chart (e.g. over a sphere pole, where the chart's normal "
                    f"flips). Keep the reference away from it or use another chart."
                )
            if arm is not None and arm[0] == k:
                raise SimulationError(arm[1])
            if bad["pitch"][k]:
                b = int(np.argmin(pitch[:, k]))
                label = ("effector 1", "object", "effector 2")[b]
                raise SimulationError(
                    f"{label} reached pitch +-pi/2 (roll-pitch-yaw singularity) at t = {t[k]:.4g} s"
                )
            if bad["domain"][k]:
                i = int(np.argmax(self._outside(X[:, k : k + 1])[:, 0] & ~self._soft))
                raise SimulationError(self._domain_message(X[:, k], i, f"left at t = {t[k]:.4g} s"))
            if bad["residual"][k]:
                raise SimulationError(self._residual_message(X[:, k], t[k], res, k))
            c = int(np.argmin(squeeze[:, k]))
            raise SimulationError(
                f"at t = {t[k]:.4g} s pushing the effectors towards each other stopped "
                f"pressing on contact {c + 1} (compression {squeeze[c, k]:.3g} per N of "
                f"squeeze): the contacts rolled to where the law's squeeze cannot hold the "
                f"object. Keep the contacts on opposite sides of the object."
            )
        try:
            self.tracker.check_decoupling(X[:, -1], t[-1])
        except ValueError as err:
            raise SimulationError(str(err)) from None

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
        q, U, nu = x[0:18], x[18:28], x[28:38]
        qd = np.array(sys_.S1(q, U)) @ nu
        Ud = np.array(sys_.S2(q, U)) @ nu
        worst = []
        for b, label in enumerate(("effector 1", "the object", "effector 2")):
            P, Pd = q[6 * b + 3 : 6 * b + 6], qd[6 * b + 3 : 6 * b + 6]
            w = float(np.linalg.norm(np.array(W_rpy(ca.DM(P))) @ Pd))
            worst.append((w * dt, f"{label} turns {w * dt:.2g} rad per step ({w:.3g} rad/s)"))
        for i, label in ((0, "U1"), (2, "U2"), (5, "U3"), (7, "U4")):
            r = float(np.linalg.norm(Ud[i : i + 2]))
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
        chart = np.ravel(np.array(self.function(x)))[10:14]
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
