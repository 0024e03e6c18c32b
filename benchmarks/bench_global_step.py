"""The global (quaternion) simulator per step against the roll-pitch-yaw one, before/after.

One table (one run, interleaved rounds: every round times every row once; median per
step or per call, CPU time beside wall time, the CPU model and the load printed), for the
paper's set-up with free effectors:

* **the RPY simulator per step**: ``Simulator.run`` (compiled chunks, the paper law in the
  loop) on the centering task at ``dt = 1 ms`` (3 s);
* **the global simulator per step, now and before**: ``GlobalSimulator.run`` on the tumble
  at ``dt = 1 ms`` with no law (0.5 s, two chart switches: before the ball, which nothing
  holds, leaves the plates), with the compiled ``GlobalTracker`` (``squeeze="cone"``) on
  the tumble's reference (2 s) and on a held reference (the start's outputs), and, with
  ``--plan``, on a stored reorientation plan's reference (``PlanReference``, ``T + 0.5``
  s at the task's ``dt``, as ``track_plan``); and the compiled step alone (bare trigger).
  "Before" is the code of the commit ``--before`` (default ``186f5c9``, the general
  dynamics' step): a second process started on an export of that commit (``git
  archive``) times the same rows when asked, round by round, so both are measured in the
  same rounds under the same load;
* **the law per call**: the RPY paper law in C (extension and ``buffer()`` entries), the
  global law in C (numpy in and out, and the bare trigger), a whole ``GlobalTracker``
  call;
* the ratios of the issue's speed bound (global / RPY, at most 1.3).

    python3 benchmarks/bench_global_step.py [--rounds 3] [--calls 2000] [--before REV]
        [--plan PLAN.npz --rotation 0,1,0,180]

(``PLAN.npz``: a ``reorient_plan.npz`` of ``casroll simulate reorient`` for that rotation.)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
#: The rows both versions time (the global simulator), in table order.
GLOBAL_ROWS = (
    "step: global, C (bare trigger)",
    "sim: global, no law",
    "sim: global, tracker, tumble ref.",
    "sim: global, tracker, held ref.",
    "sim: global, tracker, plan ref.",
)


def global_rows(plan_path: str | None, rotation: str, calls: int) -> dict:
    """``{row: (fn, calls, steps per call)}`` of :data:`GLOBAL_ROWS` on whichever casroll
    is imported (the version of this process)."""
    from casroll.control.global_law import GlobalTracker
    from casroll.model.system import paper_system
    from casroll.sim.global_sim import GlobalSimulator, tumble_motion

    gsim = GlobalSimulator(paper_system(name="bench_glob"), dt=1e-3, compiled="yes")
    x0, _, ref = tumble_motion(gsim, pitch_rate=math.pi / 2)
    tref = ref if callable(ref) else ref.outputs  # a callable reference with many() now
    kw = {"kp": 400.0, "kd": 40.0, "squeeze": "cone", "fn_min": 1.0, "mu": 0.45}
    gtr = GlobalTracker(tref, **kw)
    r0 = ref.outputs(0.0)
    hold_ref = dataclasses.replace(r0, nu=np.zeros_like(r0.nu), nud=np.zeros_like(r0.nud))
    gtr_h = GlobalTracker(lambda t: hold_ref, **kw)
    gsim.run(x0, 2.0, law=gtr)  # compiles / loads the law and the steps it visits
    gsim.run(x0, 2.0, law=gtr_h)
    gsim.run(x0, 0.5)
    assert gtr.path == "compiled"
    S = gsim.fast_step((0, 0, 0, 0))  # the compiled step, bare trigger on its buffers
    S.in_np[0][:], S.in_np[2][0] = x0, gsim.dt
    rows = {
        GLOBAL_ROWS[0]: (S.call, calls, 1),
        GLOBAL_ROWS[1]: (lambda: gsim.run(x0, 0.5), 1, 500),
        GLOBAL_ROWS[2]: (lambda: gsim.run(x0, 2.0, law=gtr), 1, 2000),
        GLOBAL_ROWS[3]: (lambda: gsim.run(x0, 2.0, law=gtr_h), 1, 2000),
    }
    if plan_path:
        from casroll.scenario.config import build_system, load_config
        from ocp.global_plan import PlanReference
        from ocp.plan import Plan

        cfg = load_config(None, [f"task.rotation=[{rotation}]"])
        plan = Plan.load(plan_path)
        psim = GlobalSimulator(build_system(cfg), dt=float(cfg["task"]["dt"]))
        c, mu = cfg["control"], cfg["control"]["mu"]
        pref = PlanReference(plan, psim.system_for().state_layout)
        ptr = GlobalTracker(pref, kp=150.0, kd=20.0, squeeze="cone", fn_min=c["fn_min"],
                            mu=c["cone_margin"] * mu)  # fmt: skip
        ch = int(plan.meta.get("chart", 0))
        T = plan.T + 0.5
        psim.run(plan.X[0], T, ptr, charts=(0, ch, 0, ch))
        n = round(T / psim.dt)
        rows[GLOBAL_ROWS[4]] = (lambda: psim.run(plan.X[0], T, ptr, charts=(0, ch, 0, ch)), 1, n)
    return rows


def _time(fn, calls: int, per: int) -> tuple[float, float]:
    c0, w0 = time.process_time(), time.perf_counter()
    for _ in range(calls):
        fn()
    k = calls * per
    return (time.process_time() - c0) / k, (time.perf_counter() - w0) / k


def worker(args) -> None:
    """The "before" process: build the rows, say which exist, then time the row named on
    each line of stdin (one JSON line back per row)."""
    out = sys.stdout
    sys.stdout = sys.stderr  # anything the library prints goes to stderr
    rows = global_rows(args.plan, args.rotation, args.calls // 10)
    out.write(json.dumps(sorted(rows)) + "\n")
    out.flush()
    for line in sys.stdin:
        fn, calls, per = rows[line.strip()]
        out.write(json.dumps(_time(fn, calls, per)) + "\n")
        out.flush()


def start_before(rev: str, args) -> tuple[subprocess.Popen, set, tempfile.TemporaryDirectory]:
    """A worker process on an export of ``rev`` (``git archive``); ``(process, its rows,
    the export's directory)``."""
    tmp = tempfile.TemporaryDirectory(prefix="bench_global_before_")
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", rev], check=True, capture_output=True
    ).stdout
    subprocess.run(["tar", "-x", "-C", tmp.name], input=archive, check=True)
    env = dict(os.environ, PYTHONPATH=tmp.name)
    cmd = [sys.executable, __file__, "--worker", "--calls", str(args.calls),
           "--rotation", args.rotation] + (["--plan", args.plan] if args.plan else [])  # fmt: skip
    proc = subprocess.Popen(cmd, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    if not line:
        raise SystemExit(f"the before process (commit {rev}) did not start: see its stderr")
    return proc, set(json.loads(line)), tmp


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--calls", type=int, default=2000, help="law calls per round and row")
    ap.add_argument("--before", default="186f5c9", help="the commit 'before' is timed at")
    ap.add_argument("--plan", default=None, help="a reorient_plan.npz for the plan row")
    ap.add_argument("--rotation", default="0,1,0,180", help="the plan's task.rotation")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        return worker(args)
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from _machine import cpu_model  # benchmarks/_machine.py

    from casroll.codegen import compiled_law
    from casroll.control.law import OUTPUT_I, Tracker
    from casroll.model.system import paper_system
    from casroll.scenario.tasks import centering_task
    from casroll.sim.global_sim import GlobalSimulator, tumble_motion
    from casroll.sim.simulator import Simulator

    n = args.calls
    before, before_rows, tmp = start_before(args.before, args)
    # ---- the RPY paper law and simulator
    rpy = paper_system(name="bench_rpy")
    tracker = Tracker(rpy, OUTPUT_I)
    task = centering_task(rpy)
    law_ext = compiled_law(tracker)
    law_buf = compiled_law(tracker, entry="buffer")
    assert law_ext.path == "compiled" and law_buf.path == "compiled"
    yd, yd1, yd2 = (np.asarray(a, float).ravel() for a in task.reference.at(0.0))
    pr = np.asarray(Tracker.params(), float)
    xr = np.asarray(task.x0, float)
    rsim = Simulator(tracker, dt=1e-3)
    rsim.run(task.x0, task.reference, task.T)  # builds / loads the compiled loop
    r_steps = round(task.T / 1e-3)
    # ---- the global law (the tumble with gravity, the "cone" squeeze), now
    now = global_rows(args.plan, args.rotation, n // 10)
    from casroll.control.global_law import GlobalTracker

    gsim = GlobalSimulator(paper_system(name="bench_glob"), dt=1e-3, compiled="yes")
    x0, _, ref = tumble_motion(gsim, pitch_rate=math.pi / 2)
    gtr = GlobalTracker(ref, kp=400.0, kd=40.0, squeeze="cone", fn_min=1.0, mu=0.45)
    assert gsim.compile_law(gtr)  # binds the compiled law (compiled='yes')
    g = gsim.system_for()
    ev = gtr.evaluator(g)
    D = ev.direct  # the DirectFunction behind the bound evaluator
    gyd, gyd1, gyd2 = gtr.reference_inputs(0.3)
    gp = gtr.params
    for b, a in zip(D.in_np, (x0, gyd, gyd1, gyd2, gp), strict=True):
        b[:] = a

    rows = {
        "law: RPY, C (extension entry)": (lambda: law_ext(xr, yd, yd1, yd2, pr), n, 1),
        "law: RPY, C (buffer entry)": (lambda: law_buf(xr, yd, yd1, yd2, pr), n, 1),
        "law: global, C (buffer, numpy)": (lambda: ev(x0, gyd, gyd1, gyd2, gp), n, 1),
        "law: global, C (bare trigger)": (D.call, n, 1),
        "GlobalTracker call (ref + C)": (lambda: gtr(0.3, x0, g), n // 10, 1),
        "sim: RPY Simulator.run": (
            lambda: rsim.run(task.x0, task.reference, task.T), 1, r_steps),
    }  # fmt: skip
    order = list(rows) + [f"{r} [now]" for r in GLOBAL_ROWS if r in now]
    order += [f"{r} [before]" for r in GLOBAL_ROWS if r in before_rows]
    times: dict[str, list[tuple[float, float]]] = {k: [] for k in order}
    load0 = os.getloadavg()[0]
    for _ in range(args.rounds):
        for name in rows:
            times[name].append(_time(*rows[name]))
        for r in GLOBAL_ROWS:  # now and before, one after the other
            if r in now:
                times[f"{r} [now]"].append(_time(*now[r]))
            if r in before_rows:
                before.stdin.write(r + "\n")
                before.stdin.flush()
                times[f"{r} [before]"].append(tuple(json.loads(before.stdout.readline())))
    before.stdin.close()
    before.wait()
    tmp.cleanup()
    med = {k: (statistics.median(a for a, _ in t), statistics.median(b for _, b in t))
           for k, t in times.items()}  # fmt: skip
    print(
        f"CPU: {cpu_model()}; load {load0:.1f} -> {os.getloadavg()[0]:.1f}; "
        f"{args.rounds} interleaved rounds; medians per call (law) or per step (sim); "
        f"before = commit {args.before}"
    )
    print(f"{'row':44s} {'CPU [us]':>10s} {'wall [us]':>10s}")
    for name, (c, w) in med.items():
        print(f"{name:44s} {c * 1e6:10.2f} {w * 1e6:10.2f}")
    F = gsim.step_function((0, 0, 0, 0))
    print(f"SX instructions: global law {gtr.law_function(g).n_instructions()}, RPY law "
          f"{tracker.law.n_instructions()}; global step now {F.n_instructions()}, before "
          f"(the general dynamics) {gsim.step_function((0, 0, 0, 0), 'general').n_instructions()}"
          f" (compiled after common-subexpression elimination)")  # fmt: skip
    print("ratios global / RPY simulator per step (CPU; the bound is 1.3):")
    base = med["sim: RPY Simulator.run"][0]
    for r in GLOBAL_ROWS[1:]:
        for v in ("now", "before"):
            if f"{r} [{v}]" in med:
                q = med[f"{r} [{v}]"][0] / base
                print(f"  {r + ' [' + v + ']':52s} {q:8.2f}  {'met' if q <= 1.3 else 'NOT met'}")
    q = med["law: global, C (buffer, numpy)"][0] / med["law: RPY, C (buffer entry)"][0]
    print(f"  {'law in C, numpy in/out (buffer vs buffer)':52s} {q:8.2f}")


if __name__ == "__main__":
    main()
