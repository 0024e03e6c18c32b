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

The numbers go to stdout, the files to a new folder under ``<tmp>/casroll-runs`` (its
path is printed at the end; ``--out DIR``: a new or empty folder instead, as the CLI's).
Units: metres, radians, seconds, newtons.
"""

from __future__ import annotations

import argparse
import logging
import math
from pathlib import Path

from casroll.base.files import InputError
from casroll.control.law import OUTPUT_II, Gains, Tracker
from casroll.io.folders import ResultsFolder, default_base
from casroll.model.system import paper_system
from casroll.ocp import Collocation, GraspPlanner, Plan, grasp_adaptation_problem
from casroll.ocp.compare import compare, perturbed_state, plan_reference, plot_comparison
from casroll.sim.simulator import Simulator

NAME = "04_plan_track_compare"
#: Every run makes a new folder ``<DEFAULT_OUT>/04_plan_track_compare-<date>-<time>-<id>``.
DEFAULT_OUT = default_base()
MU = 0.5  # friction coefficient of both contacts
FN_MIN = 1.0  # least normal force [N]


def parse_args(argv=None) -> tuple[argparse.Namespace, argparse.ArgumentParser]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help=f"a new or empty output folder (default: a new folder under {DEFAULT_OUT})",
    )
    parser.add_argument("--N", type=int, default=40, help="collocation intervals (default 40)")
    parser.add_argument("--dt", type=float, default=1e-3, help="RK4 step [s] (default 1e-3)")
    return parser.parse_args(argv), parser


def main(argv=None) -> dict:
    logging.basicConfig(level=logging.INFO, format="%(message)s")  # progress: stderr
    args, parser = parse_args(argv)
    try:  # a new folder; --out: a new or empty one (never an earlier run's)
        folder = ResultsFolder.open(args.out, NAME)
    except InputError as err:
        parser.error(str(err))
    out = folder.path

    # Step 1: the believed model (planner and controller) and the true plant.
    model = paper_system(object_mass=2.2, name="model")
    plant = paper_system(object_mass=2.0, name="plant")
    X = model.layout.x  # the state's names: x[X.index("u2")], x[X["U2"]], X.labels

    # Step 2: the problem -- path of the ball, contacts free (on the plates), friction.
    problem = grasp_adaptation_problem(model, N=args.N, mu=MU, fn_min=FN_MIN)
    print(
        f"problem {problem.name!r}: T = {problem.T:g} s, N = {problem.N:d}, mu = {problem.mu:g}, "
        f"fn_min = {problem.fn_min:g} N, weight {problem.weight:.2f} N"
    )

    # Step 3: transcribe and solve (IPOPT progress goes to the log every 5 iterations).
    planner = GraspPlanner(problem, Collocation(3, "radau"), log_every=5)
    print(f"setup (model, per-interval derivatives, NLP): {planner.setup():.2f} s")
    plan = planner.solve()
    polar = X.indices(["u2", "u4"])  # the contacts' polar angles on the ball
    alpha = plan.X[-1, polar] - 0.5 * math.pi  # final polar angles below the equator
    alpha_star = math.atan(1 / MU)
    fn_star = problem.weight / (2 * math.sqrt(1 + MU**2))
    terms = ", ".join(f"{k} {v:.3g}" for k, v in plan.meta["cost_terms"].items())
    print(
        f"plan: {plan.meta['iterations']} iterations, {plan.meta['solve_time_s']:.2f} s; "
        f"cost {plan.cost:.5g} ({terms})"
    )
    # At rest at a polar angle a the least normal force is W / (2 (sin a + mu cos a)),
    # smallest at a* = atan(1/mu); rolling 0.1 m on a plate turns the ball by 1.0 rad.
    fn_at_end = problem.weight / (2 * (math.sin(alpha.mean()) + MU * math.cos(alpha.mean())))
    print(
        f"contacts end {alpha[0]:.3f} / {alpha[1]:.3f} rad below the equator (free optimum "
        f"atan(1/mu) = {alpha_star:.3f} rad; the 0.1 m plates allow 1.0 rad of rolling)"
    )
    print(
        f"normal force {plan.fn[0].mean():.2f} -> {plan.fn[-1].mean():.2f} N; static optimum "
        f"at that angle {fn_at_end:.2f} N, free optimum {fn_star:.2f} N"
    )

    # Step 4: save and reload (the .npz holds the arrays and the JSON metadata).
    plan_path = plan.save(out / "plan.npz")
    plan = Plan.load(plan_path)
    print(f"plan saved to {plan_path}")

    # Step 5: the output-II reference sampled at the simulation rate.
    reference = plan_reference(plan, model, dt=args.dt)

    # Step 6: the tracker (paper gains, least squeeze inside 0.9 mu) on the model,
    # closed around the plant, from a perturbed initial state (2 mm, 0.01 rad, 0.02 rad).
    tracker = Tracker(model, OUTPUT_II)
    params = Tracker.params(Gains(zeta=0.65, settling_time=0.5), fn_min=FN_MIN, mu=MU)
    x0 = perturbed_state(plant, plan)
    sim = Simulator(tracker, dt=args.dt, plant=plant).run(x0, reference, plan.T, params)
    print(f"tracked {sim.t[-1]:.1f} s in {sim.meta['wall_time_s']:.2f} s of wall time")

    # Step 7: compare, plot, summarise.
    cmp = compare(plan, sim, plant, mu=MU, fn_min=FN_MIN)
    for label, s in cmp.summary["loci"].items():
        print(f"{label:<24s} max {s['max_mm']:.2f} mm, RMS {s['rms_mm']:.2f} mm")
    s = cmp.summary["sim"]
    print(
        f"true forces: min fn {s['min_fn_N']:.2f} N (>= {FN_MIN:g}: {s['fn_ok']}), "
        f"min cone margin {s['min_cone_margin_N']:.3f} N (inside: {s['cone_ok']})"
    )
    for path in plot_comparison(cmp, plant, out):
        print(f"figure {path}")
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
    sim.save(out / "tracked.npz")
    path = folder.finish(summary)  # summary.json last: the run is complete
    print(f"summary written to {path}")
    print(f"results in {out}")
    return summary


if __name__ == "__main__":
    main()
