"""Tutorial 10: closing the loop online -- integral action, force-aware MPC, re-planning.

Example 07 showed the paper's tracker losing the grasp when the model's object mass is
20 % low. Here the same grasp adaptation runs on the *true* plant with everything a real
cell adds at once (``ocp.robustness.Scenario``):

* the model's object mass 20 % below the true 2 kg, the true mu 10 % below the model's 0.5;
* a 5 N downward push on the object for 50 ms at t = 1 s;
* noisy measurements: contact coordinates 0.2 mm, object pose 0.5 mm and 0.5 mrad;
* sampled-data control at 1 kHz (torques held between samples).

Three controllers track the same offline plan (made on the wrong model):

(a) the paper's tracker; (b) the tracker with integral action on the outputs (the integral
enters as an extra ``yd''``: the law is untouched); (c) the force-aware MPC -- one QP per
period over a 0.1 s horizon with friction pyramids, normal-force, torsion and torque
bounds on the law's affine force maps -- with integral action, re-planning the grasp every
0.1 s from the measured state.

Run: ``python3 examples/10_mpc_robustness.py [--out DIR] [--quick]``; prints the table and
writes a figure, the Markdown table and a JSON summary into a new folder under
``<tmp>/casroll-runs`` (its path is printed at the end; ``--out DIR``: a new or empty
folder instead, as the CLI's). ``casroll mpc`` is the same job from the command line.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from casroll.base.files import InputError, atomic_write
from casroll.io.folders import ResultsFolder, default_base
from casroll.ocp.robustness import (
    Scenario,
    plot_scenario,
    run_scenario,
    scenario_json,
    summary_table,
)

NAME = "10_mpc_robustness"
#: Every run makes a new folder ``<DEFAULT_OUT>/10_mpc_robustness-<date>-<time>-<id>``.
DEFAULT_OUT = default_base()


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help=f"a new or empty output folder (default: a new folder under {DEFAULT_OUT})",
    )
    parser.add_argument("--quick", action="store_true", help="a 0.6 s version (for a smoke test)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")  # progress: stderr
    try:  # a new folder; --out: a new or empty one (never an earlier run's)
        folder = ResultsFolder.open(args.out, NAME)
    except InputError as err:
        parser.error(str(err))
    out = folder.path

    # Step 1: the scenario (every number has a default: the issue's).
    sc = Scenario()
    if args.quick:
        sc = Scenario(
            T=0.6,
            move_time=0.5,
            shift=0.05,
            plan_N=12,
            push_start=0.3,
            replan_window=0.3,
            replan_N=6,
        )
    # Step 2: plan offline on the model, run the three controllers on the true plant.
    res = run_scenario(sc)
    # Step 3: the table and the figure side by side.
    table = summary_table(res.rows)
    goal = ", ".join(f"{v:.4g}" for v in res.goal)
    print(f"true mu = {sc.mu_true:.3g}; goal [{goal}] m\n{table}")
    for r in res.rows:
        if r["slip"]:
            print(
                f"{r['controller']} slips: for {r['slip_time_s']:.3f} s in total, by up to "
                f"{r['worst_cone_violation_N']:.3f} N (mu_true fn - |Ft| < 0)"
            )
    png = plot_scenario(res, out / "mpc_robustness.png")
    atomic_write(out / "summary.md", lambda tmp: Path(tmp).write_text(table + "\n"))
    summary = scenario_json(res)
    folder.finish(summary)  # summary.json last: the run is complete
    print(f"wrote {png}, summary.md and summary.json")
    print(f"results in {out}")
    return summary


if __name__ == "__main__":
    main()
