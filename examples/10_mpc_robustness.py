"""Tutorial 9: closing the loop online -- integral action, force-aware MPC, re-planning.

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

Run: ``python3 examples/10_mpc_robustness.py [--out DIR] [--quick]``; writes a figure, a
Markdown table and a JSON summary. ``casroll mpc`` is the same job from the command line.
"""

from __future__ import annotations

import argparse
import logging
import tempfile
from pathlib import Path

from casroll.base.files import atomic_write
from casroll.cli.jobs import write_json
from casroll.ocp.robustness import (
    Scenario,
    plot_scenario,
    run_scenario,
    scenario_json,
    summary_table,
)

log = logging.getLogger("examples.09")


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out",
        type=Path,
        default=Path(tempfile.gettempdir()) / "casroll-runs" / "10_mpc_robustness",
    )
    parser.add_argument("--quick", action="store_true", help="a 0.6 s version (for a smoke test)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")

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
    log.info("true mu = %.3g; goal %s\n%s", sc.mu_true, res.goal, table)
    for r in res.rows:
        if r["slip"]:
            log.info(
                "%s slips: for %.3f s in total, by up to %.3f N (mu_true fn - |Ft| < 0)",
                r["controller"],
                r["slip_time_s"],
                r["worst_cone_violation_N"],
            )
    args.out.mkdir(parents=True, exist_ok=True)
    png = plot_scenario(res, args.out / "mpc_robustness.png")
    atomic_write(args.out / "summary.md", lambda tmp: Path(tmp).write_text(table + "\n"))
    summary = scenario_json(res)
    write_json(args.out / "summary.json", summary)
    log.info("wrote %s, summary.md and summary.json", png)
    return summary


if __name__ == "__main__":
    main()
