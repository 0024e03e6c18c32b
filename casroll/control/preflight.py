"""Checks of a run's input, before anything runs (bad input: ``ValueError``).

* :func:`check_run_args`: ``dt``, ``T`` (a whole number of steps), ``every``, ``method``,
  the size of the result.
* :func:`check_params`: the law's raw parameter vector ``[Kp (10), Kd (10), fn_min, mu]``
  (every gain finite and positive, ``fn_min`` finite and ``>= 0``, ``mu`` finite and
  positive), naming the parameter and its range.
* :func:`rk4_gain_check`: RK4 on the designed error dynamics ``s^2 + kd s + kp`` of each
  output: refused when RK4 is unstable on them (``|R(lambda dt)| >= 1``, ``R`` the RK4
  amplification polynomial; on the negative real axis that is ``|lambda| dt > 2.785``),
  a warning with the numbers when inaccurate (see :func:`rk4_error`).
* :func:`check_initial_error`: an angle output (label ``[rad]``, the object's
  roll-pitch-yaw) a whole turn or more from its reference at ``t = 0`` (half a turn warns).
"""

from __future__ import annotations

import logging
import math
import numbers

import numpy as np

from casroll.base.defaults import DEFAULTS

__all__ = [
    "MAX_SAMPLES",
    "WARN_STEPS",
    "check_initial_error",
    "check_params",
    "check_run_args",
    "finite_positive",
    "rk4_amplification",
    "rk4_error",
    "rk4_gain_check",
    "zoh_gain_check",
    "zoh_poles",
]

log = logging.getLogger(__name__)

_CHECKS = DEFAULTS["checks"]
#: A run may store at most this many states (about 1.1 kB each with the derived arrays).
MAX_SAMPLES = 2_000_000
#: More steps than this log a warning (a mistake in the units of T or dt?).
WARN_STEPS = 100_000_000


def finite_positive(where: str, value, allow_zero: bool = False) -> float:
    """``value`` as a float if it is a finite real number > 0 (``>= 0``); else ``ValueError``."""
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
    v = float(value) if ok else math.nan
    if not (ok and math.isfinite(v) and (v >= 0 if allow_zero else v > 0)):
        rng = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{where} must be a finite number {rng}, got {value!r}")
    return v


# ---------------------------------------------------------------------- arguments
def check_run_args(dt: float, T, every, method) -> tuple[int, int]:
    """Validate a run's arguments; returns ``(n_steps, every)``.

    ``T`` must be a positive whole number of steps ``dt`` (to 1e-6 relative), ``every`` a
    positive integer, ``method`` ``'rk4'`` or ``'cvodes'``, and the result no larger than
    :data:`MAX_SAMPLES` stored states. More than :data:`WARN_STEPS` steps log a warning.
    """
    if method not in ("rk4", "cvodes"):
        raise ValueError(f"unknown method {method!r}: use 'rk4' or 'cvodes'")
    T = finite_positive("T (duration [s])", T)
    integral = isinstance(every, numbers.Integral) or (
        isinstance(every, float) and every.is_integer()
    )
    if isinstance(every, bool) or not integral or every < 1:
        raise ValueError(f"every must be a positive integer (keep every n-th step), got {every!r}")
    every = int(every)
    steps = T / dt
    n_steps = round(steps)
    if n_steps < 1:
        raise ValueError(
            f"T = {T:g} s is shorter than one step dt = {dt:g} s; use T >= dt (or a smaller dt)"
        )
    if abs(steps - n_steps) > 1e-6 * steps:
        raise ValueError(
            f"T = {T:g} s is not a whole number of steps dt = {dt:g} s ({steps:.6g} steps): "
            f"use e.g. T = {n_steps * dt:.10g} s"
        )
    n_steps = int(n_steps)
    samples = -(-n_steps // every) + 1
    if samples > MAX_SAMPLES:
        raise ValueError(
            f"T = {T:g} s at dt = {dt:g} s keeping every {every}-th step would store {samples:.3g} "
            f"states (about {samples * 1.1e3 / 2**30:.3g} GB): keep fewer (every >= "
            f"{-(-n_steps // (MAX_SAMPLES - 1))}) or shorten the run"
        )
    if n_steps > WARN_STEPS:
        log.warning(
            "T = %g s at dt = %g s is %.3g RK4 steps: check the units of T and dt", T, dt, n_steps
        )
    return n_steps, every


def check_params(p, labels: tuple[str, ...] | None = None, layout=None) -> np.ndarray:
    """Validate the law's parameter vector ``[Kp (ny), Kd (ny), fn_min, mu, cone_margin]``
    (named by ``layout.params``, default the paper tracker's); returns it.

    Every gain must be finite and positive, ``fn_min`` finite and ``>= 0`` [N], ``mu``
    finite and positive and ``cone_margin`` in ``(0, 1]`` (the law's design cone is
    ``cone_margin * mu``). ``labels`` names the output components in the messages.
    """
    if layout is None:
        from casroll.control.law import Tracker
        from casroll.model.system import paper_system

        layout = Tracker(paper_system()).layout
    P = layout.params
    what = ", ".join(f"{b} ({P.size_of(b)})" if P.size_of(b) > 1 else b for b in P.block_names)
    try:
        arr = np.asarray(p, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"params must be {P.size} numbers [{what}], got {p!r}") from None
    if arr.shape != (P.size,):
        raise ValueError(f"params must have shape ({P.size},) = [{what}], got {arr.shape}")
    ny = layout.ny
    labels = labels or layout.y.labels
    for name in ("Kp", "Kd"):
        block = arr[P[name]]
        for i in range(ny):
            v = block[i]
            if not (math.isfinite(v) and v > 0):
                raise ValueError(
                    f"params: {name}[{i}] (gain of {labels[i]}) must be a finite number > 0, "
                    f"got {v!r}"
                )
    for name, what, ok, rng in (
        ("fn_min", "", lambda v: v >= 0, "a finite number >= 0 N"),
        ("mu", ", the friction coefficient", lambda v: v > 0, "a finite number > 0"),
        ("cone_margin", ", the design margin", lambda v: 0 < v <= 1, "a number in (0, 1]"),
    ):
        i = P.index(name)
        v = arr[i]
        if not (math.isfinite(v) and ok(v)):
            raise ValueError(f"params: {name} (params[{i}]{what}) must be {rng}, got {v!r}")
    return arr


def _gains(p):
    """``(Kp, Kd)`` of a parameter vector ``[Kp (ny), Kd (ny), fn_min, mu, cone_margin]``."""
    ny = (p.size - 3) // 2
    return p[0:ny], p[ny : 2 * ny]


# ---------------------------------------------------------------------- time step
def rk4_amplification(z):
    """RK4's amplification factor ``R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24`` (``z = lambda dt``)."""
    z = np.asarray(z, dtype=complex)
    return 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24


def _error_poles(kp, kd) -> np.ndarray:
    """The poles (n, 2) of ``s^2 + kd s + kp`` per component."""
    kp, kd = np.asarray(kp, float), np.asarray(kd, float)
    disc = np.sqrt(np.asarray(kd**2 - 4 * kp, dtype=complex))
    return np.stack([(-kd + disc) / 2, (-kd - disc) / 2], axis=-1)


def rk4_error(z) -> np.ndarray:
    """Relative error of RK4 on the mode ``exp(lambda t)`` over one decay time ``1/|Re lambda|``.

    ``|R(z) exp(-z) - 1|`` per step times the ``1/|Re z|`` steps of one decay time
    (``z = lambda dt``); about ``|z|^5 / (120 |Re z|)`` for small steps. 3e-10 for the
    paper's gains at ``dt = 1e-3``.
    """
    z = np.asarray(z, dtype=complex)
    return np.abs(rk4_amplification(z) * np.exp(-z) - 1) / np.abs(z.real)


def rk4_gain_check(
    p,
    dt: float,
    labels: tuple[str, ...] | None = None,
    warn: float | None = None,
    quiet: bool = False,
) -> dict:
    """RK4 with step ``dt`` on the designed error dynamics of the gains in ``p``.

    Raises ``ValueError`` when RK4 is unstable on some component (``|R(lambda dt)| >= 1``)
    with the largest stable step; logs a warning with the numbers when the error estimate
    :func:`rk4_error` exceeds ``warn`` (default ``DEFAULTS['checks']['rk4_error_warn']``)
    unless ``quiet``.
    Returns ``{'lambda_dt', 'amplification', 'error', 'dt_stable', 'dt_accurate'}``
    of the worst component.
    """
    warn = _CHECKS["rk4_error_warn"] if warn is None else warn
    p = np.asarray(p, float)
    kp, kd = _gains(p)
    labels = labels or tuple(f"y[{i}]" for i in range(kp.size))
    lam = _error_poles(kp, kd)  # (ny, 2)
    z = lam * dt
    amp = np.abs(rk4_amplification(z)).max(axis=1)
    err = rk4_error(z).max(axis=1)
    i = int(np.argmax(amp))
    scale = np.linspace(1e-3, 1.0, 2000)  # largest stable step along the worst mode's ray
    zz = np.abs(rk4_amplification(np.outer(scale, z[i]))).max(axis=1)
    dt_stable = dt * float(scale[np.argmax(zz >= 1)]) if np.any(zz >= 1) else dt
    j = int(np.argmax(err))
    dt_acc = dt * min(1.0, (warn / err[j]) ** 0.25) if err[j] > 0 else dt
    info = {
        "step": "dt",
        "lambda_dt": float(np.abs(z).max()),
        "amplification": float(amp.max()),
        "error": float(err.max()),
        "dt_stable": dt_stable,
        "dt_accurate": dt_acc,
    }
    uniform = np.all(kp == kp[0]) and np.all(kd == kd[0])
    if amp[i] >= 1:
        k = i
        which = "every output" if uniform else labels[k]
        raise ValueError(
            f"time step dt = {dt:g} s is too large for the gains: RK4 is unstable on the error "
            f"dynamics of {which} (kp = {kp[k]:.4g}, kd = {kd[k]:.4g}: "
            f"|lambda| dt = {np.abs(z[k]).max():.3g}, |R(lambda dt)| = {amp[k]:.3g} >= 1; "
            f"RK4 is stable up to |lambda| dt = 2.785 on the real axis). Use dt < "
            f"{dt_stable:.3g} s (better <= {dt_acc:.2g} s for accuracy) or softer gains "
            f"(a longer settling time)."
        )
    if err[j] > warn and not quiet:
        log.warning(
            "time step dt = %g s is coarse for the gains of %s (kp = %.4g, kd = %.4g, "
            "|lambda| dt = %.3g): RK4 integrates the designed error dynamics with a relative "
            "error of %.2g per decay time (> %g); the run may fail its residual checks. "
            "Use dt <= %.2g s or softer gains.",
            dt,
            "every output" if uniform else labels[j],
            kp[j],
            kd[j],
            float(np.abs(z[j]).max()),
            err[j],
            warn,
            dt_acc,
        )
    return info


def check_initial_error(y0, yref0, labels: tuple[str, ...]) -> None:
    """An angle output (label ending ``[rad]``) a whole turn or more from its reference.

    Angles that differ by whole turns are the same orientation, but the law tracks the
    angle itself: it would turn the object round ``k`` times in about one settling time,
    a motion no fixed step follows (e.g. a yaw 100 pi off). Refused (``ValueError``) at
    a whole turn or more; more than half a turn logs a warning (the law turns the long
    way round).
    """
    e = np.asarray(yref0, float) - np.asarray(y0, float)
    for i, label in enumerate(labels):
        if not label.endswith("[rad]") or abs(e[i]) <= math.pi:
            continue
        turns = abs(e[i]) / (2 * math.pi)
        short = math.remainder(float(e[i]), 2 * math.pi)
        if turns >= 1 - 1e-9:
            wrapped = float(y0[i]) + float(e[i]) - short
            raise ValueError(
                f"the initial state's {label} = {y0[i]:.6g} is {abs(e[i]):.6g} rad "
                f"({turns:.3g} turns) from the reference's {yref0[i]:.6g}: the law would turn "
                f"the object round {int(turns)} time(s) in about one settling time. Angles a "
                f"whole turn apart are the same orientation: wrap the state's angle by whole "
                f"turns (to {wrapped:.6g} rad, {short:+.3g} rad from the reference) or start "
                f"the reference at the initial output."
            )
        log.warning(
            "the initial state's %s is %.4g rad from the reference: the law turns the object "
            "the long way round (the short way is %.4g rad)",
            label,
            e[i],
            short,
        )


def zoh_poles(kp, kd, period: float) -> np.ndarray:
    """Poles (n, 2) of the designed error dynamics under sampled-data control: the outer
    loop's ``v = -kp e - kd e'`` computed at each sample and held for one ``period``,
    ``e(k+1) = Phi e(k)`` with ``Phi = [[1 - T^2 kp/2, T - T^2 kd/2], [-T kp, 1 - T kd]]``.
    ``period`` may also be an array (m,) with one gain pair: poles (m, 2)."""
    kp, kd = np.atleast_1d(np.asarray(kp, float)), np.atleast_1d(np.asarray(kd, float))
    T = np.asarray(period, float)  # a scalar, or periods (m,) for one (kp, kd)
    a, b = 1 - T * T * kp / 2, T - T * T * kd / 2
    c, d = -T * kp, 1 - T * kd
    tr, det = a + d, a * d - b * c
    disc = np.sqrt(np.asarray(tr**2 - 4 * det, dtype=complex))
    return np.stack([(tr + disc) / 2, (tr - disc) / 2], axis=-1)


def _zoh_error(kp: float, kd: float, period: float) -> float:
    """Relative error of the held loop's poles against ``exp(lambda T)``, per decay time."""
    zs = sorted(zoh_poles(kp, kd, period)[0], key=np.angle)
    ls = sorted(_error_poles(kp, kd).ravel(), key=np.angle)
    return max(
        abs(zz / np.exp(ll * period) - 1) / abs((ll * period).real)
        for zz, ll in zip(zs, ls, strict=True)
    )


def zoh_gain_check(
    p,
    period: float,
    labels: tuple[str, ...] | None = None,
    warn: float | None = None,
    quiet: bool = False,
) -> dict:
    """Sampled-data control with ``period`` [s] on the designed error dynamics of ``p``.

    Refuses (``ValueError``) a period the held outer loop is unstable with (a pole of
    :func:`zoh_poles` on or outside the unit circle); warns when the poles differ from the
    continuous design's ``exp(lambda T)`` by more than ``warn`` (default
    ``DEFAULTS['checks']['zoh_error_warn']``) relative, per decay time. Same dict as
    :func:`rk4_gain_check`.
    """
    warn = _CHECKS["zoh_error_warn"] if warn is None else warn
    p = np.asarray(p, float)
    kp, kd = _gains(p)
    labels = labels or tuple(f"y[{i}]" for i in range(kp.size))
    uniform = np.all(kp == kp[0]) and np.all(kd == kd[0])
    z = zoh_poles(kp, kd, period)
    lam = _error_poles(kp, kd)
    amp = np.abs(z).max(axis=1)
    err = np.array([_zoh_error(kp[i], kd[i], period) for i in range(kp.size)])
    i, j = int(np.argmax(amp)), int(np.argmax(err))
    scale = np.linspace(1e-3, 1.0, 2000)
    stable = np.abs(zoh_poles(kp[i], kd[i], period * scale)).max(axis=-1) < 1
    dt_stable = period * float(scale[np.argmin(stable)]) if not stable.all() else period
    dt_acc = period
    if err[j] > warn:  # the longest period (on a log grid) whose error is below warn
        for sc in np.geomspace(1.0, 1e-6, 121):
            if _zoh_error(kp[j], kd[j], period * sc) <= warn:
                dt_acc = period * float(sc)
                break
    info = {
        "step": "control period",
        "lambda_dt": float(np.abs(lam * period).max()),
        "amplification": float(amp.max()),
        "error": float(err.max()),
        "dt_stable": dt_stable,
        "dt_accurate": dt_acc,
    }
    which = "every output" if uniform else labels[i]
    if amp[i] >= 1:
        raise ValueError(
            f"control period {period:g} s is too long for the gains: the sampled outer loop "
            f"is unstable on the error dynamics of {which} (kp = {kp[i]:.4g}, kd = "
            f"{kd[i]:.4g}: |lambda| T = {np.abs(lam[i] * period).max():.3g}, pole modulus "
            f"{amp[i]:.3g} >= 1). Use a control rate above {1 / dt_stable:.3g} Hz (better "
            f">= {1 / dt_acc:.2g} Hz) or softer gains."
        )
    if err[j] > warn and not quiet:
        log.warning(
            "control period %g s is long for the gains of %s (|lambda| T = %.3g): the "
            "sampled outer loop differs from the continuous design by %.2g per decay time "
            "(> %g). Use a control rate >= %.2g Hz or softer gains.",
            period,
            "every output" if uniform else labels[j],
            float(np.abs(lam[j] * period).max()),
            err[j],
            warn,
            1 / dt_acc,
        )
    return info
