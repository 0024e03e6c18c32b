"""The user's jobs as functions (simulate a task, summarise a run); the CLI calls these.

Each job writes into one results folder: ``.npz`` data, a JSON summary, PNG figures and
(optionally) a GIF animation, every file written atomically.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from casroll.config import build_system
from casroll.control import Gains, Tracker
from casroll.forces import force_measures
from casroll.progress import Steps
from casroll.simulate import SimResult, Simulator, atomic_write
from casroll.tasks import Task, centering_task, grasp_adaptation_task

__all__ = ["TASKS", "make_task", "simulate_task", "step_metrics", "summarize", "write_json"]

log = logging.getLogger(__name__)

TASKS = ("centering", "grasp_adaptation")


def write_json(path: Path, data: dict) -> Path:
    """Write ``data`` as indented JSON, atomically."""

    def write(tmp):
        Path(tmp).write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")

    atomic_write(Path(path), write)
    return Path(path)


def make_task(system, name: str, cfg: dict) -> Task:
    """One of the paper's tasks with the parameters of ``cfg``."""
    if name == "centering":
        c = cfg["centering"]
        return centering_task(
            system,
            tuple(c["offset1"]),
            tuple(c["offset3"]),
            c["lift"],
            cfg["simulate"]["T"],
            c["move_time"],
        )
    if name == "grasp_adaptation":
        g = cfg["grasp_adaptation"]
        return grasp_adaptation_task(
            system, g["lower"], g["shift"], cfg["simulate"]["T"], g["move_time"]
        )
    raise ValueError(f"unknown task {name!r}; choose one of {', '.join(TASKS)}")


def law_params(cfg: dict) -> np.ndarray:
    c = cfg["control"]
    return Tracker.params(
        Gains(c["zeta"], c["settling_time"]), c["fn_min"], c["mu"], c["cone_margin"]
    )


def step_metrics(t: np.ndarray, e: np.ndarray) -> dict[str, float]:
    """Overshoot (fraction of the initial error) and 2 % settling time [s] of an error
    signal ``e(t)`` that starts at a step ``e(0) != 0`` and should decay to 0."""
    e0 = e[0]
    if e0 == 0:
        return {"overshoot": 0.0, "settling_time": 0.0}
    r = e / e0
    overshoot = float(max(0.0, -r.min()))
    outside = np.nonzero(np.abs(r) > 0.02)[0]
    ts = float(t[outside[-1] + 1]) if outside.size and outside[-1] + 1 < t.size else float(t[-1])
    return {"overshoot": overshoot, "settling_time": ts}


def summarize(res: SimResult, mu: float, fn_min: float) -> dict:
    """Key numbers of a run: errors, step metrics, force margins, residuals, timing."""
    fm = force_measures(res.lam, mu)
    err = res.error
    steps = {}
    for i, label in enumerate(res.meta.get("labels", [])):
        if abs(err[0, i]) > 1e-9:
            steps[label] = step_metrics(res.t, err[:, i])
    return {
        "final_error_max": float(np.abs(err[-1]).max()),
        "error_max_after_1s": float(np.abs(err[res.t >= 1.0]).max()) if res.t[-1] >= 1 else None,
        "step_response": steps,
        "min_normal_force_N": fm["normal"].min(axis=0).tolist(),
        "min_cone_margin_N": fm["cone_margin"].min(axis=0).tolist(),
        "cone_ok_everywhere": bool(np.all(res.cone_ok > 0.5)),
        "normal_force_above_min": bool(np.all(fm["normal"] >= fn_min - 1e-9)),
        "inside_friction_cone": bool(np.all(fm["cone_margin"] >= -1e-9)),
        "max_residuals": res.max_residuals(),
        "wall_time_s": res.meta.get("wall_time_s"),
        "real_time_factor": res.meta.get("real_time_factor"),
        "simulated_time_s": float(res.t[-1]),
    }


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
        system = build_system(cfg)
        task = make_task(system, name, cfg)
        tracker = Tracker(system, task.output)
        _ = tracker.closed_loop
    sim = Simulator(tracker, dt=cfg["simulate"]["dt"])
    p = law_params(cfg)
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
    data = res.save(out / f"{name}.npz")
    summary = summarize(res, cfg["control"]["mu"], cfg["control"]["fn_min"])
    summary["task"] = name
    summary["data"] = data.name
    files = []
    if figures:
        from casroll import plots

        with steps(f"{name}: figures"):
            files += [Path(f).name for f in plots.task_figures(res, out, name)]
    if animation:
        from casroll.animate import animate

        with steps(f"{name}: animation"):
            files.append(
                animate(
                    system, res.t, res.x, out / f"{name}_animation", title=name.replace("_", " ")
                ).name
            )
    summary["files"] = files
    write_json(out / f"{name}_summary.json", summary)
    return summary
