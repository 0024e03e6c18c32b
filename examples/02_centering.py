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

Files go to ``DIR`` (default: a folder under the system temp directory).
Units: metres, radians, seconds, newtons.
"""

from __future__ import annotations

import argparse
import logging
import math
import tempfile
from pathlib import Path

from casroll.cli.jobs import write_json
from casroll.control.law import Gains, Tracker
from casroll.model.system import paper_system
from casroll.scenario.tasks import centering_task
from casroll.show.plots import describe, paper_figures, summarize
from casroll.sim.simulator import Simulator

log = logging.getLogger("casroll.examples.02")

DEFAULT_OUT = Path(tempfile.gettempdir()) / "casroll-runs" / "02_centering"
MU = 0.5  # real friction coefficient of the contacts (the law designs for 0.9 mu)


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out", type=Path, default=DEFAULT_OUT, help=f"output folder (default: {DEFAULT_OUT})"
    )
    parser.add_argument("--dt", type=float, default=1e-3, help="RK4 step [s] (default 1e-3)")
    return parser.parse_args(argv)


def main(argv=None) -> dict:
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    args = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    # Step 1: the paper's system (ball radius 0.1 m, 2 kg; 1 kg flat effectors).
    system = paper_system()

    # Step 2: the task -- initial state, reference (step of U1, U3; quintic lift) and T.
    task = centering_task(system)
    log.info(
        "task %r: %s (output %s, T = %g s)", task.name, task.description, task.output.name, task.T
    )

    # Step 3: the tracker with the paper's gains (damping 0.65, 2 % settling time 0.5 s)
    # and the default grasp-force parameters (fn_min = 1 N, design mu = 0.9 * 0.5).
    gains = Gains(zeta=0.65, settling_time=0.5)
    tracker = Tracker(system, task.output)
    params = Tracker.params(gains, fn_min=1.0, mu=MU)
    log.info(
        "gains: wn = %.3f rad/s, Kp = %.2f, Kd = %.3f; designed overshoot %.2f %%",
        gains.wn,
        gains.kp[0],
        gains.kd[0],
        100 * gains.overshoot,
    )

    # The decoupling matrix Lg Lf h (10 x 12) must have full row rank along the way.
    log.info("cond(Lg Lf h) at the start: %.3g", tracker.check_decoupling(task.x0))

    # Step 4: simulate, keeping every step (fine grid for overshoot and settling time).
    sim = Simulator(tracker, dt=args.dt)
    result = sim.run(task.x0, task.reference, task.T, params=params, every=1)
    log.info("simulated %.1f s in %.2f s of wall time", result.t[-1], result.meta["wall_time_s"])

    # Step 5: the numbers -- step response of the contact outputs, forces, residuals.
    summary = summarize(result, mu=MU)
    summary["designed"] = {
        "overshoot": gains.overshoot,
        "settling_time_envelope": 4.0 / (gains.zeta * gains.wn),
        "wn": gains.wn,
    }
    for line in describe(summary):
        log.info("%s", line)

    # The zero dynamics: the contact points on the ball are not controlled; they move
    # while the effector points are centred and come to rest elsewhere (nonholonomy).
    U0, U1 = result.x[0, 18:28], result.x[-1, 18:28]
    log.info(
        "contact on the ball: contact 1 (u2, v2) (%.3f, %.3f) -> (%.3f, %.3f) rad, "
        "contact 2 (u4, v4) (%.3f, %.3f) -> (%.3f, %.3f) rad",
        U0[2],
        U0[3],
        U1[2],
        U1[3],
        U0[7],
        U0[8],
        U1[7],
        U1[8],
    )
    if min(min(u, math.pi - u) for u in result.x[:, [20, 25]].ravel()) < 0.1:
        log.warning("a contact came within 0.1 rad of a pole of the ball's chart")

    # Step 6: figures (Figs. 7, 8a, 8b, forces, errors), the run and the summary.
    figs = paper_figures(result, args.out, mu=MU, prefix="centering_")
    for name, path in figs.items():
        log.info("figure %-18s %s", name, path)
    npz = result.save(args.out / "centering.npz")
    summary_path = args.out / "centering_summary.json"
    write_json(summary_path, summary)
    log.info("run saved to %s, summary to %s", npz, summary_path)
    return summary


if __name__ == "__main__":
    main()
