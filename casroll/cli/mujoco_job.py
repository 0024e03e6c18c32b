"""``casroll mujoco TASK``: a paper task with MuJoCo as the plant (the job behind the command).

:func:`prepare` applies the command's options to ``cfg['mujoco']``, validates them, builds
the system and the task and checks the scene (an arm with no kinematic tree, a surface
MuJoCo cannot represent, a missing ``mujoco`` package: exit 2, before any folder exists);
:func:`mujoco_job` runs :func:`casroll.mujoco.run.run_task` and writes ``<task>.npz``,
``<task>_contacts.npz``, ``<task>_casroll.npz`` and ``<task>_summary.json``. A lost contact
raises :class:`GraspLostError` *after* writing them (exit 1, the folder marked INCOMPLETE).

``casroll mujoco track PLAN.npz``: a saved plan tracked in MuJoCo's loop and on casroll's
plant (:func:`casroll.mujoco.track.track_plan`; the plan checked against the model, a plan
for another model refused: exit 2); writes ``track.npz``, ``track_contacts.npz``,
``track_casroll.npz``, the figures and ``track_summary.json`` (:func:`track_job`).

``casroll mujoco robustness``: the robustness scenario of ``casroll mpc`` (``[mpc]``) with
MuJoCo as the true plant for its controllers (:func:`casroll.mujoco.robust.run_robustness`);
writes the runs (``robustness_<controller>*.npz``), ``robustness_table.md`` and
``robustness_summary.json``; a grasp lost by any controller raises :class:`GraspLostError`
after all of them ran and everything was written (exit 1, marked INCOMPLETE).

``casroll mujoco reorient [PLAN.npz]``: a reorientation by rolling (the global system's
``reorient_plan.npz`` of ``casroll simulate reorient``, or planned here from ``[task]``)
tracked by the global law with MuJoCo as the plant and in casroll's global simulator
(:func:`casroll.mujoco.global_loop.run_reorient`, :func:`reorient_job`); writes
``reorient_mujoco.npz``, ``reorient_mujoco_contacts.npz``, ``reorient_global.npz``
(``reorient_plan.npz`` when planned here) and ``reorient_mujoco_summary.json``; a lost
contact: exit 1 after writing.

``casroll mujoco three_finger`` and ``casroll mujoco table``: the K-contact tasks of
:mod:`casroll.scenario.multi_tasks` in MuJoCo's loop and in casroll's
(:func:`casroll.mujoco.multi.run_multi_task`, :func:`multi_job`), the law reading the
state rebuilt from MuJoCo's bodies; writes ``<task>.npz``, ``<task>_contacts.npz``,
``<task>_casroll.npz`` and ``<task>_summary.json``; a lost contact: exit 1 after writing.
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

from casroll.base.files import atomic_write
from casroll.base.progress import Steps

__all__ = [
    "GraspLostError",
    "add_arguments",
    "mujoco_job",
    "multi_job",
    "prepare",
    "reorient_job",
    "reorient_lines",
    "robustness_job",
    "summary_lines",
    "track_job",
    "track_lines",
]

log = logging.getLogger(__name__)

#: The command's options -> the ``[mujoco]`` keys they set.
OPTIONS = {
    "tactile_noise": "tactile_noise",
    "latency": "latency",
    "object_mass_scale": "object_mass_scale",
    "friction_scale": "friction_scale",
    "seed": "seed",
}
#: The options that set the tactile pads (read by the estimator only).
PAD_OPTIONS = ("tactile_noise", "latency", "seed")
#: The options the robustness scenario sets itself (``[mpc]``: mass_error, mu_factor).
PLANT_OPTIONS = ("object_mass_scale", "friction_scale")
#: The command's tasks: the two paper tasks, the robustness scenario and plan -> track, and
#: the K-contact tasks (casroll.scenario.multi_tasks: three fingertips, plates on a table).
TASK_CHOICES = (
    "centering",
    "grasp_adaptation",
    "robustness",
    "track",
    "three_finger",
    "table",
    "reorient",
)
#: The K-contact tasks (casroll.mujoco.multi.run_multi_task).
MULTI_TASK_CHOICES = ("three_finger", "table")


class GraspLostError(RuntimeError):
    """A contact was lost in MuJoCo (the results up to then are written)."""


def _write_summary(out: Path, name: str, files: list[str], summary: dict) -> None:
    """``summary`` (with ``files``: the run's files and this one) as strict JSON (a NaN is
    an error, not a silent ``NaN``) in ``out / name``, atomically."""
    summary["files"] = [*files, name]
    text = json.dumps(summary, indent=2, sort_keys=True, allow_nan=False)
    atomic_write(out / name, lambda t: Path(t).write_text(text + "\n"))


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "task",
        choices=TASK_CHOICES,
        help="a paper task, or robustness: casroll mpc's scenario ([mpc]) on the MuJoCo plant "
        "(there the controllers read MuJoCo's state with the scenario's noise unless "
        "--estimator), or track PLAN.npz: a saved plan tracked in MuJoCo's loop and on "
        "casroll's plant, as casroll compare tracks it, or three_finger / table: a K-contact "
        "task (three fingertips; two plates and a table), the law reading MuJoCo's state, "
        "or reorient [PLAN.npz]: a reorientation by rolling (casroll simulate reorient's "
        "reorient_plan.npz, or planned from [task]) tracked by the global law in MuJoCo",
    )
    p.add_argument(
        "plan",
        nargs="?",
        metavar="PLAN.npz",
        help="with track: a plan written by 'casroll plan' for the configured model; with "
        "reorient (optional): a reorient_plan.npz of 'casroll simulate reorient'",
    )
    p.add_argument(
        "--allow-model-mismatch",
        action="store_true",
        help="with track: track a plan made for another model on purpose (the differences "
        "are listed in the summary); without it such a plan is refused (exit status 2)",
    )
    state = p.add_mutually_exclusive_group()
    state.add_argument(
        "--estimator",
        dest="estimator",
        action="store_true",
        default=None,
        help="the law reads the EKF's estimate from effector and tactile sensing (default; "
        "mujoco.estimator)",
    )
    state.add_argument(
        "--true-state",
        dest="estimator",
        action="store_false",
        help="the law reads the state reconstructed from MuJoCo's bodies",
    )
    p.add_argument("--tactile-noise", type=float, metavar="M", help="tactile noise [m] (5e-4)")
    p.add_argument("--latency", type=float, metavar="S", help="tactile latency [s] (1e-3)")
    p.add_argument("--seed", type=int, metavar="N", help="seed of the tactile noise (0)")
    p.add_argument(
        "--object-mass-scale",
        type=float,
        metavar="S",
        help="the plant's object mass and inertia / the model's (1: no model error)",
    )
    p.add_argument(
        "--friction-scale", type=float, metavar="S", help="MuJoCo's friction / control.mu (1)"
    )


def prepare(args: argparse.Namespace, cfg: dict):
    """The options into ``cfg['mujoco']``, checked; the task prepared (bad input: exit 2)."""
    from casroll.mujoco.loop import require_mujoco
    from casroll.mujoco.run import prepare_task
    from casroll.scenario.config import ConfigError, check_mujoco_values

    require_mujoco()  # a missing extra is reported before any work
    plan = getattr(args, "plan", None)
    if args.task == "track" and plan is None:
        raise ConfigError(
            "casroll mujoco track needs the plan to track: casroll mujoco track PLAN.npz "
            "(a plan written by casroll plan)"
        )
    if args.task == "reorient":
        return _prepare_reorient(args, cfg)
    if args.task != "track" and plan is not None:
        raise ConfigError(
            f"casroll mujoco {args.task} takes no plan ({plan}); to track a plan use "
            f"casroll mujoco track {plan}"
        )
    if args.task != "track" and getattr(args, "allow_model_mismatch", False):
        raise ConfigError(
            f"casroll mujoco {args.task}: --allow-model-mismatch is for casroll mujoco track "
            f"PLAN.npz (a plan made for another model); drop it"
        )
    if args.task == "robustness":
        return _prepare_robustness(args, cfg)
    if args.task in MULTI_TASK_CHOICES:
        return _prepare_multi(args, cfg)
    m = cfg["mujoco"]
    if args.estimator is not None:
        m["estimator"] = bool(args.estimator)
    for opt, key in OPTIONS.items():
        v = getattr(args, opt, None)
        if v is not None:
            m[key] = v
    names = {k: f"--{k.replace('_', '-')}" for k in OPTIONS}
    unused = [names[k] for k in PAD_OPTIONS if getattr(args, k, None) is not None]
    if not m["estimator"] and unused:  # they set the tactile pads, which only the EKF reads
        raise ConfigError(
            f"{', '.join(unused)} set(s) the tactile pads of the estimator, which the law does "
            f"not read with --true-state (mujoco.estimator = false): drop {', '.join(unused)} "
            f"or use --estimator"
        )
    try:
        check_mujoco_values(m)
    except Exception as err:  # name the option, not the key, when the option set it
        text = str(err)
        for key, flag in names.items():
            if getattr(args, key, None) is not None:
                text = text.replace(f"mujoco.{key}", flag)
        raise type(err)(text) from None
    if args.task == "track":
        from casroll.mujoco.track import prepare_track

        # bad file, another model's plan (unless --allow-model-mismatch): exit 2
        return prepare_track(cfg, Path(plan), allow_model_mismatch=args.allow_model_mismatch)
    return prepare_task(cfg, args.task)


def _refuse_estimator_options(args: argparse.Namespace, command: str, law: str, why: str):
    """The options given (of :data:`OPTIONS`) for a loop whose ``law`` reads the state
    rebuilt from MuJoCo's bodies; ``--estimator`` and the tactile pads' options refused
    there (ConfigError naming them, ``why`` there is no estimator)."""
    from casroll.scenario.config import ConfigError

    given = [k for k in OPTIONS if getattr(args, k, None) is not None]
    unused = (["--estimator"] if args.estimator else []) + [
        f"--{k.replace('_', '-')}" for k in given if k in PAD_OPTIONS
    ]
    if unused:
        raise ConfigError(
            f"{command}: {', '.join(unused)} not used: {law} reads the state rebuilt from "
            f"MuJoCo's bodies ({why}); drop {', '.join(unused)}"
        )
    return given


def _prepare_multi(args: argparse.Namespace, cfg: dict) -> dict:
    """``casroll mujoco three_finger | table``: a K-contact task (its own system, from
    casroll.scenario.multi_tasks), the law reading the state rebuilt from MuJoCo's bodies;
    the plant's error and the control rate from ``[mujoco]``, the length ``simulate.T``
    (bad input: ConfigError, exit 2)."""
    from casroll.base.defaults import DEFAULTS
    from casroll.mujoco.loop import LoopSettings
    from casroll.mujoco.scene import PlantModel
    from casroll.scenario.config import ConfigError, check_mujoco_values

    given = _refuse_estimator_options(
        args, f"casroll mujoco {args.task}", "the K-contact law", "no K-contact estimator yet"
    )
    changed = sorted(k for k, v in cfg["model"].items() if v != DEFAULTS["model"].get(k))
    if changed:
        raise ConfigError(
            f"casroll mujoco {args.task}: model.{changed[0]} is not used: the K-contact task "
            f"builds its own system (casroll.scenario.multi_tasks); drop the [model] settings"
        )
    m = cfg["mujoco"]
    for k in given:
        m[k] = getattr(args, k)
    check_mujoco_values(m)
    T = cfg["simulate"]["T"]
    plant = PlantModel(m["object_mass_scale"], m["friction_scale"])
    settings = LoopSettings(control_rate=m["control_rate"], plant=plant)
    period = 1.0 / settings.control_rate
    if abs(T / period - round(T / period)) > 1e-6 or round(T / period) < 1:
        raise ConfigError(
            f"simulate.T = {T!r} s must be a positive whole number of control periods "
            f"(1/mujoco.control_rate = {period:g} s)"
        )
    return {"multi": args.task, "T": float(T), "settings": settings, "skip": m["skip"]}


def _prepare_reorient(args: argparse.Namespace, cfg: dict) -> dict:
    """``casroll mujoco reorient [PLAN.npz]``: the plan (loaded and checked against the
    configured ball and plates, or None: planned by the job from ``[task]``), the plant's
    error and the control rate from ``[mujoco]`` (bad input: exit 2, nothing written)."""
    import numpy as np

    from casroll.base.files import InputError
    from casroll.model.global_system import GlobalSystem
    from casroll.mujoco.loop import LoopSettings
    from casroll.mujoco.scene import PlantModel
    from casroll.scenario.config import ConfigError, check_mujoco_values
    from ocp.jobs_reorient import reorient_problem
    from ocp.plan import Plan

    if getattr(args, "allow_model_mismatch", False):
        raise ConfigError(
            "casroll mujoco reorient: --allow-model-mismatch is for casroll mujoco track "
            "PLAN.npz; a reorientation plan must be the configured ball's: drop it"
        )
    given = _refuse_estimator_options(
        args, "casroll mujoco reorient", "the global law", "no estimator of the global system yet"
    )
    m = cfg["mujoco"]
    for k in given:
        m[k] = getattr(args, k)
    check_mujoco_values(m)
    problem = reorient_problem(cfg)  # the configured set-up (ConfigError for another)
    plan = None
    if args.plan is not None:
        where = f"casroll mujoco reorient: {args.plan}"
        plan = Plan.load(Path(args.plan))  # InputError: not a plan file
        if not plan.meta.get("global"):
            raise InputError(
                f"{where} is a plan of the roll-pitch-yaw system (casroll plan); track it with "
                f"casroll mujoco track {args.plan}, or give the reorient_plan.npz of casroll "
                f"simulate reorient"
            )
        if not plan.success or not all(
            np.all(np.isfinite(getattr(plan, k))) for k in ("X", "Xc", "tau")
        ):
            raise InputError(f"{where} did not converge or holds non-finite values: plan again")
        from casroll.model.atlas import atlas_for

        chart = int(plan.meta.get("chart", 0))
        atlas = atlas_for(problem.system.obj)
        if not 0 <= chart < len(atlas.charts):
            raise InputError(f"{where}: the plan's chart {chart} is not one of the ball's atlas")
        c = atlas.charts[chart]
        g = GlobalSystem.of(problem.system, obj_charts=(c, c))
        x0 = plan.X[0]
        if x0.size != g.layout.nx:
            raise InputError(
                f"{where}: its states have {x0.size} entries, the global system's {g.layout.nx}"
            )
        res = {k: v for k, v in g.consistency(x0).items() if k != "unit"}
        worst = max(res, key=res.get)
        if res[worst] > 1e-8:
            raise InputError(
                f"{where} was made for another model: its start is not a consistent state of "
                f"the configured ball and plates (residual {worst} = {res[worst]:.3g}); plan "
                f"again for this model (casroll simulate reorient)"
            )
    plant = PlantModel(m["object_mass_scale"], m["friction_scale"])
    settings = LoopSettings(control_rate=m["control_rate"], plant=plant)
    return {
        "reorient": True,
        "plan": plan,
        "plan_file": None if args.plan is None else str(args.plan),
        "problem": problem,
        "settings": settings,
        "skip": m["skip"],
    }


def reorient_job(cfg: dict, out: Path, steps: Steps | None = None, prepared=None) -> dict:
    """``casroll mujoco reorient``: plan (unless a plan was given), then track the plan in
    MuJoCo's loop and in casroll's global simulator
    (:func:`casroll.mujoco.global_loop.run_reorient`); write the files (module doc) and
    ``reorient_mujoco_summary.json``; returns the summary (raises :class:`GraspLostError`
    after writing when a contact was lost)."""
    from casroll.mujoco.global_loop import run_reorient
    from ocp.global_plan import GlobalPlanner

    steps = steps or Steps(enabled=False)
    out = Path(out)
    p = prepared
    plan, files = p["plan"], []
    if plan is None:
        with steps("reorient: the rolling path and the plan"):
            plan = GlobalPlanner(p["problem"], evaluation="auto").solve()
        files.append(plan.save(out / "reorient_plan.npz").name)
    with steps(f"reorient: MuJoCo's loop and casroll's global simulator ({plan.T:.3g} s plan)"):
        tr = run_reorient(
            plan,
            p["problem"].system,
            p["settings"],
            fn_min=cfg["control"]["fn_min"],
            cone_margin=cfg["control"]["cone_margin"],
            skip=p["skip"],
        )
    files += [q.name for q in tr.save(out)]
    summary = dict(tr.summary)
    summary["plan"]["file"] = p["plan_file"] or "reorient_plan.npz"
    _write_summary(out, "reorient_mujoco_summary.json", files, summary)
    for line in reorient_lines(summary):
        log.info("%s", line)
    if tr.lost is not None:
        raise GraspLostError(f"reorient: the grasp was lost: {tr.lost['message']}")
    return summary


def reorient_lines(s: dict) -> list[str]:
    """A reorientation's MuJoCo summary as a few readable lines for the log."""
    v, m, g = s["mujoco_vs_global"], s["mujoco"], s["global"]
    rel = [x for x in v["normal_force_rel"] if x is not None]
    force = f", normal force max {100 * max(rel):.3g} %" if rel else ""
    cone = m["least_cone_margin_N"]
    return [
        f"reorient {s['plan']['file']}: {s['T']:g} s, the global law reads MuJoCo's state",
        f"  MuJoCo: attitude error {m['attitude_error_mrad']:.3g} mrad, contacts "
        f"{m['contact_error_mm'][0]:.3g} / {m['contact_error_mm'][1]:.3g} mm from their "
        f"targets, least cone margin {'-' if cone is None else f'{cone:+.3g}'} N, "
        f"{len(m['chart_switches'])} chart switches",
        f"  global simulator: attitude error {g['attitude_error_mrad']:.3g} mrad, contacts "
        f"{g['contact_error_mm'][0]:.3g} / {g['contact_error_mm'][1]:.3g} mm, least cone "
        f"margin {g['least_cone_margin_N']:+.3g} N, {len(g['chart_switches'])} chart switches",
        f"  MuJoCo vs global: object {v['object_position_mm']:.3g} mm / "
        f"{v['object_angle_mrad']:.3g} mrad, loci max {max(v['loci_mm']):.3g} mm{force}, "
        f"slip {' / '.join(f'{d:.3g}' for d in v['slip_distance_mm'])} mm; checks "
        + ("all met" if v["ok"] else "missed: " + ", ".join(
            k for k, c in v["checks"].items() if not c["ok"])),
        f"  {s['cpu_time_s']:.3g} s CPU ({s['wall_time_s']:.3g} s wall) in MuJoCo's loop, "
        f"{s['global_cpu_time_s']:.3g} s CPU ({s['global_wall_time_s']:.3g} s wall) in the "
        f"global simulator",
    ]  # fmt: skip


def multi_job(cfg: dict, out: Path, steps: Steps | None = None, prepared=None) -> dict:
    """``casroll mujoco three_finger | table``: the prepared K-contact task in MuJoCo's loop
    and in casroll's (:func:`casroll.mujoco.multi.run_multi_task`); writes ``<task>.npz``,
    ``<task>_contacts.npz``, ``<task>_casroll.npz`` and ``<task>_summary.json``; returns
    the summary (raises :class:`GraspLostError` after writing when a contact was lost)."""
    from casroll.mujoco.multi import run_multi_task

    steps = steps or Steps(enabled=False)
    p = prepared
    with steps(f"{p['multi']}: MuJoCo's loop and casroll's"):
        tr = run_multi_task(p["multi"], p["T"], p["settings"], p["skip"])
    out = Path(out)
    files = [q.name for q in tr.save(out)]
    summary = dict(tr.summary)
    _write_summary(out, f"{tr.name}_summary.json", files, summary)
    v = summary["versus_casroll"]
    rel = [x for x in v["normal_force_rel"] if x is not None]
    force = f", normal force max {100 * max(rel):.3g} %" if rel else ""
    slip = " / ".join(f"{d:.3g}" for d in summary["contacts"]["slip_distance_mm"])
    log.info(
        "%s: %g s, %d contacts, the law reads MuJoCo's state\n  vs casroll's loop: object "
        "%.4g mm / %.4g mrad, loci max %.4g mm%s\n  MuJoCo slip distance %s mm; checks %s",
        tr.name,
        summary["T"],
        summary["K"],
        v["object_position_mm"],
        v["object_angle_mrad"],
        max(max(c) for c in v["loci_mm"]),
        force,
        slip,
        "all met"
        if v["ok"]
        else "missed: " + ", ".join(k for k, c in v["checks"].items() if not c["ok"]),
    )
    if tr.lost is not None:
        raise GraspLostError(f"{tr.name}: the grasp was lost: {tr.lost['message']}")
    return summary


def _prepare_robustness(args: argparse.Namespace, cfg: dict):
    """``casroll mujoco robustness``: the scenario of ``cfg['mpc']`` and the sensors,
    checked (bad input: ConfigError, exit 2)."""
    from casroll.mujoco.run import SUPPORTED_EFFECTORS, SUPPORTED_OBJECTS
    from casroll.mujoco.sensors import SensorSettings
    from casroll.scenario.config import ConfigError, check_mujoco_values
    from ocp.jobs_mpc import scenario_from_config

    given = [k for k in OPTIONS if getattr(args, k, None) is not None]
    plant = [f"--{k.replace('_', '-')}" for k in given if k in PLANT_OPTIONS]
    if plant:
        raise ConfigError(
            f"casroll mujoco robustness: {', '.join(plant)} not used: the scenario sets the "
            f"plant's error (mpc.mass_error, mpc.mu_factor); drop {', '.join(plant)}"
        )
    pads = [f"--{k.replace('_', '-')}" for k in given if k in PAD_OPTIONS]
    estimator = bool(args.estimator)  # robustness: the true state unless --estimator
    if pads and not estimator:
        raise ConfigError(
            f"{', '.join(pads)} set(s) the tactile pads of the estimator, which the "
            f"controllers read only with --estimator: drop {', '.join(pads)} or add --estimator"
        )
    m = cfg["mujoco"]
    for k in given:
        m[k] = getattr(args, k)
    check_mujoco_values(m)
    mdl = cfg["model"]
    if mdl["arms"] != "free":
        raise ConfigError(
            f"casroll mujoco robustness: model.arms = {mdl['arms']!r}; the scenario on the "
            f"MuJoCo plant drives free effectors (model.arms = 'free')"
        )
    for which, ok in (("object", SUPPORTED_OBJECTS), ("effector", SUPPORTED_EFFECTORS)):
        if mdl[which] not in ok:
            raise ConfigError(
                f"casroll mujoco robustness: model.{which} = {mdl[which]!r} is not supported "
                f"by the MuJoCo plant; use model.{which} = {' or '.join(map(repr, ok))}"
            )
    sc, which = scenario_from_config(cfg)  # ConfigError on a bad [mpc]
    sensors = SensorSettings(m["tactile_noise"], m["latency"], m["seed"], hold=sc.control_period)
    return {"scenario": sc, "which": which, "estimator": estimator, "sensors": sensors}


def robustness_job(cfg: dict, out: Path, steps: Steps | None = None, prepared=None) -> dict:
    """Run the prepared robustness scenario on the MuJoCo plant; write the runs, the table
    and ``robustness_summary.json``; returns the summary (raises :class:`GraspLostError`
    after writing when a controller lost the grasp)."""
    from casroll.mujoco.robust import robustness_table, run_robustness
    from casroll.scenario.config import build_system

    def make_system(mass, name):
        return build_system(cfg, object_mass=mass)

    p = prepared
    res = run_robustness(
        p["scenario"],
        p["which"],
        estimator=p["estimator"],
        sensors=p["sensors"],
        make_system=make_system,
        steps=steps,
    )
    out = Path(out)
    files = [q.name for q in res.save(out)]
    summary = res.summary()
    _write_summary(out, "robustness_summary.json", files, summary)
    log.info(
        "robustness scenario on the MuJoCo plant (true mu %.3g, the controllers read the %s):\n%s",
        p["scenario"].mu_true,
        res.state,
        robustness_table(res.rows),
    )
    if res.lost:
        which = "; ".join(f"{n}: {lost['message']}" for n, lost in res.lost)
        raise GraspLostError(f"robustness: the grasp was lost ({which})")
    return summary


def track_job(cfg: dict, out: Path, steps: Steps | None = None, prepared=None) -> dict:
    """``casroll mujoco track PLAN.npz``: track the prepared plan in MuJoCo's loop and on
    casroll's plant (:func:`casroll.mujoco.track.track_plan`); write ``track.npz``,
    ``track_contacts.npz``, ``track_casroll.npz``, the figures and ``track_summary.json``;
    returns the summary (raises :class:`GraspLostError` after writing when a contact was
    lost)."""
    from casroll.mujoco.track import NAME, plot_track, track_plan

    steps = steps or Steps(enabled=False)
    out = Path(out)
    tr = track_plan(prepared=prepared, steps=steps)
    files = [p.name for p in tr.save(out)]
    with steps("track: figures"):
        files += [p.name for p in plot_track(tr, out)]
    summary = dict(tr.summary)
    _write_summary(out, f"{NAME}_summary.json", files, summary)
    for line in track_lines(summary):
        log.info("%s", line)
    if tr.lost is not None:
        raise GraspLostError(f"track: the grasp was lost: {tr.lost['message']}")
    return summary


def track_lines(s: dict) -> list[str]:
    """A plan -> track summary as a few readable lines for the log."""
    lines = [f"track {s['plan']}: {s['T']:g} s, the law reads the {s['state']} state"]
    for who in ("mujoco", "casroll"):
        c = s[f"planned_vs_{who}"]
        if c is not None:
            loci = " / ".join(f"{v:.3g}" for v in c["loci_max_mm"])
            lines.append(f"  planned vs tracked ({who}): loci max {loci} mm (U1 / U2 / U3 / U4)")
    v = s["mujoco_vs_casroll"]
    if v is not None:
        rel = [x for x in v["normal_force_rel"] if x is not None]
        force = f", normal force max {100 * max(rel):.3g} %" if rel else ""
        lines.append(
            f"  MuJoCo vs casroll: loci max {max(v['loci_mm']):.3g} mm, object "
            f"{v['object_position_mm']:.3g} mm / {v['object_angle_mrad']:.3g} mrad{force}"
        )
    c = s["contacts"]
    slip = " / ".join(f"{d:.3g}" for d in c["slip_distance_mm"])
    lost = "none" if c["lost"] is None else c["lost"]["message"]
    lines.append(f"  MuJoCo slip distance {slip} mm (contact 1 / 2); contact lost: {lost}")
    return lines


def summary_lines(s: dict) -> list[str]:
    """The summary as a few readable lines for the log."""
    lines = [f"{s['task']}: {s['T']:g} s, the law reads the {s['state']} state"]
    v = s["versus_casroll"]
    if v is not None:
        rel = [x for x in v["normal_force_rel"] if x is not None]
        fn = [x for x in v["normal_force_N"] if x is not None]
        force = (
            f"normal force max {100 * max(rel):.3g} % ({max(fn):.3g} N)"
            if rel
            else f"normal force not compared (the run ended within the {v['skip_s']:g} s start-up)"
        )
        lines.append(
            f"  vs casroll's loop: object {v['object_position_mm']:.4g} mm / "
            f"{v['object_angle_mrad']:.4g} mrad, loci max {max(v['loci_mm']):.4g} mm, {force}"
        )
    c = s["contacts"]
    slip = " / ".join(f"{d:.3g}" for d in c["slip_distance_mm"])
    lost = "none" if c["lost"] is None else c["lost"]["message"]
    lines.append(f"  MuJoCo slip distance {slip} mm (contact 1 / 2); contact lost: {lost}")
    e = s["estimation"]
    if e is not None:
        lines.append(
            f"  estimation error max: object {e['object_position_mm']:.3g} mm / "
            f"{e['object_angle_mrad']:.3g} mrad, contact points "
            f"{max(e['contact_points_mm']):.3g} mm"
        )
    rtf = s["real_time_factor"]
    lines.append(f"  {s['wall_time_s']:.3g} s wall, real-time factor {rtf:.3g}")
    return lines


def mujoco_job(cfg: dict, out: Path, steps: Steps | None = None, prepared=None) -> dict:
    """Run the prepared task; write the files and ``<task>_summary.json``; returns the
    summary (raises :class:`GraspLostError` after writing when a contact was lost)."""
    from casroll.mujoco.run import run_task

    if isinstance(prepared, dict) and "scenario" in prepared:
        return robustness_job(cfg, out, steps, prepared)
    if isinstance(prepared, dict) and "multi" in prepared:
        return multi_job(cfg, out, steps, prepared)
    if isinstance(prepared, dict) and "reorient" in prepared:
        return reorient_job(cfg, out, steps, prepared)
    from casroll.mujoco.track import PreparedTrack

    if isinstance(prepared, PreparedTrack):
        return track_job(cfg, out, steps, prepared)
    steps = steps or Steps(enabled=False)
    out = Path(out)
    tr = run_task(prepared=prepared, steps=steps)
    files = [p.name for p in tr.save(out)]
    summary = dict(tr.summary)
    _write_summary(out, f"{tr.name}_summary.json", files, summary)
    for line in summary_lines(summary):
        log.info("%s", line)
    if tr.lost is not None:
        raise GraspLostError(f"{tr.name}: the grasp was lost: {tr.lost['message']}")
    return summary
