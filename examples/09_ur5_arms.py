"""Tutorial 9: the paper's two tasks held by two UR5s (URDF arms through adam-robotics).

What this shows
---------------
1. The scene (:func:`casroll.arms.scenes.ur5_pair`): two UR5s (the URDF shipped in
   ``casroll/data/urdf``) facing each other across the paper's 2 kg ball, bases at
   ``y = +-0.8 m``, ``z = 0.5 m``, each with the paper's 1 kg plate on its flange. The arms'
   joint angles are coordinates of the state, their joint torques the inputs.
2. Initial states by numerical IK (``consistent_state``; an unreachable pose is reported
   with the IK residual and the nearest joint limit).
3. Both paper tasks (centering, output I; grasp adaptation, output II) with the paper's
   tracker; the simulation stops naming the joint and the time if an arm crossed a joint
   limit or a singularity.
4. Figures: the paper's figures and the joint torques against the UR5's limits (150 N m on
   joints 1-3, 28 N m on joints 4-6); a JSON summary with the peak torques, the smallest
   manipulability and the largest condition number of the decoupling matrix.

Run::

    python3 examples/09_ur5_arms.py [--out DIR] [--T 3.0]

Needs ``pip install 'casroll[urdf]'``. The numbers go to stdout, the files to a new
folder under ``<tmp>/casroll-runs`` (its path is printed at the end; ``--out DIR``: a new
or empty folder instead, as the CLI's). Units: metres, radians, seconds, newtons.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from casroll import plots, scenes
from casroll.base.files import InputError
from casroll.control.law import Tracker
from casroll.io.folders import ResultsFolder, default_base
from casroll.scenario.tasks import centering_task, grasp_adaptation_task
from casroll.show.arm_report import arm_summary, plot_joint_torques
from casroll.sim.simulator import Simulator

NAME = "09_ur5_arms"
#: Every run makes a new folder ``<DEFAULT_OUT>/09_ur5_arms-<date>-<time>-<id>``.
DEFAULT_OUT = default_base()
MU = 0.5


def main(argv=None) -> dict:
    logging.basicConfig(level=logging.INFO, format="%(message)s")  # progress: stderr
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--out",
        type=Path,
        default=None,
        help=f"a new or empty output folder (default: a new folder under {DEFAULT_OUT})",
    )
    ap.add_argument("--T", type=float, default=3.0, help="duration of each task [s]")
    args = ap.parse_args(argv)
    try:  # a new folder; --out: a new or empty one (never an earlier run's)
        folder = ResultsFolder.open(args.out, NAME)
    except InputError as err:
        ap.error(str(err))
    out = folder.path
    system = scenes.ur5_pair()
    L = system.layout
    print(f"state: {L.nx} entries ({', '.join(L.x.names[:6])} ...)")
    summary = {}
    for make in (centering_task, grasp_adaptation_task):
        task = make(system, T=args.T)
        for k in (1, 2):
            theta = ", ".join(f"{v:.3f}" for v in task.x0[L.x[f"arm{k}"]])
            print(f"{task.name}: arm {k} starts at theta = [{theta}] rad")
        tracker = Tracker(system, task.output)
        res = Simulator(tracker, dt=1e-3).run(
            task.x0, task.reference, task.T, params=tracker.params(mu=MU)
        )
        info = arm_summary(system, res)
        info["max_residuals"] = res.max_residuals()
        info["max_final_error"] = float(abs(res.error[-1]).max())
        figs = plots.paper_figures(res, out, MU, prefix=f"{task.name}_")
        png = plot_joint_torques(system, res, out / f"{task.name}_joint_torques.png")
        info["files"] = [Path(f).name for f in figs.values()] + [png.name]
        summary[task.name] = info
        for k in (1, 2):
            a = info[f"arm{k}"]
            print(
                f"{task.name} arm {k}: peak |tau| / limit = {a['peak_over_limit']:.2f}, "
                f"min manipulability {a['min_measures']['manipulability']:.3f}"
            )
        residuals = ", ".join(f"{n} {v:.1e}" for n, v in info["max_residuals"].items())
        print(
            f"{task.name}: max cond(Lg Lf h) = {info['max_cond_decoupling']:.3g}, "
            f"residuals {residuals}"
        )
    folder.finish(summary)  # summary.json last: the run is complete
    print(f"results in {out}")
    return summary


if __name__ == "__main__":
    main()
