"""Long runs stay clean: 60 s at 1 kHz passes every residual check; repeated runs in one
process do not grow memory (issue 10). Prints one table.

    python3 benchmarks/bench_long_runs.py [--T 60] [--runs 25]

Part 1: each paper task for T seconds at dt = 1e-3 (RK4, every state checked): wall time
and the largest residual over every step, with its ratio to the tolerance.
Part 2: the resident set size (RSS, from /proc/self/statm) after each of ``runs`` 3 s
runs of the task in one process: (a) one Simulator reused, (b) a fresh system,
tracker and Simulator per run (a sweep). Growth is reported from run 5 (after the
first-run allocations have settled) to the last.
"""

from __future__ import annotations

import argparse
import gc
import os
import time

from casroll.base.defaults import DEFAULTS
from casroll.control.law import Tracker
from casroll.model.system import paper_system
from casroll.scenario.tasks import centering_task, grasp_adaptation_task
from casroll.sim.simulator import Simulator

PAGE = os.sysconf("SC_PAGE_SIZE")


def rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * PAGE / 2**20


TASKS = (centering_task, grasp_adaptation_task)


def long_run(make, T: float) -> tuple[float, dict]:
    system = paper_system()
    task = make(system, T=T)
    sim = Simulator(Tracker(system, task.output), dt=1e-3)
    tic = time.perf_counter()
    res = sim.run(task.x0, task.reference, task.T, every=100)
    return time.perf_counter() - tic, res.meta["max_residuals"]


def memory(make, runs: int, fresh: bool) -> list[float]:
    """RSS [MB] after each of ``runs`` 3 s runs of a task in this process."""
    out = []
    system = paper_system()
    task = make(system)
    sim = Simulator(Tracker(system, task.output), dt=1e-3)
    for _ in range(runs):
        if fresh:
            system = paper_system()
            task = make(system)
            sim = Simulator(Tracker(system, task.output), dt=1e-3)
        sim.run(task.x0, task.reference, task.T)
        gc.collect()
        out.append(rss_mb())
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--T", type=float, default=60.0)
    ap.add_argument("--runs", type=int, default=25)
    args = ap.parse_args(argv)
    tol = DEFAULTS["checks"]
    cols = {}
    for make in TASKS:
        wall, seen = long_run(make, args.T)
        col = {f"wall time of {args.T:g} s at 1 kHz [s]": f"{wall:.1f}"}
        for k, v in seen.items():
            col[f"max {k} over every step (tolerance {tol[k]:g})"] = f"{v:.2e}"
        worst = min(tol[k] / max(v, 1e-300) for k, v in seen.items())
        col["smallest tolerance / max ratio"] = f"{worst:.1e}"
        for label, fresh in (("one Simulator reused", False), ("fresh model per run", True)):
            rss = memory(make, args.runs, fresh)
            k = min(4, len(rss) - 1)
            col[f"RSS after run 1 / 5 / {args.runs} [MB], {label}"] = (
                f"{rss[0]:.1f} / {rss[k]:.1f} / {rss[-1]:.1f}"
            )
            col[f"RSS growth run 5 -> {args.runs} [MB], {label}"] = f"{rss[-1] - rss[k]:+.2f}"
        cols[make(paper_system()).name] = col
    names = list(cols)
    print(f"| quantity | {' | '.join(names)} |")
    print("|---" * (len(names) + 1) + "|")
    for row in cols[names[0]]:
        print(f"| {row} | {' | '.join(cols[n][row] for n in names)} |")


if __name__ == "__main__":
    main()
