"""Tutorial 12: turn the paper's ball to a new orientation by rolling it between the plates.

What this shows
---------------
1. The reorientation task (:mod:`casroll.ocp.global_plan`): the ball is turned by 180
   degrees about the horizontal axis normal to the plates (the plate-ball problem's
   holonomy: no straight roll can do it) and by 90 degrees about a horizontal axis at 45
   degrees to the plates, by rolling alone -- the plates translate but never turn -- and the
   plates' contact points come back to where they started. The plates are 0.2 m wide and
   rolling the ball once around would take 0.63 m, so the planner has to find a rolling
   path: a first guess of straight rolls (a small NLP), then collocation over the
   quaternion system (no gimbal lock, one chart of the ball's atlas per plan), minimising
   the squeeze plus an effort term with the friction cones held.
2. Each plan is tracked by the chart-free law (:class:`casroll.control.global_law.GlobalTracker`)
   in the global simulator, which switches the contacts' charts where it must.
3. One table: the final attitude error, the contacts' distance from their targets, the
   least friction-cone margin ``mu fn - |Ft|`` of the tracked run, the plan's size and cost.

Run::

    python3 examples/12_reorient.py [--out DIR] [--only normal180|diag90]

The same as ``casroll simulate reorient --set task.rotation=[0,1,0,180]`` (and
``[1,1,0,90]``). Each plan takes a few minutes of CPU on the first run (the planner's C is
compiled once and cached). The numbers go to stdout, the plans, runs and summaries to a new
folder under ``<tmp>/casroll-runs`` (``--out DIR``: a new or empty folder instead).
Units: metres, radians, seconds, newtons.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from casroll.base.files import InputError
from casroll.io.folders import ResultsFolder, default_base
from casroll.ocp.jobs_reorient import reorient_task
from casroll.scenario.config import load_config

NAME = "12_reorient"
#: Every run makes a new folder ``<DEFAULT_OUT>/12_reorient-<date>-<time>-<id>``.
DEFAULT_OUT = default_base()
#: The two turns: a world axis (the plates' normal is y, gravity along -z) and degrees.
TURNS = {
    "normal180": ([0.0, 1.0, 0.0, 180.0], 8),
    "diag90": ([1.0, 1.0, 0.0, 90.0], 12),
}


def main(argv=None) -> dict:
    logging.basicConfig(level=logging.INFO, format="%(message)s")  # progress: stderr
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--out",
        type=Path,
        default=None,
        help=f"a new or empty output folder (default: a new folder under {DEFAULT_OUT})",
    )
    ap.add_argument("--only", choices=sorted(TURNS), default=None, help="one of the turns")
    args = ap.parse_args(argv)
    try:
        folder = ResultsFolder.open(args.out, NAME)
    except InputError as err:
        ap.error(str(err))
    rows = {}
    for name, (rotation, rolls) in TURNS.items():
        if args.only is not None and name != args.only:
            continue
        cfg = load_config(None, [f"task.rotation={rotation}", f"task.rolls={rolls}"])
        out = folder.path / name
        out.mkdir()
        rows[name] = reorient_task(cfg, out)
    print("the paper's ball turned by rolling alone between two 0.2 m plates (mu = 0.5)")
    print(
        f"{'turn':10s} {'att err':>10s} {'contacts':>16s} {'cone margin':>12s} "
        f"{'rolls':>5s} {'T':>6s} {'N':>4s} {'iters':>5s}"
    )
    for name, s in rows.items():
        e1, e3 = s["contact_error_mm"]
        p = s["plan"]
        print(
            f"{name:10s} {s['attitude_error_mrad']:7.4f}mrad {e1:6.4f}/{e3:6.4f}mm "
            f"{s['least_cone_margin_N']:10.3f}N {p['rolls']:5d} {p['T']:5.2f}s {p['N']:4d} "
            f"{p['iterations']:5d}"
        )
    folder.finish({"turns": rows})
    print(f"results in {folder.path}")
    return rows


if __name__ == "__main__":
    main()
