"""Plan -> track -> compare: execute a plan with the output-II tracker under model error.

1. :func:`plan_reference`: the plan as a :class:`~casroll.control.references.Sampled` reference
   for output II, ``y = [X2, Phi2, u2, v2, u4, v4]`` (object pose and the contact points
   on the object) with ``y'`` and ``y''`` from the collocation polynomials: ``y`` from the
   state polynomial, ``y' = [nu_obj, (S2 nu)_obj]`` and ``y''`` its derivative along
   ``(q', U', nu') = (S1 nu, S2 nu, a)`` with ``a`` the derivative of the ``nu`` polynomial.
2. Tracking under model error is ``casroll.sim.simulator.Simulator(tracker, plant=true_system)``:
   the *true* system's ``xdot`` driven by the tracker's law built on *another* (the
   tracker's) model -- e.g. an object mass 10 % off -- by RK4 (1 kHz by default) in
   compiled ``mapaccum`` chunks; the contact forces reported are the true ones.
3. :func:`compare`: planned vs tracked contact loci ``U1 .. U4`` (distance on each body's
   surface [m], and chart coordinates), force margins along the way, how close each
   effector contact came to its plate's edge (plan and tracked), as a :class:`Comparison`
   with a JSON-able summary; :func:`plot_comparison` draws the figures (the plates' edges
   on the effectors' loci).

Arrays are indexed ``[k, ...]`` over the simulation time grid (like ``SimResult``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from casroll.base.defaults import DEFAULTS
from casroll.control.references import Sampled
from casroll.model.layout import LAMBDA, Layout
from casroll.model.system import TwoArmSystem
from casroll.sim.checks import plate_edges, plate_margins
from casroll.sim.simulator import SimResult

from .model import PlanningModel
from .plan import Plan

__all__ = [
    "LOCI",
    "Comparison",
    "compare",
    "perturbed_state",
    "plan_reference",
    "plot_comparison",
]

log = logging.getLogger("ocp.compare")  # the same logger under either import name

#: The contact coordinates' layout (the same in every system: ``casroll.model.layout``).
_U = Layout.build(((), ()), ((), ()), ("",) * 10).U
#: The four contact loci: label, slice of U (block ``U1`` .. ``U4`` of the layout), which
#: surface ("effector1", "obj", ...).
LOCI = (
    ("U1 (effector 1)", _U["U1"], "effector1"),
    ("U2 (object, contact 1)", _U["U2"], "obj"),
    ("U3 (effector 2)", _U["U3"], "effector2"),
    ("U4 (object, contact 2)", _U["U4"], "obj"),
)
_BLOCKS = ("U1", "U2", "U3", "U4")


# ---------------------------------------------------------------------- reference
def plan_reference(
    plan: Plan, system: TwoArmSystem, dt: float = DEFAULTS["simulate"]["dt"]
) -> Sampled:
    """Output-II reference ``(y, y', y'')`` (10 each) sampled every ``dt`` s on ``[0, T]``.

    ``system`` is the model the plan was made with (for ``S2`` and its derivative).
    """
    t = np.arange(0.0, plan.T + 0.5 * dt, dt)
    t[-1] = min(t[-1], plan.T)
    Z, A = plan.state(t), plan.accel(t)
    out = PlanningModel(system).output_ii.map(t.size)(Z.T, A.T)
    y, yd, ydd = (np.array(o) for o in out)
    return Sampled(t, y, yd, ydd)


def perturbed_state(
    system: TwoArmSystem,
    plan: Plan,
    dX2=(0.002, -0.002, 0.001),
    dPhi2=(0.01, -0.01, 0.01),
    dU=(0.0, 0.0, 0.02, 0.02, 0.0, 0.0, 0.0, -0.02, -0.02, 0.0),
) -> np.ndarray:
    """The plan's initial state moved by small offsets, made consistent again (38,).

    ``dX2`` [m], ``dPhi2`` [rad] and ``dU`` (10) offset the object pose and the contact
    coordinates; the effector poses follow from ``system.consistent_state`` (at rest).
    """
    x0, L = plan.X[0], system.layout
    Lx = L.x
    U = x0[Lx["U"]] + np.asarray(dU, float)
    return system.consistent_state(
        x0[Lx["X2"]] + np.asarray(dX2, float),
        x0[Lx["Phi2"]] + np.asarray(dPhi2, float),
        U[L.U["contact1"]],
        U[L.U["contact2"]],
        guess=(x0[Lx["arm1"]], x0[Lx["arm2"]]),
    )


# ---------------------------------------------------------------------- closed loop
# ---------------------------------------------------------------------- comparison
def _locus_points(surface, uv: np.ndarray) -> np.ndarray:
    """Surface points (K, 3) [m] in body coordinates of chart coordinates ``uv`` (K, 2)."""
    return np.array(surface.point.map(uv.shape[0])(uv[:, 0], uv[:, 1])).T


def _fn_margin(lam: np.ndarray, mu: float) -> tuple[np.ndarray, np.ndarray]:
    lam = np.asarray(lam, float)
    fn = -lam[:, LAMBDA.indices(("F1z", "F2z"))]
    ft = np.stack([np.linalg.norm(lam[:, LAMBDA[f"Ft{k}"]], axis=1) for k in (1, 2)], axis=1)
    return fn, mu * fn - ft


@dataclass
class Comparison:
    """Planned vs tracked contact loci and force margins on the simulation grid ``t`` (K,).

    Attributes
    ----------
    t : (K,) [s]
    U_plan, U_sim : (K, 10) contact coordinates of the plan and of the simulation.
    locus_error : dict label -> (K,) distance on the body between planned and tracked
        contact point [m] (labels of :data:`LOCI`).
    fn_sim, margin_sim : (K, 2) true normal force [N] and cone margin ``mu fn - |Ft|`` [N].
    fn_plan, margin_plan : (K, 2) the plan's, interpolated to ``t``.
    summary : dict of JSON-able numbers (see :func:`compare`).
    """

    t: np.ndarray
    U_plan: np.ndarray
    U_sim: np.ndarray
    locus_error: dict[str, np.ndarray]
    fn_sim: np.ndarray
    margin_sim: np.ndarray
    fn_plan: np.ndarray
    margin_plan: np.ndarray
    summary: dict = field(default_factory=dict)


def compare(
    plan: Plan, sim: SimResult, system: TwoArmSystem, mu: float, fn_min: float
) -> Comparison:
    """Contact-locus errors and force margins of ``sim`` against ``plan``.

    Summary keys: per locus ``max_mm`` and ``rms_mm`` (distance on the body surface),
    ``max_chart`` (largest chart-coordinate error), and overall ``min_fn_N``,
    ``min_cone_margin_N``, ``fn_ok`` (``fn >= fn_min`` everywhere), ``cone_ok`` (inside
    the cone ``|Ft| <= mu fn`` everywhere) for the simulation and for the plan; ``plate``:
    per effector contact on a plate (:func:`casroll.sim.checks.plate_edges` of ``system``)
    its ``edges_m`` and, for the ``plan`` (at its nodes and collocation points) and the
    ``tracked`` run, the coordinate that came closest to an edge
    (:func:`casroll.sim.checks.plate_margins`: ``margin_mm`` inside it, negative off the
    plate), and ``min_plate_margin_mm`` of the tracked run (None without plates).
    """
    t, L = np.asarray(sim.t), system.layout
    U_plan = plan.state(t)[:, L.x["U"]]
    U_sim = sim.x[:, L.x["U"]]
    errors, summ = {}, {"loci": {}}
    for label, sl, surf in LOCI:
        s = getattr(system, surf)
        e = np.linalg.norm(_locus_points(s, U_sim[:, sl]) - _locus_points(s, U_plan[:, sl]), axis=1)
        errors[label] = e
        summ["loci"][label] = {
            "max_mm": float(1e3 * e.max()),
            "rms_mm": float(1e3 * np.sqrt(np.mean(e**2))),
            "max_chart": float(np.abs(U_sim[:, sl] - U_plan[:, sl]).max()),
        }
    edges = plate_edges(system)
    t_pts = np.concatenate([plan.t, plan.t_colloc])
    U_pts = np.vstack([plan.X, plan.Xc])[:, L.x["U"]]
    on_plan, on_sim = plate_margins(edges, U_pts, t_pts), plate_margins(edges, U_sim, t)
    summ["plate"] = {
        label: {"edges_m": edges[label], "plan": on_plan[label], "tracked": on_sim[label]}
        for label in edges
    }
    summ["min_plate_margin_mm"] = min((v["margin_mm"] for v in on_sim.values()), default=None)
    fn_s, mg_s = _fn_margin(sim.lam, mu)
    fn_p, mg_p = _fn_margin(plan.forces(t), mu)
    fn_pc, mg_pc = _fn_margin(plan.lam, mu)  # at the collocation points themselves
    summ.update(
        {
            "max_locus_error_mm": max(v["max_mm"] for v in summ["loci"].values()),
            "mu": mu,
            "fn_min_N": fn_min,
            "sim": {
                "min_fn_N": float(fn_s.min()),
                "min_cone_margin_N": float(mg_s.min()),
                "fn_ok": bool(fn_s.min() >= fn_min),
                "cone_ok": bool(mg_s.min() >= 0.0),
                "tracker_cone_ok_everywhere": bool(np.all(sim.cone_ok > 0.5)),
                "max_output_error": float(np.abs(sim.error).max()),
                "max_residuals": sim.max_residuals(),
            },
            "plan": {
                "min_fn_N": float(fn_pc.min()),
                "min_cone_margin_N": float(mg_pc.min()),
                "fn_ok": bool(fn_pc.min() >= fn_min - 1e-6),
                "cone_ok": bool(mg_pc.min() >= -1e-6),
            },
        }
    )
    return Comparison(t, U_plan, U_sim, errors, fn_s, mg_s, fn_p, mg_p, summ)


# ---------------------------------------------------------------------- figures
def draw_plate_edges(ax, edges, whole: bool = False) -> None:
    """The edges ``[[u_lo, u_hi], [v_lo, v_hi]]`` [m] of a plate on the loci axes ``ax``,
    dotted: ``whole`` the plate's outline, else only the edges within reach of the loci
    drawn so far (a quarter of the view beyond it; the view keeps the loci's scale)."""
    (u0, u1), (v0, v1) = edges
    kw = {"color": "k", "lw": 1.0, "ls": ":", "label": "plate edge"}
    if whole:
        ax.plot([u0, u1, u1, u0, u0], [v0, v0, v1, v1, v0], **kw)
        return
    ax.autoscale_view()
    xlim, ylim = ax.get_xlim(), ax.get_ylim()
    pad_x, pad_y = 0.25 * (xlim[1] - xlim[0]), 0.25 * (ylim[1] - ylim[0])
    for x in (u0, u1):
        if xlim[0] - pad_x <= x <= xlim[1] + pad_x:
            ax.axvline(x, **kw)
            kw["label"] = None
    for y in (v0, v1):
        if ylim[0] - pad_y <= y <= ylim[1] + pad_y:
            ax.axhline(y, **kw)
            kw["label"] = None


def _axis_labels(system: TwoArmSystem, surf: str, block: str) -> tuple[str, str]:
    s = getattr(system, surf)
    lu, lv = system.layout.U.labels_of(block)
    return f"{lu} ({s.name})", f"{lv} ({s.name})"


def plot_comparison(cmp: Comparison, system: TwoArmSystem, out_dir) -> list[Path]:
    """Write ``loci.png`` (planned dashed vs tracked solid, per locus; the effectors' plate
    edges dotted, with the least distance of the tracked contact inside them),
    ``locus_error.png`` and ``forces.png`` (normal force and cone margin, plan vs
    simulation) to ``out_dir``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []

    edges = plate_edges(system)
    fig, axes = plt.subplots(2, 2, figsize=(10, 8.5))
    for ax, (label, _, surf), block in zip(axes.T.ravel(), LOCI, _BLOCKS, strict=True):
        iu, iv = system.layout.U.indices(system.layout.U.names_of(block))
        ax.plot(cmp.U_plan[:, iu], cmp.U_plan[:, iv], "--", lw=2, label="planned")
        ax.plot(cmp.U_sim[:, iu], cmp.U_sim[:, iv], "-", lw=1.2, label="tracked")
        ax.plot(cmp.U_plan[0, iu], cmp.U_plan[0, iv], "ko", ms=4, label="start")
        title = label
        if label in edges:
            draw_plate_edges(ax, edges[label])
            m = cmp.summary.get("plate", {}).get(label, {}).get("tracked")
            if m is not None:
                title += f": {m['coordinate']} {m['margin_mm']:.1f} mm inside the edge"
        xl, yl = _axis_labels(system, surf, block)
        ax.set(xlabel=xl, ylabel=yl, title=title)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Contact loci: plan (dashed) vs tracked with 10 % mass error (solid)")
    fig.tight_layout()
    paths.append(out / "loci.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 4))
    for label, e in cmp.locus_error.items():
        ax.plot(cmp.t, 1e3 * e, label=label)
    ax.set(
        xlabel="time [s]",
        ylabel="tracked - planned contact point [mm]",
        title="Contact-locus error (distance on each body)",
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    paths.append(out / "locus_error.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    fig, axes = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    fn_min = cmp.summary.get("fn_min_N", 0.0)
    for k, c in enumerate(("C0", "C1")):
        axes[0].plot(cmp.t, cmp.fn_plan[:, k], "--", color=c, label=f"contact {k + 1} planned")
        axes[0].plot(cmp.t, cmp.fn_sim[:, k], "-", color=c, label=f"contact {k + 1} tracked")
        axes[1].plot(cmp.t, cmp.margin_plan[:, k], "--", color=c, label=f"contact {k + 1} planned")
        axes[1].plot(cmp.t, cmp.margin_sim[:, k], "-", color=c, label=f"contact {k + 1} tracked")
    axes[0].axhline(fn_min, color="k", lw=0.8, ls=":", label="fn_min")
    axes[1].axhline(0.0, color="k", lw=0.8, ls=":", label="cone edge")
    axes[0].set(ylabel="normal force fn [N]", title="Contact forces (true plant in simulation)")
    axes[1].set(xlabel="time [s]", ylabel="cone margin mu fn - |Ft| [N]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, ncol=2)
    fig.tight_layout()
    paths.append(out / "forces.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)
    return paths
