"""Tutorial 3: grasp adaptation while moving the ball sideways (paper Sec. VII-B, Figs. 9-11).

What this shows
---------------
1. Build the paper's set-up: a 0.1 m ball held between two flat effectors.
2. Take the ready-made grasp-adaptation task: the contacts start on the ball's equator,
   where friction alone must carry the weight (large squeeze), and are rolled 0.5 rad
   down the ball (a step of the object-side contact outputs ``U2, U4``: output II), where
   the effectors support the ball from below, while the ball moves 0.2 m sideways.
3. Run the feedback-linearising tracker in closed loop (RK4 at 1 kHz, every step kept).
4. Check the designed step response of ``u2, u4`` (6.8 % overshoot, ~0.5 s to settle),
   the rolling constraints, and the grasp: the normal force needed drops as the contacts
   move below the equator.
5. Draw the paper's figures: contact loci on the object (Fig. 10), the object's sideways
   motion (Fig. 11a) and the contact loci on the effectors (Fig. 11b, the zero dynamics),
   plus forces and errors.
6. Save the run (``.npz``, reloadable with ``SimResult.load``) and a JSON summary.

Run::

    python3 examples/03_grasp_adaptation.py [--out DIR] [--dt 1e-3]

Files go to ``DIR`` (default: a folder under the system temp directory).
Units: metres, radians, seconds, newtons.
"""

from __future__ import annotations

import argparse
import logging
import tempfile
from pathlib import Path

from casroll.cli.jobs import write_json
from casroll.control.forces import force_measures
from casroll.control.law import Gains, Tracker
from casroll.model.system import paper_system
from casroll.scenario.tasks import grasp_adaptation_task
from casroll.show.plots import describe, paper_figures, summarize
from casroll.sim.simulator import Simulator

log = logging.getLogger("casroll.examples.03")

DEFAULT_OUT = Path(tempfile.gettempdir()) / "casroll-runs" / "03_grasp_adaptation"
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

    # Step 2: the task -- initial state, reference (step of u2, u4; quintic shift) and T.
    task = grasp_adaptation_task(system)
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

    # The grasp: on the equator the squeeze alone holds the ball (fn >= m g / (2 mu));
    # below it the effectors carry part of the weight, so the law squeezes less.
    fm = force_measures(result.lam, MU)["normal"]
    log.info("normal force at the start %.2f / %.2f N, at the end %.2f / %.2f N", *fm[0], *fm[-1])

    # The zero dynamics: the contact points on the effectors are not controlled; they
    # move while the ball rolls and come to rest somewhere (Lagrange stable).
    U0, U1 = result.x[0, 18:28], result.x[-1, 18:28]
    log.info(
        "contact on effector 1 (u1, v1) (%.3f, %.3f) -> (%.3f, %.3f) m, "
        "on effector 2 (u3, v3) (%.3f, %.3f) -> (%.3f, %.3f) m",
        U0[0],
        U0[1],
        U1[0],
        U1[1],
        U0[5],
        U0[6],
        U1[5],
        U1[6],
    )
    if abs(result.x[:, [18, 19, 23, 24]]).max() > 0.1:
        log.warning("a contact left the 0.2 x 0.2 m effector plate")

    # Step 6: figures (Figs. 10, 11a, 11b, forces, errors), the run and the summary.
    figs = paper_figures(result, args.out, mu=MU, prefix="grasp_adaptation_")
    for name, path in figs.items():
        log.info("figure %-18s %s", name, path)
    npz = result.save(args.out / "grasp_adaptation.npz")
    summary_path = args.out / "grasp_adaptation_summary.json"
    write_json(summary_path, summary)
    log.info("run saved to %s, summary to %s", npz, summary_path)
    return summary


if __name__ == "__main__":
    main()
