"""Planning jobs for the ``casroll`` CLI: plan, compare, and plan -> track -> compare.

The configuration is the CLI's (``casroll.scenario.config``): ``[plan]`` gives the transcription
(``N``, ``degree``, ``scheme``), the horizon ``T``, the relative ``mass_error`` of the
model the planner and the tracker believe and the ``edge_margin`` [m] the plan keeps the
effector contacts inside their plates (the tracked contact must stay on them: a contact
off its plate stops the run, ``checks.plate_overhang``); ``[grasp_adaptation]`` the object motion
(``shift`` along x over ``move_time``); ``[control]`` friction, least normal force and
gains; ``[simulate]`` the RK4 step. The plant that is simulated is the configured model.

A plan is tracked only with the model it was made for (the tracker's, i.e. the configured
model with its ``mass_error``): :func:`load_plan_for` refuses a plan made for another
model with :class:`~ocp.plan.PlanModelError` (exit status 2 in the CLI) unless the model
error is asked for on purpose (``allow_model_mismatch``, ``casroll compare
--allow-model-mismatch``); the differences are then listed in the summary
(``model_mismatch``), next to the deliberate tracker-vs-plant difference
(``model_error``).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from casroll.base.files import InputError, write_json
from casroll.base.progress import Steps
from casroll.control.law import OUTPUT_II, Tracker
from casroll.model.identity import definition_changes, model_definition, model_hash
from casroll.scenario.config import build_system
from casroll.scenario.tasks import law_params
from casroll.sim.checks import plate_edges, plate_margins
from casroll.sim.simulator import Simulator, Tolerances

from .collocation import Collocation
from .compare import compare, perturbed_state, plan_reference, plot_comparison
from .diagnostics import PlanError
from .plan import Plan
from .problem import grasp_adaptation_problem
from .solve import GraspPlanner

__all__ = [
    "compare_job",
    "compare_simulator",
    "grasp_planner",
    "load_plan_for",
    "plan_job",
    "plan_track_compare",
    "planning_model",
]

log = logging.getLogger("ocp.jobs")  # the same logger under either import name


def planning_model(cfg: dict):
    """The model the planner and the tracker believe (object mass off by mass_error)."""
    mass = cfg["model"]["object_mass"] * (1.0 + cfg["plan"]["mass_error"])
    return build_system(cfg, object_mass=mass)


_model = planning_model  # the former name


def load_plan_for(
    plan: Path | Plan, model, allow_model_mismatch: bool = False, warn: bool = True
) -> tuple[Plan, list[str]]:
    """The plan (loaded if a path) checked for tracking with ``model``.

    Returns the plan and how ``model`` differs from the plan's model (empty: none).

    Raises
    ------
    casroll.base.files.InputError
        Not a readable plan file; a plan that did not converge or holds non-finite
        values; or (:class:`~ocp.plan.PlanModelError`) a plan made for another model,
        unless ``allow_model_mismatch``.
    """
    where = f"plan {plan}" if not isinstance(plan, Plan) else "the plan"
    if not isinstance(plan, Plan):
        plan = Plan.load(plan)
    if not plan.success:
        raise InputError(
            f"{where} did not converge (IPOPT status {plan.meta.get('status', 'unknown')}): "
            f"it is not a plan to track. Plan again (casroll plan)."
        )
    bad = [k for k in ("X", "Xc", "a", "lam", "tau") if not np.all(np.isfinite(getattr(plan, k)))]
    if bad:
        raise InputError(f"{where} holds non-finite values (in {', '.join(bad)}). Plan again.")
    changes = plan.model_changes(model)
    if changes and not allow_model_mismatch:
        plan.check_model(model, where)  # raises PlanModelError with the differences
    if changes and warn:
        log.warning("tracking a plan made for another model: %s", "; ".join(changes))
    return plan, changes


def grasp_planner(cfg: dict) -> GraspPlanner:
    """The grasp-adaptation planner of ``cfg`` (not yet set up): what :func:`plan_job`
    solves (and :mod:`casroll.cli.prebuild` builds ahead of it)."""
    p, g, c = cfg["plan"], cfg["grasp_adaptation"], cfg["control"]
    problem = grasp_adaptation_problem(
        _model(cfg),
        shift=g["shift"],
        move_time=g["move_time"],
        T=p["T"],
        N=p["N"],
        mu=c["mu"],
        fn_min=c["fn_min"],
        edge_margin=p["edge_margin"],
    )
    return GraspPlanner(problem, Collocation(p["degree"], p["scheme"]), quiet=False)


def compare_simulator(cfg: dict):
    """``(model, plant, tracker, simulator)`` of :func:`compare_job`: the tracker on the
    planning model, simulated on the configured plant (model error)."""
    model = planning_model(cfg)
    plant = build_system(cfg)
    tracker = Tracker(model, OUTPUT_II)
    tol = Tolerances(**cfg["checks"])
    return (
        model,
        plant,
        tracker,
        Simulator(tracker, dt=cfg["simulate"]["dt"], plant=plant, tolerances=tol),
    )


def plan_job(cfg: dict, out: Path, steps: Steps | None = None) -> Path:
    """Solve the grasp-adaptation plan of ``cfg``; write ``plan.npz`` and its summary.

    Raises
    ------
    ocp.PlanError
        If IPOPT does not reach the optimum (the message names the worst constraint);
        the last iterate is then written to ``plan_failed.npz``.
    """
    steps = steps or Steps(enabled=False)
    out = Path(out)
    p = cfg["plan"]
    planner = grasp_planner(cfg)
    model = planner.problem.system
    with steps(f"plan: setup (N = {p['N']}, {p['scheme']} degree {p['degree']})"):
        planner.setup()
    with steps("plan: IPOPT"):
        try:
            plan = planner.solve()
        except PlanError as err:  # keep the last iterate for diagnosis (never tracked)
            err.plan.save(out / "plan_failed.npz")
            raise
    path = plan.save(out / "plan.npz")
    write_json(
        out / "plan_summary.json",
        {
            k: plan.meta[k]
            for k in (
                "scheme",
                "degree",
                "N",
                "T",
                "status",
                "iterations",
                "solve_time_s",
                "cost",
                "cost_terms",
            )
        }
        | {
            "final_normal_force_N": plan.fn[-1].tolist(),
            "model_object_mass_kg": model.obj_body.mass,
            "model_hash": model_hash(model),
            "edge_margin_m": p["edge_margin"],
            # the plan's closest approach to each plate's edge, at its nodes and points
            "plate": plate_margins(
                plate_edges(model),
                np.vstack([plan.X, plan.Xc])[:, model.layout.x["U"]],
                np.concatenate([plan.t, plan.t_colloc]),
            ),
        },
    )
    log.info(
        "plan: %d iterations, cost %.5g, written to %s", plan.meta["iterations"], plan.cost, path
    )
    return path


def compare_job(
    cfg: dict,
    plan_path: Path | Plan,
    out: Path,
    steps: Steps | None = None,
    allow_model_mismatch: bool = False,
) -> dict:
    """Track the saved plan on the configured plant with the model-error tracker; write
    ``tracked.npz``, the comparison figures and ``compare_summary.json``.

    ``plan_path`` is a plan file or a loaded :class:`Plan`; it is checked with
    :func:`load_plan_for` (a plan for another model is refused unless
    ``allow_model_mismatch``).
    """
    steps = steps or Steps(enabled=False)
    out = Path(out)
    c = cfg["control"]
    model, plant, tracker, sim = compare_simulator(cfg)
    plan, mismatch = load_plan_for(plan_path, model, allow_model_mismatch)
    dt = cfg["simulate"]["dt"]
    with steps("compare: track the plan (model error)"):
        reference = plan_reference(plan, model, dt=dt)
        x0 = perturbed_state(plant, plan)
        sim = sim.run(x0, reference, plan.T, law_params(cfg, tracker))
    sim.meta.update(
        model=model_definition(plant),  # the simulated plant; the tracker's model below
        model_hash=model_hash(plant),
        tracker_model_hash=model_hash(model),
        plan_model_hash=plan.model_hash,
    )
    sim.save(out / "tracked.npz")
    with steps("compare: figures"):
        cmp = compare(plan, sim, plant, mu=c["mu"], fn_min=c["fn_min"])
        figures = [p.name for p in plot_comparison(cmp, plant, out)]
    summary = dict(cmp.summary)
    problem = plan.meta.get("problem", {})
    summary.update(
        plan=str(plan_path) if not isinstance(plan_path, Plan) else "(in memory)",
        figures=figures,
        plant_object_mass_kg=plant.obj_body.mass,
        model_object_mass_kg=model.obj_body.mass,
        plan_model_hash=plan.model_hash,
        model_hash=model_hash(model),
        # differences of the plan's model from the tracker's (asked for on purpose)
        model_mismatch=mismatch,
        # the deliberate model error: tracker's model vs the simulated plant
        model_error=definition_changes(
            model_definition(model), model_definition(plant), ("tracker model", "plant")
        ),
        plan_mu=problem.get("mu"),
        plan_fn_min_N=problem.get("fn_min"),
    )
    write_json(out / "compare_summary.json", summary)
    for label, s in cmp.summary["loci"].items():
        log.info("%-24s max %.2f mm, RMS %.2f mm", label, s["max_mm"], s["rms_mm"])
    for label, s in cmp.summary["plate"].items():
        for who in ("plan", "tracked"):
            m = s[who]
            log.info(
                "%-24s %-7s closest to the plate's edge %+.3g m: %s = %+.4f m, %.1f mm inside",
                label,
                who,
                m["edge_m"],
                m["coordinate"],
                m["value_m"],
                m["margin_mm"],
            )
    return summary


def plan_track_compare(cfg: dict, out: Path, steps: Steps | None = None) -> dict:
    """The demo's planning part: :func:`plan_job` then :func:`compare_job` into ``out``."""
    path = plan_job(cfg, out, steps)
    return compare_job(cfg, path, out, steps)
