"""Benchmark of row (d)'s control period against row (c)'s, interleaved in one run.

The robustness scenario's short closed loop (the tuned model mass, 1.2 s, the push at
0.5 s, measurement noise, no re-planning: the re-plans are the same for (c) and (d) and
timed in ``bench_mpc.py --replan-only``) runs in the order (c), (d) before, (d) first lean,
(d) after, (c), ... on the true plant, the periods through the compiled steps: (c)
``casroll.mpc.step.FastStep``, (d) ``casroll.mpc.est_step.FastEstimatedStep`` (the
model-error filter, the pose noise's covariance for the next update, the robust cone, the
QP and the least squeeze in one C function) plus the estimator's held noise terms (the
force Jacobian and the second-order term, C calls every ``refresh`` periods). (d) "before"
is the former period (``estimated_step_function(lean=False)``, its library from the cache
or built once), "first lean" the lean period with ``lean_rows=False`` and, as the
former, the estimator's former curvature (120 points, the dense map), "after" the lean
one, the default; their torques and filter states are compared over the run (the same
numbers: equal bitwise). Prints one table, per control
period, median / 90th percentile of wall and CPU time, and the CPU time's mean over all
periods and maximum (this process):

* the controller's whole period from Python (``Episode.wall_s`` /
  ``controller_cpu_s``: measurement check, reference, the C calls, the bookkeeping);
* the step's C call(s) alone: its ``Function.buffer()`` trigger(s) of the period (timed
  inside the loop, where the code and data are cold between periods, not back to back);
* for (d) the held noise terms' compiled calls (the force Jacobian and the curvature),
  over the periods that refresh them (every ``refresh``-th), and the C per period with
  them, over all periods (the step's call plus, every ``refresh``-th, the held terms);
* the rest of the period: all in less those C calls (the Python of the period);
* each step's C call back to back (``--hot`` times, (c) and (d) alternating; the code and
  data hot in the caches: the floor of the in-loop numbers), and each after 16 MB of
  other data written (the caches cold, as after a period of the plant: the ceiling);
* for (d) the pose noise's covariance as a call beside the C period (the estimator's
  compiled secant from Python and the numpy assembly, ``ModelErrorEstimator.noise_cov``),
  back to back and cold, the alternative to computing it inside the period;
* (d) on the Python path, once, for the ratio (numpy filter and QP data, ``conic``).

Run: ``python3 benchmarks/bench_mpc_est.py [--repeats 2] [--duration 1.2] [--no-before]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


class Clock:
    """Wall and CPU time of the wrapped calls, summed per control period."""

    def __init__(self) -> None:
        self.wall: list[float] = []
        self.cpu: list[float] = []
        self.calls: list[int] = []
        self._w = self._c = 0.0
        self._n = 0

    def wrap(self, fn):
        def timed(*a, **k):
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                return fn(*a, **k)
            finally:
                self._w += time.perf_counter() - t0
                self._c += time.process_time() - c0
                self._n += 1

        return timed

    def close_period(self) -> None:
        self.wall.append(self._w)
        self.cpu.append(self._c)
        self.calls.append(self._n)
        self._w = self._c = 0.0
        self._n = 0


def setup(seed: int = 1):
    from casroll.control.law import Tracker
    from casroll.mpc import TruePlant
    from ocp.compare import plan_reference
    from ocp.robustness import Scenario, _scenario_problem, problem_output
    from ocp.solve import GraspPlanner

    sc = Scenario(T=1.2, move_time=1.0, push_start=0.5, replan=False, seed=seed)
    model, true_body, problem = _scenario_problem(sc)
    plan = GraspPlanner(problem, quiet=True).solve()
    ref = plan_reference(plan, model, dt=sc.control_period)
    tracker = Tracker(model, problem_output())
    plant = TruePlant(model, sc.control_period, body=true_body)
    return sc, problem, plan, ref, tracker, plant


def former_curvature(est):
    """The estimator's former curvature Function (``_curvature(lean=False)``: the 120
    points and the dense map) compiled with the same flags, as a numpy callable: the held
    terms of the "before" rows."""
    from casroll.codegen import compile_functions
    from casroll.estimator.model_error import MODEL_ERROR_FLAGS, _direct

    F = est._curvature(lean=False)
    flags = {"curvature": MODEL_ERROR_FLAGS["curvature"]}
    lib = compile_functions({"curvature": [F]}, "model_error_curvature_full", flags=flags)
    return _direct(lib.fast(F.name()), F)


def instrumented(env, name: str, fast: bool = True, lean: bool = True, diag: bool = True):
    """The scenario's controller ``name`` with its step's C calls and (with an estimator)
    its noise Jacobians' call timed (two :class:`Clock`); ``lean=False``: (d)'s former
    period (``casroll.mpc.est_step.estimated_step_function(lean=False)``, its library
    loaded from the cache or built), the "before"; ``diag=False``: the first lean period
    (``lean_rows=False``: the dense force rows, the full ``Wl cov Wl'``), the lean "before";
    the two befores' held terms with the former curvature (:func:`former_curvature`)."""
    from casroll.mpc.est_step import FastEstimatedStep
    from ocp.robustness import scenario_controller

    sc, problem, plan, ref, tracker, _ = env
    ctrl, _, _ = scenario_controller(sc, name, tracker, ref, problem, plan)
    ctrl.fast = fast
    clock, noise_clock = Clock(), Clock()
    if not fast:
        return ctrl, (clock, noise_clock)
    if ctrl.estimator is not None and not (lean and diag):
        step = FastEstimatedStep(
            ctrl.qp, ctrl.tracker, ctrl.estimator, ctrl.confidence, lean=lean, lean_rows=diag
        )
        step.function  # noqa: B018 - load (or build) now
        ctrl.__dict__["_step"] = step
    step = ctrl._step
    buf, trigger, names = step._buf
    step.__dict__["_buf"] = (buf, clock.wrap(trigger), names)
    if ctrl.estimator is not None:
        est = ctrl.estimator
        fns = est.functions
        if not (lean and diag):  # the before: the former curvature (120 points, dense map)
            fns[est.curvature_function.name()] = former_curvature(est)
        fns[est.curvature_function.name()] = noise_clock.wrap(fns[est.curvature_function.name()])
        est.__dict__["force_noise"] = noise_clock.wrap(est.force_noise)
    call = ctrl.__call__

    def period(*a, **k):
        try:
            return call(*a, **k)
        finally:
            clock.close_period()
            noise_clock.close_period()

    ctrl.__dict__["_period"] = period
    return ctrl, (clock, noise_clock)


class _Timed:
    """A controller whose calls close the clock's period (``run_episode`` calls ``ctrl``)."""

    def __init__(self, ctrl) -> None:
        self.ctrl = ctrl

    def __getattr__(self, k):
        return getattr(self.ctrl, k)

    def __call__(self, *a, **k):
        return self.ctrl.__dict__["_period"](*a, **k)


def row(label: str, wall, cpu) -> str:
    w, c = np.array(wall) * 1e3, np.array(cpu) * 1e3
    q = (
        np.median(w),
        np.percentile(w, 90),
        np.median(c),
        np.percentile(c, 90),
        c.mean(),
        c.max(),
    )
    return f"| {label} | " + " | ".join(f"{v:.3f}" for v in q) + " |"


def cold_and_hot(triggers: dict, n: int) -> dict:
    """Each trigger ``n`` times, the steps alternating: back to back (the second of two
    calls) and after 16 MB of other data written (the caches cold); ``(wall, cpu)`` lists
    per label and kind."""
    junk = np.zeros(2 << 20)
    out = {(label, kind): ([], []) for label in triggers for kind in ("hot", "cold")}
    for _ in range(n):
        for label, trig in triggers.items():
            for kind in ("cold", "hot"):
                if kind == "cold":
                    junk += 1.0
                t0, c0 = time.perf_counter(), time.process_time()
                trig()
                out[label, kind][0].append(time.perf_counter() - t0)
                out[label, kind][1].append(time.process_time() - c0)
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2, help="rounds of (c), (d) before, (d) after")
    ap.add_argument("--duration", type=float, default=1.2, help="episode length [s]")
    ap.add_argument("--hot", type=int, default=2000, help="back-to-back C calls of each step")
    ap.add_argument(
        "--no-before", action="store_true", help="without (d)'s former period (the before)"
    )
    ap.add_argument(
        "--no-lean-before",
        action="store_true",
        help="without the first lean period (lean_rows=False)",
    )
    args = ap.parse_args(argv)
    from casroll.mpc import MeasurementNoise, Push, run_episode
    from ocp.robustness import ESTIMATED

    env = setup()
    sc, _, plan, _, _, plant = env
    push = Push(sc.push_force, sc.push_start, sc.push_duration)
    res: dict[str, dict] = {}
    last: dict[str, object] = {}
    keep = []  # the controllers whose buffers the back-to-back triggers use
    order = [
        ("mpc+replan", "(c) MPC, compiled step", True, True),
        (ESTIMATED, "(d) before: the former period", False, True),
        (ESTIMATED, "(d) before: the first lean period", True, False),
        (ESTIMATED, "(d) after: the lean period", True, True),
    ]
    if args.no_before:
        order.pop(1)
    if args.no_lean_before:
        order.pop(-2)
    runs: dict[str, list] = {}  # (d)'s torques and final filter state per run
    for _ in range(args.repeats):
        for name, label, lean, diag in order:
            ctrl, (clock, nclock) = instrumented(env, name, lean=lean, diag=diag)
            noise = MeasurementNoise(sc.noise_contact, sc.noise_position, sc.noise_angle, sc.seed)
            ep = run_episode(_Timed(ctrl), plant, plan.X[0], args.duration, push=push, noise=noise)
            keys = ("all_w", "all_c", "c_w", "c_c", "py_w", "py_c", "n_w", "n_c", "cn_w", "cn_c")
            r = res.setdefault(label, {k: [] for k in (*keys, "rows")})
            aw, ac = ep.wall_s[1:], ep.meta["controller_cpu_s"][1:]
            cw, cc = np.array(clock.wall[1:]), np.array(clock.cpu[1:])
            nw, nc = np.array(nclock.wall[1:]), np.array(nclock.cpu[1:])
            r["all_w"] += list(aw)
            r["all_c"] += list(ac)
            r["c_w"] += list(cw)
            r["c_c"] += list(cc)
            r["py_w"] += list(aw - cw - nw)
            r["py_c"] += list(ac - cc - nc)
            refresh = np.array(nclock.calls[1:]) > 0
            r["n_w"] += list(nw[refresh])
            r["n_c"] += list(nc[refresh])
            r["cn_w"] += list(cw + nw)
            r["cn_c"] += list(cc + nc)
            if ctrl.estimator is not None:
                est = ctrl.estimator
                runs.setdefault(label, []).append((np.array(ep.tau), est.s.copy(), est.P.copy()))
            r["rows"].append(ep.summary(sc.mu_true, plan.X[-1, ctrl.tracker.system.layout.x["X2"]]))
            last[label] = ctrl._step._buf[1]
            keep.append(ctrl)
    # the C calls back to back and cold, (c) and (d) alternating, from the last inputs
    est = keep[-1].estimator
    inputs = est.noise_inputs(ep.x_measured[-1], keep[-1]._tau_prev)
    last["(d) pose-noise covariance beside the period"] = lambda: est.noise_cov(inputs)
    hc = cold_and_hot(last, args.hot)
    ctrl, _ = instrumented(env, ESTIMATED, fast=False)
    noise = MeasurementNoise(sc.noise_contact, sc.noise_position, sc.noise_angle, sc.seed)
    ep = run_episode(ctrl, plant, plan.X[0], min(args.duration, 0.3), push=push, noise=noise)
    py = (ep.wall_s[1:], ep.meta["controller_cpu_s"][1:])

    load = os.getloadavg()
    print(
        f"\nbench_mpc_est: {cpu_model()}, {os.cpu_count()} CPUs, load average "
        f"{load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f}; {args.repeats} interleaved "
        f"rounds of {', '.join(o[1] for o in order)}, {args.duration:g} s each at "
        f"1 kHz; ms per control period; CPU time of this process"
    )
    print("| path | wall median | wall p90 | CPU median | CPU p90 | CPU mean | CPU max |")
    print("|---|---|---|---|---|---|---|")
    for label, r in res.items():
        print(row(f"{label}: period from Python, all in", r["all_w"], r["all_c"]))
        print(row(f"{label}: its step's C call(s) in the loop", r["c_w"], r["c_c"]))
        if r["n_w"]:
            n = len(r["n_w"])
            print(
                row(f"{label}: held noise terms' C calls ({n} refresh periods)", r["n_w"], r["n_c"])
            )
            print(row(f"{label}: C per period, refreshes included", r["cn_w"], r["cn_c"]))
        print(row(f"{label}: the rest of the period (Python)", r["py_w"], r["py_c"]))
    for label in last:
        what = "its step's C call" if label in res else "from Python"
        print(row(f"{label}: {what} back to back ({args.hot}x)", *hc[label, "hot"]))
        print(row(f"{label}: {what}, caches cold ({args.hot}x)", *hc[label, "cold"]))
    print(row("(d) on the Python path, all in (0.3 s)", *py))
    ref_runs = runs.get(order[1][1]) if not args.no_before else None
    if ref_runs:
        for label, rr in runs.items():
            if label == order[1][1]:
                continue
            for (tau_a, s_a, P_a), (tau_b, s_b, P_b) in zip(ref_runs, rr, strict=False):
                dt = np.abs(tau_a - tau_b).max()
                ds = max(np.abs(s_a - s_b).max(), np.abs(P_a - P_b).max())
                print(
                    f"{label} against {order[1][1]}: torques max |diff| {dt:.3g} N/N m over "
                    f"{len(tau_a)} periods (scale {np.abs(tau_a).max():.3g}), the filter's "
                    f"final state and covariance max |diff| {ds:.3g}"
                )
    for label, r in res.items():
        for s in r["rows"]:
            print(
                f"{label}: slip {s['slip']}, least margin {s['min_cone_margin_N']:+.3f} N, "
                f"final error {s['final_object_error_mm']:.3f} mm, QP binding "
                f"{s['qp_binding_periods']} periods"
            )


if __name__ == "__main__":
    main()
