"""Benchmark: a UR5 pair's planner blocks, compiled cold (an empty temporary cache).

Prints one table: the per-interval Functions' sizes (SX instructions), the cold build
(code generation, compile wall time, the compiler processes' CPU time, files, processes)
with the default build (``ocp.compiled``: pieces of ``PIECE_INSTRUCTIONS``, flags per role
``ROLE_FLAGS``), the time
per mapped call over the N intervals of each compiled block against the SX VM (CPU and
wall), their largest difference, and one cold solve of the grasp-adaptation plan each way.

    python3 benchmarks/bench_planner_compile.py [--N 20] [--before] [--levels -O0,-O1]

``--before`` adds the former build (one file per block at ``-O1``); ``--levels`` builds the
pieces again at other optimisation levels (each cold, one at a time) to compare compile
CPU time and run time. Build rows first, then the interleaved call timings.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _machine import cpu_model

from casroll.arms import scenes
from ocp import compiled
from ocp.problem import grasp_adaptation_problem
from ocp.solve import GraspPlanner

FLAGS_REST = "-march=native -ffp-contract=off"


def _add(rows: list, row: tuple[str, str]) -> None:
    """Append a row and show it at once on stderr (a long run keeps what it measured)."""
    rows.append(row)
    print(*row, sep="  ", file=sys.stderr, flush=True)


def _inputs(F, rng, N):
    """Random inputs of the mapped Function (states near the start, a positive step)."""
    out = []
    for i in range(F.n_in()):
        shape = F.size_in(i)
        if F.name_in(i) == "h":
            out.append(np.full(shape, 0.05))
        elif F.name_in(i) in ("zi", "x0", "x1", "Xc"):
            out.append(0.3 * rng.standard_normal(shape))
        else:
            out.append(rng.standard_normal(shape))
    return out


def _timed(F, args, reps: int) -> tuple[float, float]:
    """(CPU, wall) seconds per call, median of 5 batches of ``reps`` calls."""
    cpu, wall = [], []
    for _ in range(5):
        c, t = time.process_time(), time.perf_counter()
        for _ in range(reps):
            F.call(args)
        cpu.append((time.process_time() - c) / reps)
        wall.append((time.perf_counter() - t) / reps)
    return float(np.median(cpu)), float(np.median(wall))


def _build(blocks, tmp: Path, tag: str, flags, pieces):
    os.environ["CASROLL_CACHE"] = str(tmp / f"cache-{tag}")
    c0 = os.times()
    tic = time.perf_counter()
    built = compiled.compile_blocks(blocks, "ur5_plan", flags=flags, quiet=True, pieces=pieces)
    wall = time.perf_counter() - tic
    c1 = os.times()
    cpu = c1.children_user + c1.children_system - c0.children_user - c0.children_system
    assert not built.cache_hit
    return built, wall, cpu


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--N", type=int, default=20)
    ap.add_argument("--before", action="store_true", help="also the former build (-O1, whole)")
    ap.add_argument("--levels", default="", help="comma-separated extra levels, e.g. -O0,-O1")
    args = ap.parse_args(argv)
    rows: list[tuple[str, str]] = []
    system = scenes.ur5_pair()
    problem = grasp_adaptation_problem(system, N=args.N)
    vm = GraspPlanner(problem, quiet=True, evaluation="vm")
    blocks = vm.transcription.blocks
    for role, F in blocks.items():
        _add(rows, (f"{role}: SX instructions", f"{F.n_instructions()}"))
    builds = {}
    saved = os.environ.get("CASROLL_CACHE")
    with tempfile.TemporaryDirectory(prefix="casroll-bench-plan-") as tmp:
        todo = [("default", None, None)]
        if args.before:
            todo.append(("before", f"-O1 {FLAGS_REST}", {}))
        for lvl in filter(None, args.levels.split(",")):
            todo.append((f"pieces {lvl}", f"{lvl} {FLAGS_REST}", None))
        for tag, flags, pieces in todo:
            built, wall, cpu = _build(blocks, Path(tmp), tag.replace(" ", ""), flags, pieces)
            builds[tag] = built
            t = built.timings
            what = f"{t['files']} files, " + ("per role" if flags is None else flags.split()[0])
            _add(rows, (f"cold build [{tag}: {what}]: wall", f"{wall:.1f} s"))
            _add(rows, ("  generating C (in this process)", f"{t['generate_s']:.1f} s"))
            _add(rows, (f"  compiler CPU ({t['processes']} processes)", f"{cpu:.1f} s"))
            _add(
                rows, ("  pieces per role", ", ".join(f"{r} {n}" for r, n in built.pieces.items()))
            )
        rng = np.random.default_rng(0)
        N = args.N
        for role, F in blocks.items():
            M = {"vm": F.map(N)}
            for tag, built in builds.items():
                M[tag] = built.functions[role].map(N)
            a = _inputs(M["vm"], rng, N)
            want = [np.array(v) for v in M["vm"].call(a)]
            for tag in builds:
                got = [np.array(v) for v in M[tag].call(a)]
                diff = max(float(np.max(np.abs(g - w))) for g, w in zip(got, want, strict=True))
                scale = max(float(np.max(np.abs(w))) for w in want)
                _add(
                    rows,
                    (f"{role} [{tag}] - SX VM (max |diff| / max |value|)", f"{diff / scale:.1e}"),
                )
            reps = {tag: 3 if tag == "vm" else 20 for tag in M}
            times = {tag: [] for tag in M}
            for _ in range(3):  # interleaved
                for tag, Fm in M.items():
                    times[tag].append(_timed(Fm, a, reps[tag]))
            for tag in M:
                c, w = np.median(np.array(times[tag]), axis=0)
                _add(
                    rows,
                    (
                        f"{role} mapped over N={N} [{tag}]: CPU / wall",
                        f"{1e3 * c:.2f} / {1e3 * w:.2f} ms",
                    ),
                )
        # One cold solve each way (the compiled planner loads the default build).
        os.environ["CASROLL_CACHE"] = str(Path(tmp) / "cache-default")
        cp = GraspPlanner(problem, quiet=True, evaluation="compiled")
        for tag, pl in (("compiled", cp), ("vm", vm)):
            pl.setup()
            c, t = time.process_time(), time.perf_counter()
            plan = pl.solve()
            _add(
                rows,
                (
                    f"solve N={N} [{tag}; {pl.evaluation_used}]: CPU / wall",
                    f"{time.process_time() - c:.2f} / {time.perf_counter() - t:.2f} s, "
                    f"{plan.meta['iterations']} iterations, cost {plan.cost:.9g}",
                ),
            )
    if saved is None:
        os.environ.pop("CASROLL_CACHE", None)
    else:
        os.environ["CASROLL_CACHE"] = saved
    w = max(len(a) for a, _ in rows)
    print(f"{'UR5 pair planner blocks (' + cpu_model() + f', {os.cpu_count()} CPUs)':{w}s}  value")
    for a, b in rows:
        print(f"{a:{w}s}  {b}")


if __name__ == "__main__":
    main()
