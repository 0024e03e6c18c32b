"""The K-contact law's cost per call in C against the two-contact law's.

One table (interleaved rounds: every round times every row once; median per call, CPU
time beside wall time, the CPU model printed), and per row the instructions of one call
of the generated C function counted by callgrind (a small C driver that ``dlopen``s the
library and calls the function on the same inputs; nothing of Python inside the count):

* today's law (:class:`casroll.control.law.Tracker`, the paper's pair, twist coordinates);
* the K-contact law (:class:`casroll.control.multi_law.MultiTracker`) on the same pair
  (K = 2, the generalised-coordinate formulation and the closed-form squeeze);
* the K-contact law on the three-finger task and on the table task (K = 3, the QP by
  daqp linked statically).

The inputs are states along each task's closed-loop run (every cone feasible). Every row
calls the compiled library through ``casadi.Function.buffer()`` (no allocation).

    python3 benchmarks/bench_multi_law.py [--rounds 7] [--calls 200] [--no-callgrind]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
from _machine import cpu_model  # benchmarks/_machine.py (scripts run from benchmarks/)

from casroll.codegen import cached_library
from casroll.codegen.loader import DirectFunction
from casroll.codegen.manifest import function_hashes
from casroll.control.law import Tracker
from casroll.control.multi_law import MultiTracker
from casroll.model.multi import MultiContactSystem
from casroll.model.system import paper_system
from casroll.mpc.step import solver_dependencies
from casroll.scenario.multi_tasks import table_task, three_finger_task
from casroll.sim.multi_sim import MultiSimulator

DRIVER = r"""
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
typedef long long int ci;
typedef int (*fun_t)(const double**, double**, ci*, double*, int);
typedef int (*work_t)(ci*, ci*, ci*, ci*);
typedef int (*ck_t)(void);
typedef void (*v_t)(void);
typedef const ci* (*sp_t)(ci);
typedef ci (*n_t)(void);
/* nonzeros of a sparsity: CasADi writes a dense one compactly as {nrow, ncol, 1} */
static ci nnz(const ci* s) { return s[2] == 1 ? s[0] * s[1] : s[2 + s[1]]; }
static void* sym(void* h, const char* n, const char* s) {
  char b[512]; snprintf(b, sizeof b, "%s%s", n, s); return dlsym(h, b);
}
int main(int argc, char** argv) {
  /* lib name inputs.bin calls */
  void* h = dlopen(argv[1], RTLD_NOW); if (!h) { fprintf(stderr, "%s\n", dlerror()); return 1; }
  const char* n = argv[2]; long calls = atol(argv[4]);
  fun_t f = (fun_t)sym(h, n, ""); work_t wk = (work_t)sym(h, n, "_work");
  ck_t co = (ck_t)sym(h, n, "_checkout"); v_t inc = (v_t)sym(h, n, "_incref");
  sp_t spi = (sp_t)sym(h, n, "_sparsity_in"), spo = (sp_t)sym(h, n, "_sparsity_out");
  n_t nin = (n_t)sym(h, n, "_n_in"), nout = (n_t)sym(h, n, "_n_out");
  ci sa, sr, si, sw; wk(&sa, &sr, &si, &sw);
  const double** arg = calloc(sa + 1, sizeof *arg); double** res = calloc(sr + 1, sizeof *res);
  ci* iw = calloc(si + 1, sizeof *iw); double* w = calloc(sw + 1, sizeof *w);
  FILE* fp = fopen(argv[3], "rb");
  for (ci i = 0; i < nin(); i++) {
    ci m = nnz(spi(i));
    double* a = calloc(m + 1, sizeof *a);
    if (fread(a, sizeof *a, m, fp) != (size_t)m) return 2;
    arg[i] = a;
  }
  fclose(fp);
  for (ci i = 0; i < nout(); i++) res[i] = calloc(nnz(spo(i)) + 1, sizeof(double));
  if (inc) inc();
  int mem = co ? co() : 0;
  for (long k = 0; k < calls; k++) if (f(arg, res, iw, w, mem)) return 3;
  printf("%.17g\n", res[0][0]);
  return 0;
}
"""


def _compile(F, deps=None):
    flags = None if deps is None else deps.flags
    definition = None if deps is None else {"link": deps.link}
    key = {"functions": function_hashes([F]), "dependencies": None if deps is None else deps.digest}
    lib = cached_library(
        "bench_multi_law", key, lambda: {"functions": [F]}, flags=flags, definition=definition
    )
    return lib


def _rows():
    """(label, Function, compiled library, list of input tuples)."""
    out = []
    ps = paper_system(name="bench_pair")
    ms = MultiContactSystem.from_two_arm(ps, name="bench_pair_k")
    rng = np.random.default_rng(0)
    today, k2 = Tracker(ps), MultiTracker(ms)
    h = 0.5 * np.pi
    ins2, ins2k = [], []
    for _ in range(8):
        x = ps.consistent_state(
            [0, 0, 0.5],
            rng.uniform(-0.3, 0.3, 3),
            [*rng.uniform(-0.03, 0.03, 2), 1.5, h + 0.1 * rng.uniform(), h],
            [*rng.uniform(-0.03, 0.03, 2), 1.6, -h, -h + 0.1 * rng.uniform()],
            rng.normal(0, 0.1, 10),
        )
        y = np.array(today.output_fn(x)[0]).ravel()
        r = (x, y + 1e-3, np.zeros(10), np.zeros(10))
        ins2.append((*r, today.params(mu=1.0)))
        ins2k.append((*r, k2.params(mu=1.0)))
    out.append(("today's law, paper pair (K = 2)", today.law, _compile(today.law), ins2, None))
    out.append(("K-contact law, paper pair (K = 2)", k2.law, _compile(k2.law), ins2k, None))
    deps = solver_dependencies("daqp")
    for task in (three_finger_task(), table_task()):
        res = MultiSimulator(task.tracker, task.reference).run(
            task.x0, task.t_final, 5e-3, task.params, every=25
        )
        ins = [
            (x, *(np.array(v).ravel() for v in task.reference(t)), task.params)
            for t, x in zip(res.t, res.x, strict=True)
        ]
        F = task.tracker.law
        out.append((f"K-contact law, {task.name} (K = 3, daqp)", F, _compile(F, deps), ins, deps))
    return out


def _callgrind(lib, name, args, calls, deps=None) -> float | None:
    """Instructions of one call of the C function ``name``: the library's sources built
    again at ``-O2`` without ``-march=native`` (valgrind does not know every instruction
    of this CPU), called by the driver ``1`` and ``1 + calls`` times."""
    vg, cc = shutil.which("valgrind"), shutil.which("cc") or shutil.which("gcc")
    if vg is None or cc is None:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        (t / "d.c").write_text(DRIVER)
        subprocess.run([cc, "-O2", "-o", str(t / "d"), str(t / "d.c"), "-ldl"], check=True)
        srcs = sorted(str(p) for p in Path(lib.directory).glob("*.c"))
        inc = [] if deps is None else [f for f in deps.flags.split() if f.startswith("-I")]
        link = [] if deps is None or not deps.link else [deps.link]
        so = t / "l.so"
        subprocess.run(
            [
                cc,
                "-O2",
                "-ffp-contract=off",
                "-fPIC",
                "-shared",
                *inc,
                "-o",
                str(so),
                *srcs,
                *link,
                "-lm",
            ],
            check=True,
        )
        blob = np.concatenate([np.asarray(a, float).ravel(order="F") for a in args])
        blob.tofile(t / "in.bin")
        counts = []
        for n in (1, 1 + calls):  # the difference is `calls` calls of the function alone
            out = t / f"cg{n}.out"
            subprocess.run(
                [
                    vg,
                    "--tool=callgrind",
                    f"--callgrind-out-file={out}",
                    str(t / "d"),
                    str(so),
                    name,
                    str(t / "in.bin"),
                    str(n),
                ],
                check=True,
                capture_output=True,
            )
            total = [ln for ln in out.read_text().splitlines() if ln.startswith("summary:")]
            counts.append(int(total[0].split()[1]))
        return (counts[1] - counts[0]) / calls


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--calls", type=int, default=200)
    ap.add_argument("--no-callgrind", action="store_true")
    args = ap.parse_args()
    rows = _rows()
    fns = []
    for label, F, lib, ins, _deps in rows:
        d = DirectFunction(lib.external(F.name()))
        vm = [np.array(v, float).ravel() for v in F(*ins[0])]
        c = d(*ins[0])
        err = max(
            float(np.max(np.abs(np.ravel(a) - np.ravel(b)))) for a, b in zip(vm, c, strict=True)
        )
        fns.append((label, d, ins, err))
    cpu = {r[0]: [] for r in fns}
    wall = {r[0]: [] for r in fns}
    for _ in range(args.rounds):
        for label, d, ins, _err in fns:
            bufs = []
            for a in ins:
                for i, v in enumerate(a):
                    d.in_np[i][:] = np.asarray(v, float).ravel(order="F")
                bufs.append([b.copy() for b in d.in_np])
            c0, w0 = time.process_time(), time.perf_counter()
            for k in range(args.calls):
                src = bufs[k % len(bufs)]
                for i, b in enumerate(src):
                    d.in_np[i][:] = b
                d.call()
            cpu[label].append((time.process_time() - c0) / args.calls)
            wall[label].append((time.perf_counter() - w0) / args.calls)
    print(
        f"CPU: {cpu_model()}; {os.cpu_count()} cores (shared, loaded); "
        f"{args.rounds} rounds x {args.calls} calls"
    )
    print("| law | CPU [us] | wall [us] | callgrind [instr/call] | C - VM |")
    print("|---|---|---|---|---|")
    base = base_ir = None
    for label, d, ins, err in fns:
        row = next(r for r in rows if r[0] == label)
        ir = None
        if not args.no_callgrind:
            ir = _callgrind(row[2], d.name, ins[len(ins) // 2], 20, row[4])
        c, w = 1e6 * statistics.median(cpu[label]), 1e6 * statistics.median(wall[label])
        base = c if base is None else base
        base_ir = ir if base_ir is None else base_ir
        irs = "-" if ir is None else f"{ir:,.0f} ({ir / base_ir:.2f}x)"
        print(f"| {label} | {c:.1f} ({c / base:.2f}x) | {w:.1f} | {irs} | {err:.1e} |")


if __name__ == "__main__":
    main()
