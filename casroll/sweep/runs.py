"""One run of a sweep: its inputs from the parameter values (driver side) and its
evaluation on the compiled closed loop (worker side; numpy and ctypes only).

:class:`Setup` builds, once per sweep, the nominal model, the task, the tracker, the
reference samples and the :class:`~casroll.sweep.loop.ClosedLoop`; ``Setup.inputs(values)``
maps a run's parameter values to the loop's inputs (:class:`RunInput`). A
:class:`Context` (picklable: the library path, the reference, the law parameters) is sent
to every worker once; :func:`evaluate` runs a batch there.
"""

from __future__ import annotations

import hashlib
import logging
import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from casroll.sim.checks import max_condition
from casroll.sim.plants import theta_of
from casroll.sim.simulator import reference_layout
from casroll.sweep.loop import METRICS, ClosedLoop
from casroll.sweep.sampling import measurement_noise, noise_seed
from casroll.sweep.spec import SweepError, SweepSpec

__all__ = ["DECOUPLING", "Context", "RunInput", "Setup", "evaluate"]

log = logging.getLogger("casroll.sweep")

#: The contact coordinates (elements of the layout's ``U``) that parameters offset.
OFFSETS = ("u1", "v1", "u2", "v2", "u3", "v3", "u4", "v4")
#: The tracking error's parts (``_row``): the outputs' names in the tracker's layout.
_Y_POSITION, _Y_ANGLE = ("x2", "y2", "z2"), ("roll2", "pitch2", "yaw2")


@dataclass(frozen=True)
class RunInput:
    """The compiled loop's per-run inputs of run ``index``."""

    index: int
    x0: np.ndarray
    theta: np.ndarray
    push: np.ndarray
    mu_true: float
    hold: int
    noise_std: np.ndarray
    noise_seed: int


@dataclass(frozen=True, eq=False)
class Setup:
    """What every run of ``spec`` shares (module docstring)."""

    spec: SweepSpec
    out: Path | None = None  # where a plan is made for task = "plan" without a plan file

    @property
    def cfg(self) -> dict:
        return self.spec.config

    @cached_property
    def variant(self) -> str:
        rate = self.spec.fixed.get("control_rate", 0.0)
        return "sampled" if "control_rate" in self.spec.varied or rate > 0 else "continuous"

    @cached_property
    def model(self):
        from casroll.scenario.config import build_system

        return build_system(self.cfg)

    @cached_property
    def _task(self) -> tuple:
        """``(output, x0, reference, T)`` of the nominal task."""
        from casroll.scenario.tasks import make_task

        if self.spec.task != "plan":
            t = make_task(self.model, self.spec.task, self.cfg)
            return t.output, t.x0, t.reference, t.T
        from casroll.control.law import OUTPUT_II
        from casroll.ocp.compare import plan_reference

        if self.spec.plan is not None:
            plan = self.plan
        else:
            import copy

            from casroll.ocp.jobs import plan_job
            from casroll.ocp.plan import Plan

            cfg = copy.deepcopy(self.cfg)
            cfg["plan"]["mass_error"] = 0.0  # the plan of the nominal model
            out = self.out if self.out is not None else Path.cwd()
            plan = Plan.load(plan_job(cfg, out))
        ref = plan_reference(plan, self.model, dt=self.dt)
        return OUTPUT_II, np.array(plan.X[0], float), ref, float(plan.T)

    @cached_property
    def plan(self):
        """The plan file of ``task = "plan"`` (``[sweep] plan``), read and checked as
        ``casroll compare`` checks its plan (:func:`casroll.ocp.jobs.load_plan_for`: a
        readable, converged, finite plan) and made for this sweep's nominal model, the
        model its law uses (the model errors are the sweep's parameters).

        Raises
        ------
        casroll.base.files.InputError
            Not a usable plan file, or (:class:`SweepError`) a plan for another model.
        """
        from casroll.ocp.jobs import load_plan_for

        path = Path(self.spec.plan)
        plan, changes = load_plan_for(path, self.model, allow_model_mismatch=True, warn=False)
        if changes:
            raise SweepError(
                f"[sweep] plan {path} was made for another model: {'; '.join(changes)}. The "
                f"sweep tracks it with the law of its configured model and varies the true "
                f"plant ([parameters] mass_error, ...): plan with the sweep's model "
                f"('casroll plan --set plan.mass_error=0' and the sweep's [model]), or leave "
                f"[sweep] plan out and the sweep makes the plan"
            )
        return plan

    def validate(self) -> None:
        """Check what can be checked before the results folder is claimed: the plan file
        of ``task = "plan"`` (:attr:`plan`) and the task's duration against the step
        (a plan the sweep makes itself is checked when it is made)."""
        if self.spec.task == "plan" and self.spec.plan is None:
            return
        _ = self.n_steps

    @property
    def dt(self) -> float:
        return float(self.cfg["simulate"]["dt"])

    @cached_property
    def n_steps(self) -> int:
        T = self._task[3]
        n = int(round(T / self.dt))
        if n < 1:
            raise ValueError(f"T = {T} s is shorter than one step dt = {self.dt} s")
        return n

    @cached_property
    def tracker(self):
        from casroll.control.law import Tracker

        return Tracker(self.model, self._task[0])

    @cached_property
    def loop(self) -> ClosedLoop:
        return ClosedLoop(self.tracker, self.dt, self.n_steps, self.variant)

    @cached_property
    def law_params(self) -> np.ndarray:
        from casroll.scenario.tasks import law_params

        return law_params(self.cfg, self.tracker)

    def context(self, library: Path, serialized: str | None = None) -> Context:
        h, N = self.dt, self.n_steps
        t = np.arange(N) * h
        ref = self._task[2]
        R = [np.asarray(ref.sample(t + dt), float) for dt in (0.0, h / 2, h)]
        iy = reference_layout(self.tracker.layout)[0]
        y_ref_end = np.asarray(ref.sample(np.array([N * h])), float)[iy, 0]
        R = tuple(np.ascontiguousarray(r) for r in R)
        params = np.asarray(self.law_params, float)
        # The loaded Functions keep the reference and the law parameters in their buffers
        # (set once, shared by every run), so the cache key holds them too: two sweeps of one
        # library with other references (another plan) must not share a loaded Function.
        shared = hashlib.sha256(b"".join(a.tobytes() for a in (*R, params))).hexdigest()[:16]
        return Context(
            key=f"{library.name}{library.stat().st_mtime_ns}-{shared}",
            library=str(library),
            name=self.loop.run.name(),
            R=R,
            params=params,
            y_ref_end=y_ref_end,
            n_steps=N,
            dt=h,
            serialized=serialized,
            extra={
                "y_blocks": _y_blocks(self.tracker.layout.y),
                "decoupling_shape": self.tracker.lie.size_out(1),
                "cond_max": float(self.tracker.cond_max),
                "check_times": [k * h for k in self.loop.check_steps],
            },
        )

    def inputs(self, index: int, values: dict[str, float]) -> RunInput:
        """The loop's inputs for run ``index`` with parameter ``values``.

        Raises ``ValueError`` (e.g. an offset that puts a contact on a chart singularity):
        the run is then recorded as failed with the message.
        """
        v = values
        x_nom = self._task[1]
        L = self.model.layout
        X, Uv = L.x, L.U
        U = x_nom[X["U"]].copy()
        for c in OFFSETS:
            U[Uv.index(c)] += v[f"offset_{c}"]
        if any(v[f"offset_{c}"] for c in OFFSETS):
            x0 = self.model.consistent_state(
                x_nom[X["X2"]],
                x_nom[X["Phi2"]],
                U[Uv["contact1"]],
                U[Uv["contact2"]],
                x_nom[X["nu"]],
            )
        else:
            x0 = x_nom
        theta = theta_of(self.model.obj_body)
        theta[0] /= 1 + v["mass_error"]
        theta[1:] /= (1 + v["mass_error"]) * (1 + v["inertia_error"])
        start = v["push_start"]
        push = np.array(
            [
                *(v[f"push_f{a}"] for a in "xyz"),
                *(v[f"push_t{a}"] for a in "xyz"),
                start,
                start + v["push_duration"],
            ]
        )
        mu_true = self.cfg["control"]["mu"] / (1 + v["mu_error"])
        rate = v["control_rate"]
        hold = max(1, int(round(1.0 / (rate * self.dt)))) if rate > 0 else 1
        std = np.zeros(L.nx)
        q_units = np.array(L.q.units)  # lengths and angles of the three bodies' poses
        std[X["q"]][q_units == "m"] = v["noise_position"]
        std[X["q"]][q_units == "rad"] = v["noise_angle"]
        std[X["U"]], std[X["nu"]] = v["noise_contact"], v["noise_velocity"]
        return RunInput(
            index,
            np.asarray(x0, float),
            theta,
            push,
            float(mu_true),
            hold,
            std,
            noise_seed(self.spec.seed, index),
        )


@dataclass(frozen=True)
class Context:
    """What a worker needs for every run of a sweep (sent once per worker)."""

    key: str
    library: str
    name: str
    R: tuple
    params: np.ndarray
    y_ref_end: np.ndarray
    n_steps: int
    dt: float
    serialized: str | None = None  # the run Function, to compile where the library is missing
    extra: dict = field(default_factory=dict)


_LOADED: dict[tuple, object] = {}


def _library(ctx: Context) -> str:
    if Path(ctx.library).is_file() or ctx.serialized is None:
        return ctx.library
    import casadi as ca

    from casroll.sweep.loop import compile_function

    return str(compile_function(ca.Function.deserialize(ctx.serialized)))


def _direct(ctx: Context):
    key = ("direct", ctx.key)
    if key not in _LOADED:
        from casroll.codegen import DirectFunction

        d = DirectFunction(_library(ctx), ctx.name)
        for i in range(3):  # the reference: the same for every run
            d.in_np[1 + i][:] = ctx.R[i].reshape(-1, order="F")
        _LOADED[key] = d
    return _LOADED[key]


#: Inputs of the run Function that are the same for every run of a batch (the reference
#: R0, R1, R2 and the law parameters): passed once to the map, not repeated per run.
_SHARED = [1, 2, 3, 5]


def _mapped(ctx: Context, batch: int, threads: int):
    """A :class:`DirectFunction` of the run Function mapped over ``batch`` runs with
    ``threads`` threads (a thread map of ``threads`` serial maps of ``ceil(batch /
    threads)`` runs; a short batch is padded with its last run). The shared inputs (the
    reference, the law parameters) are not repeated and stay in the buffers; everything
    moves through preallocated numpy buffers (no DM conversion: converting the tiled
    reference cost more than the runs, ``benchmarks/bench_sweep_batch.py``)."""
    threads = max(1, min(threads, batch))
    per = -(-batch // threads)
    key = ("map", ctx.key, per, threads)
    if key not in _LOADED:
        import casadi as ca

        from casroll.codegen import DirectFunction

        F = ca.external(ctx.name, _library(ctx))
        inner = F.map(f"{ctx.name}_serial{per}", "serial", per, _SHARED, [])
        M = inner.map(f"{ctx.name}_threads{threads}", "thread", threads, _SHARED, [])
        d = DirectFunction(M)
        for i in range(3):
            d.in_np[1 + i][:] = ctx.R[i].reshape(-1, order="F")
        d.in_np[5][:] = ctx.params
        _LOADED[key] = d
    return _LOADED[key], per * threads


def _noise(ctx: Context, r: RunInput) -> np.ndarray:
    return measurement_noise(r.noise_std, r.noise_seed, ctx.n_steps)


#: The decoupling-matrix columns a run adds to the loop's :data:`METRICS` (``_decoupling``).
DECOUPLING = ("max_cond_decoupling", "t_first_decoupling_singular")


def _decoupling(ctx: Context, D) -> dict:
    """The condition number check of the decoupling matrices ``D`` (ny x ntau K, the run's
    states at ``ctx.extra['check_times']``), as a single run makes it
    (:meth:`casroll.control.law.Tracker.check_decoupling`): the largest condition number and
    the first of those times where it is not below the tracker's ``cond_max`` (-1: none)."""
    rows, cols = ctx.extra["decoupling_shape"]
    Ds = np.ravel(np.asarray(D, float), order="F").reshape(-1, cols, rows)  # (K, col, row)
    cond = max_condition(Ds)
    first = -1.0
    if not cond < ctx.extra["cond_max"]:
        for t, Dk in zip(ctx.extra["check_times"], Ds, strict=True):
            if not max_condition(Dk[None]) < ctx.extra["cond_max"]:
                first = float(t)
                break
    return dict(zip(DECOUPLING, (cond, first), strict=True))


def _row(ctx: Context, x_end, metrics, y_end, D) -> dict:
    m = dict(zip(METRICS, (float(v) for v in np.ravel(metrics)), strict=True))
    m.update(_decoupling(ctx, D))
    e = ctx.y_ref_end - np.ravel(y_end)
    b = ctx.extra["y_blocks"]
    m["final_position_error"] = float(np.linalg.norm(e[b["position"]]))
    m["final_angle_error"] = float(np.linalg.norm(e[b["angle"]]))
    m["final_contact_error"] = float(np.max(np.abs(e[b["contact"]])))
    m["final_state_finite"] = bool(np.all(np.isfinite(x_end)))
    return m


def _y_blocks(y) -> dict[str, list[int]]:
    """Indices of the outputs ``y`` (a layout Vector): the object's position, its angles and
    the rest (the contact coordinates)."""
    pos, ang = y.indices(_Y_POSITION), y.indices(_Y_ANGLE)
    rest = [i for i in range(y.size) if i not in pos + ang]
    return {"position": pos, "angle": ang, "contact": rest}


def evaluate(ctx: Context, batch: list[RunInput], threads: int = 1) -> list[dict]:
    """Run ``batch`` on the compiled loop; one result dict per run (``index``, metrics or
    ``error``). ``threads > 1`` evaluates the batch as one ``Function.map`` call with that
    many threads; otherwise one direct call per run."""
    out = []
    if threads > 1 and len(batch) > 1:
        try:
            d, n = _mapped(ctx, len(batch), threads)
            runs = batch + [batch[-1]] * (n - len(batch))  # padded to the map's size
            N = ctx.n_steps
            d.in_np[0][:] = np.concatenate([r.x0 for r in runs])
            noise = d.in_np[4].reshape(n, N, runs[0].x0.size)  # (run, step, x)
            for j, r in enumerate(runs):
                noise[j] = _noise(ctx, r).T
            d.in_np[6][:] = np.concatenate([r.theta for r in runs])
            d.in_np[7][:] = np.concatenate([r.push for r in runs])
            d.in_np[8][:] = [r.mu_true for r in runs]
            d.in_np[9][:] = [float(r.hold) for r in runs]
            d.call()
            if d.ret():
                raise RuntimeError(f"{ctx.name} returned an error status")
            xe, me, ye, De = (b.reshape(n, -1).T for b in d.out_np)
        except Exception as err:  # recorded per run: the sweep goes on
            return [{"index": r.index, "error": f"{type(err).__name__}: {err}"} for r in batch]
        for j, r in enumerate(batch):
            out.append({"index": r.index, **_row(ctx, xe[:, j], me[:, j], ye[:, j], De[:, j])})
        return out
    d = _direct(ctx)
    for r in batch:
        try:
            args = [
                r.x0,
                None,
                None,
                None,
                _noise(ctx, r),
                ctx.params,
                r.theta,
                r.push,
                [r.mu_true],
                [float(r.hold)],
            ]
            xe, me, ye, De = d.matrices(*args)
            out.append({"index": r.index, **_row(ctx, xe, me, ye, De)})
        except Exception as err:  # recorded per run: the sweep goes on
            out.append({"index": r.index, "error": f"{type(err).__name__}: {err}"})
    return out


def finite_or_none(v: float) -> float | None:
    return v if math.isfinite(v) else None
