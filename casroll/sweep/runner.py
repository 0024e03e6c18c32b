"""Running a sweep: serial, local processes or a Dask cluster, one code path.

``run_sweep(spec, out)`` first checks everything it can before it writes anything: the
executor's address (its syntax, then whether a Dask scheduler answers there, with a
timeout), the task (a plan file must be a plan for the sweep's model), and it compiles the
closed loop once (content-keyed cache; a cache folder that cannot be written is named with
its variable). Only then does it claim the results folder (:class:`~casroll.sweep.store.Store`:
locked, refused when it holds anything else) and run: it draws the pending runs' inputs in
this process batch by batch, as the workers take them (never the whole list at once),
keeps each finished batch on disk atomically and finally writes ``runs.csv``,
``summary.json``/``summary.txt`` and the figures. A sweep that stops before its first run
is on disk leaves the folder as it found it; one that stops later (Ctrl-C, a worker that
died) keeps its finished runs, and the same call resumes it.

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
import re
import shutil
import socket
import struct
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from casroll.sweep.loop import METRICS
from casroll.sweep.report import classify, summarize, summary_text, write_figures
from casroll.sweep.runs import DECOUPLING, Context, RunInput, Setup, evaluate
from casroll.sweep.sampling import Sampler
from casroll.sweep.spec import PARAMETERS, SweepError, SweepSpec
from casroll.sweep.store import Store, check_folder, write_table

__all__ = [
    "COLUMNS",
    "CONNECT_TIMEOUT_S",
    "SweepResult",
    "SweepRunError",
    "check_executor",
    "rerun",
    "run_sweep",
]

log = logging.getLogger("casroll.sweep")

#: The columns of a sweep's table ``runs.csv``, in order.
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
class SweepRunError(RuntimeError):
    """The sweep stopped after it started (a worker died, the cluster failed): exit status
    1; the finished runs are kept and the same call resumes."""


#: Seconds to wait for a Dask scheduler to connect and answer its handshake.
CONNECT_TIMEOUT_S = 10.0
#: Protocols a Dask scheduler address may use (``host:port`` alone is tcp).
_PROTOCOLS = ("tcp", "tls", "ws", "wss")
_ADDRESS = re.compile(r"^(?:(?P<proto>[A-Za-z][A-Za-z0-9+.-]*)://)?(?P<rest>.*)$")


def check_executor(executor: str) -> tuple[str, str, int] | None:
    """``None`` for ``"serial"``, ``"processes"`` and ``"local"``; else the Dask address
    as ``(protocol, host, port)``.

    Raises
    ------
    SweepError
        A malformed address (no host, no or a non-numeric port, an unknown protocol).
    """
    if executor in ("serial", "processes", "local"):
        return None
    eg = "use --dask local or --dask tcp://HOST:PORT (e.g. tcp://scheduler:8786)"
    m = _ADDRESS.match(str(executor).strip())
    proto, rest = (m["proto"] or "tcp").lower(), m["rest"]
    if proto not in _PROTOCOLS:
        raise SweepError(
            f"--dask {executor!r}: unknown protocol {proto + '://'!r} (a Dask scheduler "
            f"listens on {', '.join(p + '://' for p in _PROTOCOLS)}): {eg}"
        )
    if rest.startswith("["):  # [IPv6]:port
        host, _, port = rest[1:].partition("]")
        port = port[1:] if port.startswith(":") else ""
    else:
        host, _, port = rest.rpartition(":") if ":" in rest else (rest, "", "")
    if not host:
        raise SweepError(f"--dask {executor!r}: no scheduler host in the address: {eg}")
    if "/" in host or any(c.isspace() for c in host):
        raise SweepError(f"--dask {executor!r}: {host!r} is not a host name: {eg}")
    if not port.isdigit() or not 1 <= int(port) <= 65535:
        why = "no port" if not port else f"port {port!r} is not a number from 1 to 65535"
        raise SweepError(f"--dask {executor!r}: {why}: {eg}")
    return proto, host, int(port)


def _recv(sock: socket.socket, n: int, deadline: float) -> bytes:
    data = b""
    while len(data) < n:
        left = deadline - time.monotonic()
        if left <= 0:
            break
        sock.settimeout(left)
        try:
            chunk = sock.recv(n - len(data))
        except TimeoutError:
            break
        if not chunk:
            break
        data += chunk
    return data


def _probe_scheduler(address: str, host: str, port: int, timeout: float) -> None:
    """Check that a Dask scheduler answers at ``host:port`` (plain tcp) within ``timeout``
    seconds: it sends its handshake (an 8-byte frame length, then the frames) as soon as
    it accepts a connection, before the client says anything. A server that accepts and
    stays silent is asked for ``HTTP`` once, to name the usual mistake (the dashboard's
    port for the scheduler's).

    Raises
    ------
    SweepError
        Nothing listens there, the connection times out, or what answers is not a Dask
        scheduler.
    """
    start = "Start one ('dask scheduler', then 'dask worker ADDRESS') or use --dask local"
    try:
        sock = socket.create_connection((host, port), timeout=timeout)
    except TimeoutError:
        raise SweepError(
            f"cannot reach the Dask scheduler at {address!r}: no connection within "
            f"{timeout:g} s. {start}"
        ) from None
    except OSError as err:
        raise SweepError(
            f"cannot reach the Dask scheduler at {address!r}: {err.strerror or err}. {start}"
        ) from None
    with sock:
        head = _recv(sock, 8, time.monotonic() + timeout)
        http = head.startswith(b"HTTP/")
        if not head:
            try:
                sock.sendall(b"GET / HTTP/1.0\r\n\r\n")
                http = _recv(sock, 5, time.monotonic() + 2.0) == b"HTTP/"
            except OSError:
                http = False
        if http:
            raise SweepError(
                f"{address!r} is an HTTP server, not a Dask scheduler (the dashboard? It "
                f"listens on :8787 by default, the scheduler on :8786): give the "
                f"scheduler's address, e.g. tcp://{host}:8786"
            )
        if len(head) < 8:
            raise SweepError(
                f"{address!r} accepts connections but did not answer as a Dask scheduler "
                f"within {timeout:g} s (no handshake): is the address the scheduler's "
                f"(default port 8786)? {start}"
            )
        (n,) = struct.unpack("<Q", head)
        if not 0 < n < 1 << 26:  # a handshake is a few hundred bytes
            raise SweepError(
                f"{address!r} answered, but not as a Dask scheduler (a first frame of {n} "
                f"bytes): give the scheduler's address (default port 8786)"
            )


_CTX: Context | None = None


def _init_worker(ctx: Context) -> None:
    global _CTX
    _CTX = ctx
    logging.getLogger("casroll").setLevel(logging.WARNING)


def _evaluate_global(batch: list[RunInput], threads: int) -> list[dict]:
    assert _CTX is not None
    return evaluate(_CTX, batch, threads)


class _Serial:
    """Evaluates each batch when it is submitted, in this process."""

    def __init__(self, ctx):
        self.ctx = ctx

    def submit(self, batch, threads):
        f = cf.Future()
        f.set_result(evaluate(self.ctx, batch, threads))
        return f

    def wait(self, futures):
        return list(futures)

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

    def wait(self, futures):
        return cf.wait(futures, return_when=cf.FIRST_COMPLETED).done

    def close(self):
        self.pool.shutdown(wait=True, cancel_futures=True)


class _Dask:
    def __init__(self, address: str, workers: int, parsed: tuple[str, str, int] | None):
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
        if parsed is not None:
            proto, host, port = parsed
            if proto == "tcp":
                _probe_scheduler(address, host, port, CONNECT_TIMEOUT_S)
            else:  # the server waits for the client's TLS / websocket handshake
                try:
                    socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S).close()
                except OSError as err:
                    raise SweepError(
                        f"cannot reach the Dask scheduler at {address!r}: "
                        f"{err.strerror or err or 'timed out'}"
                    ) from None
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
                self.client = Client(address, timeout=f"{CONNECT_TIMEOUT_S:g}s")
        except (OSError, TimeoutError, ValueError, MemoryError) as err:
            if self.cluster is not None:
                self.cluster.close()
            raise SweepError(
                f"cannot reach the Dask scheduler at {address!r}: {type(err).__name__}: "
                f"{err}. Start one ('dask scheduler' and 'dask worker ADDRESS') or use "
                f"--dask local"
            ) from None
        self.ctx = None

    def start(self, ctx):
        self.ctx = self.client.scatter(ctx, broadcast=True)

    def submit(self, batch, threads):
        return self.client.submit(evaluate, self.ctx, batch, threads, pure=False)

    def wait(self, futures):
        from distributed import wait

        return wait(list(futures), return_when="FIRST_COMPLETED").done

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


def _compile(setup: Setup) -> Path:
    """The compiled loop; a cache folder that cannot be written is bad input that names
    the folder and the variable that moves it (the sweep always compiles into the
    per-user cache, :func:`casroll.codegen.paths.cache_root`)."""
    from casroll.base.files import UnwritableFolderError, writable_dir
    from casroll.codegen.errors import OutputDirError
    from casroll.codegen.paths import CACHE_ENV, cache_root

    try:
        return setup.loop.compile()
    except OutputDirError as err:
        root = cache_root()
        try:
            writable_dir(root / "functions")
            why = str(err)
        except UnwritableFolderError as e:
            why = str(e)
        now = os.environ.get(CACHE_ENV)
        where = f"{CACHE_ENV}={now}" if now else f"{CACHE_ENV} is not set: the default"
        raise SweepError(
            f"the sweep compiles its closed loop into the per-user cache {root} ({where}), "
            f"which cannot be written: {why.rstrip('.')}. Set {CACHE_ENV} to a writable "
            f"folder (e.g. {CACHE_ENV}=$HOME/.cache/casroll)"
        ) from None


def _batches(
    setup: Setup, sampler: Sampler, pending: list[int], batch: int, store: Store
) -> Iterator[tuple[dict, list[RunInput]]]:
    """The pending runs' inputs, ``batch`` runs at a time, drawn only when asked for (the
    driver never holds every run's inputs); runs whose inputs cannot be made are kept as
    ``error`` rows on the way."""
    good: list[tuple[dict, RunInput]] = []
    failed: list[dict] = []
    for k in pending:
        row, ri = _prepare_row(setup, sampler, k)
        if ri is None:
            failed.append(_finish(row, setup.spec))
            continue
        good.append((row, ri))
        if len(good) == batch:
            store.add(failed)
            failed = []
            yield {r["index"]: r for r, _ in good}, [ri for _, ri in good]
            good = []
    store.add(failed)
    if good:
        yield {r["index"]: r for r, _ in good}, [ri for _, ri in good]


def _worker_failure(err: BaseException, store: Store, total: int, out: Path) -> SweepRunError:
    if isinstance(err, cf.process.BrokenProcessPool):
        what = "a worker process died (killed, or out of memory)"
    else:
        what = f"the executor failed ({type(err).__name__}: {err})"
    n = len(store.rows)
    if n:
        return SweepRunError(
            f"{what} after {n} of {total} runs; the finished runs are kept in {out}: run the "
            f"same sweep with --out {out} to resume it"
        )
    return SweepRunError(f"{what} before any run finished; nothing was kept: run the sweep again")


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
        Bad input (a malformed or unreachable scheduler, a plan for another model, an
        unwritable compile cache, a results folder in use or of another sweep), before
        anything is written.
    SweepRunError
        A worker or the cluster failed: the finished runs are kept; the same call resumes.
    KeyboardInterrupt
        Interrupted: the finished runs are on disk; the same call resumes.
    """
    out = Path(out)
    ex = spec.execution
    workers = workers or ex["workers"] or _cpu_count()
    batch = batch or ex["batch"]
    threads = threads or ex["threads"]
    tic = time.perf_counter()
    parsed = check_executor(executor)
    check_folder(out, spec)  # a folder that will be refused: before compiling for nothing
    plan_dir = None
    if spec.task == "plan" and spec.plan is None:  # made here, moved in once claimed
        plan_dir = Path(tempfile.mkdtemp(prefix="casroll-sweep-plan-"))
    setup = Setup(spec, plan_dir)
    timings = {}
    dask = None
    try:
        setup.validate()
        if executor not in ("serial", "processes"):
            dask = _Dask(executor, workers, parsed)  # fail before compiling or writing
        t0 = time.perf_counter()
        lib = _compile(setup)
        timings["compile_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        ctx = setup.context(lib, serialized=setup.loop.run.serialize() if dask else None)
        timings["prepare_s"] = time.perf_counter() - t0
        store = Store(out, spec).open()
        try:
            if plan_dir is not None:
                for f in sorted(plan_dir.iterdir()):
                    store.adopt(f)
            args = (executor, workers, batch, threads, progress, on_part)
            rows = _run(spec, setup, ctx, store, out, dask, timings, *args)
            summary = summarize(spec, rows, out)
            summary["timings_s"] = timings
            summary["executor"] = {
                "kind": executor,
                "workers": workers,
                "batch": batch,
                "threads": threads,
            }
            from casroll.base.files import write_json

            write_json(out / "summary.json", summary)
            (out / "summary.txt").write_text(summary_text(summary) + "\n")
            files = [out / "runs.csv", out / "summary.json", out / "summary.txt"]
            if figures:
                files += write_figures(spec, rows, out)
        except BaseException:
            store.close(discard=True)
            raise
        store.close()
    finally:
        if dask is not None:
            dask.close()
        if plan_dir is not None:
            shutil.rmtree(plan_dir, ignore_errors=True)
    timings["total_s"] = time.perf_counter() - tic
    return SweepResult(out, rows, summary, files, timings)


def _run(
    spec: SweepSpec,
    setup: Setup,
    ctx: Context,
    store: Store,
    out: Path,
    dask: _Dask | None,
    timings: dict,
    executor: str,
    workers: int,
    batch: int,
    threads: int,
    progress,
    on_part: Callable[[int], None] | None,
) -> list[dict]:
    """The runs still missing from ``store``, at most ``2 workers`` batches in flight;
    returns the whole table (also written to ``runs.csv``)."""
    pending = store.pending(range(spec.runs))
    if len(store.rows):
        log.info("resuming %s: %d of %d runs already done", out, len(store.rows), spec.runs)
    t0 = time.perf_counter()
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
    window = 1 if isinstance(pool, _Serial) else 2 * workers
    todo = _batches(setup, Sampler(spec), pending, batch, store)
    inflight: dict = {}
    try:
        while True:
            while len(inflight) < window:
                nxt = next(todo, None)
                if nxt is None:
                    break
                base, runs = nxt
                try:  # a pool whose worker died refuses new work: the same message
                    inflight[pool.submit(runs, threads)] = base
                except cf.process.BrokenProcessPool as err:
                    raise _worker_failure(err, store, spec.runs, out) from None
            if not inflight:
                break
            for fut in pool.wait(inflight):
                base = inflight.pop(fut)
                try:
                    result = fut.result()
                except Exception as err:
                    raise _worker_failure(err, store, spec.runs, out) from None
                store.add([_finish({**base[r["index"]], **r}, spec) for r in result])
                if bar is not None:
                    n = len(store.rows)
                    rate = f"{100 * store.successes / n:.1f} %"
                    bar.update(task, completed=n, rate=rate)
                if on_part is not None:
                    on_part(len(store.rows))
    finally:
        if bar is not None:
            bar.stop()
        if pool is not dask:
            pool.close()
    timings["run_s"] = time.perf_counter() - t0
    rows = store.table()
    write_table(out / "runs.csv", rows, COLUMNS)
    return rows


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
