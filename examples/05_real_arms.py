"""Tutorial 5: beyond the paper -- two PUMA-like 6-DOF arms roll the ball (centering task).

What this shows
---------------
1. Two PUMA-like 6R arms (:class:`casroll.arms.joint.JointArm`: shoulder 0.3 m above the
   base, 0.4 m upper arm and forearm, spherical wrist, 0.1 m to the effector plate) on a
   table whose top is at z = 0.3 m, facing each other across the ball
   (:func:`casroll.arms.scenes.puma_pair`).
2. They are joint-space arms: their joint angles are coordinates of the state
   (``system.layout.x`` names them) and their joint torques the inputs ``tau``.
3. The centering task's start by the arms' closed-form inverse kinematics.
4. The paper's feedback-linearising tracker (output I) for the whole task: the contacts
   roll to the plate centres while the ball rises 0.1 m.
5. The joints along the run and how close each arm came to its elbow, wrist and shoulder
   singularities (``casroll.show.arm_report``).
6. The joint torques against time (PNG) and the peak torques (JSON).

Run::

    python3 examples/05_real_arms.py [--out DIR] [--dt 1e-3]

The numbers go to stdout, the files to a new folder under ``<tmp>/casroll-runs`` (its
path is printed at the end; ``--out DIR``: a new or empty folder instead, as the CLI's).
Units: metres, radians, seconds, newtons, newton metres.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np

from casroll import scenes
from casroll.base.files import InputError, write_json
from casroll.control.law import Gains, Tracker
from casroll.io.folders import ResultsFolder, default_base
from casroll.scenario.tasks import centering_task
from casroll.show.arm_report import arm_summary, plot_joint_torques
from casroll.sim.simulator import Simulator

NAME = "05_real_arms"
#: Every run makes a new folder ``<DEFAULT_OUT>/05_real_arms-<date>-<time>-<id>``.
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

    # Steps 1-2: the arms and the two-arm system (the paper's ball and plates otherwise).
    system = scenes.puma_pair(name="real_arms")
    L = system.layout
    arm1 = system.arm1
    print(
        f"arms: d1 {arm1.d1:.2f} m, a2 {arm1.a2:.2f} m, a3 {arm1.a3:.2f} m, "
        f"d6 {arm1.d6:.2f} m, reach {arm1.reach:.2f} m, {arm1.total_mass:.1f} kg each"
    )
    print(f"state layout: {', '.join(L.x.names[: L.x.size_of('q')])}")

    # Step 3: the task, its start in joint space (closed-form IK in consistent_state).
    task = centering_task(system)
    for k in (1, 2):
        theta = task.x0[L.x[f"arm{k}"]]
        print(f"arm {k} start: theta = {np.array2string(theta, precision=3)} rad")

    # Step 4: the tracker (paper gains: damping 0.65, 2 % settling time 0.5 s) and the run.
    tracker = Tracker(system, task.output)
    params = tracker.params(Gains(zeta=0.65, settling_time=0.5), fn_min=1.0, mu=MU)
    print(f"cond(Lg Lf h) at the start: {tracker.check_decoupling(task.x0):.3g}")
    result = Simulator(tracker, dt=args.dt).run(
        task.x0, task.reference, task.T, params=params, every=10
    )
    print(f"simulated {result.t[-1]:.1f} s in {result.meta['wall_time_s']:.2f} s of wall time")
    residuals = result.max_residuals()
    print(f"max residuals: {', '.join(f'{k} {v:.1e}' for k, v in residuals.items())}")
    print(f"max |tracking error| at the end: {float(np.abs(result.error[-1]).max()):.2e}")

    # Steps 5-6: joints, singularity measures, torques; figure and numbers.
    summary = {
        "T": float(result.t[-1]),
        "dt": args.dt,
        "wall_time_s": result.meta["wall_time_s"],
        "max_residuals": residuals,
        **arm_summary(system, result),
    }
    for k in (1, 2):
        theta = result.x[:, L.x[f"arm{k}"]]
        summary[f"arm{k}"]["joint_range_rad"] = np.ptp(theta, axis=0).tolist()
        peak = np.array2string(np.array(summary[f"arm{k}"]["peak_abs_tau"]), precision=2)
        measures = ", ".join(f"{n} {v:.3f}" for n, v in summary[f"arm{k}"]["min_measures"].items())
        print(f"arm {k}: peak |tau| = {peak} N m (joints 1..6); smallest measures: {measures}")
    png = plot_joint_torques(system, result, out / "joint_torques.png")
    json_path = write_json(out / "peak_joint_torques.json", summary)
    files = [png.name, json_path.name]
    folder.finish({"example": NAME, "files": files})  # summary.json last: the run is complete
    print(f"wrote {png} and {json_path}")
    print(f"results in {out}")
    return summary


if __name__ == "__main__":
    main()
