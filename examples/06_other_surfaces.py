"""Beyond the paper: the same tracker on other object and effector surfaces.

Nothing in casroll is specific to the ball and the flat effectors: every surface is a chart
from which the geometry is derived symbolically. This tutorial runs the paper's tasks with

1. a triaxial ellipsoid object (its usual chart is *not* orthogonal) between flat effectors,
   in the grasp-adaptation task;
2. the ball between two cylindrical effectors (radius 0.3 m), centering task;
3. the ball between two toroidal effectors (R = 0.3 m, r = 0.1 m), centering task;
4. the ellipsoid in the centering task -- where the uncontrolled contact points on the
   object (the zero dynamics of output I) roll *above* the equator, so holding the weight
   needs a squeeze whose line leaves the design friction cone: the law reports it
   (``cone_ok = 0``) instead of failing silently. Planning the motion (``ocp/``) avoids it.

Run: ``python3 examples/06_other_surfaces.py [--out DIR]``; prints the key numbers and
writes a figure of the normal forces and a JSON table into a new folder under
``<tmp>/casroll-runs`` (its path is printed at the end; ``--out DIR``: a new or empty
folder instead, as the CLI's).
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from casroll import Cylinder, Ellipsoid, RigidBody, Torus, paper_system
from casroll.base.files import InputError, atomic_write
from casroll.control.forces import force_measures
from casroll.control.law import Tracker
from casroll.io.folders import ResultsFolder, default_base
from casroll.scenario.tasks import centering_task, grasp_adaptation_task
from casroll.sim.simulator import Simulator

NAME = "06_other_surfaces"
#: Every run makes a new folder ``<DEFAULT_OUT>/06_other_surfaces-<date>-<time>-<id>``.
DEFAULT_OUT = default_base()


def ellipsoid_system():
    """A 2 kg homogeneous ellipsoid with semi-axes 0.12, 0.10, 0.09 m."""
    a, b, c, m = 0.12, 0.10, 0.09, 2.0
    inertia = np.diag([b * b + c * c, a * a + c * c, a * a + b * b]) * 0.2 * m
    return paper_system(obj=Ellipsoid(a, b, c), obj_body=RigidBody(m, inertia), name="ellipsoid")


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help=f"a new or empty output folder (default: a new folder under {DEFAULT_OUT})",
    )
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")  # progress: stderr
    try:  # a new folder; --out: a new or empty one (never an earlier run's)
        folder = ResultsFolder.open(args.out, NAME)
    except InputError as err:
        parser.error(str(err))

    # Step 1: the systems -- only the surfaces (and the object's inertia) change.
    cases = [
        ("ellipsoid, grasp adaptation", ellipsoid_system(), grasp_adaptation_task, {}),
        (
            "cylindrical effectors, centering",
            paper_system(effector1=Cylinder(0.3), effector2=Cylinder(0.3), name="cylinders"),
            centering_task,
            {"offset1": (0.1, -0.03), "offset3": (-0.1, 0.04)},
        ),
        (
            "toroidal effectors, centering",
            paper_system(effector1=Torus(0.3, 0.1), effector2=Torus(0.3, 0.1), name="tori"),
            centering_task,
            {"offset1": (0.1, -0.3), "offset3": (-0.1, 0.3)},
        ),
        ("ellipsoid, centering", ellipsoid_system(), centering_task, {}),
    ]
    table = {}
    fig, axes = plt.subplots(len(cases), 1, figsize=(7, 2.2 * len(cases)), sharex=True)
    for ax, (label, system, make_task, kw) in zip(axes, cases, strict=True):
        # Step 2: the task (consistent initial state and reference) for this system.
        task = make_task(system, **kw)
        # Step 3: the tracker derives its Lie derivatives for these surfaces symbolically.
        tracker = Tracker(system, task.output)
        # Step 4: simulate the closed loop (RK4, 1 kHz).
        res = Simulator(tracker, dt=1e-3).run(task.x0, task.reference, task.T)
        fm = force_measures(res.lam, mu=0.5)
        table[label] = {
            "final_error_max": float(np.abs(res.error[-1]).max()),
            "max_constraint_residual": max(res.max_residuals().values()),
            "min_normal_force_N": float(fm["normal"].min()),
            "max_normal_force_N": float(fm["normal"].max()),
            "min_cone_margin_N": float(fm["cone_margin"].min()),
            "cone_ok_everywhere": bool(np.all(res.cone_ok > 0.5)),
            "wall_time_s": res.meta["wall_time_s"],
        }
        r = table[label]
        print(
            f"{label:<34s} final error {r['final_error_max']:.1e}, residual "
            f"{r['max_constraint_residual']:.1e}, fn {r['min_normal_force_N']:.2f} .. "
            f"{r['max_normal_force_N']:.2f} N, min cone margin {r['min_cone_margin_N']:+.3f} N, "
            f"cone_ok {'everywhere' if r['cone_ok_everywhere'] else 'NOT everywhere'}, "
            f"{r['wall_time_s']:.2f} s"
        )
        # Step 5: plot both normal forces.
        for k in range(2):
            ax.plot(res.t, fm["normal"][:, k], label=f"contact {k + 1}")
        ax.set_ylabel("normal force [N]")
        ax.set_title(
            label
            + ("" if table[label]["cone_ok_everywhere"] else "  (squeeze outside the design cone)"),
            fontsize=9,
        )
        ax.legend(fontsize=7)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    png = folder.path / "normal_forces.png"
    atomic_write(png, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    plt.close(fig)
    path = folder.finish(table)  # summary.json last: the run is complete
    print(f"wrote {png} and {path}")
    print(f"results in {folder.path}")
    return table


if __name__ == "__main__":
    main()
