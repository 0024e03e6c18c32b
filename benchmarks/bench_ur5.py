"""Benchmark: the control law of the two-UR5 model (casroll.arms.scenes.ur5_pair, output I).

Prints one table: symbolic build time, SX instructions of the law (SX VM and the compiled
core), cold code generation + compile time (a fresh cache and folder; wall and the
compilers' CPU time), with the default flags and with the former ``-O1`` for the
``dynamics`` and ``forces`` files (before/after), the compiler's CPU time per generated file
and flag set (one file at a time), the compiled law's
time per call in a tight C loop (CPU time, the generated C called directly), the ctypes
path from Python and the SX VM; and the compiled law against the SX law (max difference).

    python3 benchmarks/bench_ur5.py [--calls 200000]
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from casroll import codegen, scenes
from casroll.control.law import OUTPUT_I, Tracker
from casroll.scenario.tasks import centering_task
from casroll.sim.simulator import reference_layout

C_BENCH = r"""
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "%(model)s_control.h"
static double clock_s(clockid_t id) {
  struct timespec t; clock_gettime(id, &t); return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}
int main(int argc, char **argv) {
  long calls = argc > 1 ? atol(argv[1]) : 200000;
  static double x[%(nx)d] = {%(x)s}, yd[%(ny)d] = {%(yd)s}, yd1[%(ny)d] = {%(yd1)s};
  static double yd2[%(ny)d] = {%(yd2)s}, p[%(np)d] = {%(p)s};
  double tau[%(nt)d], lam[8], ok;
  casadi_int na, nr, niw, nw;
  %(model)s_law_work(&na, &nr, &niw, &nw);
  const casadi_real **arg = calloc((size_t)na + 1, sizeof *arg);
  casadi_real **res = calloc((size_t)nr + 1, sizeof *res);
  casadi_int *iw = calloc((size_t)niw + 1, sizeof *iw);
  casadi_real *w = calloc((size_t)nw + 1, sizeof *w);
  arg[0] = x, arg[1] = yd, arg[2] = yd1, arg[3] = yd2, arg[4] = p;
  res[0] = tau, res[1] = lam, res[2] = &ok;
  %(model)s_law(arg, res, iw, w, 0);
  double c0 = clock_s(CLOCK_PROCESS_CPUTIME_ID);
  for (long i = 0; i < calls; ++i) %(model)s_law(arg, res, iw, w, 0);
  double c1 = clock_s(CLOCK_PROCESS_CPUTIME_ID);
  printf("%%.1f %%.17g\n", 1e9 * (c1 - c0) / (double)calls, tau[0]);
  return 0;
}
"""


#: The flags of the dynamics and forces files before they moved to -O0 (the "before" row).
BEFORE = {"dynamics": "-O1", "forces": "-O1"}


def _child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _cold_build(tracker, tmp: Path, tag: str, flags=None):
    """A cold build into a fresh folder and cache: (model, wall [s], compilers' CPU [s])."""
    os.environ["CASROLL_CACHE"] = str(tmp / f"cache-{tag}")
    cpu, tic = _child_cpu(), time.perf_counter()
    cm = codegen.build(tracker, tmp / f"ur5_outI-{tag}", flags=flags)
    return cm, time.perf_counter() - tic, _child_cpu() - cpu


def _file_cpu(cm, flags: str) -> dict[str, float]:
    """The compiler's CPU time [s] per source group with ``flags`` (one file at a time)."""
    out = {}
    for g in cm.manifest["groups"]:
        src = cm.out_dir / f"{cm.model}_{g}.c"
        cpu = _child_cpu()
        subprocess.run(
            ["cc", *flags.split(), "-fPIC", "-c", str(src), "-o", os.devnull], check=True
        )
        out[g] = _child_cpu() - cpu
    return out


def _fmt(v) -> str:
    return ", ".join(f"{float(a):.17g}" for a in np.ravel(v))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=200000)
    args = ap.parse_args(argv)
    rows = []
    tic = time.perf_counter()
    system = scenes.ur5_pair()
    task = centering_task(system)
    tracker = Tracker(system, OUTPUT_I)
    n_law = tracker.law.n_instructions()
    rows.append(("symbolic model + SX law", f"{time.perf_counter() - tic:.2f} s"))
    rows.append(("law SX instructions (VM)", f"{n_law}"))
    with tempfile.TemporaryDirectory(prefix="casroll-bench-ur5-") as tmp:
        _, wall0, cpu0 = _cold_build(tracker, Path(tmp), "before", flags=BEFORE)
        rows.append(("cold generate + compile, before (-O1 dynamics, forces)", f"{wall0:.2f} s"))
        rows.append(("  compilers' CPU time, before", f"{cpu0:.2f} s"))
        cm, wall1, cpu1 = _cold_build(tracker, Path(tmp), "default")
        rows.append(("cold generate + compile, default flags", f"{wall1:.2f} s"))
        rows.append(("  compilers' CPU time, default flags", f"{cpu1:.2f} s"))
        for g in cm.manifest["groups"]:
            lines = (cm.out_dir / f"{cm.model}_{g}.c").read_text().count("\n")
            rows.append((f"  {g}.c: lines", f"{lines}"))
        for flags in dict.fromkeys([codegen.DEFAULT_FLAGS["control"], "-O1", "-O0"]):
            for g, t in _file_cpu(cm, flags).items():
                rows.append((f"  {g}.c: compiler CPU ({flags})", f"{t:.2f} s"))
        L = tracker.layout
        r = task.reference.sample([0.0])[:, 0]
        iy, iyd, iydd = reference_layout(L)
        p = tracker.params()
        law_args = [task.x0, r[iy], r[iyd], r[iydd], p]
        d = cm.fast("law")
        for buf, a in zip(d.in_np, law_args, strict=True):
            buf[:] = a
        d.call()
        want = [np.ravel(np.array(a)) for a in tracker.law(*law_args)]
        got = [np.array(b, copy=True) for b in d.out_np]
        diff = max(float(np.abs(a - b).max()) for a, b in zip(got, want, strict=True))
        n = 20000
        t0 = time.perf_counter()
        for _ in range(n):
            d.call()
        rows.append(("law, Python fast call", f"{1e6 * (time.perf_counter() - t0) / n:.2f} us"))
        t0 = time.perf_counter()
        for _ in range(200):
            tracker.law(*law_args)
        rows.append(("law, SX VM", f"{1e6 * (time.perf_counter() - t0) / 200:.1f} us"))
        # The tight C loop on the generated control file, with the build's flags.
        src = Path(tmp) / "bench.c"
        src.write_text(
            C_BENCH
            % {
                "model": cm.model,
                "nx": L.nx,
                "ny": L.ny,
                "np": L.nparams,
                "nt": L.ntau,
                "x": _fmt(law_args[0]),
                "yd": _fmt(law_args[1]),
                "yd1": _fmt(law_args[2]),
                "yd2": _fmt(law_args[3]),
                "p": _fmt(p),
            }
        )
        flags = codegen.DEFAULT_FLAGS["control"].split()
        exe = Path(tmp) / "bench"
        ctl = cm.out_dir / f"{cm.model}_control.c"
        subprocess.run(
            ["cc", *flags, "-I", str(cm.out_dir), str(src), str(ctl), "-lm", "-o", str(exe)],
            check=True,
        )
        out = subprocess.run(
            [str(exe), str(args.calls)], capture_output=True, text=True, check=True
        )
        ns, tau0 = out.stdout.split()
        rows.append((f"law, tight C loop ({' '.join(flags)})", f"{float(ns) / 1e3:.2f} us"))
        rows.append(("compiled law - SX law (max |diff|)", f"{diff:.1e}"))
        rows.append(("C loop tau[0] - SX tau[0]", f"{abs(float(tau0) - want[0][0]):.1e}"))
    w = max(len(a) for a, _ in rows)
    print(f"{'two UR5s, output I':{w}s}  value")
    for a, b in rows:
        print(f"{a:{w}s}  {b}")


if __name__ == "__main__":
    main()
