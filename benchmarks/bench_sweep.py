"""Sweep throughput: 1,000 runs of the 3 s centering task (RK4 at 1 kHz, the compiled
closed loop on the true plant), by executor. Prints one table.

    python3 benchmarks/bench_sweep.py [--runs 1000] [--workers 2]

Rows: one direct call per run in this process (serial); local processes (one direct call
per run, batches of 8 runs per task); the same on a Dask LocalCluster; one process with
``Function.map`` over batches of 16 runs with 2 threads. The compiled loop is warm (the
cold compile is timed once, first). Wall time includes drawing the inputs, writing every
batch to disk and the table, not the figures.
"""

from __future__ import annotations

import argparse
import logging
import os
import tempfile
import time
from pathlib import Path

from casroll.sweep import load_sweep, run_sweep

SWEEP = {
    "sweep": {"task": "centering", "seed": 1},
    "parameters": {
        "mass_error": {"dist": "uniform", "low": -0.1, "high": 0.3},
        "mu_error": {"dist": "normal", "mean": 0.0, "std": 0.05, "low": -0.5},
        "offset_u1": {"dist": "lhs", "low": -0.01, "high": 0.01},
        "push_fy": {"dist": "uniform", "low": -10.0, "high": 10.0},
        "noise_angle": {"dist": "choice", "values": [0.0, 1e-4]},
    },
    "fixed": {"push_start": 1.0, "push_duration": 0.1},
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--skip-serial", action="store_true")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    spec = load_sweep(SWEEP, overrides=[f"sweep.runs={args.runs}"])
    w = args.workers
    tmp = Path(tempfile.mkdtemp(prefix="casroll-bench-sweep-"))
    tic = time.perf_counter()
    run_sweep(load_sweep(SWEEP, overrides=["sweep.runs=2"]), tmp / "warm", "serial", figures=False)
    warm = time.perf_counter() - tic
    cases = [
        ("serial, one call per run", dict(executor="serial", batch=8, threads=1), 1),
        (f"{w} local processes, batch 8", dict(executor="processes", workers=w, batch=8), w),
        (f"Dask LocalCluster {w} workers, batch 8", dict(executor="local", workers=w, batch=8), w),
        (
            "1 process, Function.map batch 16, 2 threads",
            dict(executor="serial", batch=16, threads=2),
            2,
        ),
    ]
    if args.skip_serial:
        cases = cases[1:]
    rows, tables = [], {}
    for label, kw, cores in cases:
        out = tmp / label.split()[0].strip(",")
        tic = time.perf_counter()
        res = run_sweep(spec, out, figures=False, **kw)
        wall = time.perf_counter() - tic
        tables[label] = (out / "runs.csv").read_text()
        rows.append(
            (
                label,
                wall,
                args.runs / wall,
                args.runs / wall / cores,
                res.timings.get("run_s", float("nan")),
            )
        )
    same = len(set(tables.values())) == 1
    load = os.getloadavg()[0]
    print(
        f"sweep benchmark: {args.runs} runs of the 3 s centering task, {os.cpu_count()} CPUs, "
        f"load average {load:.1f} at the end; first call (build + compile or cache) {warm:.1f} s"
    )
    print(f"{'executor':45s} {'wall [s]':>9s} {'runs/s':>8s} {'runs/s/core':>12s} {'runs [s]':>9s}")
    for label, wall, rps, rpc, run_s in rows:
        print(f"{label:45s} {wall:9.1f} {rps:8.1f} {rpc:12.1f} {run_s:9.1f}")
    local = next((r for r in rows if "local processes" in r[0]), None)
    dask = next((r for r in rows if "Dask" in r[0]), None)
    if local and dask:
        print(f"Dask / local processes wall time: {dask[1] / local[1]:.2f}x (target <= 1.5x)")
    print(f"identical tables across executors: {same}")


if __name__ == "__main__":
    main()
