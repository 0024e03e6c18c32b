"""Closed-loop simulation of a K-contact system under its law (:mod:`casroll.control.multi_law`).

Fixed-step classical RK4 of the closed loop ``x' = xdot(x, tau(x, yd(t)))`` (the system's
own ``xdot`` at the law's torques, the law re-evaluated at every stage with the reference
at the stage time). The reference is a ``casadi.Function`` ``t -> (yd, yd_dot, yd_ddot)``
(:func:`reference_function` makes one from an SX expression of ``t``, its derivatives by
automatic differentiation). One RK4 step is one ``casadi.Function`` (MX: the law's QP
inside), called once per step.

Every state is checked, as :mod:`casroll.sim.checks` does for two contacts: the
per-contact norms of the consistency residuals (gap, normal, psi, slip, spin of
:attr:`MultiContactSystem.residuals <casroll.model.multi.MultiContactSystem.residuals>`)
against :class:`~casroll.sim.checks.Tolerances` (today's defaults), the object's pitch
away from the roll-pitch-yaw singularity and a finite state; a failure raises
:class:`~casroll.sim.checks.SimulationError` naming the time, the quantity and the contact.
The law's ``cone_ok`` is recorded; :attr:`MultiSimResult.cone_use` gives each contact's
use of its true friction cone from the plant's own contact forces.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from casroll.control.multi_law import MultiTracker
from casroll.model.multi import lambda_vector
from casroll.model.rigid import PITCH_LIMIT
from casroll.sim.checks import SimulationError, Tolerances

__all__ = ["MultiSimResult", "MultiSimulator", "reference_function"]

#: The residuals checked at every state, in the order of ``MultiContactSystem.residuals``.
RESIDUALS = ("gap", "normal", "psi", "slip", "spin")
#: Rows of each residual per contact.
_ROWS = {"gap": 3, "normal": 3, "psi": 2, "slip": 3, "spin": 1}


def reference_function(name: str, ny: int, expr: Callable[[ca.SX], ca.SX]) -> ca.Function:
    """``t -> (yd, yd_dot, yd_ddot)`` from ``expr(t)`` (an SX ``ny``-vector of the SX time
    ``t``), the derivatives by automatic differentiation."""
    t = ca.SX.sym("t")
    y = ca.vec(expr(t))
    if y.shape != (ny, 1):
        raise ValueError(f"reference_function: expr(t) must have {ny} components, got {y.shape}")
    y1 = ca.jacobian(y, t)
    y2 = ca.jacobian(y1, t)
    return ca.Function(name, [t], [y, y1, y2], ["t"], ["yd", "yd_dot", "yd_ddot"])


@dataclass(frozen=True)
class MultiSimResult:
    """The output of :meth:`MultiSimulator.run` on the kept steps.

    ``t`` (n), ``x`` (n, nx), ``y`` and ``y_ref`` (n, ny), ``tau`` (n, ntau), ``lam`` (n,
    4K) the law's contact forces, ``lam_plant`` (n, 4K) the plant's multipliers at the
    law's torques, ``cone_ok`` (n), ``residuals`` per name (n, K) the per-contact norms,
    ``meta`` the run's settings.
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    y_ref: np.ndarray
    tau: np.ndarray
    lam: np.ndarray
    lam_plant: np.ndarray
    cone_ok: np.ndarray
    residuals: dict
    meta: dict = field(default_factory=dict)

    @property
    def K(self) -> int:
        return self.lam.shape[1] // 4

    def cone_use(self, mu) -> np.ndarray:
        """``|Ft| / (mu fn)`` per kept step and contact (n, K) of the plant's forces
        (<= 1 inside the true cone; ``inf`` where a contact pulls)."""
        lam_v = lambda_vector(self.K)
        mu = np.broadcast_to(np.asarray(mu, float), (self.K,))
        out = np.empty((self.t.size, self.K))
        for k in range(self.K):
            ft = np.linalg.norm(self.lam_plant[:, lam_v[f"Ft{k + 1}"]], axis=1)
            fn = -self.lam_plant[:, lam_v.index(f"F{k + 1}z")]
            with np.errstate(divide="ignore", invalid="ignore"):
                out[:, k] = np.where(fn > 0, ft / (mu[k] * fn), np.inf)
        return out

    def normal_forces(self) -> np.ndarray:
        """``fn`` (n, K) of the plant's forces [N]."""
        lam_v = lambda_vector(self.K)
        return -self.lam_plant[:, [lam_v.index(f"F{k + 1}z") for k in range(self.K)]]


@dataclass(frozen=True, eq=False)
class MultiSimulator:
    """RK4 of a :class:`~casroll.control.multi_law.MultiTracker`'s closed loop (module
    docstring).

    Parameters
    ----------
    tracker : MultiTracker
    reference : casadi.Function
        ``t -> (yd, yd_dot, yd_ddot)`` (:func:`reference_function`).
    tolerances : Tolerances
        The residual tolerances checked at every state.
    """

    tracker: MultiTracker
    reference: ca.Function
    tolerances: Tolerances = field(default_factory=Tolerances)

    def __post_init__(self) -> None:
        if not isinstance(self.tracker, MultiTracker):
            raise TypeError(
                f"MultiSimulator: tracker must be a MultiTracker, got {type(self.tracker).__name__}"
            )
        ref = self.reference
        ny = self.tracker.ny
        if not isinstance(ref, ca.Function) or ref.n_in() != 1 or ref.n_out() != 3:
            raise ValueError(
                "MultiSimulator: reference must be a casadi.Function t -> (yd, yd_dot, "
                "yd_ddot); make one with reference_function"
            )
        if any(ref.size_out(i) != (ny, 1) for i in range(3)):
            raise ValueError(
                f"MultiSimulator: the reference's outputs must be {ny}-vectors (the outputs "
                f"of {self.tracker.output.name!r}), got {[ref.size_out(i) for i in range(3)]}"
            )

    @cached_property
    def step(self) -> ca.Function:
        """``(x, t, h, params) -> x_next``: one RK4 step of the closed loop."""
        L = self.tracker.system.layout
        x, t, h = ca.MX.sym("x", L.nx), ca.MX.sym("t"), ca.MX.sym("h")
        p = ca.MX.sym("params", self.tracker.params_vector.size)
        cl, ref = self.tracker.closed_loop, self.reference

        def f(xx, tt):
            return cl(xx, *ref(tt), p)

        k1 = f(x, t)
        k2 = f(x + 0.5 * h * k1, t + 0.5 * h)
        k3 = f(x + 0.5 * h * k2, t + 0.5 * h)
        k4 = f(x + h * k3, t + h)
        xn = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return ca.Function(
            f"{self.tracker.system.name}_rk4",
            [x, t, h, p],
            [xn],
            ["x", "t", "h", "params"],
            ["x_next"],
        )

    @cached_property
    def monitor(self) -> ca.Function:
        """``(x, t, params) -> (y, yd, tau, lambda, lambda_plant, cone_ok, res[5K], pitch)``."""
        tr = self.tracker
        sys_ = tr.system
        L = sys_.layout
        x, t = ca.MX.sym("x", L.nx), ca.MX.sym("t")
        p = ca.MX.sym("params", tr.params_vector.size)
        yd, yd1, yd2 = self.reference(t)
        tau, lam, ok = tr.law(x, yd, yd1, yd2, p)
        lam_plant = sys_.contact_forces(x, tau)[0]
        y = tr.output_fn(x)[0]
        res = sys_.residuals(x)
        K = sys_.K
        norms = []
        for name, r in zip(RESIDUALS, res, strict=True):
            n = _ROWS[name]
            norms += [ca.norm_2(r[k * n : (k + 1) * n]) for k in range(K)]
        pitch = ca.fabs(ca.cos(x[L.x.index("pitch2")]))
        return ca.Function(
            f"{sys_.name}_monitor",
            [x, t, p],
            [y, yd, tau, lam, lam_plant, ok, ca.vertcat(*norms), pitch],
        )

    def run(
        self, x0, t_final: float, dt: float = 1e-3, params=None, every: int = 1
    ) -> MultiSimResult:
        """Integrate from ``x0`` (checked: ``ValueError`` naming the cause) to ``t_final``
        [s] with the step ``dt`` [s]; keep every ``every``-th step and the last one.

        Raises
        ------
        ValueError
            Bad arguments or an inconsistent initial state.
        SimulationError
            A state beyond a tolerance, a roll-pitch-yaw singularity or a non-finite state
            (message: the time, the quantity, the contact).
        """
        tr = self.tracker
        sys_ = tr.system
        for name, v in (("t_final", t_final), ("dt", dt)):
            if (
                isinstance(v, bool)
                or not isinstance(v, (int, float))
                or not math.isfinite(v)
                or v <= 0
            ):
                raise ValueError(
                    f"MultiSimulator.run: {name} must be a finite number > 0 [s], got {v!r}"
                )
        if isinstance(every, bool) or not isinstance(every, int) or every < 1:
            raise ValueError(f"MultiSimulator.run: every must be an integer >= 1, got {every!r}")
        p = tr.params() if params is None else np.asarray(params, float).ravel()
        if p.shape != (tr.params_vector.size,):
            raise ValueError(
                f"MultiSimulator.run: params must have {tr.params_vector.size} entries "
                f"(MultiTracker.params), got {p.shape}"
            )
        x = np.asarray(x0, float).ravel()
        sys_.check_state(x)
        n = int(round(t_final / dt))
        if abs(n * dt - t_final) > 1e-9 * t_final or n < 1:
            raise ValueError(
                f"MultiSimulator.run: t_final = {t_final:g} s is not a whole number of steps "
                f"dt = {dt:g} s"
            )
        keep = sorted(set(range(0, n + 1, every)) | {n})
        rows = {k: [] for k in ("t", "x", "y", "yd", "tau", "lam", "lamp", "ok", "res")}
        K = sys_.K
        tol = np.repeat([getattr(self.tolerances, r) for r in RESIDUALS], K)
        for i in range(n + 1):
            t = i * dt
            y, yd, tau, lam, lamp, ok, res, pitch = (
                np.array(v, float).ravel() for v in self.monitor(x, t, p)
            )
            if not (np.all(np.isfinite(x)) and np.all(np.isfinite(tau))):
                raise SimulationError(f"t = {t:.4g} s: the state or the torques are not finite")
            if pitch[0] < PITCH_LIMIT:
                raise SimulationError(
                    f"t = {t:.4g} s: the object's pitch reached +-pi/2 (roll-pitch-yaw singularity)"
                )
            over = res / tol
            j = int(np.argmax(over))
            if over[j] > 1:
                name, k = RESIDUALS[j // K], j % K + 1
                raise SimulationError(
                    f"t = {t:.4g} s: {name} residual at contact {k} is {res[j]:.3g} > "
                    f"{tol[j]:g} (the contact is lost or the step dt = {dt:g} s is too long)"
                )
            if i in keep:
                for key, v in (
                    ("t", t),
                    ("x", x),
                    ("y", y),
                    ("yd", yd),
                    ("tau", tau),
                    ("lam", lam),
                    ("lamp", lamp),
                    ("ok", ok[0]),
                    ("res", res),
                ):
                    rows[key].append(v)
            if i < n:
                x = np.array(self.step(x, t, dt, p), float).ravel()
        res = np.array(rows["res"])
        return MultiSimResult(
            t=np.array(rows["t"]),
            x=np.array(rows["x"]),
            y=np.array(rows["y"]),
            y_ref=np.array(rows["yd"]),
            tau=np.array(rows["tau"]),
            lam=np.array(rows["lam"]),
            lam_plant=np.array(rows["lamp"]),
            cone_ok=np.array(rows["ok"]),
            residuals={r: res[:, i * K : (i + 1) * K] for i, r in enumerate(RESIDUALS)},
            meta={"dt": dt, "t_final": t_final, "params": p.tolist(), "K": K},
        )
