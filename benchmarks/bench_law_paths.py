"""The law's numeric call paths and its arithmetic, side by side: what a user's call costs.

Default table (one process, interleaved rounds: every round times every row once; best
and median per call, CPU time beside wall time, the CPU model and load printed):

* ``tracker.law(...)``: the SX Function on CasADi's virtual machine (``Function.__call__``);
* ``compiled_law(tracker, "vm")``: the VM through ``buffer()``;
* the compiled law of the previous formulation (``Tracker(twist=False)``) and of the
  default one, each as the bare ``buffer()`` trigger on preallocated arrays
  (``law.direct.call()``), through ``compiled_law(..., entry="buffer")`` and through the
  default ``compiled_law(tracker)`` (the extension entry): numpy in, numpy out; the
  last once with every result dropped (so the entry refills its arrays) and once with
  the last eight results kept (so it allocates new ones on every call);
* the generated core's operation counts (SX instructions, divisions, square roots, trig).

``--steps REV ...`` instead times the law of ``casroll/control/law.py`` at each git
revision given (the arithmetic cut step by step; needs a git checkout): each is generated,
compiled at the law library's flags (the first and the last one also without
``-fno-thread-jumps``, the former flags)
and timed in a tight C loop (CPU time per call), the binaries run in turn, round after
round.

    python3 benchmarks/bench_law_paths.py [--rounds 15]
    python3 benchmarks/bench_law_paths.py --steps 10830bb 1a10cfa 6b5950e 5b99a33
"""

from __future__ import annotations

import argparse
import collections
import importlib.util
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np
from _machine import cpu_model  # benchmarks/_machine.py (scripts run from benchmarks/)

import casroll as cr
from casroll.codegen import compiled_law
from casroll.codegen.fastlaw import LAW_FLAGS
from casroll.codegen.functions import cse_function, law_functions
from casroll.control.law import OUTPUT_I, Tracker
from casroll.scenario.tasks import centering_task

REPO = Path(__file__).resolve().parent.parent
OPS = {getattr(ca, n): n for n in dir(ca) if n.startswith("OP_")}


def counts(tracker) -> str:
    """SX instructions of the law's generated core (without the fallback search) and its
    floating-point operations by kind (squares and doublings counted as multiplications)."""
    L = tracker.lean_terms
    core = cse_function(
        "core", L.ins, [L.tau_a, L.t_s, L.lam_a, L.e_s, L.s_feas, L.cone_ok, *L.fallback]
    )
    c = collections.Counter(OPS.get(core.instruction_id(k)) for k in range(core.n_instructions()))
    return (
        f"{core.n_instructions()} instr: {c['OP_MUL'] + c['OP_SQ'] + c['OP_TWICE']} mul, "
        f"{c['OP_ADD'] + c['OP_SUB'] + c['OP_NEG']} add/sub, {c['OP_DIV']} div, "
        f"{c['OP_SQRT']} sqrt, {c['OP_SIN'] + c['OP_COS']} sin/cos"
    )


def timed(paths: dict, rounds: int) -> dict:
    wall: dict[str, list[float]] = {k: [] for k in paths}
    cpu: dict[str, list[float]] = {k: [] for k in paths}
    for _ in range(rounds):  # interleaved: each round times every path once
        for k, (f, n) in paths.items():
            t0, c0 = time.perf_counter(), time.process_time()
            for _ in range(n):
                f()
            wall[k].append((time.perf_counter() - t0) / n * 1e6)
            cpu[k].append((time.process_time() - c0) / n * 1e6)
    return {k: (wall[k], cpu[k]) for k in paths}


def header(rounds: int, what: str) -> None:
    load = os.getloadavg()
    print(
        f"CPU: {cpu_model()}; load {load[0]:.1f}/{load[1]:.1f}; {rounds} interleaved rounds; {what}"
    )


def paths_table(rounds: int) -> None:
    system = cr.paper_system()
    task = centering_task(system)
    new, old = Tracker(system, OUTPUT_I), Tracker(system, OUTPUT_I, twist=False)
    args = (task.x0, *task.reference.at(0.0), Tracker.params())
    vm = compiled_law(new, "vm")
    laws = {}
    for tag, tr in (("previous (twist=False)", old), ("default (twist form)", new)):
        laws[tag] = (compiled_law(tr, entry="buffer"), compiled_law(tr), tr)
    rows = {
        "tracker.law(...)  (SX VM, Function call)": (lambda: new.law(*args), 200),
        "compiled_law(tracker, 'vm')  (SX VM, buffer)": (lambda: vm(*args), 1000),
    }
    for tag, (buf, ext, _) in laws.items():
        d = buf.direct
        for b, a in zip(d.in_np, args, strict=True):
            b[:] = a
        rows[f"{tag}: bare law.direct.call()"] = (d.call, 20000)
        rows[f"{tag}: compiled_law(.., entry='buffer')"] = (lambda b=buf: b(*args), 20000)
        rows[f"{tag}: compiled_law(tracker)  ({ext.entry})"] = (lambda e=ext: e(*args), 20000)
        held = collections.deque(maxlen=8)  # every result kept for 8 calls: none refilled
        rows[f"{tag}: the same, results kept"] = (lambda e=ext, h=held: h.append(e(*args)), 20000)
    res = timed(rows, rounds)
    want = [np.ravel(np.array(a)) for a in new.law(*args)]
    for buf, ext, _ in laws.values():
        for got in (buf(*args), ext(*args)):
            np.testing.assert_allclose(got[0], want[0], rtol=1e-12, atol=1e-12)
    header(rounds, "us per call")
    print(f"{'path':62s} {'wall best':>9s} {'wall med':>9s} {'CPU best':>9s} {'CPU med':>9s}")
    for k, (w, c) in res.items():
        print(
            f"{k:62s} {min(w):9.3f} {statistics.median(w):9.3f} "
            f"{min(c):9.3f} {statistics.median(c):9.3f}"
        )
    for tag, (_, _, tr) in laws.items():
        print(f"{tag}: core {counts(tr)}")


C_MAIN = r"""
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
typedef long long int casadi_int;
int %(name)s(const double** arg, double** res, casadi_int* iw, double* w, int mem);
int %(name)s_work(casadi_int*, casadi_int*, casadi_int*, casadi_int*);
int main(int argc, char** argv) {
  long calls = atol(argv[1]);
  double a[%(n)d];
  FILE* f = fopen(argv[2], "r");
  for (int i = 0; i < %(n)d; i++) if (fscanf(f, "%%lf", &a[i]) != 1) return 2;
  fclose(f);
  casadi_int na, nr, niw, nw;
  %(name)s_work(&na, &nr, &niw, &nw);
  const double** arg = calloc(na + 5, sizeof(double*));
  double** res = calloc(nr + 3, sizeof(double*));
  casadi_int* iw = calloc(niw + 1, sizeof(casadi_int));
  double* w = calloc(nw + 1, sizeof(double));
  double tau[64], lam[8], ok;
  %(args)s
  res[0] = tau; res[1] = lam; res[2] = &ok;
  struct timespec t0, t1;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t0);
  for (long i = 0; i < calls; i++) %(name)s(arg, res, iw, w, 0);
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t1);
  printf("%%.6f %%.17g\n", ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / calls,
         tau[0]);
  return 0;
}
"""


def _law_module(rev: str, tmp: Path):
    """``casroll/control/law.py`` at git revision ``rev`` as a module of its own."""
    src = subprocess.run(
        ["git", "-C", str(REPO), "show", f"{rev}:casroll/control/law.py"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    path = tmp / f"law_{rev}.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location(f"law_{rev}", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def steps_table(revs: list[str], rounds: int, calls: int) -> None:
    system = cr.paper_system()
    task = centering_task(system)
    args = np.concatenate([task.x0, *task.reference.at(0.0), Tracker.params()])
    sizes = np.cumsum([0, 38, 10, 10, 10])
    with tempfile.TemporaryDirectory() as t:
        tmp = Path(t)
        np.savetxt(tmp / "args.txt", args)
        bins, info = {}, {}
        no_tj = LAW_FLAGS.replace(" -fno-thread-jumps", "")
        variants = [(revs[0], no_tj), *((r, LAW_FLAGS) for r in revs), (revs[-1], no_tj)]
        for rev, flags in variants:
            mod = _law_module(rev, tmp)
            tr = mod.Tracker(system, mod.OUTPUT_I)
            law = law_functions(tr)[0]
            name = f"law_{rev}"
            law = ca.Function(name, law.mx_in(), law.call(law.mx_in()))
            cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
            cg.add(law)
            cg.generate(str(tmp) + os.sep)
            main = C_MAIN % {
                "name": name,
                "n": args.size,
                "args": " ".join(f"arg[{i}] = a + {s};" for i, s in enumerate(sizes)),
            }
            (tmp / f"main_{rev}.c").write_text(main)
            label = f"{rev} [{flags}]"
            exe = tmp / f"b{len(bins)}"
            subprocess.run(
                [
                    "gcc",
                    *flags.split(),
                    str(tmp / f"main_{rev}.c"),
                    str(tmp / f"{name}.c"),
                    "-o",
                    str(exe),
                    "-lm",
                ],
                check=True,
            )
            np.testing.assert_allclose(
                np.ravel(np.array(tr.law(*np.split(args, sizes[1:]))[0]))[0],
                np.ravel(np.array(Tracker(system, OUTPUT_I).law(*np.split(args, sizes[1:]))[0]))[0],
                rtol=1e-12,
            )
            bins[label] = exe
            info[label] = counts(tr)
        per: dict[str, list[float]] = {k: [] for k in bins}
        for _ in range(rounds):
            for k, exe in bins.items():
                out = subprocess.run(
                    [str(exe), str(calls), str(tmp / "args.txt")],
                    capture_output=True,
                    text=True,
                    check=True,
                ).stdout.split()
                per[k].append(float(out[0]))
    header(rounds, f"the law in a tight C loop ({calls} calls per run), ns CPU per call")
    print(f"{'revision [flags]':88s} {'best':>7s} {'median':>7s}  core")
    for k, v in per.items():
        print(f"{k:88s} {min(v):7.1f} {statistics.median(v):7.1f}  {info[k]}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--steps", nargs="+", metavar="REV", help="time the law at these revisions")
    ap.add_argument("--calls", type=int, default=200000, help="C loop length (--steps)")
    a = ap.parse_args()
    if a.steps:
        steps_table(a.steps, a.rounds, a.calls)
    else:
        paths_table(a.rounds)


if __name__ == "__main__":
    main()
