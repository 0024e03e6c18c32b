"""Tutorial 7: how much model error does the tracker tolerate? (beyond the paper)

The feedback-linearising law cancels the dynamics of the model it was built on. Here the
controller's model and the plant differ: the ball's mass is off by -20 % ... +30 %, and in
a second sweep the real friction coefficient is lower than the one the law designs for.
For each case the grasp-adaptation task runs on the true plant
(``Simulator(tracker, plant=plant)``) and we record

* the steady tracking error of the object's height (the PD outer loop has no integral
  action, so a weight mismatch ``dm g`` leaves an offset ``dm g / (m Kp)``-like),
* the largest deviation of the contact points on the ball from their goal,
* the least true normal force and friction-cone margin: does the grasp hold?

Run: ``python3 examples/07_model_error.py [--out DIR]``; prints one line per case and
writes a figure and a JSON table into a new folder under ``<tmp>/casroll-runs`` (its path
is printed at the end; ``--out DIR``: a new or empty folder instead, as the CLI's).
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from casroll import paper_system
from casroll.base.files import InputError, atomic_write
from casroll.control.forces import force_measures
from casroll.control.law import Tracker
from casroll.io.folders import ResultsFolder, default_base
from casroll.scenario.tasks import grasp_adaptation_task
from casroll.sim.simulator import Simulator

NAME = "07_model_error"
#: Every run makes a new folder ``<DEFAULT_OUT>/07_model_error-<date>-<time>-<id>``.
DEFAULT_OUT = default_base()

MASS = 2.0  # kg, the true ball
MU_DESIGN = 0.5  # the friction coefficient the law is told


def simulate(mass_error: float):
    """Grasp adaptation with a model mass ``MASS (1 + mass_error)`` on the true plant:
    ``(tracker, result)``. Each model mass is its own controller, hence its own compiled
    simulator (cached: a second run of this example compiles nothing)."""
    # Step 1: the controller's model and the true plant differ only in the ball's mass.
    model = paper_system(object_mass=MASS * (1 + mass_error), name="model")
    plant = paper_system(object_mass=MASS, name="plant")
    # Step 2: the task's initial state is consistent for both (same geometry).
    task = grasp_adaptation_task(model)
    # Step 3: the law on the model, closed around the plant.
    tracker = Tracker(model, task.output)
    sim = Simulator(tracker, dt=1e-3, plant=plant)
    return tracker, sim.run(task.x0, task.reference, task.T, params=Tracker.params(mu=MU_DESIGN))


#: Runs by model mass error: the real friction coefficient does not enter the closed loop
#: (only the law's design value does), so the friction sweep reuses one run.
_RUNS: dict[float, tuple] = {}


def run_case(mass_error: float, mu_true: float) -> dict:
    """The measures of the run with model mass error ``mass_error``, judged against the
    real friction coefficient ``mu_true``."""
    if mass_error not in _RUNS:
        _RUNS[mass_error] = simulate(mass_error)
    tracker, res = _RUNS[mass_error]
    # Step 4: what a user cares about -- tracking and whether the grasp holds for real.
    fm = force_measures(res.lam, mu_true)
    late = res.t >= 2.5
    Y = tracker.layout.y  # the outputs' names (output II: x2 .. yaw2, u2, v2, u4, v4)
    on_ball = Y.indices(["u2", "v2", "u4", "v4"])
    return {
        "mass_error": mass_error,
        "mu_true": mu_true,
        "height_error_mm": float(1e3 * np.abs(res.error[late, Y.index("z2")]).max()),
        "object_contact_error_rad": float(np.abs(res.error[late][:, on_ball]).max()),
        "min_normal_force_N": float(fm["normal"].min()),
        "min_cone_margin_N": float(fm["cone_margin"].min()),
        "grasp_holds": bool(fm["cone_margin"].min() >= -1e-9 and fm["normal"].min() > 0),
        "max_constraint_residual": max(res.max_residuals().values()),
    }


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

    # Sweep 1: object mass off, friction as designed.
    mass_cases = [run_case(e, MU_DESIGN) for e in (-0.2, -0.1, 0.0, 0.1, 0.2, 0.3)]
    # Sweep 2: correct mass, the real surface slipperier than the law assumes.
    mu_cases = [run_case(0.0, mu) for mu in (0.5, 0.45, 0.4, 0.35)]
    for c in mass_cases + mu_cases:
        print(
            f"mass error {100 * c['mass_error']:+4.0f} %, mu {c['mu_true']:.2f}: height error "
            f"{c['height_error_mm']:.2f} mm, contact error {c['object_contact_error_rad']:.3f} "
            f"rad, min fn {c['min_normal_force_N']:.2f} N, min cone margin "
            f"{c['min_cone_margin_N']:+.3f} N -> grasp {'holds' if c['grasp_holds'] else 'SLIPS'}"
        )

    # Step 5: one figure with both sweeps.
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    e = [100 * c["mass_error"] for c in mass_cases]
    a1.plot(e, [c["height_error_mm"] for c in mass_cases], "o-", label="height error")
    a1.set_xlabel("model mass error [%]")
    a1.set_ylabel("steady height error [mm]")
    a1.set_title("object mass off")
    a1.legend()
    mus = [c["mu_true"] for c in mu_cases]
    a2.plot(mus, [c["min_cone_margin_N"] for c in mu_cases], "s-", label="least cone margin")
    a2.axhline(0.0, color="k", lw=0.8, ls="--", label="slip")
    a2.set_xlabel("true friction coefficient mu [-] (law designs for 0.9 x 0.5)")
    a2.set_ylabel("mu fn - |Ft| [N]")
    a2.set_title("friction overestimated")
    a2.legend()
    fig.tight_layout()
    png = folder.path / "model_error.png"
    atomic_write(png, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    plt.close(fig)
    table = {"mass_sweep": mass_cases, "friction_sweep": mu_cases}
    path = folder.finish(table)  # summary.json last: the run is complete
    print(f"wrote {png} and {path}")
    print(f"results in {folder.path}")
    return table


if __name__ == "__main__":
    main()
