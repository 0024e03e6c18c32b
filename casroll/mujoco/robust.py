"""The robustness scenario of ``casroll mpc`` with MuJoCo as the true plant.

:func:`run_robustness` takes :class:`ocp.robustness.Scenario` (the controller's model has
the object's mass ``mass_error`` off, the true friction is ``mu_factor`` times the model's,
a push, measurement noise), plans the grasp adaptation offline on the *model*, and runs
each controller of ``which`` -- (a) ``tracker``, (b) ``tracker+I``, (c) ``mpc+replan``, (d)
``mpc+est`` (c with the online model-error estimator and the robust design cone,
:class:`casroll.estimator.model_error.ModelErrorEstimator`; its row adds the estimated mass)
and the ablation ``tracker+I@mpc_cone``, built as :func:`ocp.robustness.run_scenario` builds
them -- in MuJoCo's loop (:class:`~casroll.mujoco.loop.MujocoLoop`) instead of casroll's
own true plant:

* MuJoCo's object has the scenario's true mass and inertia (``PlantModel.object_mass_scale
  = 1 / (1 + mass_error)``) and MuJoCo's Coulomb and torsional friction are the model's
  times ``mu_factor`` (``friction_scale``);
* the push is an external force on the object's centre of mass (``xfrc_applied``), held
  over each control period that starts inside the push (as the casroll plant holds it);
* the controllers read either MuJoCo's true state (reconstructed from its bodies) with the
  scenario's measurement noise (``estimator=False``, the default: the same noise model and
  seed as ``casroll mpc``) or the EKF's estimate from the robot's sensing (effector poses
  and rates, the tactile pads; ``estimator=True``, :mod:`casroll.mujoco.sensors`).

Measured per MuJoCo step and contact, from MuJoCo's contact forces (``mj_contactForce``):
the normal force, the tangential force, their cone margin ``mu_true fn - |Ft|`` [N] with
MuJoCo's own friction coefficient; MuJoCo's slip speed and slip distance
(:class:`~casroll.mujoco.loop.ContactLog`). MuJoCo's soft contact keeps its forces inside
its elliptic cone: the margin goes to zero where a contact slides, and the slip is the
measured slip distance (not a flag). A contact MuJoCo stops reporting ends that
controller's run (``lost``: its time and contact); the other controllers still run.

:meth:`MujocoRobustness.save` writes, per controller, ``robustness_<stem>.npz`` (a
:class:`~casroll.sim.result.SimResult` recording the model it was controlled with),
``robustness_<stem>_contacts.npz`` (per MuJoCo step) and ``robustness_<stem>_forces.npz``
(per MuJoCo step: normal and tangential force, torsion moment, cone margin), plus
``robustness_table.md`` and ``robustness_summary.json`` (:meth:`MujocoRobustness.summary`).
"""

from __future__ import annotations

import json
import logging
import math
import time
from contextlib import nullcontext
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np

from casroll.base.files import atomic_write, save_npz
from casroll.control.law import OUTPUT_II, Tracker
from casroll.estimator.ekf import EKFNoise, RollingEKF
from casroll.model.identity import model_definition, model_hash
from casroll.model.system import paper_system
from casroll.mpc import (
    MeasurementNoise,
    Push,
)
from casroll.mpc.plant import noisy
from casroll.mujoco.loop import (
    LoopSettings,
    MujocoLoop,
    MujocoRun,
    PlantView,
    loop_contact_settings,
    require_mujoco,
)
from casroll.mujoco.scene import PlantModel
from casroll.mujoco.sensors import EstimatorSource, SensorSettings, TactilePads
from ocp.compare import plan_reference
from ocp.problem import grasp_adaptation_problem
from ocp.robustness import ABLATION, CONTROLLERS, ESTIMATED, Scenario, scenario_controller
from ocp.solve import GraspPlanner

__all__ = [
    "FILE_STEMS",
    "MujocoRobustness",
    "RobustnessRun",
    "StepForces",
    "robustness_table",
    "run_robustness",
]

log = logging.getLogger(__name__)

#: A controller's name -> the stem of its files (``robustness_<stem>.npz``).
FILE_STEMS = {
    "tracker": "tracker",
    "tracker+I": "tracker_I",
    "mpc+replan": "mpc_replan",
    ESTIMATED: "mpc_est",
    ABLATION: "tracker_I_mpc_cone",
}


@dataclass
class StepForces:
    """MuJoCo's contact forces per MuJoCo step (S) and contact (axis 1: contact 1, 2):
    ``t`` (S,) [s] (the step's end), ``normal`` and ``tangential`` (``|Ft|``) [N],
    ``torsion`` (``|Mz|``) [N m], summed over the pair's contacts; ``mu`` MuJoCo's Coulomb
    coefficient (the true one)."""

    t: np.ndarray
    normal: np.ndarray
    tangential: np.ndarray
    torsion: np.ndarray
    mu: float

    UNITS: ClassVar[dict[str, str]] = {
        "t": "s",
        "normal": "N",
        "tangential": "N",
        "torsion": "N m",
        "cone_margin": "N",
    }

    @property
    def cone_margin(self) -> np.ndarray:
        """``mu fn - |Ft|`` (S, 2) [N]."""
        return self.mu * self.normal - self.tangential

    def save(self, path: Path) -> Path:
        arrays = {k: np.asarray(getattr(self, k)) for k in self.UNITS}
        arrays["meta"] = np.array(json.dumps({"units": self.UNITS, "mu": self.mu}))
        return save_npz(path, arrays)


class _Recorder:
    """The state the controller reads: ``inner`` (an
    :class:`~casroll.mujoco.sensors.EstimatorSource`, its sensors sampled every MuJoCo
    step) or, without it, the true reconstructed state with ``noise`` (drawn as ``casroll
    mpc`` draws it). MuJoCo's contact forces per step are the loop's read-out
    (:attr:`MujocoRun.forces <casroll.mujoco.loop.MujocoRun>`, :meth:`forces`)."""

    def __init__(self, system, mu: float, noise: MeasurementNoise, inner=None) -> None:
        require_mujoco()
        self.system, self.mu, self.noise, self.inner = system, float(mu), noise, inner
        self.rng = np.random.default_rng(noise.seed)
        if inner is not None and hasattr(inner, "on_step"):
            self.on_step = inner.on_step

    def __call__(self, k: int, t: float, view: PlantView) -> np.ndarray:
        if self.inner is not None:
            return self.inner(k, t, view)
        return noisy(self.system, view.x_true, self.noise, self.rng)

    def forces(self, run: MujocoRun) -> StepForces:
        """MuJoCo's forces per step of ``run`` (normal: the contact log's)."""
        f = run.forces
        return StepForces(
            f["time"],
            run.contacts.normal_force,
            np.linalg.norm(f["tangential"], axis=2),
            np.abs(f["torsion"]),
            self.mu,
        )


class _Driven:
    """A ``casroll.mpc`` controller as the loop's ``controller(k, t, x)``, keeping what
    each period's command says (QP binding, infeasible, re-plans, time)."""

    def __init__(self, ctrl, period: float) -> None:
        self.ctrl, self.period = ctrl, period
        self.cmds: list = []

    def __call__(self, k: int, t: float, x: np.ndarray):
        cmd = self.ctrl(t, x, self.period)
        self.cmds.append(cmd)
        return cmd.tau, bool(cmd.cone_ok)

    def arrays(self) -> dict[str, np.ndarray]:
        c = self.cmds
        return {
            "cone_ok": np.array([m.cone_ok for m in c], bool),
            "qp_binding": np.array([m.qp_binding for m in c], bool),
            "qp_violated": np.array([m.qp_violated for m in c], bool),
            "replanned": np.array([m.replanned for m in c], int),
            "wall_s": np.array([m.wall_s for m in c], float),
        }


@dataclass
class RobustnessRun:
    """One controller on the MuJoCo plant: the loop's run, MuJoCo's forces per step, the
    controller's per-period records and the table's row."""

    name: str
    run: MujocoRun
    forces: StepForces
    periods: dict
    row: dict

    @property
    def lost(self) -> dict | None:
        return self.run.lost


@dataclass
class MujocoRobustness:
    """What :func:`run_robustness` returns (module docstring)."""

    scenario: Scenario
    runs: dict
    goal: np.ndarray
    state: str
    replan: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    plant: dict = field(default_factory=dict)

    @property
    def rows(self) -> list[dict]:
        return [r.row for r in self.runs.values()]

    @property
    def lost(self) -> list[tuple[str, dict]]:
        """``(controller, lost)`` of every run that lost a contact."""
        return [(n, r.lost) for n, r in self.runs.items() if r.lost is not None]

    def summary(self) -> dict:
        """JSON-able: the scenario, the plant, how the controllers read the state, the rows
        (units in the keys), the re-planner's statistics, timings [s]."""
        sc = self.scenario
        return {
            "scenario": asdict(sc),
            "mu_true": sc.mu_true,
            "goal_position_m": [float(v) for v in self.goal],
            "plant": self.plant,
            "state": self.state,
            "rows": self.rows,
            "replan": self.replan,
            "timings_s": self.timings,
        }

    def save(self, folder: Path | str) -> list[Path]:
        """The files of the module docstring (not the summary: the caller writes it)."""
        folder = Path(folder)
        paths: list[Path] = []
        for name, r in self.runs.items():
            stem = f"robustness_{FILE_STEMS[name]}"
            paths += r.run.save(folder, stem)
            paths.append(r.forces.save(folder / f"{stem}_forces.npz"))
        table = robustness_table(self.rows)
        path = folder / "robustness_table.md"
        atomic_write(path, lambda t: Path(t).write_text(table + "\n"))
        return [*paths, path]


def _row(
    name: str, run: MujocoRun, forces: StepForces, periods: dict, goal, X2, skip: float
) -> dict:
    """The table's row of one controller's MuJoCo run (``X2``: the object position's
    slice of the state; ``skip`` [s] the start-up left out of the force minima)."""
    cs = run.contacts.summary()
    res = run.result
    err = np.asarray(res.x[-1, X2]) - np.asarray(goal, float)
    m = forces.cone_margin
    late = forces.t > skip
    if not late.any():  # a run that ended within the start-up: all of it
        late = np.ones(forces.t.size, bool)
    p = periods
    return {
        "controller": name,
        "T_s": float(res.t[-1]),
        "lost": run.lost,
        "slip_distance_mm": cs["slip_distance_mm"],
        "max_slip_speed_mm_s": cs["max_slip_speed_mm_s"],
        "min_normal_force_N": [float(np.min(forces.normal[late, k])) for k in range(2)],
        "dropout_steps": cs["steps_lost"],
        "skip_s": skip,
        "peak_normal_force_N": [float(np.max(forces.normal[:, k])) for k in range(2)],
        "min_cone_margin_N": [float(np.min(m[late, k])) for k in range(2)],
        "max_cone_use": [
            float(
                np.max(
                    forces.tangential[late, k]
                    / np.maximum(forces.mu * forces.normal[late, k], 1e-12)
                )
            )
            for k in range(2)
        ],
        # at T; a run that lost the grasp ended early (None; its last error: below)
        "final_object_error_mm": None if run.lost else float(1e3 * np.linalg.norm(err)),
        "last_object_error_mm": float(1e3 * np.linalg.norm(err)),
        "qp_binding_periods": int(p["qp_binding"].sum()),
        "qp_infeasible_periods": int(p["qp_violated"].sum()),
        "replans": int((p["replanned"] == 1).sum()),
        "replans_failed": int((p["replanned"] == -1).sum()),
        "controller_ms_median": float(1e3 * np.median(p["wall_s"])) if p["wall_s"].size else None,
        "wall_time_s": res.meta["wall_time_s"],
        "cpu_time_s": res.meta["cpu_time_s"],
    }


_COLUMNS = (
    ("controller", "controller", "{}"),
    ("slip_distance_mm", "MuJoCo slip distance, contact 1 / 2 [mm]", "{:.3f} / {:.3f}"),
    ("max_slip_speed_mm_s", "max slip speed 1 / 2 [mm/s]", "{:.2f} / {:.2f}"),
    ("min_normal_force_N", "least normal force 1 / 2 [N]", "{:.2f} / {:.2f}"),
    ("min_cone_margin_N", "least cone margin 1 / 2 [N]", "{:+.3f} / {:+.3f}"),
    ("dropout_steps", "MuJoCo steps without contact 1 / 2", "{} / {}"),
    ("lost", "contact lost", "{}"),
    ("final_object_error_mm", "final object error [mm]", "{:.3f}"),
    ("qp_binding_periods", "QP binding periods", "{}"),
    ("replans", "re-plans", "{}"),
)


def _cell(row: dict, key: str, fmt: str) -> str:
    v = row.get(key)
    if key == "lost":
        return "no" if v is None else f"contact {v['contact']} at {v['t']:.4g} s"
    if v is None:
        return "-"
    return fmt.format(*v) if isinstance(v, (list, tuple)) else fmt.format(v)


def robustness_table(rows: list[dict]) -> str:
    """The rows as one Markdown table."""
    head = "| " + " | ".join(c[1] for c in _COLUMNS) + " |"
    sep = "|" + "---|" * len(_COLUMNS)
    body = ["| " + " | ".join(_cell(r, k, f) for k, _, f in _COLUMNS) + " |" for r in rows]
    return "\n".join([head, sep, *body])


def run_robustness(
    sc: Scenario | None = None,
    which=CONTROLLERS,
    *,
    estimator: bool = False,
    sensors: SensorSettings | None = None,
    T: float | None = None,
    lost_after: float | None = None,
    skip: float = 0.01,
    make_system=None,
    compiled: bool | None = None,
    steps=None,
) -> MujocoRobustness:
    """The scenario ``sc`` (default: the defaults) with MuJoCo as the true plant for the
    controllers ``which`` (module docstring).

    ``estimator``: the controllers read the EKF's estimate from the robot's sensing
    (``sensors``: the tactile pads' noise, latency and seed) instead of MuJoCo's true state
    with the scenario's measurement noise; ``T``: the episodes' length [s] (default the
    plan's ``sc.T``; a whole number of control periods); ``lost_after`` [s]: a contact
    MuJoCo does not report for this long is lost (default one control period: MuJoCo's
    soft contact drops a sliding contact for single 0.1 ms steps, measured, and returns;
    see ``docs/mujoco_loop.md``); ``skip`` [s]: the start-up (MuJoCo's contact forces
    build up from zero) left out of the least normal force and cone margin;
    ``make_system(mass, name)`` the
    model (default :func:`casroll.model.system.paper_system`: the paper's free effectors);
    ``steps`` an optional progress reporter. A lost contact does not raise: that run stops
    there and its row says when and which.

    Example::

        from ocp.robustness import Scenario
        from casroll.mujoco.robust import run_robustness, robustness_table

        res = run_robustness(Scenario(), T=0.5)
        print(robustness_table(res.rows))
        res.save("out")
    """
    sc = Scenario() if sc is None else sc
    for w in which:
        if w not in FILE_STEMS:
            raise ValueError(f"unknown controller {w!r}; use any of {tuple(FILE_STEMS)}")
    T = sc.T if T is None else float(T)
    n = round(T / sc.control_period)
    if not (math.isfinite(T) and n >= 1 and abs(n * sc.control_period - T) <= 1e-9) or T > sc.T:
        raise ValueError(
            f"T = {T!r} s must be a whole number (>= 1) of control periods "
            f"{sc.control_period:g} s and at most the plan's {sc.T:g} s"
        )
    require_mujoco()
    if make_system is None:

        def make_system(mass, name):
            return paper_system(object_mass=mass, name=name)

    tic = time.perf_counter()
    model = make_system(sc.mass * (1 + sc.mass_error), "model")
    for k, arm in enumerate(model.arms):
        if not hasattr(getattr(arm, "body", None), "inertia"):
            from casroll.crosscheck.scene import SceneError

            raise SceneError(
                f"the MuJoCo robustness scenario drives free effectors only: arm {k + 1} is "
                f"{type(arm).__name__} (model.arms = 'free')"
            )
    problem = grasp_adaptation_problem(
        model,
        shift=sc.shift,
        move_time=sc.move_time,
        T=sc.T,
        N=sc.plan_N,
        mu=sc.mu_model,
        fn_min=sc.fn_min,
        edge_margin=0.0,  # as ocp.robustness.run_scenario plans it
    )
    with steps("mujoco robustness: offline plan (IPOPT)") if steps else nullcontext():
        plan = GraspPlanner(problem, quiet=True).solve()
    timings = {"offline_plan_s": time.perf_counter() - tic}
    ref = plan_reference(plan, model, dt=sc.control_period)
    goal = plan.X[-1, model.layout.x["X2"]]
    tracker = Tracker(model, OUTPUT_II)
    push = Push(sc.push_force, sc.push_start, sc.push_duration)
    noise = MeasurementNoise(sc.noise_contact, sc.noise_position, sc.noise_angle, sc.seed)
    plant = PlantModel(object_mass_scale=1.0 / (1.0 + sc.mass_error), friction_scale=sc.mu_factor)
    contact = loop_contact_settings(sc.mu_model)
    settings = LoopSettings(
        control_rate=1.0 / sc.control_period,
        contact=contact,
        plant=plant,
        lost_after=sc.control_period if lost_after is None else lost_after,
    )
    sensors = sensors or SensorSettings(hold=settings.lost_after)
    x0 = plan.X[0]

    def wrench(t: float) -> np.ndarray:
        return push.wrench(t)

    runs, rp = {}, {}
    for name in which:
        t0 = time.perf_counter()
        ctrl, params, source = scenario_controller(
            sc, name, tracker, ref, problem, plan, compiled=compiled, timings=timings
        )
        t_setup = time.perf_counter()
        ctrl.reset()  # builds what its periods need (as run_episode does)
        timings[f"{name}_controller_setup_s"] = time.perf_counter() - t_setup
        inner = None
        if estimator:
            dt = contact.dt
            pads = TactilePads(model, dt, sensors)
            ekf = RollingEKF(
                model,
                sc.control_period,
                latency=sensors.latency,
                noise=EKFNoise(tactile=max(sensors.noise, 1e-6)),
            )
            inner = EstimatorSource(ekf, pads, x0)
        rec = _Recorder(model, sc.mu_true, noise, inner)
        driven = _Driven(ctrl, sc.control_period)
        with steps(f"mujoco robustness: {name} ({T:g} s)") if steps else nullcontext():
            run = MujocoLoop(tracker, settings).run(
                x0,
                ref,
                T,
                params=params,
                state_source=rec,
                controller=driven,
                object_wrench=wrench,
            )
        timings[f"{name}_s"] = time.perf_counter() - t0
        run.result.meta.update(
            task="robustness",
            controller=name,
            model=model_definition(model),
            model_hash=model_hash(model),
            state=_state_name(estimator),
            push={"force_N": list(push.force), "start_s": push.start, "duration_s": push.duration},
        )
        forces = rec.forces(run)
        periods = driven.arrays()
        row = _row(name, run, forces, periods, goal, model.layout.x["X2"], skip)
        if name in ("mpc+replan", ESTIMATED) and sc.replan:
            rp = source.stats.as_dict()
            row.update(replans=rp["replans_ok"], replans_failed=rp["replans_failed"])
        if name == ESTIMATED:  # what the estimator made of the model's mass at the end
            m_hat, m_sd = ctrl.estimator.mass()
            row.update(mass_estimate_kg=float(m_hat), mass_estimate_sd_kg=float(m_sd))
        runs[name] = RobustnessRun(name, run, forces, periods, row)
        if run.lost is not None:
            log.warning("%s: %s", name, run.lost["message"])
    plant_info = {
        "object_mass_kg": sc.mass,
        "model_object_mass_kg": float(model.obj_body.mass),
        "object_mass_scale": plant.object_mass_scale,
        "friction": contact.friction * plant.friction_scale,
        "model_friction": sc.mu_model,
        "torsional_friction_m": contact.torsional * plant.friction_scale,
        "mujoco_dt_s": contact.dt,
        "lost_after_s": settings.lost_after,
        "control_rate_Hz": settings.control_rate,
    }
    return MujocoRobustness(sc, runs, goal, _state_name(estimator), rp, timings, plant_info)


def _state_name(estimator: bool) -> str:
    if estimator:
        return "estimated (EKF from effector and tactile sensing)"
    return "true (from MuJoCo) with the scenario's measurement noise"
