"""Plan -> track with MuJoCo as the plant: a planner's plan tracked in MuJoCo's loop.

The MuJoCo counterpart of ``casroll compare`` (:func:`ocp.jobs.compare_job`):

1. the plan (a :class:`~ocp.plan.Plan` or its file) is checked against the model the
   tracker believes (:func:`ocp.jobs.planning_model`: the configured model with the
   object's mass ``plan.mass_error`` off) by :func:`ocp.jobs.load_plan_for` -- a plan made
   for another model is refused (:class:`~ocp.plan.PlanModelError`, exit status 2) unless
   ``allow_model_mismatch``;
2. the output-II tracker on that model follows the plan's reference
   (:func:`ocp.compare.plan_reference`) from the plan's start moved by
   :func:`ocp.compare.perturbed_state`, as ``casroll compare`` does, at the control rate
   with zero-order hold; the law reads the EKF's estimate from the robot's sensing
   (default) or MuJoCo's reconstructed state;
3. the plant is MuJoCo's (:class:`~casroll.mujoco.loop.MujocoLoop`) with the *configured*
   object -- the mass ``casroll compare``'s plant has, times ``mujoco.object_mass_scale``:
   :class:`~casroll.mujoco.scene.PlantModel` scales the tracker's model by the plant's
   mass over the model's;
4. beside it, casroll's own sampled-data loop of the same tracker on casroll's plant of
   the same mass (:class:`~casroll.sim.simulator.Simulator` with ``plant`` and the same
   control rate, RK4 substeps of a quarter period), from the same start;
5. compared (:func:`track_summary`): each tracked run against the plan
   (:func:`ocp.compare.compare`: the four contact loci [mm] on their bodies, normal force
   and cone margin, the plates' edges) and MuJoCo's run against casroll's
   (:func:`~casroll.mujoco.compare.compare_loops`: object [mm, mrad], loci [mm], normal
   force [relative, N]), MuJoCo's slip distance and contact loss per contact.

:meth:`MujocoTrackRun.save` writes ``track.npz`` (MuJoCo's tracked run, a
:class:`~casroll.sim.result.SimResult` that records the plant's model as ``casroll
compare``'s ``tracked.npz`` does, so ``casroll export`` and the viewer read it),
``track_contacts.npz`` (per MuJoCo step) and ``track_casroll.npz`` (casroll's tracked
run); :func:`plot_track` the figures. Every number of the summary is recomputed from the
files by ``tests/test_mujoco_track.py``.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from casroll.base.defaults import DEFAULTS
from casroll.base.progress import Steps
from casroll.control.law import OUTPUT_II, Tracker
from casroll.control.references import Sampled
from casroll.estimator.ekf import EKFNoise, RollingEKF
from casroll.model.identity import definition_changes, model_definition, model_hash
from casroll.model.system import TwoArmSystem
from casroll.mujoco.compare import compare_loops, loop_targets
from casroll.mujoco.loop import (
    LoopSettings,
    MujocoLoop,
    MujocoRun,
    loop_contact_settings,
    require_mujoco,
)
from casroll.mujoco.run import (
    MujocoOptions,
    check_surfaces,
    estimation_errors,
    options_from_config,
)
from casroll.mujoco.scene import PlantModel, build_spec
from casroll.mujoco.sensors import EstimatorSource, SensorSettings, TactilePads
from casroll.scenario.config import ConfigError, build_system
from casroll.scenario.tasks import law_params, simulator_options
from casroll.sim.checks import plate_edges
from casroll.sim.result import SimResult
from casroll.sim.simulator import Simulator, Tolerances
from ocp.compare import LOCI, Comparison, compare, draw_plate_edges, plan_reference
from ocp.compare import perturbed_state as _perturbed_state
from ocp.jobs import load_plan_for, planning_model
from ocp.plan import Plan, PlanModelError

__all__ = [
    "NAME",
    "MujocoTrackRun",
    "PreparedTrack",
    "plot_track",
    "prepare_track",
    "track_plan",
    "track_summary",
]

#: The file stem of a plan -> track run (``track.npz``, ``track_contacts.npz``, ...).
NAME = "track"
_BLOCKS = ("U1", "U2", "U3", "U4")
_MISMATCH_OPTION = "casroll mujoco track --allow-model-mismatch"


@dataclass
class PreparedTrack:
    """What :func:`prepare_track` built and checked (nothing run yet).

    model : the tracker's (the plan's) model; plant : casroll's plant (the configured
    object, times ``options.object_mass_scale``); x0 : the perturbed start on the plant;
    reference : the plan's output-II reference; mismatch : how the plan's model differs
    from ``model`` (empty unless ``allow_model_mismatch``).
    """

    cfg: dict
    plan: Plan
    plan_source: str
    model: TwoArmSystem
    plant: TwoArmSystem
    tracker: Tracker
    params: np.ndarray
    x0: np.ndarray
    reference: Sampled
    options: MujocoOptions
    mismatch: list[str]

    @property
    def plant_model(self) -> PlantModel:
        """MuJoCo's plant against the tracker's model: the plant's object mass (and, with
        it, inertia) over the model's; friction ``options.friction_scale``."""
        scale = self.plant.obj_body.mass / self.model.obj_body.mass
        return PlantModel(scale, self.options.friction_scale)


def prepare_track(
    cfg: dict | None,
    plan: Plan | Path | str,
    options: MujocoOptions | None = None,
    allow_model_mismatch: bool = False,
) -> PreparedTrack:
    """Load and check the plan, build the tracker, the plant and MuJoCo's scene (nothing
    is run). Bad input raises before any work: an unreadable plan file, a plan that did
    not converge or was made for another model (:class:`~casroll.base.files.InputError`,
    :class:`~ocp.plan.PlanModelError`), a surface or arm the MuJoCo plant cannot hold
    (:class:`~casroll.crosscheck.scene.SceneError`), a plan length that is not a whole
    number of control periods or a latency not shorter than it (ConfigError)."""
    cfg = copy.deepcopy(DEFAULTS) if cfg is None else cfg
    require_mujoco()
    check_surfaces(cfg["model"], "casroll mujoco track")
    options = options or options_from_config(cfg)
    source = "(in memory)" if isinstance(plan, Plan) else str(plan)
    model = planning_model(cfg)
    try:
        plan, mismatch = load_plan_for(
            plan if isinstance(plan, Plan) else Path(plan), model, allow_model_mismatch
        )
    except PlanModelError as err:  # name this command's option, not compare's
        text = str(err).replace("casroll compare --allow-model-mismatch", _MISMATCH_OPTION)
        raise PlanModelError(text) from None
    T, rate = float(plan.T), options.control_rate
    periods = round(T * rate)
    if periods < 1 or abs(periods / rate - T) > 1e-9:
        raise ConfigError(
            f"casroll mujoco track: the plan's T = {T:g} s is not a whole number (>= 1) of "
            f"control periods 1/mujoco.control_rate = {1.0 / rate:g} s; change "
            f"mujoco.control_rate or plan again with another plan.T"
        )
    if options.estimator and options.latency >= T:
        raise ConfigError(
            f"casroll mujoco track: mujoco.latency = {options.latency:g} s is not shorter "
            f"than the plan's T = {T:g} s; give a latency below T"
        )
    plant = build_system(cfg, object_mass=cfg["model"]["object_mass"] * options.object_mass_scale)
    tracker = Tracker(model, OUTPUT_II)
    params = law_params(cfg, tracker)
    x0 = _perturbed_state(plant, plan)
    reference = plan_reference(plan, model, dt=min(cfg["simulate"]["dt"], 1.0 / rate))
    prepared = PreparedTrack(
        cfg, plan, source, model, plant, tracker, params, x0, reference, options, mismatch
    )
    X = model.layout.x
    loci = {
        "effector1": np.vstack([x0[X["U1"]]]),
        "object": np.vstack([x0[X["U2"]], x0[X["U4"]]]),
        "effector2": np.vstack([x0[X["U3"]]]),
    }
    mu = float(params[tracker.layout.params.index("mu")])
    build_spec(model, loci, loop_contact_settings(mu), prepared.plant_model)  # SceneError
    return prepared


@dataclass
class MujocoTrackRun:
    """A plan tracked in MuJoCo's loop (``run``) and on casroll's plant (``reference``;
    None when MuJoCo's run ended at its start), the comparisons (``planned_mujoco``,
    ``planned_casroll``: :class:`ocp.compare.Comparison`; ``versus``:
    :func:`~casroll.mujoco.compare.compare_loops`), the estimation errors and the summary
    (:func:`track_summary`)."""

    prepared: PreparedTrack
    run: MujocoRun
    reference: SimResult | None
    planned_mujoco: Comparison
    planned_casroll: Comparison | None
    versus: dict | None
    estimation: dict | None
    summary: dict

    @property
    def lost(self) -> dict | None:
        return self.run.lost

    def save(self, folder: Path | str) -> list[Path]:
        """``track.npz``, ``track_contacts.npz`` and ``track_casroll.npz``."""
        folder = Path(folder)
        paths = self.run.save(folder, NAME)
        if self.reference is not None:
            paths.append(self.reference.save(folder / f"{NAME}_casroll.npz"))
        return paths


def _locus_summary(c: Comparison, skip: float) -> dict:
    """Planned vs tracked: per locus max and RMS [mm], the plates' closest approach, the
    least normal force and cone margin of the tracked run (over the whole run, and after
    the start-up ``skip`` [s]: MuJoCo's first sample is at zero penetration)."""
    s = c.summary
    late = c.t >= skip
    return {
        "loci_max_mm": [s["loci"][label]["max_mm"] for label, _, _ in LOCI],
        "loci_rms_mm": [s["loci"][label]["rms_mm"] for label, _, _ in LOCI],
        "max_locus_error_mm": s["max_locus_error_mm"],
        "min_plate_margin_mm": s["min_plate_margin_mm"],
        "plate": {k: v["tracked"] for k, v in s["plate"].items()},
        "min_fn_N": s["sim"]["min_fn_N"],
        "min_cone_margin_N": s["sim"]["min_cone_margin_N"],
        "min_fn_after_skip_N": float(c.fn_sim[late].min()) if late.any() else None,
        "min_cone_margin_after_skip_N": float(c.margin_sim[late].min()) if late.any() else None,
    }


def track_summary(tr: MujocoTrackRun) -> dict:
    """The summary of a plan -> track run (JSON-able; lengths [mm], forces [N]):

    * ``planned_vs_mujoco``, ``planned_vs_casroll``: each tracked run against the plan --
      ``loci_max_mm`` / ``loci_rms_mm`` (the four loci U1..U4 of :data:`ocp.compare.LOCI`),
      ``max_locus_error_mm``, the plates' closest approach of the tracked contact
      (``plate``, ``min_plate_margin_mm``), ``min_fn_N``, ``min_cone_margin_N`` (and
      ``..._after_skip_N``, after the start-up ``skip_s``);
    * ``mujoco_vs_casroll``: ``loci_mm`` (the four loci between the two tracked runs),
      ``object_position_mm``, ``object_angle_mrad``, ``normal_force_rel`` and
      ``normal_force_N`` (largest difference per contact after ``skip_s``), ``checks``
      against :func:`~casroll.mujoco.compare.loop_targets`;
    * ``contacts``: MuJoCo's ``slip_distance_mm``, ``max_slip_speed_mm_s``,
      ``min_normal_force_N``, ``steps_lost`` per contact, ``lost``;
    * ``estimation`` (None with the true state), the plan's and models' identity, times.
    """
    p, run = tr.prepared, tr.run
    meta = run.result.meta
    cs = run.contacts.summary()
    versus = None
    if tr.versus is not None:
        v = tr.versus
        fn_m, fn_c = v["series"]["fn_mujoco"], v["series"]["fn_casroll"]
        dfn = np.abs(fn_m - fn_c)[v["series"]["t"] >= v["skip_s"]]
        versus = {
            "loci_mm": v["loci_mm"],
            "object_position_mm": v["object_position_mm"],
            "object_angle_mrad": v["object_angle_mrad"],
            "normal_force_rel": v["normal_force_rel"],
            "normal_force_N": [float(dfn[:, k].max()) if dfn.size else None for k in range(2)],
            "skip_s": v["skip_s"],
            "checks": v["checks"],
            "ok": v["ok"],
        }
    problem = p.plan.meta.get("problem", {})
    skip = p.options.skip
    return {
        "task": NAME,
        "plan": p.plan_source,
        "plan_problem": problem.get("name"),
        "plan_model_hash": p.plan.model_hash,
        "model_hash": model_hash(p.model),
        "plant_model_hash": model_hash(p.plant),
        "model_mismatch": p.mismatch,
        "model_error": definition_changes(
            model_definition(p.model), model_definition(p.plant), ("tracker model", "plant")
        ),
        "state": meta["state"],
        "T": meta["T"],
        "plan_T": float(p.plan.T),
        "control_rate": meta["control_rate"],
        "mujoco_dt": meta["dt"],
        "plant": {
            "object_mass": meta["plant_object_mass"],
            "model_object_mass": meta["model_object_mass"],
            "friction": meta["friction"],
        },
        "planned_vs_mujoco": _locus_summary(tr.planned_mujoco, skip),
        "planned_vs_casroll": (
            None
            if tr.planned_casroll is None
            else _locus_summary(tr.planned_casroll, p.options.skip)
        ),
        "mujoco_vs_casroll": versus,
        "contacts": {
            "slip_distance_mm": cs["slip_distance_mm"],
            "max_slip_speed_mm_s": cs["max_slip_speed_mm_s"],
            "min_normal_force_N": cs["min_normal_force_N"],
            "steps_lost": cs["steps_lost"],
            "lost": run.lost,
        },
        "estimation": tr.estimation,
        "wall_time_s": meta["wall_time_s"],
        "cpu_time_s": meta["cpu_time_s"],
        "real_time_factor": meta["real_time_factor"],
    }


def _estimator_source(system: TwoArmSystem, opt: MujocoOptions, x0: np.ndarray):
    """The EKF on the tracker's model and the tactile pads, as ``casroll mujoco TASK``."""
    dt = loop_contact_settings(1.0).dt  # MuJoCo's step: the pads sample at every one
    pads = TactilePads(system, dt, SensorSettings(opt.tactile_noise, opt.latency, opt.seed))
    noise = EKFNoise(tactile=max(opt.tactile_noise, 1e-6))
    ekf = RollingEKF(system, 1.0 / opt.control_rate, latency=opt.latency, noise=noise)
    return EstimatorSource(ekf, pads, x0)


def track_plan(
    plan: Plan | Path | str | None = None,
    cfg: dict | None = None,
    options: MujocoOptions | None = None,
    prepared: PreparedTrack | None = None,
    steps: Steps | None = None,
    allow_model_mismatch: bool = False,
) -> MujocoTrackRun:
    """Track ``plan`` (a :class:`~ocp.plan.Plan` or its file) with MuJoCo as the plant
    and on casroll's plant, and compare (module docstring). A lost contact does not raise:
    MuJoCo's run stops there, casroll's loop runs as long, and :attr:`MujocoTrackRun.lost`
    says when and which (the CLI exits 1 on it).

    Example::

        from casroll.mujoco.track import plot_track, track_plan

        tr = track_plan("plan.npz")  # made by casroll plan with the default configuration
        print(tr.summary["mujoco_vs_casroll"]["loci_mm"], tr.lost)
        tr.save("out"); plot_track(tr, "out")
    """
    steps = steps or Steps(enabled=False)
    if prepared is None:
        if plan is None:
            raise ValueError("track_plan: give a plan (or a PreparedTrack)")
        with steps("track: the plan checked, symbolic model and MuJoCo scene"):
            prepared = prepare_track(cfg, plan, options, allow_model_mismatch)
    p = prepared
    opt, tracker, plant = p.options, p.tracker, p.plant
    T = float(p.plan.T)
    settings = LoopSettings(control_rate=opt.control_rate, plant=p.plant_model)
    source = _estimator_source(p.model, opt, p.x0) if opt.estimator else None
    how = "the EKF's estimate" if opt.estimator else "MuJoCo's state"
    with steps(f"track: MuJoCo loop ({T:g} s, the law reads {how})"):
        run = MujocoLoop(tracker, settings).run(
            p.x0, p.reference, T, params=p.params, state_source=source
        )
    ident = {
        "task": NAME,
        "model": model_definition(plant),  # the plant, as casroll compare's tracked.npz
        "model_hash": model_hash(plant),
        "tracker_model_hash": model_hash(p.model),
        "plan_model_hash": p.plan.model_hash,
    }
    run.result.meta.update(
        ident,
        plant_model={
            "object_mass_scale": p.plant_model.object_mass_scale,
            "friction_scale": opt.friction_scale,
        },
        sensors=(
            {"tactile_noise": opt.tactile_noise, "latency": opt.latency, "seed": opt.seed}
            if opt.estimator
            else None
        ),
    )
    mu, fn_min = float(p.cfg["control"]["mu"]), float(p.cfg["control"]["fn_min"])
    T_run = float(run.result.t[-1])
    ref = cmp_c = versus = None
    if T_run > 0:
        with steps(f"track: casroll's own loop on its plant ({T_run:g} s)"):
            period = 1.0 / opt.control_rate
            sim = Simulator(
                tracker,
                dt=period / 4,
                control_rate=opt.control_rate,
                plant=plant,
                compiled=simulator_options(p.cfg)["compiled"],
                tolerances=Tolerances(**p.cfg["checks"]),
            )
            ref = sim.run(p.x0, p.reference, T_run, params=p.params, every=1)
            ref.meta.update(ident, plant="casroll")
        cmp_c = compare(p.plan, ref, plant, mu=mu, fn_min=fn_min)
        versus = compare_loops(plant, run, ref, skip=opt.skip, targets=loop_targets(plant))
    cmp_m = compare(p.plan, run.result, plant, mu=mu, fn_min=fn_min)
    est = estimation_errors(plant, run.result.x, run.x_law) if opt.estimator else None
    out = MujocoTrackRun(p, run, ref, cmp_m, cmp_c, versus, est, {})
    out.summary = track_summary(out)
    return out


# ---------------------------------------------------------------------- figures
def plot_track(tr: MujocoTrackRun, out_dir: Path | str) -> list[Path]:
    """Write ``track_loci.png`` (per locus: planned dashed, casroll's tracked run and
    MuJoCo's; the effectors' plates' edges dotted, as ``casroll compare``'s figures),
    ``track_locus_error.png`` (each tracked run's distance from the plan, and MuJoCo's from
    casroll's, per locus [mm]) and ``track_forces.png`` (normal forces: plan, casroll,
    MuJoCo) to ``out_dir``; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    system = tr.prepared.plant
    L = system.layout
    cm, cc = tr.planned_mujoco, tr.planned_casroll
    edges = plate_edges(system)
    state = tr.summary["state"]
    paths = []

    fig, axes = plt.subplots(2, 2, figsize=(10, 8.5))
    for ax, (label, _, surf), block in zip(axes.T.ravel(), LOCI, _BLOCKS, strict=True):
        iu, iv = L.U.indices(L.U.names_of(block))
        ax.plot(cm.U_plan[:, iu], cm.U_plan[:, iv], "--", lw=2, label="planned")
        if cc is not None:
            ax.plot(cc.U_sim[:, iu], cc.U_sim[:, iv], "-", lw=1.6, label="tracked, casroll")
        ax.plot(cm.U_sim[:, iu], cm.U_sim[:, iv], "-.", lw=1.0, label="tracked, MuJoCo")
        ax.plot(cm.U_plan[0, iu], cm.U_plan[0, iv], "ko", ms=4, label="planned start")
        ax.plot(cm.U_sim[0, iu], cm.U_sim[0, iv], "kx", ms=6, label="tracked start (perturbed)")
        title = label
        if label in edges:
            draw_plate_edges(ax, edges[label])
            m = cm.summary.get("plate", {}).get(label, {}).get("tracked")
            if m is not None:
                title += f": MuJoCo {m['margin_mm']:.1f} mm inside"
        s = getattr(system, surf)
        lu, lv = L.U.labels_of(block)
        ax.set(xlabel=f"{lu} ({s.name})", ylabel=f"{lv} ({s.name})", title=title)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"Contact loci: plan vs tracked on casroll's plant and in MuJoCo ({state} state)")
    fig.tight_layout()
    paths.append(out / f"{NAME}_loci.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for j, (label, _, _) in enumerate(LOCI):
        c = f"C{j}"
        ax.plot(cm.t, 1e3 * cm.locus_error[label], "-", color=c, label=f"{label}: MuJoCo - plan")
        if cc is not None:
            ax.plot(cc.t, 1e3 * cc.locus_error[label], "--", color=c, label="casroll - plan")
    if tr.versus is not None:
        s = tr.versus["series"]
        ax.plot(s["t"], 1e3 * s["loci_m"].max(axis=1), "k:", label="MuJoCo - casroll (largest)")
    ax.set(
        xlabel="time [s]",
        ylabel="contact point distance [mm]",
        title="Tracked - planned contact loci (distance on each body)",
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    paths.append(out / f"{NAME}_locus_error.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for k in range(2):
        c = f"C{k}"
        ax.plot(cm.t, cm.fn_plan[:, k], "--", color=c, lw=2, label=f"contact {k + 1} planned")
        if cc is not None:
            ax.plot(cc.t, cc.fn_sim[:, k], "-", color=c, lw=1.6, alpha=0.6, label="casroll")
        ax.plot(cm.t, cm.fn_sim[:, k], ":", color=c, lw=1.2, label="MuJoCo")
    ax.axhline(cm.summary.get("fn_min_N", 0.0), color="k", lw=0.8, ls=":", label="fn_min")
    ax.set(xlabel="time [s]", ylabel="normal force fn [N]", title="Normal forces")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=2)
    fig.tight_layout()
    paths.append(out / f"{NAME}_forces.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)
    return paths
