"""The user's jobs as functions (simulate a task, summarise a run); the CLI calls these.

Each job writes into one results folder: ``.npz`` data, a JSON summary, PNG figures and
(optionally) a GIF animation, every file written atomically.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from casroll.base.files import write_json
from casroll.base.progress import Steps
from casroll.control.forces import force_measures
from casroll.control.law import Tracker
from casroll.model.identity import model_definition, model_hash
from casroll.scenario.config import build_system
from casroll.scenario.tasks import TASKS, law_params, make_task, simulator_options
from casroll.show import plots
from casroll.show.arm_report import arm_lines, arm_summary, plot_joint_torques
from casroll.sim.simulator import Simulator, Tolerances

__all__ = [
    "TASKS",
    "law_params",
    "make_task",
    "simulate_task",
    "simulator_options",
    "task_simulator",
    "write_json",
]

log = logging.getLogger(__name__)


def _warn_outside_cone(name: str, t, fm: dict, mu: float) -> None:
    """A WARNING when a contact's force left its friction cone (``mu fn - |Ft| < 0``) or
    pulled (``fn < 0``): the model holds the contacts rolling by assumption, so from that
    time on the motion is not what a grasp with this ``mu`` would do (the numbers are the
    forces no-slip rolling needs). ``fm``: :func:`casroll.control.forces.force_measures` at the
    times ``t``."""
    for k in range(fm["cone_margin"].shape[1]):
        bad = np.nonzero((fm["cone_margin"][:, k] < 0) | (fm["normal"][:, k] < 0))[0]
        if bad.size:
            log.warning(
                "%s: contact %d leaves its friction cone at t = %.4g s (least margin %.3g N, "
                "mu = %g): the model keeps it rolling without slip, so the motion from then "
                "on is not what a real grasp would do",
                name,
                k + 1,
                float(t[bad[0]]),
                float(fm["cone_margin"][:, k].min()),
                mu,
            )


def task_simulator(cfg: dict, name: str):
    """``(system, task, tracker, simulator)`` of the paper task ``name`` under ``cfg``: what
    :func:`simulate_task` runs (and :mod:`casroll.cli.prebuild` builds ahead of it: the
    same Functions, so the same compiled library)."""
    system = build_system(cfg)
    task = make_task(system, name, cfg)
    tracker = Tracker(system, task.output)
    _ = tracker.closed_loop
    sim = Simulator(
        tracker,
        dt=cfg["simulate"]["dt"],
        tolerances=Tolerances(**cfg["checks"]),
        **simulator_options(cfg),
    )
    return system, task, tracker, sim


def simulate_task(
    cfg: dict,
    name: str,
    out: Path,
    steps: Steps | None = None,
    figures: bool = True,
    animation: bool = True,
) -> dict:
    """Run one paper task with ``cfg``; write ``<name>.npz``, figures, GIF and summary.

    Returns the summary dict (also written to ``<name>_summary.json``).
    """
    steps = steps or Steps(enabled=False)
    out = Path(out)
    with steps(f"{name}: symbolic model"):
        system, task, tracker, sim = task_simulator(cfg, name)
    p = law_params(cfg, tracker)
    with steps(f"{name}: closed-loop simulation ({task.T:g} s)"):
        res = sim.run(
            task.x0,
            task.reference,
            task.T,
            params=p,
            method=cfg["simulate"]["method"],
            every=cfg["simulate"]["every"],
        )
    res.meta["task"] = name
    res.meta["model"] = model_definition(system)  # what the run was made with
    res.meta["model_hash"] = model_hash(system)
    data = res.save(out / f"{name}.npz")
    summary = plots.summarize(res, cfg["control"]["mu"])
    summary["task"] = name
    summary["data"] = data.name
    fm = force_measures(res.lam, cfg["control"]["mu"])
    summary["normal_force_above_min"] = bool(
        np.all(fm["normal"] >= cfg["control"]["fn_min"] - 1e-9)
    )
    _warn_outside_cone(name, res.t, fm, cfg["control"]["mu"])
    summary["arms"] = arm_summary(system, res)
    for line in arm_lines(summary["arms"]) + plots.plate_lines(summary["plate"]):
        log.info("%s: %s", name, line)
    files = []
    if figures:
        with steps(f"{name}: figures"):
            figs = plots.paper_figures(res, out, cfg["control"]["mu"], prefix=f"{name}_")
            files += [Path(f).name for f in figs.values()]
            if cfg["model"]["arms"] != "free":
                files.append(
                    plot_joint_torques(system, res, out / f"{name}_joint_torques.png").name
                )
    if animation:
        from casroll.show.animate import animate

        with steps(f"{name}: animation"):
            files.append(
                animate(
                    system, res.t, res.x, out / f"{name}_animation", title=name.replace("_", " ")
                ).name
            )
    summary["files"] = files
    write_json(out / f"{name}_summary.json", summary)
    return summary
