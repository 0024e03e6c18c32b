"""Paper-style figures of a closed-loop run (Sarkar, Yun & Kumar 1997, Figs. 7-8 and 10-11).

Every function takes a :class:`~casroll.sim.simulator.SimResult`, draws one figure with
matplotlib's object-oriented API (Agg, no display, no global pyplot state), writes it as
PNG *atomically* (a temporary file in the target folder, then ``os.replace``) and returns
the path written. :func:`paper_figures` draws the set that fits the run's output (I or II);
:func:`summarize` and :func:`step_metrics` give the numbers the figures show.

Columns are found by name in the result's layout (``SimResult.meta['layout']``, see
``casroll.model.layout``): the object pose ``x2, y2, z2, roll2, pitch2, yaw2`` [m, rad] and the
contact coordinates ``u1, v1`` (effector 1), ``u2, v2`` (object, contact 1), ``u3, v3``
(effector 2), ``u4, v4`` (object, contact 2); results without a layout have the paper's.

Units of contact coordinates depend on the charts: for the paper's set-up (flat effectors,
a ball) ``U1, U3`` are metres and ``U2, U4`` radians (:data:`PAPER_UNITS`); pass ``units``
for other surfaces.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from casroll.base.defaults import DEFAULTS
from casroll.control.forces import force_measures
from casroll.sim.checks import plate_margins
from casroll.sim.simulator import SimResult, atomic_write

_MU = DEFAULTS["control"]["mu"]  # the real friction coefficient

__all__ = [
    "PAPER_UNITS",
    "describe",
    "paper_figures",
    "plate_lines",
    "plot_contact_coordinates",
    "plot_effector_loci",
    "plot_forces",
    "plot_object_motion",
    "plot_tracking_errors",
    "step_metrics",
    "summarize",
]

log = logging.getLogger(__name__)

#: Units of the contact coordinates in the paper's set-up (planes: m, sphere chart: rad).
PAPER_UNITS: dict[str, str] = {"U1": "m", "U2": "rad", "U3": "m", "U4": "rad"}

#: The contact coordinates that are plotted.
_U_INDEX = ("u1", "v1", "u2", "v2", "u3", "v3", "u4", "v4")
_BLOCK = {"U1": ("u1", "v1"), "U2": ("u2", "v2"), "U3": ("u3", "v3"), "U4": ("u4", "v4")}
_WHERE = {
    "U1": "effector 1",
    "U2": "object, contact 1",
    "U3": "effector 2",
    "U4": "object, contact 2",
}
_POSE = {
    "x2": "m",
    "y2": "m",
    "z2": "m",
    "roll2": "rad",
    "pitch2": "rad",
    "yaw2": "rad",
}
_DPI = 120


# ---------------------------------------------------------------------- helpers
def _save(fig: Figure, path) -> Path:
    """Write ``fig`` as PNG to ``path`` atomically and return the path."""
    path = Path(path)
    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=_DPI))
    log.debug("wrote %s", path)
    return path


def _output_names(result: SimResult) -> list[str]:
    """Bare names of the outputs (``"z2"``, ``"u1"``, ...) from ``meta['labels']``."""
    labels = result.meta.get("labels")
    if not labels or len(labels) != result.y.shape[1]:
        raise ValueError("SimResult.meta['labels'] must name each of the outputs")
    return [str(lab).split()[0] for lab in labels]


def _reference_of(result: SimResult, name: str) -> np.ndarray | None:
    """The reference of coordinate ``name`` if it is an output of the run, else None."""
    names = _output_names(result)
    return result.y_ref[:, names.index(name)] if name in names else None


def _coordinate(result: SimResult, name: str) -> np.ndarray:
    if name not in _U_INDEX and name not in _POSE:
        raise ValueError(f"unknown coordinate {name!r}; use one of {[*_POSE, *_U_INDEX]}")
    if "layout" in result.meta:
        return result.column("x", name)
    from casroll.model.system import paper_system  # results written before layouts were stored

    return result.x[:, paper_system().layout.x.index(name)]


def _unit(name: str, units: Mapping[str, str]) -> str:
    if name in _POSE:
        return _POSE[name]
    block = "U" + name[1]
    return units.get(block, "chart units")


def _min_span(ax, values, span: float = 2e-3) -> None:
    """Keep at least ``span`` of y range so round-off (1e-17) is not drawn as motion."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if v.size and np.ptp(v) < span:
        mid = 0.5 * (v.max() + v.min())
        ax.set_ylim(mid - span / 2, mid + span / 2)


def _params(result: SimResult) -> tuple[float | None, float | None]:
    """``(fn_min, mu_design)`` of the law from ``meta['params']`` (None if absent)."""
    p = result.meta.get("params")
    if p is None or len(p) < 22:
        return None, None
    return float(p[20]), float(p[21])


# ---------------------------------------------------------------------- numbers
def step_metrics(t, y, start: float, goal: float, t_step: float = 0.0, band: float = 0.02):
    """Overshoot and settling time of a step response ``y(t)`` from ``start`` to ``goal``.

    Parameters
    ----------
    t, y : arrays (K,)
        Time grid [s] and the response. Use the finest grid available (``every=1``): the
        settling time is interpolated linearly between samples.
    start, goal : float
        Value before the step and the commanded value (``goal != start``).
    t_step : float
        Time of the step [s].
    band : float
        Settling band as a fraction of the step (0.02: the 2 % settling time).

    Returns
    -------
    dict with ``overshoot`` (fraction of the step; 0 if the response never passes the
    goal), ``peak_time`` [s after the step] and ``settling_time`` [s after the step]: the
    time after which ``|y - goal| <= band |goal - start|`` for good (``inf`` if the
    response is outside the band at the last sample).
    """
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    if t.shape != y.shape or t.ndim != 1:
        raise ValueError(f"t and y must be 1-D arrays of the same length, got {t.shape}, {y.shape}")
    step = goal - start
    if step == 0:
        raise ValueError("step_metrics: start and goal are equal, there is no step")
    keep = t >= t_step
    t, s = t[keep] - t_step, (y[keep] - start) / step  # normalised: 0 -> 1
    k_peak = int(np.argmax(s))
    overshoot = max(float(s[k_peak]) - 1.0, 0.0)
    outside = np.abs(s - 1.0) > band
    if not outside.any():
        settling = 0.0
    elif outside[-1]:
        settling = math.inf
    else:
        k = int(np.nonzero(outside)[0][-1])  # last sample outside the band
        d0, d1 = abs(s[k] - 1.0) - band, abs(s[k + 1] - 1.0) - band  # > 0, <= 0
        settling = float(t[k] + (t[k + 1] - t[k]) * d0 / (d0 - d1))
    return {"overshoot": overshoot, "peak_time": float(t[k_peak]), "settling_time": settling}


def summarize(result: SimResult, mu: float = _MU) -> dict:
    """JSON-able summary of a run.

    Keys: ``final_error`` (output name -> ``y_ref - y`` at the end), ``max_final_error``,
    ``steps`` (for each output whose reference is a constant different from its initial
    value: ``start``, ``goal`` and :func:`step_metrics`), ``min_normal_force`` [N] and
    ``min_cone_margin`` [N] (``mu fn - |Ft|`` with the real friction coefficient ``mu``)
    per contact, ``cone_ok_min``, ``max_residuals``, ``plate`` (per effector contact on a
    plate, ``meta['plates']``: the coordinate that came closest to its edge and
    ``margin_mm`` inside it, :func:`casroll.sim.checks.plate_margins`; empty without
    plates) and the run's ``meta``.
    """
    names = _output_names(result)
    err = result.error[-1]
    steps = {}
    for i, n in enumerate(names):
        ref = result.y_ref[:, i]
        start, goal = float(result.y[0, i]), float(ref[0])
        if np.all(ref == ref[0]) and abs(goal - start) > 1e-12:
            steps[n] = {
                "start": start,
                "goal": goal,
                **step_metrics(result.t, result.y[:, i], start, goal),
            }
    fm = force_measures(result.lam, mu)
    return {
        "final_time": float(result.t[-1]),
        "final_error": {n: float(e) for n, e in zip(names, err, strict=True)},
        "max_final_error": float(np.max(np.abs(err))),
        "steps": steps,
        "mu": mu,
        "min_normal_force": [float(v) for v in fm["normal"].min(axis=0)],
        "min_cone_margin": [float(v) for v in fm["cone_margin"].min(axis=0)],
        "cone_ok_min": float(np.min(result.cone_ok)),
        "max_residuals": result.max_residuals(),
        "max_cond_decoupling": result.meta.get("max_cond_decoupling"),
        "plate": _plate_summary(result),
        "meta": result.meta,
    }


def _plate_summary(result: SimResult) -> dict:
    """:func:`casroll.sim.checks.plate_margins` of the run's effector contacts against the
    plates it recorded (``meta['plates']``; ``{}`` without)."""
    plates = result.meta.get("plates") or {}
    if not plates:
        return {}
    coords = {n: _coordinate(result, n) for n in ("u1", "v1", "u3", "v3")}
    return plate_margins(plates, coords, result.t)


def plate_lines(plate: dict) -> list[str]:
    """One line per effector contact of a ``plate`` summary (:func:`summarize`,
    :func:`casroll.sim.checks.plate_margins`): its closest approach to the plate's edge."""
    return [
        f"{label}: closest to the plate's edge at t = {m['t_s']:.3g} s, {m['coordinate']} = "
        f"{m['value_m']:+.4f} m, "
        f"{m['margin_mm']:.1f} mm inside the plate's edge {m['edge_m']:+.3g} m"
        if m["margin_mm"] >= 0
        else f"{label}: off the plate at t = {m['t_s']:.3g} s, {m['coordinate']} = "
        f"{m['value_m']:+.4f} m, {-m['margin_mm']:.1f} mm past its edge {m['edge_m']:+.3g} m"
        for label, m in plate.items()
    ]


def describe(summary: dict) -> list[str]:
    """Human-readable lines of a :func:`summarize` dict (step responses, forces, residuals)."""
    lines = [
        f"step of {name:<3} {s['start']:+.3f} -> {s['goal']:+.3f}: overshoot "
        f"{100 * s['overshoot']:.2f} %, peak {s['peak_time']:.3f} s, 2 % settling "
        f"{s['settling_time']:.3f} s"
        for name, s in summary["steps"].items()
    ]
    fn, cm = summary["min_normal_force"], summary["min_cone_margin"]
    lines += [
        f"max |error| at t = {summary['final_time']:.1f} s: {summary['max_final_error']:.2e}",
        f"min normal force {fn[0]:.2f} N / {fn[1]:.2f} N; min cone margin {cm[0]:.3f} N / "
        f"{cm[1]:.3f} N; cone_ok {summary['cone_ok_min']:.0f}",
        "max residuals: " + ", ".join(f"{k} {v:.1e}" for k, v in summary["max_residuals"].items()),
    ]
    return lines + plate_lines(summary.get("plate") or {})


# ---------------------------------------------------------------------- figures
def plot_effector_loci(result: SimResult, path, units: Mapping[str, str] = PAPER_UNITS) -> Path:
    """Contact loci on the two effectors, ``v1`` vs ``u1`` and ``v3`` vs ``u3`` (Fig. 7),
    with the plates' edges the run recorded (``meta['plates']``) dotted."""
    from casroll.ocp.compare import draw_plate_edges

    plates = result.meta.get("plates") or {}
    margins = _plate_summary(result)
    fig = Figure(figsize=(10, 4.6), layout="constrained")
    axes = fig.subplots(1, 2)
    for ax, block in zip(axes, ("U1", "U3"), strict=True):
        un, vn = _BLOCK[block]
        u, v = _coordinate(result, un), _coordinate(result, vn)
        unit = units.get(block, "chart units")
        ax.plot(u, v, color="C0", label="contact locus")
        ax.plot(u[0], v[0], "o", color="C2", ms=8, label=f"start (t = {result.t[0]:.2g} s)")
        ax.plot(u[-1], v[-1], "X", color="C3", ms=8, label=f"end (t = {result.t[-1]:.2g} s)")
        ur, vr = _reference_of(result, un), _reference_of(result, vn)
        if ur is not None and vr is not None:
            ax.plot(ur[-1], vr[-1], "+", color="k", ms=14, mew=2, label="reference (goal)")
        ax.set_xlabel(f"{un} [{unit}]")
        ax.set_ylabel(f"{vn} [{unit}]")
        title = f"Contact point on {_WHERE[block]} ({block})"
        label = f"{block} ({_WHERE[block]})"
        if label in plates:
            draw_plate_edges(ax, plates[label], whole=True)
            m = margins[label]
            title += f"\n{m['coordinate']} {m['margin_mm']:.1f} mm inside the plate's edge"
        ax.set_title(title)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True)
        ax.legend(loc="best", fontsize="small")
    fig.suptitle(f"Contact loci on the effectors (output {result.meta.get('output', '?')})")
    return _save(fig, path)


def plot_object_motion(result: SimResult, path, component: str = "z2") -> Path:
    """One object coordinate vs time with its reference, and its tracking error (Figs. 8a,
    11a)."""
    if component not in _POSE:
        raise ValueError(f"component must be one of {list(_POSE)}, got {component!r}")
    unit = _POSE[component]
    y = _coordinate(result, component)
    ref = _reference_of(result, component)
    fig = Figure(figsize=(8, 6), layout="constrained")
    ax, ax_e = fig.subplots(2, 1, sharex=True, height_ratios=[2, 1])
    ax.plot(result.t, y, color="C0", label=f"{component} (simulated)")
    _min_span(ax, y if ref is None else np.concatenate([y, ref]))
    if ref is not None:
        ax.plot(result.t, ref, "--", color="k", lw=1.2, label=f"{component} reference")
        scale, eunit = (1e3, "mm") if unit == "m" else (1e3, "mrad")
        ax_e.plot(result.t, (ref - y) * scale, color="C1", label="reference - simulated")
        ax_e.set_ylabel(f"error [{eunit}]")
        ax_e.legend(loc="best", fontsize="small")
    ax_e.set_xlabel("time t [s]")
    ax_e.grid(True)
    ax.set_ylabel(f"{component} [{unit}]")
    ax.set_title(f"Object motion: {component}(t)")
    ax.grid(True)
    ax.legend(loc="best")
    return _save(fig, path)


def plot_contact_coordinates(
    result: SimResult, path, side: str = "object", units: Mapping[str, str] = PAPER_UNITS
) -> Path:
    """Contact coordinates vs time on the object (``U2, U4``) or the effectors (``U1, U3``).

    Coordinates that are outputs of the run are drawn with their reference; the others are
    the zero dynamics (Figs. 8b, 10, 11b).
    """
    blocks = {"object": ("U2", "U4"), "effector": ("U1", "U3")}.get(side)
    if blocks is None:
        raise ValueError(f"side must be 'object' or 'effector', got {side!r}")
    fig = Figure(figsize=(10, 6.5), layout="constrained")
    axes = fig.subplots(2, 2, sharex=True)
    controlled = []
    for row, block in enumerate(blocks):
        for col, name in enumerate(_BLOCK[block]):
            ax = axes[row, col]
            vals = _coordinate(result, name)
            ax.plot(result.t, vals, color=f"C{2 * row + col}", label=name)
            ref = _reference_of(result, name)
            if ref is not None:
                ax.plot(result.t, ref, "--", color="k", lw=1.2, label=f"{name} reference")
                controlled.append(name)
                vals = np.concatenate([vals, ref])
            _min_span(ax, vals)
            ax.set_ylabel(f"{name} [{_unit(name, units)}]")
            ax.set_title(f"{name}: {_WHERE[block]}", fontsize="medium")
            ax.grid(True)
            ax.legend(loc="best", fontsize="small")
    for ax in axes[1]:
        ax.set_xlabel("time t [s]")
    where = "object" if side == "object" else "effectors"
    kind = "controlled outputs" if controlled else "zero dynamics (not controlled)"
    fig.suptitle(f"Contact coordinates on the {where}: {kind}")
    return _save(fig, path)


def plot_forces(result: SimResult, path, mu: float = _MU) -> Path:
    """Normal force, friction use and friction-cone margin of both contacts vs time."""
    fm = force_measures(result.lam, mu)
    fn_min, mu_design = _params(result)
    fig = Figure(figsize=(8, 8), layout="constrained")
    ax_n, ax_r, ax_c = fig.subplots(3, 1, sharex=True)
    for k in range(2):
        # Contact 2 dashed on top: with a symmetric grasp the two curves coincide.
        style = {"color": f"C{k}", "ls": "-" if k == 0 else (0, (4, 3)), "lw": 2.2 - k}
        lab = f"contact {k + 1}"
        ax_n.plot(result.t, fm["normal"][:, k], label=lab, **style)
        ratio = fm["tangential"][:, k] / fm["normal"][:, k]
        ax_r.plot(result.t, ratio, label=lab, **style)
        ax_c.plot(result.t, fm["cone_margin"][:, k], label=lab, **style)
    if fn_min is not None:
        ax_n.axhline(fn_min, ls="--", color="k", lw=1, label=f"fn_min = {fn_min:g} N")
    ax_n.set_ylabel("normal force fn [N]")
    ax_n.set_title("Contact forces of the arms on the object")
    ax_r.axhline(mu, ls="--", color="C3", lw=1, label=f"friction coefficient mu = {mu:g}")
    if mu_design is not None:
        ax_r.axhline(mu_design, ls=":", color="k", lw=1, label=f"design mu = {mu_design:g}")
    ax_r.set_ylabel("|Ft| / fn [-]")
    ax_c.axhline(0.0, ls="--", color="C3", lw=1, label="cone boundary")
    ax_c.set_ylabel("cone margin mu fn - |Ft| [N]")
    ax_c.set_xlabel("time t [s]")
    for ax in (ax_n, ax_r, ax_c):
        ax.grid(True)
        ax.legend(loc="best", fontsize="small")
    return _save(fig, path)


def plot_tracking_errors(result: SimResult, path, units: Mapping[str, str] = PAPER_UNITS) -> Path:
    """``|y_ref - y|`` of every output on a log scale: the designed exponential decay."""
    names = _output_names(result)
    labels = [
        f"{n} [{_unit(n, units)}]" if n in _POSE or n in _U_INDEX else lab
        for n, lab in zip(names, result.meta["labels"], strict=True)
    ]
    fig = Figure(figsize=(8, 5), layout="constrained")
    ax = fig.subplots()
    err = np.abs(result.error)
    floor = 1e-16
    for i, lab in enumerate(labels):
        ax.semilogy(result.t, np.maximum(err[:, i], floor), color=f"C{i % 10}", label=lab)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("|reference - output| [m or rad]")
    ax.set_title(f"Tracking errors, output {result.meta.get('output', '?')} ({len(names)} outputs)")
    ax.grid(True, which="both", alpha=0.4)
    ax.legend(loc="upper right", fontsize="x-small", ncol=2)
    return _save(fig, path)


def paper_figures(
    result: SimResult,
    out_dir,
    mu: float = _MU,
    prefix: str = "",
    units: Mapping[str, str] = PAPER_UNITS,
) -> dict[str, Path]:
    """All figures for a run, chosen by its output; returns ``{figure name: path}``.

    Output I (centering, Figs. 7-8): effector loci, object height ``z2``, the object's
    contact coordinates (zero dynamics). Output II (grasp adaptation, Figs. 10-11): the
    object's contact coordinates, the object's sideways motion ``x2``, the effectors'
    contact coordinates (zero dynamics). Both: forces and tracking errors.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    output = result.meta.get("output")
    names = _output_names(result)
    # The object coordinate with the largest reference move is the one the task moves.
    moves = {n: float(np.ptp(result.y_ref[:, names.index(n)])) for n in _POSE if n in names}
    component = max(moves, key=moves.get) if moves else "z2"
    figs: dict[str, Path] = {}
    if output == "II":
        figs["object_contacts"] = plot_contact_coordinates(
            result, out / f"{prefix}object_contacts.png", "object", units
        )
        figs["object_motion"] = plot_object_motion(
            result, out / f"{prefix}object_motion.png", component
        )
        figs["effector_contacts"] = plot_contact_coordinates(
            result, out / f"{prefix}effector_contacts.png", "effector", units
        )
        figs["effector_loci"] = plot_effector_loci(
            result, out / f"{prefix}effector_loci.png", units
        )
    else:
        figs["effector_loci"] = plot_effector_loci(
            result, out / f"{prefix}effector_loci.png", units
        )
        figs["object_motion"] = plot_object_motion(
            result, out / f"{prefix}object_motion.png", component
        )
        figs["object_contacts"] = plot_contact_coordinates(
            result, out / f"{prefix}object_contacts.png", "object", units
        )
        figs["effector_contacts"] = plot_contact_coordinates(
            result, out / f"{prefix}effector_contacts.png", "effector", units
        )
    figs["forces"] = plot_forces(result, out / f"{prefix}forces.png", mu)
    figs["tracking_errors"] = plot_tracking_errors(
        result, out / f"{prefix}tracking_errors.png", units
    )
    return figs
