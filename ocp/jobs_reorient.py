"""``casroll simulate reorient``: plan a reorientation by rolling, then track it.

The job of the reorientation task (:mod:`ocp.global_plan`): the configuration's ball
between its two plates is turned by ``task.rotation`` (a world axis and an angle in
degrees; the plates' normal is the world y axis) by rolling alone, the plates' contact
points back at their start. Planned over the quaternion system
(:class:`~ocp.global_plan.GlobalPlanner`), then tracked with the chart-free law
(:class:`~casroll.control.global_law.GlobalTracker`, the ``"cone"`` squeeze) in the global
simulator (:class:`~casroll.sim.global_sim.GlobalSimulator`, charts switched on the way).

Writes ``reorient_plan.npz`` (a :class:`~ocp.plan.Plan` of the global layout),
``reorient.npz`` (the :class:`~casroll.sim.global_sim.GlobalRun`) and
``reorient_summary.json``: the final attitude error [mrad], the plates' contact errors
[mm], the least friction-cone margin ``mu fn - |Ft|`` [N] of the tracked run, the chart
switches, the residuals and the plan's numbers. The task's acceptance (``ok``): attitude
error under 1 mrad, contacts within 1 mm of their targets, forces inside the cones
throughout.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np

from casroll.base.errors import ConfigError
from casroll.base.files import write_json
from casroll.base.progress import Steps
from casroll.control.global_law import rotation_vector
from casroll.model.attitude import quat_rotation
from casroll.model.layout import LAMBDA
from casroll.scenario.config import build_system

from .global_plan import GlobalPlanner, GlobalPlanProblem, axis_angle_matrix, track_plan

__all__ = ["planner_unit_drift", "reorient_problem", "reorient_summary", "reorient_task"]

log = logging.getLogger(__name__)


def _rotation(cfg: dict) -> np.ndarray:
    rot = cfg["task"]["rotation"]
    if len(rot) != 4:
        raise ConfigError(
            f"task.rotation: give [ax, ay, az, angle_deg] (a world axis and an angle in "
            f"degrees), got {rot!r}"
        )
    axis = np.asarray(rot[:3], float)  # index-ok: the axis of [ax, ay, az, angle]
    if not np.linalg.norm(axis) > 0:
        raise ConfigError(f"task.rotation: the axis must not be zero, got {rot!r}")
    return axis_angle_matrix(axis, math.radians(float(rot[3])))


def reorient_summary(run, plan, planner: GlobalPlanner, mu: float) -> dict:
    """The numbers of a tracked reorientation (the module doc's summary)."""
    pb = planner.problem
    X = run.layout.x
    xT = run.x[-1]
    R_goal = pb.rotation @ quat_rotation(run.x[0][X["Q2"]])
    err = float(np.linalg.norm(rotation_vector(quat_rotation(xT[X["Q2"]]).T @ R_goal)))
    U1T, U3T = planner.targets
    e1 = float(np.linalg.norm(xT[X["U1"]] - U1T))
    e3 = float(np.linalg.norm(xT[X["U3"]] - U3T))
    lam = run.lam
    fn = -lam[:, LAMBDA.indices(("F1z", "F2z"))]
    ft = np.hypot(lam[:, LAMBDA.indices(("F1x", "F2x"))], lam[:, LAMBDA.indices(("F1y", "F2y"))])
    margin = float((mu * fn - ft).min())
    plan_fn = plan.fn
    out = {
        "rotation_deg": math.degrees(float(np.linalg.norm(rotation_vector(pb.rotation)))),
        "rotation_axis": (
            rotation_vector(pb.rotation)
            / max(1e-300, float(np.linalg.norm(rotation_vector(pb.rotation))))
        ).tolist(),
        "attitude_error_mrad": 1e3 * err,
        "contact_error_mm": [1e3 * e1, 1e3 * e3],
        "object_position_error_mm": 1e3 * float(np.linalg.norm(xT[X["X2"]] - run.x[0][X["X2"]])),
        "least_cone_margin_N": margin,
        "normal_force_N": [float(fn.min()), float(fn.max())],
        "chart_switches": len(run.switches),
        "largest_switch_jump": max(
            [0.0] + [max(s.jump_point, s.jump_normal, s.jump_force) for s in run.switches]
        ),
        "residuals": {k: float(v.max()) for k, v in run.residuals.items()},
        "unit_drift": float(run.unit_drift.max()) if run.unit_drift.size else 0.0,
        "duration_s": float(run.t[-1]),
        "plan": {
            "T": plan.T,
            "N": plan.N,
            "rolls": int(plan.meta["problem"]["rolls"]),
            "iterations": plan.meta["iterations"],
            "cost": plan.cost,
            "solve_cpu_s": plan.meta["solve_cpu_s"],
            "chart": plan.meta["chart"],
            "normal_force_N": [float(plan_fn.min()), float(plan_fn.max())],
            "least_cone_margin_N": float(plan.cone_margin(mu).min()),
            "unit_drift": planner_unit_drift(plan, planner),
        },
    }
    out["ok"] = bool(err < 1e-3 and max(e1, e3) < 1e-3 and margin > 0)
    return out


def planner_unit_drift(plan, planner: GlobalPlanner) -> float:
    """``max | |Q|^2 - 1 |`` over the plan's nodes and collocation points."""
    X = planner.gsys.state_layout
    worst = 0.0
    for arr in (plan.X, plan.Xc):
        for b in (1, 2, 3):
            Q = arr[:, X[f"Q{b}"]]
            worst = max(worst, float(np.abs((Q * Q).sum(axis=1) - 1).max()))
    return worst


def reorient_problem(cfg: dict) -> GlobalPlanProblem:
    """The reorientation problem of ``cfg`` (``[task]``, ``control.mu``, ``control.fn_min``,
    ``plan.edge_margin``) for its ball between two plates held by free effectors
    (:class:`~casroll.base.errors.ConfigError` for another set-up)."""
    t = cfg["task"]
    system = build_system(cfg)
    if (
        cfg["model"]["arms"] != "free"
        or system.obj.name != "sphere"
        or any(e.name != "plane" for e in (system.effector1, system.effector2))
    ):
        raise ConfigError(
            "the reorient task rolls a ball (model.object = 'sphere') between two plates "
            "(model.effector = 'plane') held by free effectors (model.arms = 'free')"
        )
    c = cfg["control"]
    return GlobalPlanProblem(
        system,
        _rotation(cfg),
        mu=c["mu"],
        fn_min=c["fn_min"],
        rolls=int(t["rolls"]),
        speed=float(t["speed"]),
        seed=int(t["seed"]),
        intervals_per_roll=int(t["intervals_per_roll"]),
        edge_margin=cfg["plan"]["edge_margin"],
    )


def reorient_task(cfg: dict, out: Path, steps: Steps | None = None) -> dict:
    """Plan and track ``cfg["task"]``'s reorientation; write the files of the module doc
    into ``out``; returns the summary."""
    steps = steps or Steps(enabled=False)
    out = Path(out)
    t, c = cfg["task"], cfg["control"]
    problem = reorient_problem(cfg)
    planner = GlobalPlanner(problem, evaluation="auto")
    with steps("reorient: the rolling path and the plan"):
        plan = planner.solve()
    plan.save(out / "reorient_plan.npz")
    with steps(f"reorient: tracking the plan ({plan.T:.3g} s)"):
        run, _ = track_plan(
            plan, planner, dt=float(t["dt"]), fn_min=c["fn_min"], cone_margin=c["cone_margin"]
        )
    run.save(out / "reorient.npz")
    summary = reorient_summary(run, plan, planner, c["mu"])
    summary["files"] = ["reorient_plan.npz", "reorient.npz"]
    write_json(out / "reorient_summary.json", summary)
    log.info(
        "reorient: %.4g deg turned by rolling: attitude error %.3g mrad, contacts %.3g / %.3g "
        "mm from their targets, least cone margin %.3g N, %d chart switches",
        summary["rotation_deg"],
        summary["attitude_error_mrad"],
        *summary["contact_error_mm"],
        summary["least_cone_margin_N"],
        summary["chart_switches"],
    )
    return summary
