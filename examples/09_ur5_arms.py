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

Needs ``pip install 'casroll[urdf]'``. Units: metres, radians, seconds, newtons.
"""

from __future__ import annotations

import argparse
import json
import logging
import tempfile
from pathlib import Path

from casroll import plots, scenes
from casroll.base.files import atomic_write
from casroll.control.law import Tracker
from casroll.scenario.tasks import centering_task, grasp_adaptation_task
from casroll.show.arm_report import arm_summary, plot_joint_torques
from casroll.sim.simulator import Simulator

log = logging.getLogger("casroll.examples.09")
DEFAULT_OUT = Path(tempfile.gettempdir()) / "casroll-runs" / "09_ur5_arms"
MU = 0.5


def main(argv=None) -> dict:
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    ap.add_argument("--T", type=float, default=3.0, help="duration of each task [s]")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    system = scenes.ur5_pair()
    L = system.layout
    log.info("state: %d entries (%s ...)", L.nx, ", ".join(L.x.names[:6]))
    summary = {}
    for make in (centering_task, grasp_adaptation_task):
        task = make(system, T=args.T)
        for k in (1, 2):
            log.info(
                "%s: arm %d starts at theta = %s rad",
                task.name,
                k,
                [round(v, 3) for v in task.x0[L.x[f"arm{k}"]]],
            )
        tracker = Tracker(system, task.output)
        res = Simulator(tracker, dt=1e-3).run(
            task.x0, task.reference, task.T, params=tracker.params(mu=MU)
        )
        info = arm_summary(system, res)
        info["max_residuals"] = res.max_residuals()
        info["max_final_error"] = float(abs(res.error[-1]).max())
        figs = plots.paper_figures(res, args.out, MU, prefix=f"{task.name}_")
        png = plot_joint_torques(system, res, args.out / f"{task.name}_joint_torques.png")
        info["files"] = [Path(f).name for f in figs.values()] + [png.name]
        summary[task.name] = info
        for k in (1, 2):
            a = info[f"arm{k}"]
            log.info(
                "%s arm %d: peak |tau| / limit = %.2f, min manipulability %.3f",
                task.name,
                k,
                a["peak_over_limit"],
                a["min_measures"]["manipulability"],
            )
        log.info(
            "%s: max cond(Lg Lf h) = %.3g, residuals %s",
            task.name,
            info["max_cond_decoupling"],
            info["max_residuals"],
        )
    text = json.dumps(summary, indent=2)
    atomic_write(args.out / "summary.json", lambda tmp: Path(tmp).write_text(text))
    log.info("wrote %s", args.out)
    return summary


if __name__ == "__main__":
    main()
