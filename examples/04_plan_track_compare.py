"""Tutorial 4: plan the grasp adaptation for the least squeeze, then track the plan.

What this shows
---------------
1. Two models of the paper's set-up: the one the planner and the controller believe
   (ball 2.2 kg) and the true plant (ball 2.0 kg): a 10 % model error.
2. The planning problem (``ocp.GraspPlanProblem``): the ball moves 0.2 m along x in 2 s
   (then holds until T = 3 s) while both contacts start on its equator -- where friction
   alone must carry the weight, ``fn >= m g / (2 mu)`` -- and may roll anywhere on the
   ball and on the 0.2 m effector plates; the cost is the squared normal forces (plus a
   little regularisation).
3. Solve it by direct collocation (Radau IIA, degree 3, N = 40 intervals) with IPOPT, and
   compare the final contact angle with the static optimum of a ball held between two
   frictional point contacts, ``alpha* = atan(1 / mu)`` below the equator (where each
   contact force is vertical and on the cone's edge), which the plates may cut short.
4. Save the plan (``.npz`` + JSON metadata, atomically) and read it back.
5. Turn the plan into an output-II reference (object pose and the contact points on the
   ball, with first and second derivatives from the collocation polynomials).
6. Track it: the feedback-linearising law built on the 2.2 kg model drives the true
   2.0 kg plant (RK4 at 1 kHz) from a perturbed initial state.
7. Compare planned and tracked contact loci on the effectors and on the ball (max / RMS
   error in mm), and the force margins (least normal force, least cone margin) along the
   way; write figures and a JSON summary.

Run::

    python3 examples/04_plan_track_compare.py [--out DIR] [--N 40]

Files go to ``DIR`` (default: a folder under the system temp directory).
Units: metres, radians, seconds, newtons.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import tempfile
from pathlib import Path

from casroll.control.law import OUTPUT_II, Gains, Tracker
from casroll.model.system import paper_system
from casroll.ocp import Collocation, GraspPlanner, Plan, grasp_adaptation_problem
from casroll.ocp.compare import compare, perturbed_state, plan_reference, plot_comparison
from casroll.sim.simulator import Simulator, atomic_write

log = logging.getLogger("casroll.examples.04")

DEFAULT_OUT = Path(tempfile.gettempdir()) / "casroll-runs" / "04_plan_track_compare"
MU = 0.5  # friction coefficient of both contacts
FN_MIN = 1.0  # least normal force [N]


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out", type=Path, default=DEFAULT_OUT, help=f"output folder (default: {DEFAULT_OUT})"
    )
    parser.add_argument("--N", type=int, default=40, help="collocation intervals (default 40)")
    parser.add_argument("--dt", type=float, default=1e-3, help="RK4 step [s] (default 1e-3)")
    return parser.parse_args(argv)


def main(argv=None) -> dict:
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    args = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    # Step 1: the believed model (planner and controller) and the true plant.
    model = paper_system(object_mass=2.2, name="model")
    plant = paper_system(object_mass=2.0, name="plant")

    # Step 2: the problem -- path of the ball, contacts free (on the plates), friction.
    problem = grasp_adaptation_problem(model, N=args.N, mu=MU, fn_min=FN_MIN)
    log.info(
        "problem %r: T = %g s, N = %d, mu = %g, fn_min = %g N, weight %.2f N",
        problem.name,
        problem.T,
        problem.N,
        problem.mu,
        problem.fn_min,
        problem.weight,
    )

    # Step 3: transcribe and solve (IPOPT progress goes to the log every 5 iterations).
    planner = GraspPlanner(problem, Collocation(3, "radau"), log_every=5)
    log.info("setup (model, per-interval derivatives, NLP): %.2f s", planner.setup())
    plan = planner.solve()
    alpha = plan.X[-1, [20, 25]] - 0.5 * math.pi  # final polar angles below the equator
    alpha_star = math.atan(1 / MU)
    fn_star = problem.weight / (2 * math.sqrt(1 + MU**2))
    log.info(
        "plan: %d iterations, %.2f s; cost %.5g (%s)",
        plan.meta["iterations"],
        plan.meta["solve_time_s"],
        plan.cost,
        ", ".join(f"{k} {v:.3g}" for k, v in plan.meta["cost_terms"].items()),
    )
    # At rest at a polar angle a the least normal force is W / (2 (sin a + mu cos a)),
    # smallest at a* = atan(1/mu); rolling 0.1 m on a plate turns the ball by 1.0 rad.
    fn_at_end = problem.weight / (2 * (math.sin(alpha.mean()) + MU * math.cos(alpha.mean())))
    log.info(
        "contacts end %.3f / %.3f rad below the equator (free optimum atan(1/mu) = %.3f rad;"
        " the 0.1 m plates allow 1.0 rad of rolling)",
        *alpha,
        alpha_star,
    )
    log.info(
        "normal force %.2f -> %.2f N; static optimum at that angle %.2f N, free optimum %.2f N",
        plan.fn[0].mean(),
        plan.fn[-1].mean(),
        fn_at_end,
        fn_star,
    )

    # Step 4: save and reload (the .npz holds the arrays and the JSON metadata).
    plan_path = plan.save(args.out / "plan.npz")
    plan = Plan.load(plan_path)
    log.info("plan saved to %s", plan_path)

    # Step 5: the output-II reference sampled at the simulation rate.
    reference = plan_reference(plan, model, dt=args.dt)

    # Step 6: the tracker (paper gains, least squeeze inside 0.9 mu) on the model,
    # closed around the plant, from a perturbed initial state (2 mm, 0.01 rad, 0.02 rad).
    tracker = Tracker(model, OUTPUT_II)
    params = Tracker.params(Gains(zeta=0.65, settling_time=0.5), fn_min=FN_MIN, mu=MU)
    x0 = perturbed_state(plant, plan)
    sim = Simulator(tracker, dt=args.dt, plant=plant).run(x0, reference, plan.T, params)
    log.info("tracked %.1f s in %.2f s of wall time", sim.t[-1], sim.meta["wall_time_s"])

    # Step 7: compare, plot, summarise.
    cmp = compare(plan, sim, plant, mu=MU, fn_min=FN_MIN)
    for label, s in cmp.summary["loci"].items():
        log.info("%-24s max %.2f mm, RMS %.2f mm", label, s["max_mm"], s["rms_mm"])
    s = cmp.summary["sim"]
    log.info(
        "true forces: min fn %.2f N (>= %g: %s), min cone margin %.3f N (inside: %s)",
        s["min_fn_N"],
        FN_MIN,
        s["fn_ok"],
        s["min_cone_margin_N"],
        s["cone_ok"],
    )
    for path in plot_comparison(cmp, plant, args.out):
        log.info("figure %s", path)
    summary = {
        "plan": {
            k: plan.meta[k]
            for k in ("scheme", "degree", "N", "T", "status", "iterations", "solve_time_s", "cost")
        },
        "plan_cost_terms": plan.meta["cost_terms"],
        "final_polar_angles_rad": alpha.tolist(),
        "static_optimum": {
            "alpha_star_rad": alpha_star,
            "fn_star_N": fn_star,
            "fn_at_final_angle_N": fn_at_end,
            "plan_final_fn_N": plan.fn[-1].tolist(),
        },
        "comparison": cmp.summary,
    }
    sim.save(args.out / "tracked.npz")
    text = json.dumps(summary, indent=2, allow_nan=True)
    atomic_write(args.out / "summary.json", lambda tmp: Path(tmp).write_text(text))
    log.info("summary written to %s", args.out / "summary.json")
    return summary


if __name__ == "__main__":
    main()
