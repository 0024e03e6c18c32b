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

The numbers go to stdout, the files to a new folder under ``<tmp>/casroll-runs`` (its
path is printed at the end; ``--out DIR``: a new or empty folder instead, as the CLI's).
Units: metres, radians, seconds, newtons.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from casroll.base.files import InputError, write_json
from casroll.control.forces import force_measures
from casroll.control.law import Gains, Tracker
from casroll.io.folders import ResultsFolder, default_base
from casroll.model.system import paper_system
from casroll.scenario.tasks import grasp_adaptation_task
from casroll.show.plots import describe, paper_figures, summarize
from casroll.sim.simulator import Simulator

NAME = "03_grasp_adaptation"
#: Every run makes a new folder ``<DEFAULT_OUT>/03_grasp_adaptation-<date>-<time>-<id>``.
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
    X = system.layout.x  # the state's names: x[X.index("u1")], x[X["U1"]], X.labels

    # Step 2: the task -- initial state, reference (step of u2, u4; quintic shift) and T.
    task = grasp_adaptation_task(system)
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

    # The grasp: on the equator the squeeze alone holds the ball (fn >= m g / (2 mu));
    # below it the effectors carry part of the weight, so the law squeezes less.
    fn = force_measures(result.lam, MU)["normal"]
    print(
        f"normal force at the start {fn[0, 0]:.2f} / {fn[0, 1]:.2f} N, "
        f"at the end {fn[-1, 0]:.2f} / {fn[-1, 1]:.2f} N"
    )

    # The zero dynamics: the contact points on the effectors are not controlled; they
    # move while the ball rolls and come to rest somewhere (Lagrange stable).
    on_plates = X.indices(["u1", "v1", "u3", "v3"])
    a, b = result.x[0, on_plates], result.x[-1, on_plates]
    print(
        f"contact on effector 1 (u1, v1) ({a[0]:.3f}, {a[1]:.3f}) -> ({b[0]:.3f}, {b[1]:.3f}) m, "
        f"on effector 2 (u3, v3) ({a[2]:.3f}, {a[3]:.3f}) -> ({b[2]:.3f}, {b[3]:.3f}) m"
    )
    if abs(result.x[:, on_plates]).max() > 0.1:
        print("warning: a contact left the 0.2 x 0.2 m effector plate")

    # Step 6: figures (Figs. 10, 11a, 11b, forces, errors), the run and the summary.
    figs = paper_figures(result, out, mu=MU, prefix="grasp_adaptation_")
    for name, path in figs.items():
        print(f"figure {name:<18s} {path}")
    npz = result.save(out / "grasp_adaptation.npz")
    summary_path = write_json(out / "grasp_adaptation_summary.json", summary)
    print(f"run saved to {npz}, summary to {summary_path}")
    files = [Path(f).name for f in figs.values()] + [npz.name, summary_path.name]
    folder.finish({"example": NAME, "files": files})  # summary.json last: the run is complete
    print(f"results in {out}")
    return summary


if __name__ == "__main__":
    main()
