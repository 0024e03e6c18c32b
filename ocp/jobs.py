"""Planning jobs for the ``casroll`` CLI: plan, compare, and plan -> track -> compare.

The configuration is the CLI's (``casroll.config``): ``[plan]`` gives the transcription
(``N``, ``degree``, ``scheme``), the horizon ``T`` and the relative ``mass_error`` of the
model the planner and the tracker believe; ``[grasp_adaptation]`` the object motion
(``shift`` along x over ``move_time``); ``[control]`` friction, least normal force and
gains; ``[simulate]`` the RK4 step. The plant that is simulated is the configured model.
"""

from __future__ import annotations

import logging
from pathlib import Path

from casroll.config import build_system
from casroll.control import OUTPUT_II, Tracker
from casroll.jobs import law_params, write_json
from casroll.progress import Steps
from casroll.simulate import Simulator

from .collocation import Collocation
from .compare import compare, perturbed_state, plan_reference, plot_comparison
from .plan import Plan
from .problem import grasp_adaptation_problem
from .solve import GraspPlanner

__all__ = ["compare_job", "plan_job", "plan_track_compare"]

log = logging.getLogger("ocp.jobs")  # the same logger under either import name


def _model(cfg: dict):
    """The model the planner and the tracker believe (object mass off by mass_error)."""
    mass = cfg["model"]["object_mass"] * (1.0 + cfg["plan"]["mass_error"])
    return build_system(cfg, object_mass=mass)


def plan_job(cfg: dict, out: Path, steps: Steps | None = None) -> Path:
    """Solve the grasp-adaptation plan of ``cfg``; write ``plan.npz`` and its summary.

    Raises
    ------
    ocp.PlanError
        If IPOPT does not reach the optimum (the message names the worst constraint).
    """
    steps = steps or Steps(enabled=False)
    out = Path(out)
    p, g, c = cfg["plan"], cfg["grasp_adaptation"], cfg["control"]
    model = _model(cfg)
    problem = grasp_adaptation_problem(
        model,
        shift=g["shift"],
        move_time=g["move_time"],
        T=p["T"],
        N=p["N"],
        mu=c["mu"],
        fn_min=c["fn_min"],
    )
    planner = GraspPlanner(problem, Collocation(p["degree"], p["scheme"]), quiet=False)
    with steps(f"plan: setup (N = {p['N']}, {p['scheme']} degree {p['degree']})"):
        planner.setup()
    with steps("plan: IPOPT"):
        plan = planner.solve()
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
        },
    )
    log.info(
        "plan: %d iterations, cost %.5g, written to %s", plan.meta["iterations"], plan.cost, path
    )
    return path


def compare_job(cfg: dict, plan_path: Path, out: Path, steps: Steps | None = None) -> dict:
    """Track the saved plan on the configured plant with the model-error tracker; write
    ``tracked.npz``, the comparison figures and ``compare_summary.json``."""
    steps = steps or Steps(enabled=False)
    out = Path(out)
    c = cfg["control"]
    plan = Plan.load(plan_path)
    model = _model(cfg)
    plant = build_system(cfg)
    tracker = Tracker(model, OUTPUT_II)
    dt = cfg["simulate"]["dt"]
    with steps("compare: track the plan (model error)"):
        reference = plan_reference(plan, model, dt=dt)
        x0 = perturbed_state(plant, plan)
        sim = Simulator(tracker, dt=dt, plant=plant).run(x0, reference, plan.T, law_params(cfg))
    sim.save(out / "tracked.npz")
    with steps("compare: figures"):
        cmp = compare(plan, sim, plant, mu=c["mu"], fn_min=c["fn_min"])
        figures = [p.name for p in plot_comparison(cmp, plant, out)]
    summary = dict(cmp.summary)
    summary.update(
        plan=str(plan_path),
        figures=figures,
        plant_object_mass_kg=plant.obj_body.mass,
        model_object_mass_kg=model.obj_body.mass,
    )
    write_json(out / "compare_summary.json", summary)
    for label, s in cmp.summary["loci"].items():
        log.info("%-24s max %.2f mm, RMS %.2f mm", label, s["max_mm"], s["rms_mm"])
    return summary


def plan_track_compare(cfg: dict, out: Path, steps: Steps | None = None) -> dict:
    """The demo's planning part: :func:`plan_job` then :func:`compare_job` into ``out``."""
    path = plan_job(cfg, out, steps)
    return compare_job(cfg, path, out, steps)
