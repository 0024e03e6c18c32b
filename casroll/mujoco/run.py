"""A paper task with MuJoCo as the plant, end to end: the API behind ``casroll mujoco``.

:func:`run_task` builds the system and the task from a configuration (``[mujoco]`` and the
rest, :mod:`casroll.scenario.config`), runs casroll's law in MuJoCo's loop
(:class:`~casroll.mujoco.loop.MujocoLoop`) with the law reading either the EKF's estimate
from the robot's sensing (default) or the state reconstructed from MuJoCo, runs casroll's
own sampled-data closed loop of the same task over the same time
(:func:`~casroll.mujoco.compare.casroll_loop`), and summarises (:func:`task_summary`):

* ``versus_casroll``: the object's position [mm] and angle [mrad] and each contact locus
  [mm] against casroll's loop, the normal forces (largest relative and absolute
  difference after the start-up);
* ``contacts``: MuJoCo's slip distance and largest slip speed per contact, the smallest
  normal force, ``lost`` (``None`` or the time and the contact);
* ``estimation``: the estimate's largest error against MuJoCo's state at every control
  step -- the object's position [mm] and angle [mrad], the four contact points [mm]
  (``None`` with the true state).

:meth:`MujocoTaskRun.save` writes ``<task>.npz`` (the MuJoCo loop, a
:class:`~casroll.sim.result.SimResult` that records the model it was controlled with, so
``casroll export`` and the viewer read it), ``<task>_contacts.npz`` (per MuJoCo step) and
``<task>_casroll.npz`` (casroll's own loop). Every number of the summary is recomputed
from these files by ``tests/test_mujoco_cli.py``.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from casroll.base.defaults import DEFAULTS
from casroll.base.progress import Steps
from casroll.control.law import Tracker
from casroll.crosscheck.scene import SceneError
from casroll.estimator.ekf import EKFNoise, RollingEKF
from casroll.model.identity import model_definition, model_hash
from casroll.model.system import TwoArmSystem
from casroll.mujoco.compare import _points, casroll_loop, compare_loops, loop_targets
from casroll.mujoco.loop import (
    LoopSettings,
    MujocoLoop,
    MujocoRun,
    _rot,
    loop_contact_settings,
    require_mujoco,
)
from casroll.mujoco.scene import PlantModel, build_spec
from casroll.mujoco.sensors import EstimatorSource, SensorSettings, TactilePads
from casroll.scenario.config import ConfigError, build_system
from casroll.scenario.tasks import TASKS, Task, law_params, make_task, simulator_options
from casroll.sim.result import SimResult

__all__ = [
    "MujocoOptions",
    "MujocoTaskRun",
    "PreparedTask",
    "check_scene",
    "check_surfaces",
    "estimation_errors",
    "options_from_config",
    "prepare_task",
    "run_task",
    "task_summary",
]


#: The built-in surfaces whose contacts the MuJoCo plant holds from the task's start (the
#: paper's: a ball between two plates). The others start without contact in MuJoCo.
SUPPORTED_OBJECTS = ("sphere",)
SUPPORTED_EFFECTORS = ("plane",)


@dataclass(frozen=True)
class MujocoOptions:
    """The ``[mujoco]`` settings of a run (see ``DEFAULTS['mujoco']``).

    estimator : the law reads the EKF's estimate (True) or MuJoCo's reconstructed state;
    tactile_noise [m], latency [s], seed : the tactile pads'; object_mass_scale,
    friction_scale : the plant's error (:class:`~casroll.mujoco.scene.PlantModel`);
    control_rate [Hz]; skip [s] : the start-up the normal-force comparison leaves out;
    compare : also run casroll's own loop and compare.
    """

    estimator: bool = True
    tactile_noise: float = 5e-4
    latency: float = 1e-3
    seed: int = 0
    object_mass_scale: float = 1.0
    friction_scale: float = 1.0
    control_rate: float = 1000.0
    skip: float = 0.01
    compare: bool = True

    def __post_init__(self) -> None:
        SensorSettings(self.tactile_noise, self.latency, self.seed)  # ValueError by name
        PlantModel(self.object_mass_scale, self.friction_scale)
        LoopSettings(control_rate=self.control_rate)
        if not (math.isfinite(self.skip) and self.skip >= 0):
            raise ValueError(f"MujocoOptions: skip must be >= 0 [s], got {self.skip!r}")

    @property
    def plant(self) -> PlantModel:
        return PlantModel(self.object_mass_scale, self.friction_scale)


def options_from_config(cfg: dict, **changes) -> MujocoOptions:
    """The options of ``cfg['mujoco']`` (validated by the configuration), with ``changes``."""
    m = {**DEFAULTS["mujoco"], **cfg.get("mujoco", {}), **changes}
    return MujocoOptions(**{k: m[k] for k in MujocoOptions.__dataclass_fields__})


@dataclass
class MujocoTaskRun:
    """A task's MuJoCo loop (``run``), casroll's loop (``reference``; None without
    ``compare``), the comparison (:func:`~casroll.mujoco.compare.compare_loops`), the
    estimation errors and the summary (:func:`task_summary`)."""

    name: str
    system: TwoArmSystem
    run: MujocoRun
    reference: SimResult | None
    comparison: dict | None
    estimation: dict | None
    summary: dict

    @property
    def lost(self) -> dict | None:
        return self.run.lost

    def save(self, folder: Path | str) -> list[Path]:
        """``<name>.npz``, ``<name>_contacts.npz`` and ``<name>_casroll.npz``."""
        folder = Path(folder)
        paths = self.run.save(folder, self.name)
        if self.reference is not None:
            paths.append(self.reference.save(folder / f"{self.name}_casroll.npz"))
        return paths


def check_scene(
    system: TwoArmSystem, task: Task, options: MujocoOptions | None = None, mu: float = 0.5
) -> None:
    """Refuse (:class:`~casroll.crosscheck.scene.SceneError`, a ConfigError: exit 2) a
    scene MuJoCo's plant cannot represent faithfully -- an arm that is neither a free
    effector nor a URDF or PUMA-like joint arm, a surface with no verified primitive that
    is not convex where the contacts move -- by building the plant's spec for the task's
    start (nothing is run)."""
    require_mujoco()
    options = options or MujocoOptions()
    X = system.layout.x
    x0 = task.x0
    loci = {
        "effector1": np.vstack([x0[X["U1"]]]),
        "object": np.vstack([x0[X["U2"]], x0[X["U4"]]]),
        "effector2": np.vstack([x0[X["U3"]]]),
    }
    build_spec(system, loci, loop_contact_settings(float(mu)), options.plant)


@dataclass
class PreparedTask:
    """What :func:`prepare_task` built and checked (nothing run yet)."""

    name: str
    cfg: dict
    system: TwoArmSystem
    task: Task
    tracker: Tracker
    params: np.ndarray
    options: MujocoOptions


def scene_part_name(value) -> str:
    """How an error names a ``model.object``/``model.effector`` value: a built-in name as
    written, a chart table (``[model.object]``) by its ``name`` and not as the whole table."""
    if isinstance(value, dict):
        return f"a chart table (name {value.get('name', 'unnamed')!r})"
    return repr(value)


def check_surfaces(m: dict, command: str) -> None:
    """Refuse (:class:`~casroll.crosscheck.scene.SceneError`) an object or effector surface
    of the configuration's ``[model]`` table ``m`` that the MuJoCo plant cannot hold yet;
    ``command`` names the command in the message."""
    for which, ok in (("object", SUPPORTED_OBJECTS), ("effector", SUPPORTED_EFFECTORS)):
        use = f"use model.{which} = {' or '.join(repr(v) for v in ok)}"
        if isinstance(m[which], dict):
            raise SceneError(
                f"{command}: model.{which} = {scene_part_name(m[which])} is not "
                f"supported by the MuJoCo plant yet: a chart surface has no MuJoCo geom "
                f"(it would need a mesh); {use}"
            )
        if m[which] not in ok:
            raise SceneError(
                f"{command}: model.{which} = {m[which]!r} is not supported by the MuJoCo "
                f"plant yet: MuJoCo's geom for it reports no contact at the task's start "
                f"(the contacts start at zero penetration; measured for the ellipsoid object "
                f"and the cylinder and torus effectors); {use}"
            )


def prepare_task(cfg: dict, name: str, options: MujocoOptions | None = None) -> PreparedTask:
    """Build the system, the task and the law of ``cfg`` and check the scene (bad input
    raises ConfigError, SceneError or MissingExtraError: nothing is run)."""
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; choose one of {', '.join(TASKS)}")
    require_mujoco()
    check_surfaces(cfg["model"], "casroll mujoco")
    options = options or options_from_config(cfg)
    T, rate = float(cfg["simulate"]["T"]), options.control_rate
    periods = round(T * rate)
    if periods < 1 or abs(periods / rate - T) > 1e-9:  # the loop's rule, before any work
        raise ConfigError(
            f"casroll mujoco: simulate.T = {T:g} s must be a whole number (>= 1) of control "
            f"periods 1/mujoco.control_rate = {1.0 / rate:g} s; change simulate.T or "
            f"mujoco.control_rate"
        )
    if options.estimator and options.latency >= T:
        raise ConfigError(
            f"casroll mujoco: mujoco.latency = {options.latency:g} s is not shorter than "
            f"simulate.T = {T:g} s: no tactile reading that old arrives within the run (the "
            f"pads would repeat their first one); give a latency below T"
        )
    system = build_system(cfg)
    task = make_task(system, name, cfg)
    tracker = Tracker(system, task.output)
    params = law_params(cfg, tracker)
    check_scene(system, task, options, float(params[tracker.layout.params.index("mu")]))
    return PreparedTask(name, cfg, system, task, tracker, params, options)


def estimation_errors(system: TwoArmSystem, x: np.ndarray, x_law: np.ndarray) -> dict:
    """Largest error of the states the law read (``x_law``) against the true ones (``x``)
    over all control steps: the object's position [mm] and angle [mrad] (of
    ``R_true^T R_estimate``), the four contact points in their bodies' frames [mm]."""
    L = system.layout
    pos = np.linalg.norm(x[:, L.x["X2"]] - x_law[:, L.x["X2"]], axis=1)
    ang = np.array(
        [
            np.arccos(np.clip((np.trace(_rot(a).T @ _rot(b)) - 1) / 2, -1, 1))
            for a, b in zip(x[:, L.x["Phi2"]], x_law[:, L.x["Phi2"]], strict=True)
        ]
    )
    pts = np.linalg.norm(_points(system, x) - _points(system, x_law), axis=2)
    return {
        "object_position_mm": float(1e3 * pos.max()),
        "object_angle_mrad": float(1e3 * ang.max()),
        "contact_points_mm": [float(1e3 * pts[:, j].max()) for j in range(4)],
    }


def task_summary(tr: MujocoTaskRun | None = None, **parts) -> dict:
    """The summary of a task run (module docstring); ``parts`` when ``tr`` is None:
    ``name, run, comparison, estimation, options``."""
    if tr is not None:
        parts = {
            "name": tr.name,
            "run": tr.run,
            "comparison": tr.comparison,
            "estimation": tr.estimation,
        }
    run: MujocoRun = parts["run"]
    cmp = parts["comparison"]
    meta = run.result.meta
    cs = run.contacts.summary()
    versus = None
    if cmp is not None:
        fn_m, fn_c = cmp["series"]["fn_mujoco"], cmp["series"]["fn_casroll"]
        late = cmp["series"]["t"] >= cmp["skip_s"]
        dfn = np.abs(fn_m - fn_c)[late]
        versus = {
            "object_position_mm": cmp["object_position_mm"],
            "object_angle_mrad": cmp["object_angle_mrad"],
            "loci_mm": cmp["loci_mm"],
            "normal_force_rel": cmp["normal_force_rel"],
            "normal_force_N": [float(dfn[:, k].max()) if dfn.size else None for k in range(2)],
            "skip_s": cmp["skip_s"],
            "checks": cmp["checks"],
            "ok": cmp["ok"],
        }
    return {
        "task": parts["name"],
        "state": meta["state"],
        "T": meta["T"],
        "control_rate": meta["control_rate"],
        "mujoco_dt": meta["dt"],
        "plant": {
            "object_mass": meta["plant_object_mass"],
            "model_object_mass": meta["model_object_mass"],
            "friction": meta["friction"],
        },
        "versus_casroll": versus,
        "contacts": {
            "slip_distance_mm": cs["slip_distance_mm"],
            "max_slip_speed_mm_s": cs["max_slip_speed_mm_s"],
            "min_normal_force_N": cs["min_normal_force_N"],
            "lost": run.lost,
        },
        "estimation": parts["estimation"],
        "wall_time_s": meta["wall_time_s"],
        "cpu_time_s": meta["cpu_time_s"],
        "real_time_factor": meta["real_time_factor"],
    }


def run_task(
    cfg: dict | None = None,
    name: str = "centering",
    options: MujocoOptions | None = None,
    prepared: PreparedTask | None = None,
    steps: Steps | None = None,
) -> MujocoTaskRun:
    """Run the paper task ``name`` of ``cfg`` (default: the defaults) with MuJoCo as the
    plant (module docstring). A lost contact does not raise: the run stops there and
    :attr:`MujocoTaskRun.lost` says when and which (the CLI exits 1 on it).

    Example::

        from casroll.mujoco.run import run_task
        from casroll.scenario.config import load_config

        tr = run_task(load_config(overrides=["simulate.T=0.5"]), "centering")
        print(tr.summary["versus_casroll"]["object_position_mm"], tr.lost)
        tr.save("out")
    """
    steps = steps or Steps(enabled=False)
    if prepared is None:
        cfg = copy.deepcopy(DEFAULTS) if cfg is None else cfg
        with steps(f"{name}: symbolic model and MuJoCo scene"):
            prepared = prepare_task(cfg, name, options)
    pt = prepared
    name = pt.name
    opt = pt.options if options is None else options
    system, task, tracker = pt.system, pt.task, pt.tracker
    settings = LoopSettings(control_rate=opt.control_rate, plant=opt.plant)
    source = None
    if opt.estimator:
        dt = loop_contact_settings(1.0).dt  # MuJoCo's step: the pads sample at every one
        pads = TactilePads(system, dt, SensorSettings(opt.tactile_noise, opt.latency, opt.seed))
        noise = EKFNoise(tactile=max(opt.tactile_noise, 1e-6))
        ekf = RollingEKF(system, 1.0 / opt.control_rate, latency=opt.latency, noise=noise)
        source = EstimatorSource(ekf, pads, task.x0)
    how = "the EKF's estimate" if opt.estimator else "MuJoCo's state"
    with steps(f"{name}: MuJoCo loop ({task.T:g} s, the law reads {how})"):
        run = MujocoLoop(tracker, settings).run(
            task.x0, task.reference, task.T, params=pt.params, state_source=source
        )
    run.result.meta.update(
        task=name,
        model=model_definition(system),  # the model the law was made with
        model_hash=model_hash(system),
        plant_model={
            "object_mass_scale": opt.object_mass_scale,
            "friction_scale": opt.friction_scale,
        },
        sensors=(
            {"tactile_noise": opt.tactile_noise, "latency": opt.latency, "seed": opt.seed}
            if opt.estimator
            else None
        ),
    )
    ref = cmp = None
    T_run = float(run.result.t[-1])
    if opt.compare and T_run > 0:
        with steps(f"{name}: casroll's own closed loop ({T_run:g} s)"):
            compiled = simulator_options(pt.cfg)["compiled"]
            ref = casroll_loop(
                tracker,
                task.x0,
                task.reference,
                T_run,
                opt.control_rate,
                params=pt.params,
                compiled=compiled,
            )
            ref.meta.update(
                task=name,
                model=model_definition(system),
                model_hash=model_hash(system),
                plant="casroll",
            )
        cmp = compare_loops(system, run, ref, skip=opt.skip, targets=loop_targets(system))
    est = estimation_errors(system, run.result.x, run.x_law) if opt.estimator else None
    out = MujocoTaskRun(name, system, run, ref, cmp, est, {})
    out.summary = task_summary(out)
    return out
