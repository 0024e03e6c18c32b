"""Batched evaluation inside one process: ``Function.map`` over a batch of sweep runs
against one direct call per run. Prints one table.

    python3 benchmarks/bench_sweep_batch.py [--batch 16] [--repeat 2]

The same ``batch`` runs of the 3 s centering task (the benchmark sweep of
``bench_sweep.py``: mass, mu, offset, push, noise varied) are evaluated in this process on
the compiled closed loop, warm (library loaded, map built before timing), as

* one ``DirectFunction`` call per run (what a sweep worker does with ``threads = 1``);
* ``casroll.sweep.runs.evaluate`` with ``threads = 2`` and ``= batch``: a thread map of
  serial maps through preallocated buffers, the reference passed once (not per run);
* what the sweep did before: ``F.map(batch, "serial" | "thread", 2)`` called on numpy
  arguments with the reference tiled once per run (~100 MB converted per call).

Wall and process CPU time; "CPU/wall" > 1 means threads ran in parallel. The last line
of the header says how much parallelism the machine offered at the time (two GIL-free
threads hashing against one): on a loaded machine threads cannot pay.
"""

from __future__ import annotations

import argparse
import hashlib
import logging
import os
import threading
import time

import casadi as ca
import numpy as np
from bench_sweep import SWEEP  # this folder (the script's own, on sys.path)

from casroll.sweep import load_sweep
from casroll.sweep.loop import METRICS
from casroll.sweep.runs import Setup, _noise, evaluate
from casroll.sweep.sampling import Sampler


def _stacked(ctx, batch):
    n = len(batch)
    return [
        np.column_stack([r.x0 for r in batch]),
        *(np.tile(R, (1, n)) for R in ctx.R),
        np.hstack([_noise(ctx, r) for r in batch]),
        np.tile(ctx.params[:, None], (1, n)),
        np.column_stack([r.theta for r in batch]),
        np.column_stack([r.push for r in batch]),
        np.array([[r.mu_true for r in batch]]),
        np.array([[float(r.hold) for r in batch]]),
    ]


def _metrics(rows):
    return np.array([[r[k] for k in METRICS] for r in rows])


def _parallelism() -> float:
    """Speed-up of two threads hashing (hashlib releases the GIL) over one: ~2 on two
    free cores, ~1 when another process holds one of them."""
    data = b"x" * (64 << 20)

    def work():
        hashlib.sha256(data).digest()

    t = time.perf_counter()
    work()
    one = time.perf_counter() - t
    th = [threading.Thread(target=work) for _ in range(2)]
    t = time.perf_counter()
    for x in th:
        x.start()
    for x in th:
        x.join()
    return 2 * one / (time.perf_counter() - t)


def _timed(fn, repeat):
    best = (np.inf, np.inf)
    for _ in range(repeat):
        w, c = time.perf_counter(), time.process_time()
        fn()
        best = min(best, (time.perf_counter() - w, time.process_time() - c))
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    B = args.batch
    spec = load_sweep(SWEEP, overrides=[f"sweep.runs={B}"])
    setup = Setup(spec)
    lib = setup.loop.compile()
    ctx = setup.context(lib)
    sampler = Sampler(spec)
    batch = [setup.inputs(i, sampler.values(i)) for i in range(B)]
    F = ca.external(ctx.name, str(lib))
    rows = []
    ref = _metrics(evaluate(ctx, batch, threads=1))

    def case(label, fn, check=True):
        out = fn()
        same = "" if not check or np.array_equal(_metrics(out), ref) else " [DIFFERS]"
        rows.append((label + same, *_timed(fn, args.repeat)))

    case("one direct call per run (threads = 1)", lambda: evaluate(ctx, batch, threads=1))
    for nt in (2, B):
        case(
            f"Function.map, {nt} threads (the sweep's threads = {nt})",
            lambda nt=nt: evaluate(ctx, batch, threads=nt),
        )
    # Before: the map over numpy arguments with the reference tiled per run.
    args_np = _stacked(ctx, batch)
    for mode, nt in (("serial", 1), ("thread", 2)):
        M = F.map(B, mode, nt) if mode == "thread" else F.map(B, mode)
        M(*args_np)
        lab = f"old: F.map({B}, {mode!r}{', 2' if nt == 2 else ''}) on tiled numpy arguments"
        rows.append((lab, *_timed(lambda M=M: M(*args_np), args.repeat)))
    par = _parallelism()
    print(
        f"batched evaluation: {B} runs of the 3 s centering task in one process, "
        f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}; parallelism available "
        f"now (two GIL-free hashing threads): {par:.2f}x"
    )
    print(f"{'evaluation':58s} {'wall [s]':>9s} {'ms/run':>8s} {'CPU/wall':>9s}")
    for lab, w, c in rows:
        print(f"{lab:58s} {w:9.2f} {1e3 * w / B:8.1f} {c / w if w else np.nan:9.2f}")


if __name__ == "__main__":
    main()
