"""Tutorial 2: centering the contacts while lifting the ball (paper Sec. VII-A, Figs. 6-8).

What this shows
---------------
1. Build the paper's set-up: a 0.1 m ball held between two flat effectors.
2. Take the ready-made centering task: the contacts start off the effector centres and
   are driven to them (a step of the contact outputs ``U1, U3``: output I) while the ball
   rises 0.1 m along a vertical line.
3. Run the feedback-linearising tracker in closed loop (RK4 at 1 kHz, every step kept so
   overshoot and settling time can be read off the recorded output).
4. Check what the theory promises: the step of each contact output overshoots
   ``exp(-pi zeta / sqrt(1 - zeta^2))`` = 6.8 % and settles (2 %) in about 0.5 s, the
   rolling constraints hold, the normal forces stay above ``fn_min`` and inside the cone.
5. Draw the paper's figures: contact loci on the effectors (Fig. 7), the object's height
   (Fig. 8a) and the contact loci on the object (Fig. 8b, the zero dynamics: they drift
   and then settle somewhere -- rolling is nonholonomic), plus forces and errors.
6. Save the run (``.npz``, reloadable with ``SimResult.load``) and a JSON summary.

Run::

    python3 examples/02_centering.py [--out DIR] [--dt 1e-3]

The numbers go to stdout, the files to a new folder under ``<tmp>/casroll-runs`` (its
path is printed at the end; ``--out DIR``: a new or empty folder instead, as the CLI's).
Units: metres, radians, seconds, newtons.
"""

from __future__ import annotations

import argparse
import logging
import math
from pathlib import Path

from casroll.base.files import InputError, write_json
from casroll.control.law import Gains, Tracker
from casroll.io.folders import ResultsFolder, default_base
from casroll.model.system import paper_system
from casroll.scenario.tasks import centering_task
from casroll.show.plots import describe, paper_figures, summarize
from casroll.sim.simulator import Simulator

NAME = "02_centering"
#: Every run makes a new folder ``<DEFAULT_OUT>/02_centering-<date>-<time>-<id>``.
DEFAULT_OUT = default_base()
MU = 0.5  # real friction coefficient of the contacts (the law designs for 0.9 mu)


def parse_args(argv=None) -> tuple[argparse.Namespace, argparse.ArgumentParser]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help=f"a new or empty output folder (default: a new folder under {DEFAULT_OUT})",
    )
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

    # Step 1: the paper's system (ball radius 0.1 m, 2 kg; 1 kg flat effectors).
    system = paper_system()
    X = system.layout.x  # the state's names: x[X.index("u2")], x[X["U1"]], X.labels

    # Step 2: the task -- initial state, reference (step of U1, U3; quintic lift) and T.
    task = centering_task(system)
    print(f"task {task.name!r}: {task.description} (output {task.output.name}, T = {task.T:g} s)")

    # Step 3: the tracker with the paper's gains (damping 0.65, 2 % settling time 0.5 s)
    # and the default grasp-force parameters (fn_min = 1 N, design mu = 0.9 * 0.5).
    gains = Gains(zeta=0.65, settling_time=0.5)
    tracker = Tracker(system, task.output)
    params = Tracker.params(gains, fn_min=1.0, mu=MU)
    print(
        f"gains: wn = {gains.wn:.3f} rad/s, Kp = {gains.kp[0]:.2f}, Kd = {gains.kd[0]:.3f}; "
        f"designed overshoot {100 * gains.overshoot:.2f} %"
    )

    # The decoupling matrix Lg Lf h (10 x 12) must have full row rank along the way.
    print(f"cond(Lg Lf h) at the start: {tracker.check_decoupling(task.x0):.3g}")

    # Step 4: simulate, keeping every step (fine grid for overshoot and settling time).
    sim = Simulator(tracker, dt=args.dt)
    result = sim.run(task.x0, task.reference, task.T, params=params, every=1)
    print(f"simulated {result.t[-1]:.1f} s in {result.meta['wall_time_s']:.2f} s of wall time")

    # Step 5: the numbers -- step response of the contact outputs, forces, residuals.
    summary = summarize(result, mu=MU)
    summary["designed"] = {
        "overshoot": gains.overshoot,
        "settling_time_envelope": 4.0 / (gains.zeta * gains.wn),
        "wn": gains.wn,
    }
    for line in describe(summary):
        print(line)

    # The zero dynamics: the contact points on the ball are not controlled; they move
    # while the effector points are centred and come to rest elsewhere (nonholonomy).
    on_ball = X.indices(["u2", "v2", "u4", "v4"])
    a, b = result.x[0, on_ball], result.x[-1, on_ball]
    print(
        f"contact on the ball: contact 1 (u2, v2) ({a[0]:.3f}, {a[1]:.3f}) -> "
        f"({b[0]:.3f}, {b[1]:.3f}) rad, contact 2 (u4, v4) ({a[2]:.3f}, {a[3]:.3f}) -> "
        f"({b[2]:.3f}, {b[3]:.3f}) rad"
    )
    polar = result.x[:, X.indices(["u2", "u4"])]  # the polar angles on the ball
    if min(min(u, math.pi - u) for u in polar.ravel()) < 0.1:
        print("warning: a contact came within 0.1 rad of a pole of the ball's chart")

    # Step 6: figures (Figs. 7, 8a, 8b, forces, errors), the run and the summary.
    figs = paper_figures(result, out, mu=MU, prefix="centering_")
    for name, path in figs.items():
        print(f"figure {name:<18s} {path}")
    npz = result.save(out / "centering.npz")
    summary_path = write_json(out / "centering_summary.json", summary)
    print(f"run saved to {npz}, summary to {summary_path}")
    files = [Path(f).name for f in figs.values()] + [npz.name, summary_path.name]
    folder.finish({"example": NAME, "files": files})  # summary.json last: the run is complete
    print(f"results in {out}")
    return summary


if __name__ == "__main__":
    main()
