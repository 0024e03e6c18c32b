"""Running a sweep: serial, local processes or a Dask cluster, one code path.

``run_sweep(spec, out)`` opens (or resumes) the results folder, connects the executor
(before anything is compiled, so an unreachable scheduler fails fast), compiles the
closed loop once (content-keyed cache), draws every pending run's inputs in this process,
sends batches of runs to the workers, keeps each finished batch on disk atomically and
finally writes ``runs.csv``, ``summary.json``/``summary.txt`` and the figures.

Executors (``executor=``): ``"serial"`` (this process), ``"processes"`` (a spawn-started
``ProcessPoolExecutor``), or a Dask address (``"local"`` starts a ``LocalCluster``;
``"tcp://host:8786"`` connects to a scheduler). Each worker gets the sweep's
:class:`~casroll.sweep.runs.Context` once and evaluates batches with
:func:`~casroll.sweep.runs.evaluate`; a run depends only on its index (its parameters and
noise are seeded per index), so every executor writes the same table.
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import multiprocessing
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from casroll.sweep.loop import METRICS
from casroll.sweep.report import classify, summarize, summary_text, write_figures
from casroll.sweep.runs import DECOUPLING, Context, RunInput, Setup, evaluate
from casroll.sweep.sampling import Sampler
from casroll.sweep.spec import PARAMETERS, SweepError, SweepSpec
from casroll.sweep.store import Store, write_table

__all__ = ["COLUMNS", "SweepResult", "rerun", "run_sweep"]

log = logging.getLogger("casroll.sweep")

COLUMNS = [
    "index",
    "seed",
    "noise_seed",
    *PARAMETERS,
    "object_mass_true",
    "mu_true",
    "control_rate_actual",
    "hold_steps",
    *METRICS,
    *DECOUPLING,
    "final_position_error",
    "final_angle_error",
    "final_contact_error",
    "no_slip",
    "status",
    "success",
    "message",
]


@dataclass
class SweepResult:
    """What :func:`run_sweep` returns."""

    out: Path
    rows: list[dict]
    summary: dict
    files: list[Path]
    timings: dict


def _prepare_row(setup: Setup, sampler: Sampler, index: int) -> tuple[dict, RunInput | None]:
    """The row's parameter columns and the run's inputs (None when they cannot be made)."""
    values = sampler.values(index)
    row = {"index": index, "seed": setup.spec.seed, **values}
    try:
        ri = setup.inputs(index, values)
    except (ValueError, ArithmeticError) as err:
        row["error"] = f"{type(err).__name__}: {err}"
        return row, None
    row.update(
        noise_seed=ri.noise_seed,
        object_mass_true=float(ri.theta[0]),
        mu_true=ri.mu_true,
        control_rate_actual=(1.0 / (ri.hold * setup.dt)) if setup.variant == "sampled" else 0.0,
        hold_steps=ri.hold,
    )
    return row, ri


def _finish(row: dict, spec: SweepSpec) -> dict:
    status, msg = classify(row, spec.success, spec.tolerances)
    if "error" in row:
        for k in (
            *METRICS,
            *DECOUPLING,
            "final_position_error",
            "final_angle_error",
            "final_contact_error",
        ):
            row.setdefault(k, float("nan"))
    row["no_slip"] = status not in ("slip", "error", "diverged")
    row["status"], row["message"], row["success"] = status, msg, status == "ok"
    row.pop("error", None)
    row.pop("final_state_finite", None)
    return {c: row.get(c) for c in COLUMNS}


# ---------------------------------------------------------------------- executors
_CTX: Context | None = None


def _init_worker(ctx: Context) -> None:
    global _CTX
    _CTX = ctx
    logging.getLogger("casroll").setLevel(logging.WARNING)


def _evaluate_global(batch: list[RunInput], threads: int) -> list[dict]:
    assert _CTX is not None
    return evaluate(_CTX, batch, threads)


class _Serial:
    def __init__(self, ctx):
        self.ctx = ctx

    def submit(self, batch, threads):
        return (batch, threads)  # evaluated one by one in as_completed (kept as it goes)

    def as_completed(self, futures):
        for batch, threads in futures:
            f = cf.Future()
            f.set_result(evaluate(self.ctx, batch, threads))
            yield f

    def close(self):
        pass


class _Processes:
    def __init__(self, ctx, workers):
        self.pool = cf.ProcessPoolExecutor(
            workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_init_worker,
            initargs=(ctx,),
        )

    def submit(self, batch, threads):
        return self.pool.submit(_evaluate_global, batch, threads)

    def as_completed(self, futures):
        return cf.as_completed(futures)

    def close(self):
        self.pool.shutdown(wait=True, cancel_futures=True)


class _Dask:
    def __init__(self, address: str, workers: int):
        # distributed logs every scheduler, nanny and worker start at INFO, in this process
        # and in the workers it spawns (its logging is configured when it is imported):
        # WARNING unless the user set DASK_LOGGING__DISTRIBUTED (or imported it already).
        os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "warning")
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise SweepError(
                "--dask needs the dask distributed package: pip install 'casroll[dask]'"
            ) from None
        self.cluster = None
        try:
            if address == "local":
                self.cluster = LocalCluster(
                    n_workers=workers,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=":0",  # any free port: never clash with another cluster
                    silence_logs=logging.WARNING,
                )
                self.client = Client(self.cluster)
            else:
                self.client = Client(address, timeout="5s")
        except (OSError, TimeoutError) as err:
            if self.cluster is not None:
                self.cluster.close()
            raise SweepError(
                f"cannot reach the Dask scheduler at {address!r}: {err}. Start one "
                f"('dask scheduler' and 'dask worker ADDRESS') or use --dask local"
            ) from None
        self.ctx = None

    def start(self, ctx):
        self.ctx = self.client.scatter(ctx, broadcast=True)

    def submit(self, batch, threads):
        return self.client.submit(evaluate, self.ctx, batch, threads, pure=False)

    def as_completed(self, futures):
        from distributed import as_completed

        return as_completed(futures)

    def close(self):
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def _cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover
        return os.cpu_count() or 1


def _progress(console, total: int, done: int):
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    bar = Progress(
        TextColumn("sweep"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("runs, success {task.fields[rate]}"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=console,
        transient=False,
    )
    task = bar.add_task("sweep", total=total, completed=done, rate="-")
    return bar, task


def run_sweep(
    spec: SweepSpec,
    out: str | Path,
    executor: str = "processes",
    workers: int | None = None,
    batch: int | None = None,
    threads: int | None = None,
    progress=None,
    figures: bool = True,
    on_part: Callable[[int], None] | None = None,
) -> SweepResult:
    """Run (or resume) ``spec`` into the folder ``out`` (module docstring).

    Parameters
    ----------
    executor : ``"serial"``, ``"processes"`` or a Dask address (``"local"``,
        ``"tcp://host:8786"``).
    workers : processes (or LocalCluster workers); default ``[execution] workers`` or
        the number of usable CPUs.
    batch, threads : runs per task, and ``Function.map`` threads within a task (1: one
        direct call per run); default from ``[execution]``.
    progress : a ``rich.console.Console`` for the progress bar (None: no bar).
    on_part : called with the number of finished runs after each batch is on disk.

    Raises
    ------
    SweepError
        Bad input (results folder of another sweep, unreachable scheduler), before any run.
    KeyboardInterrupt
        Interrupted: the finished runs are on disk; the same call resumes.
    """
    out = Path(out)
    ex = spec.execution
    workers = workers or ex["workers"] or _cpu_count()
    batch = batch or ex["batch"]
    threads = threads or ex["threads"]
    tic = time.perf_counter()
    dask = None
    if executor not in ("serial", "processes"):
        dask = _Dask(executor, workers)  # connect first: fail before writing or compiling
    timings = {}
    try:
        store = Store(out, spec).open()
        pending = store.pending(range(spec.runs))
        if len(store.rows):
            log.info("resuming %s: %d of %d runs already done", out, len(store.rows), spec.runs)
        setup = Setup(spec, out)
        t0 = time.perf_counter()
        lib = setup.loop.compile()
        timings["compile_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        ctx = setup.context(lib, serialized=setup.loop.run.serialize() if dask else None)
        sampler = Sampler(spec)
        prepared = [_prepare_row(setup, sampler, i) for i in pending]
        timings["prepare_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        failed_early = [_finish(r, spec) for r, ri in prepared if ri is None]
        store.add(failed_early)
        todo = [(r, ri) for r, ri in prepared if ri is not None]
        base = {r["index"]: r for r, _ in todo}
        if dask is not None:
            dask.start(ctx)
            pool = dask
        elif executor == "serial" or workers == 1:
            pool = _Serial(ctx)
        else:
            pool = _Processes(ctx, workers)
        bar = None
        if progress is not None:
            bar, task = _progress(progress, spec.runs, len(store.rows))
            bar.start()
        try:
            batches = [[ri for _, ri in todo[i : i + batch]] for i in range(0, len(todo), batch)]
            futures = [pool.submit(b, threads) for b in batches]
            for fut in pool.as_completed(futures):
                rows = [_finish({**base[r["index"]], **r}, spec) for r in fut.result()]
                store.add(rows)
                if bar is not None:
                    done = list(store.rows.values())
                    rate = sum(bool(r["success"]) for r in done) / len(done)
                    bar.update(task, completed=len(done), rate=f"{100 * rate:.1f} %")
                if on_part is not None:
                    on_part(len(store.rows))
        finally:
            if bar is not None:
                bar.stop()
            pool.close()
            dask = None
        timings["run_s"] = time.perf_counter() - t0
    finally:
        if dask is not None:
            dask.close()
    rows = store.table()
    write_table(out / "runs.csv", rows, COLUMNS)
    summary = summarize(spec, rows, out)
    summary["timings_s"] = timings
    summary["executor"] = {"kind": executor, "workers": workers, "batch": batch, "threads": threads}
    from casroll.base.files import write_json

    write_json(out / "summary.json", summary)
    (out / "summary.txt").write_text(summary_text(summary) + "\n")
    files = [out / "runs.csv", out / "summary.json", out / "summary.txt"]
    if figures:
        files += write_figures(spec, rows, out)
    timings["total_s"] = time.perf_counter() - tic
    return SweepResult(out, rows, summary, files, timings)


def rerun(spec: SweepSpec, index: int, out: str | Path | None = None, trace: bool = True):
    """Run ``index`` of ``spec`` alone (the same compiled loop): its table row, and with
    ``trace`` its state and applied torques at every step (for inspection).

    Returns ``(row, trace_dict or None)``.
    """
    if not 0 <= index < spec.runs:
        raise SweepError(f"--run {index}: the sweep has runs 0..{spec.runs - 1}")
    setup = Setup(spec, Path(out) if out is not None else None)
    lib = setup.loop.compile()
    ctx = setup.context(lib)
    row, ri = _prepare_row(setup, Sampler(spec), index)
    if ri is not None:
        row.update(evaluate(ctx, [ri])[0])
    row = _finish(row, spec)
    tr = None
    if trace and ri is not None:
        tr = setup.loop.trace(ctx, ri)
    return row, tr
