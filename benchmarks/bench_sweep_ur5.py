"""Sweep throughput of a UR5 pair (``model.arms = ur5``): the benchmark sweep of
``bench_sweep.py`` (3 s centering, RK4 at 1 kHz, the compiled closed loop over the
system's own layout, mass / mu / offset / push / noise varied) with local processes.
Prints one table: where the time goes and the projected time of 1,000 runs.

    python3 benchmarks/bench_sweep_ur5.py [--runs 1000] [--workers 2] [--probe 4]

Rows: the first call (build and compile of the closed loop, or the cache); a serial sweep
of ``--probe`` runs in this process, split into the compiled loop's calls (CPU time of the
C, measured around each call) and the rest per run (drawing the inputs, the checks of the
end state, the metrics, writing the batch); the ``--runs`` sweep with ``--workers`` local
processes (wall; CPU of this process and of the workers); the size of the table written.

Measured (AMD EPYC, 2 CPUs shared with other jobs, load 15-20): 1,000 runs with 2 local
processes in 639 s wall; CPU 96.5 s in the workers (0.10 s per run: the compiled loop,
0.11 s per run of 3,000 RK4 steps, 38 us per step, dominates) and 41.9 s in the parent
(drawing the inputs, the setup, writing the 709 kB table): 138 s of CPU, 69 s on two
idle cores; 925 of 1,000 runs succeed.
"""

from __future__ import annotations

import argparse
import logging
import os
import tempfile
import time
from pathlib import Path

from _machine import cpu_model
from bench_sweep import SWEEP  # this folder (the script's own, on sys.path)

from casroll.codegen import loader
from casroll.sweep import load_sweep, run_sweep

OVERRIDES = ["model.arms=ur5"]


def _cpu() -> tuple[float, float]:
    t = os.times()
    return t.user + t.system, t.children_user + t.children_system


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--probe", type=int, default=4, help="runs of the serial breakdown")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    tmp = Path(tempfile.mkdtemp(prefix="casroll-bench-sweep-ur5-"))
    rows: list[tuple[str, str]] = []

    tic = time.perf_counter()
    run_sweep(
        load_sweep(SWEEP, overrides=[*OVERRIDES, "sweep.runs=1"]),
        tmp / "warm",
        "serial",
        figures=False,
    )
    rows.append(
        ("first call (build + compile, or the cache)", f"{time.perf_counter() - tic:.1f} s")
    )

    # Serial breakdown: CPU time inside the compiled loop's calls, the rest per run.
    spent = {"cpu": 0.0, "calls": 0}
    original = loader.DirectFunction._evaluate

    def timed(self, *a, **kw):
        c = time.process_time()
        try:
            return original(self, *a, **kw)
        finally:
            spent["cpu"] += time.process_time() - c
            spent["calls"] += 1

    loader.DirectFunction._evaluate = timed
    try:
        probe = load_sweep(SWEEP, overrides=[*OVERRIDES, f"sweep.runs={args.probe}"])
        c0, t0 = time.process_time(), time.perf_counter()
        res = run_sweep(probe, tmp / "probe", "serial", figures=False)
        cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    finally:
        loader.DirectFunction._evaluate = original
    n = args.probe
    loop_run = spent["cpu"] / n
    rows.append((f"serial {n} runs: wall / CPU", f"{wall:.2f} / {cpu:.2f} s"))
    rows.append(("  compiled loop per run (CPU)", f"{loop_run:.3f} s ({spent['calls']} calls)"))
    rows.append(("  per 1 kHz RK4 step (CPU)", f"{1e6 * loop_run / 3000:.0f} us"))
    rows.append(("  the rest per run (CPU)", f"{(cpu - spent['cpu']) / n:.3f} s"))
    rows.append(("  runs ok", f"{sum(r.get('status') == 'ok' for r in res.rows)} / {n}"))

    spec = load_sweep(SWEEP, overrides=[*OVERRIDES, f"sweep.runs={args.runs}"])
    (s0, k0), t0 = _cpu(), time.perf_counter()
    res = run_sweep(spec, tmp / "sweep", executor="processes", workers=args.workers, figures=False)
    wall = time.perf_counter() - t0
    s1, k1 = _cpu()
    rows.append((f"{args.runs} runs, {args.workers} local processes: wall", f"{wall:.1f} s"))
    rows.append(("  CPU: this process / the workers", f"{s1 - s0:.1f} / {k1 - k0:.1f} s"))
    rows.append(("  runs per second", f"{args.runs / wall:.2f}"))
    rows.append(("  projected 1,000 runs (wall, this load)", f"{1000 * wall / args.runs:.0f} s"))
    rows.append(
        (
            f"  projected 1,000 runs on {args.workers} idle cores (CPU / {args.workers})",
            f"{1000 * (k1 - k0 + s1 - s0) / args.runs / args.workers:.0f} s",
        )
    )
    table = tmp / "sweep" / "runs.csv"
    rows.append(("  runs.csv", f"{table.stat().st_size / 1e3:.0f} kB"))
    rows.append(("  runs ok", f"{sum(r.get('status') == 'ok' for r in res.rows)} / {args.runs}"))
    load = os.getloadavg()[0]
    w = max(len(a) for a, _ in rows)
    head = f"UR5-pair sweep ({cpu_model()}, {os.cpu_count()} CPUs, load {load:.1f})"
    print(f"{head:{w}s}  value")
    for a, b in rows:
        print(f"{a:{w}s}  {b}")


if __name__ == "__main__":
    main()
