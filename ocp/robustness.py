"""The robustness scenario of ``casroll mpc``: grasp adaptation on the true plant, three ways.

The controller's model has the object's mass ``mass_error`` (-20 %) off, the true friction
coefficient is ``mu_factor`` (0.9) times the model's, the object is pushed (5 N for 50 ms at
t = 1 s) and the measurements are noisy (contact coordinates 0.2 mm, object pose 0.5 mm and
0.5 mrad). The offline plan is made on the model (:func:`ocp.problem.grasp_adaptation_problem`);
then the true plant (:class:`casroll.mpc.TruePlant`) runs under

* (a) ``tracker``: the paper's tracker on the offline plan;
* (b) ``tracker+I``: the same with integral action on the outputs;
* (c) ``mpc+replan``: the force-aware MPC with integral action, re-planning the grasp every
  ``replan_period`` s from the measured state (:class:`ocp.replan.Replanner`);
* (d) ``mpc+est`` (:data:`ESTIMATED`, on request): (c) with online estimation of the model's
  error (:class:`casroll.estimator.model_error.ModelErrorEstimator`: the wrench the wrong
  mass and the push put on the object, from the measured velocities and the commanded
  torques) fed to the MPC's force maps, and the robust design cone (every force row
  tightened by ``est_confidence`` standard deviations of the predicted force's error).

:func:`run_scenario` returns the episodes and one summary table (slip yes/no and for how
long, smallest cone margin of the TRUE forces with the TRUE mu, final object error, peak
normal force, QP and re-plan counts); :func:`plot_scenario` draws them side by side.
"""

from __future__ import annotations

import logging
import math
import time
from contextlib import nullcontext
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from casroll.base.defaults import DEFAULTS
from casroll.base.files import atomic_write
from casroll.control.law import Gains, Tracker
from casroll.estimator.model_error import ModelErrorEstimator, ModelErrorNoise
from casroll.model.system import paper_system
from casroll.mpc import (
    QP_SOLVERS,
    IntegralAction,
    MeasurementNoise,
    MpcController,
    MpcQP,
    Push,
    TrackerController,
    TruePlant,
    run_episode,
)
from casroll.scenario.config import MPC_RANGES, check_mpc_values

from .compare import plan_reference
from .problem import grasp_adaptation_problem
from .reduced import PIVOT_ORDERS, REDUCED
from .replan import TAILS, Replanner, check_period
from .scheme import SCHEMES, Collocation
from .solve import GraspPlanner

__all__ = [
    "ABLATION",
    "CONTROLLERS",
    "ESTIMATED",
    "PREPARE_PARTS",
    "Scenario",
    "ScenarioResult",
    "plot_scenario",
    "prepare_scenario",
    "run_scenario",
    "scenario_controller",
    "summary_table",
]

log = logging.getLogger(__name__)

#: The controllers a scenario compares: the tracker, with integral action, and the MPC
#: with re-planning.
CONTROLLERS = ("tracker", "tracker+I", "mpc+replan")
#: An ablation: the tracker with integral action and the MPC's (more conservative) design
#: cone -- what the squeeze alone buys, without the QP and the re-planning.
ABLATION = "tracker+I@mpc_cone"
#: (d): the MPC with integral action, re-planning and the online model-error estimator with
#: the robust design cone (run on request, as the ablation is).
ESTIMATED = "mpc+est"

_MODEL, _CONTROL, _PLAN, _MPC = (DEFAULTS[k] for k in ("model", "control", "plan", "mpc"))
#: The scenario's field of an ``[mpc]`` key where the two names differ.
_FIELD = {"cone_margin": "mpc_cone_margin"}


@dataclass(frozen=True)
class Scenario:
    """Every number of the scenario (defaults: the issue's, from ``casroll.base.defaults``:
    ``[mpc]``, ``[control]``, ``[plan]`` and ``[model]``)."""

    mass: float = _MODEL["object_mass"]  # true object mass [kg]
    mass_error: float = _MPC["mass_error"]  # model mass = mass (1 + mass_error)
    mu_model: float = _CONTROL["mu"]
    mu_factor: float = _MPC["mu_factor"]  # true mu = mu_factor mu_model
    push_force: tuple = tuple(_MPC["push_force"])  # N, world axes
    push_start: float = _MPC["push_start"]
    push_duration: float = _MPC["push_duration"]
    noise_contact: float = _MPC["noise_contact"]  # m
    noise_position: float = _MPC["noise_position"]  # m
    noise_angle: float = _MPC["noise_angle"]  # rad
    seed: int = _MPC["seed"]
    # plan
    plan_N: int = _PLAN["N"]
    T: float = _PLAN["T"]
    shift: float = 0.2
    move_time: float = 2.0
    # control
    control_period: float = _MPC["control_period"]
    zeta: float = _CONTROL["zeta"]
    settling_time: float = _CONTROL["settling_time"]
    fn_min: float = _CONTROL["fn_min"]
    cone_margin: float = _CONTROL["cone_margin"]  # the tracker's design cone (fraction of mu)
    integral_time: float = _MPC["integral_time"]  # Ki = Kp / Ti
    integral_limit: float = _MPC["integral_limit"]  # largest |Ki xi| [output acceleration]
    # MPC
    horizon: int = _MPC["horizon"]
    step: float = _MPC["step"]
    mpc_cone_margin: float = _MPC["cone_margin"]  # the MPC's design cone (fraction of mu)
    margin: float = _MPC["margin"]  # N, inside the MPC's pyramid
    mu_torsion: float = _MPC["mu_torsion"]  # m
    facets: int = _MPC["facets"]
    solver: str = _MPC["solver"]
    # re-planning
    replan: bool = _MPC["replan"]
    replan_period: float = _MPC["replan_period"]
    replan_window: float = _MPC["replan_window"]
    replan_N: int = _MPC["replan_N"]
    recovery_time: float = _MPC["recovery_time"]
    replan_tol: float = _MPC["replan_tol"]
    replan_constr_viol_tol: float = _MPC["replan_constr_viol_tol"]
    replan_mu_init: float = _MPC["replan_mu_init"]
    replan_max_iter: int = _MPC["replan_max_iter"]
    replan_feas_tol: float = _MPC["replan_feas_tol"]
    replan_scheme: str = _MPC["replan_scheme"]
    replan_degree: int = _MPC["replan_degree"]
    replan_tail: str = _MPC["replan_tail"]
    replan_reduced: str = _MPC["replan_reduced"]
    replan_reduced_pivot_order: int = _MPC["replan_reduced_pivot_order"]
    # (d): the model-error estimator and the robust cone
    est_confidence: float = 2.0  # k: rows tightened by k sigma of the force error
    est_noise: ModelErrorNoise = field(default_factory=ModelErrorNoise)

    def __post_init__(self) -> None:
        values = {key: getattr(self, _FIELD.get(key, key)) for key in MPC_RANGES}
        check_mpc_values(values, {key: _FIELD.get(key, key) for key in MPC_RANGES})
        for name in ("mass", "mu_model"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"{name} must be positive, got {getattr(self, name)!r}")
        if self.solver not in QP_SOLVERS:
            raise ValueError(f"solver must be one of {', '.join(QP_SOLVERS)}, got {self.solver!r}")
        if self.replan_scheme not in SCHEMES:
            raise ValueError(
                f"replan_scheme must be one of {', '.join(SCHEMES)}, got {self.replan_scheme!r}"
            )
        check_period(self.replan_period, self.control_period)
        check_period(self.T, self.control_period, "the episode (plan T)")
        if self.replan and self.replan_period > self.replan_window:
            raise ValueError(
                f"replan_period {self.replan_period:g} s is longer than the re-planned window "
                f"(replan_window {self.replan_window:g} s)"
            )
        if self.push_duration > 0 and any(self.push_force) and self.push_start >= self.T:
            raise ValueError(
                f"push_start {self.push_start:g} s is not within the episode (plan T "
                f"{self.T:g} s): the push would never act; for no push set push_force to "
                f"zeros or push_duration = 0"
            )
        Collocation(self.replan_degree, self.replan_scheme)  # ValueError if unknown
        if self.replan_tail not in TAILS:
            raise ValueError(f"replan_tail must be one of {TAILS}, got {self.replan_tail!r}")
        if self.replan_reduced not in REDUCED:
            raise ValueError(
                f"replan_reduced must be one of {REDUCED}, got {self.replan_reduced!r}"
            )
        if self.replan_reduced_pivot_order not in PIVOT_ORDERS:
            raise ValueError(
                f"replan_reduced_pivot_order must be one of {PIVOT_ORDERS} (MUMPS orderings), "
                f"got {self.replan_reduced_pivot_order!r}"
            )
        if not (math.isfinite(self.est_confidence) and self.est_confidence >= 0):
            raise ValueError(f"est_confidence must be >= 0, got {self.est_confidence!r}")
        if self.horizon * self.step > self.T:
            raise ValueError(
                f"MPC horizon {self.horizon} x {self.step} s is longer than the plan ({self.T} s)"
            )

    @property
    def mu_true(self) -> float:
        return self.mu_factor * self.mu_model


@dataclass
class ScenarioResult:
    """What :func:`run_scenario` returns: the episodes by controller name, one summary row
    each, the object's goal position, the re-planner's statistics and the timings [s]."""

    scenario: Scenario
    episodes: dict
    rows: list
    goal: np.ndarray
    replan: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)


def scenario_controller(
    sc: Scenario,
    name: str,
    tracker: Tracker,
    ref,
    problem,
    plan,
    compiled: bool | None = None,
    record: bool = False,
    timings: dict | None = None,
):
    """The scenario's controller ``name`` (one of :data:`CONTROLLERS`, the ablation or the
    estimated MPC) for the model of ``tracker``, tracking the offline ``plan`` (its
    reference ``ref``, its ``problem`` for the re-planner): ``(controller, params,
    reference source)``. One place, so the scenario on casroll's plant
    (:func:`run_scenario`) and on MuJoCo's (:mod:`casroll.mujoco.robust`) run the same
    controllers. ``timings`` receives the re-planner's set-up time."""
    model = tracker.system
    gains = Gains(sc.zeta, sc.settling_time)
    p_paper = Tracker.params(gains, sc.fn_min, sc.mu_model, sc.cone_margin)
    p_mpc = Tracker.params(gains, sc.fn_min, sc.mu_model, sc.mpc_cone_margin)
    timings = {} if timings is None else timings

    def integral():
        return IntegralAction.from_time(gains.kp, sc.integral_time, sc.integral_limit)

    source = ref
    if name == "tracker":
        ctrl = TrackerController(tracker, ref, p_paper, compiled=compiled)
    elif name == "tracker+I":
        ctrl = TrackerController(tracker, ref, p_paper, integral(), compiled=compiled)
    elif name == ABLATION:
        ctrl = TrackerController(tracker, ref, p_mpc, integral(), compiled=compiled)
    else:
        ia = integral()
        qp = MpcQP(
            sc.horizon,
            sc.step,
            gains.kp,
            gains.kd,
            ia.ki,
            # (d) keeps the design cone itself in the rows (it realises the command
            # with their least squeeze, not the law's): mu of the design cone
            mu=p_mpc[tracker.layout.params.index("mu")]
            * (sc.mpc_cone_margin if name == ESTIMATED else 1.0),
            fn_min=sc.fn_min,
            margin=sc.margin,
            mu_torsion=sc.mu_torsion,
            tau_max=problem.tau_max,  # the arms' own limits (URDF efforts), as the plan's
            facets=sc.facets,
            solver=sc.solver,
        )
        estimator = None
        if name == ESTIMATED:
            estimator = ModelErrorEstimator(
                model,
                sc.control_period,
                sc.est_noise,
                position=sc.noise_position,
                angle=sc.noise_angle,
                contact=sc.noise_contact,
                compiled=compiled,
            )
        if sc.replan:
            source = Replanner(
                problem,
                plan,
                sc.control_period,
                sc.replan_period,
                sc.replan_window,
                sc.replan_N,
                sc.recovery_time,
                warm_mu_init=sc.replan_mu_init,
                max_iter=sc.replan_max_iter,
                tol=sc.replan_tol,
                feas_tol=sc.replan_feas_tol,
                constr_viol_tol=sc.replan_constr_viol_tol,
                collocation=Collocation(sc.replan_degree, sc.replan_scheme),
                tail=sc.replan_tail,
                reduced=sc.replan_reduced,
                reduced_pivot_order=sc.replan_reduced_pivot_order,
            )
            timings["replan_setup_s"] = source.setup()
        ctrl = MpcController(
            tracker,
            source,
            qp,
            p_mpc,
            ia,
            compiled=compiled,
            estimator=estimator,
            confidence=sc.est_confidence,
            record=record,
        )
    params = p_paper if name in ("tracker", "tracker+I") else p_mpc
    return ctrl, params, source


def _check_controllers(which) -> None:
    for w in which:
        if w not in (*CONTROLLERS, ABLATION, ESTIMATED):
            raise ValueError(
                f"unknown controller {w!r}; use any of {(*CONTROLLERS, ABLATION, ESTIMATED)}"
            )


def _scenario_problem(sc: Scenario, make_system=None):
    """``(model, true object body, offline problem)`` of the scenario (see
    :func:`run_scenario`)."""
    if make_system is None:

        def make_system(mass, name):
            return paper_system(object_mass=mass, name=name)

    model = make_system(sc.mass * (1 + sc.mass_error), "model")
    true_body = make_system(sc.mass, "plant").obj_body
    problem = grasp_adaptation_problem(
        model,
        shift=sc.shift,
        move_time=sc.move_time,
        T=sc.T,
        N=sc.plan_N,
        mu=sc.mu_model,
        fn_min=sc.fn_min,
        # The scenario's plan (docs/MPC.md's numbers) uses the plates to their edges: its
        # episodes stay >= 3 mm inside them (largest |v| 0.0969 m, tracker+I; 0.0875 m with
        # the planner's default 10 mm margin, which changes every row a little).
        edge_margin=0.0,
    )
    return model, true_body, problem


#: What :func:`prepare_scenario` builds, in its default order.
PREPARE_PARTS = ("plant", "window", "controllers")


def prepare_scenario(
    sc: Scenario,
    which=CONTROLLERS,
    compiled: bool | None = None,
    make_system=None,
    parts=PREPARE_PARTS,
) -> None:
    """Build (or load) the compiled libraries :func:`run_scenario` with the same arguments
    needs, without running an episode (``casroll.cli.prebuild`` runs it in a second
    process while the command starts), the ``parts`` of :data:`PREPARE_PARTS` in the
    order given: the true plant's step; the re-planner's window (from a plan solved in
    the SX VM); each controller of ``which`` as :func:`scenario_controller` makes it and
    its ``reset`` builds it (the law, the MPC's step and maps)."""
    _check_controllers(which)
    bad = [p for p in parts if p not in PREPARE_PARTS]
    if bad:
        raise ValueError(f"prepare_scenario: parts must be among {PREPARE_PARTS}, got {bad}")
    model, true_body, problem = _scenario_problem(sc, make_system)
    tracker = Tracker(model, problem_output())
    for part in parts:
        _prepare_part(sc, which, compiled, model, true_body, problem, tracker, part)


def _prepare_part(sc, which, compiled, model, true_body, problem, tracker, part) -> None:
    if part == "plant":
        TruePlant(model, sc.control_period, body=true_body, compiled=compiled).functions  # noqa: B018
    elif part == "window":
        if sc.replan and {"mpc+replan", ESTIMATED} & set(which):
            # The window's libraries do not depend on the plan it starts from, so a plan
            # solved in the SX VM (~2 s, no wait for the command's compile of the
            # planner's functions) serves to build them.
            plan = GraspPlanner(problem, quiet=True, evaluation="vm").solve()
            ref = plan_reference(plan, model, dt=sc.control_period)
            name = "mpc+replan" if "mpc+replan" in which else ESTIMATED
            scenario_controller(sc, name, tracker, ref, problem, plan, compiled=compiled)
    else:
        alone = replace(sc, replan=False)  # the controllers' own functions need no plan
        for name in which:
            ctrl = scenario_controller(alone, name, tracker, None, problem, None, compiled=compiled)
            ctrl[0].reset()


def run_scenario(
    sc: Scenario,
    which=CONTROLLERS,
    compiled: bool | None = None,
    make_system=None,
    steps=None,
    record: bool = False,
) -> ScenarioResult:
    """Plan offline on the model, then run each controller of ``which`` on the true plant.

    ``make_system(mass, name)`` builds the model and the true system (default: the paper's
    set-up, :func:`casroll.model.system.paper_system`); ``steps`` an optional progress reporter
    (``casroll.base.progress.Steps``); ``record``: keep the estimator's per-period read-outs
    of (d) in its episode's ``meta["estimates"]``."""
    _check_controllers(which)
    tic = time.perf_counter()
    model, true_body, problem = _scenario_problem(sc, make_system)
    with steps("mpc: offline plan (IPOPT)") if steps is not None else nullcontext():
        plan = GraspPlanner(problem, quiet=True).solve()
    timings = {"offline_plan_s": time.perf_counter() - tic}
    ref = plan_reference(plan, model, dt=sc.control_period)
    goal = plan.X[-1, model.layout.x["X2"]]  # the object's final position
    tracker = Tracker(model, problem_output())
    plant = TruePlant(model, sc.control_period, body=true_body, compiled=compiled)
    push = Push(sc.push_force, sc.push_start, sc.push_duration)
    noise = MeasurementNoise(sc.noise_contact, sc.noise_position, sc.noise_angle, sc.seed)

    episodes, rows, rp = {}, [], {}
    for name in which:
        t0 = time.perf_counter()
        ctrl, _, source = scenario_controller(
            sc, name, tracker, ref, problem, plan, compiled=compiled, record=record, timings=timings
        )
        with steps(f"mpc: episode {name}") if steps is not None else nullcontext():
            ep = run_episode(ctrl, plant, plan.X[0], sc.T, push=push, noise=noise, name=name)
        timings[f"{name}_s"] = time.perf_counter() - t0
        row = ep.summary(sc.mu_true, goal)
        if name in ("mpc+replan", ESTIMATED) and sc.replan:
            rp = source.stats.as_dict()
            row.update(replans=rp["replans_ok"], replans_failed=rp["replans_failed"])
        if name == ESTIMATED:
            ep.meta["estimates"] = ctrl.estimates
            m_hat, m_sd = ctrl.estimator.mass()
            row.update(mass_estimate_kg=m_hat, mass_estimate_sd_kg=m_sd)
        episodes[name] = ep
        rows.append(row)
    return ScenarioResult(sc, episodes, rows, goal, rp, timings)


def problem_output():
    from casroll.control.law import OUTPUT_II

    return OUTPUT_II


_COLUMNS = (
    ("controller", "controller", "{}"),
    ("slip", "slip", "{}"),
    ("slip_time_s", "slip time [s]", "{:.3f}"),
    ("min_cone_margin_N", "min cone margin [N]", "{:+.3f}"),
    ("final_object_error_mm", "final object error [mm]", "{:.3f}"),
    ("peak_normal_force_N", "peak normal force [N]", "{:.2f}"),
    ("min_normal_force_N", "min normal force [N]", "{:.2f}"),
    ("qp_binding_periods", "QP binding periods", "{}"),
    ("qp_infeasible_periods", "QP infeasible periods", "{}"),
    ("replans", "re-plans", "{}"),
    ("controller_ms_median", "controller [ms/period]", "{:.3f}"),
    ("controller_cpu_ms_median", "controller CPU [ms/period]", "{:.3f}"),
)


def summary_table(rows: list[dict]) -> str:
    """The rows as one Markdown table."""
    head = "| " + " | ".join(c[1] for c in _COLUMNS) + " |"
    sep = "|" + "---|" * len(_COLUMNS)
    body = [
        "| " + " | ".join(fmt.format(r.get(k, "")) for k, _, fmt in _COLUMNS) + " |" for r in rows
    ]
    return "\n".join([head, sep, *body])


def plot_scenario(res: ScenarioResult, path) -> Path:
    """One figure: cone margin (true forces, true mu), object position error, normal forces."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sc = res.scenario
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    for name, ep in res.episodes.items():
        t = ep.t[:-1]
        m = ep.margins(sc.mu_true).min(axis=1)
        axes[0].plot(t, m, lw=1, label=name)
        err = 1e3 * np.linalg.norm(ep.x[:-1, ep.layout.x["X2"]] - ep_ref_position(ep), axis=1)
        axes[1].plot(t, err, lw=1, label=name)
        axes[2].plot(t, -ep.lam[:, ep.layout.lam.index("F1z")], lw=1, label=f"{name}")
    axes[0].axhline(0, color="k", lw=0.8, ls="--")
    axes[0].set(
        xlabel="t [s]",
        ylabel="min_k (mu_true fn_k - |Ft_k|) [N]",
        title=f"cone margin, true forces, true mu = {sc.mu_true:.3g}",
    )
    axes[1].set(
        xlabel="t [s]", ylabel="|X2 - X2_ref| [mm]", title="object position error", yscale="log"
    )
    axes[2].set(xlabel="t [s]", ylabel="fn_1 [N]", title="normal force, contact 1")
    for a in axes:
        a.axvspan(sc.push_start, sc.push_start + sc.push_duration, color="0.85")
        a.legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    plt.close(fig)
    return path


def ep_ref_position(ep) -> np.ndarray:
    """The reference object position the episode's controller tracked (K, 3)."""
    return ep.y_ref[:, ep.layout.y.indices(("x2", "y2", "z2"))]


def scenario_json(res: ScenarioResult) -> dict:
    return {
        "scenario": asdict(res.scenario),
        "mu_true": res.scenario.mu_true,
        "goal_position": res.goal.tolist(),
        "rows": res.rows,
        "replan": res.replan,
        "timings": res.timings,
    }
