"""First use: what a command will compile later is built in a second process meanwhile.

A command compiles each library the first time it needs it, one after the other (the
paper's task simulators, the planner's per-interval functions and read-out, the tracker on
the plant with a model error, the MPC's step ...), and each compile leaves a core idle on a
2-core machine while the command's own Python (a simulation, the figures, an animation)
leaves the other one idle. :func:`prebuild` starts one worker process (``spawn``) that
builds the libraries the command needs *later* (:data:`JOBS`), in the order the command
needs them, into the same per-user cache, while the command runs on. The worker builds
through the very functions the command calls (:func:`casroll.cli.jobs.task_simulator`,
:func:`ocp.jobs.grasp_planner`, :func:`ocp.jobs.compare_simulator`,
:func:`ocp.robustness.prepare_scenario`), so it makes the same Functions and the same cache
keys; when the command reaches a library the worker is compiling, it waits on that
library's lock (:func:`casroll.codegen.compiler.locked`) and then loads it, as it loads any
cached library. Nothing changes in what is computed.

The worker logs every cold build with its measured time (``prebuild:`` lines: generating,
compiling wall, compiler CPU) and one closing line with its own wall and CPU time. A
worker that fails logs a warning and the command builds what is missing itself. Once a
command's libraries are all built, a marker in the cache (``prebuilt/<command>-<key>.json``,
the key a hash of the configuration and the versions) skips the worker on later runs
(starting it costs a few seconds of CPU even on a warm cache: it builds the symbolic
models to find the keys). ``CASROLL_PREBUILD=0`` turns it off.

Measured (docs/first_use.md): ``casroll demo`` and ``casroll mpc`` from an empty cache.
"""

from __future__ import annotations

import contextlib
import json
import logging
import multiprocessing
import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import casadi as ca

from casroll.base.version import __version__
from casroll.codegen.manifest import canonical, sha256
from casroll.codegen.paths import cache_root

__all__ = ["ENV", "JOBS", "JOIN_S", "build", "marker_path", "prebuild"]

log = logging.getLogger(__name__)

#: The environment variable that turns the worker off (``0``).
ENV = "CASROLL_PREBUILD"

#: What each command's worker builds: ``(kind, argument)``. The command builds its first
#: library itself (the worker would start later than it). The demo's worker builds in the
#: order the command needs them (it is done long before the command needs the last one);
#: ``casroll mpc``'s builds the longest first (the controllers' law, the MPC's compiled
#: period -- the largest single build -- and its force maps, then the re-planner's
#: window), while the command compiles the planner's functions and then the true plant
#: itself (the worker's last part, loaded from the cache by then).
JOBS: dict[str, tuple[tuple[str, str], ...]] = {
    "demo": (("task", "grasp_adaptation"), ("planner", ""), ("compare", "")),
    "mpc": (("scenario", "controllers,window,plant"),),
}

#: Seconds the command waits for a worker still running when the command is done (it
#: writes its marker then); after that it is stopped.
JOIN_S = 30.0


def marker_path(cfg: dict, command: str) -> Path:
    """The marker that says ``command``'s libraries under ``cfg`` are built."""
    key = {
        "command": command,
        "jobs": JOBS.get(command, ()),
        "config": cfg,
        "casroll": __version__,
        "casadi": ca.__version__,
    }
    digest = sha256(canonical(key))[:16]
    return cache_root() / "prebuilt" / f"{command}-{digest}.json"


def build(cfg: dict, kind: str, arg: str) -> None:
    """Build (or load) the compiled libraries of one job of :data:`JOBS`."""
    if kind == "task":
        from casroll.cli.jobs import task_simulator

        task_simulator(cfg, arg)[3].uses_compiled_code  # noqa: B018 - builds the library
    elif kind == "planner":
        from casroll.ocp.jobs import grasp_planner

        planner = grasp_planner(cfg)
        planner.setup()
        planner.readout  # noqa: B018
    elif kind == "compare":
        from casroll.ocp.jobs import compare_simulator

        compare_simulator(cfg)[3].uses_compiled_code  # noqa: B018
    elif kind == "scenario":
        from casroll.ocp.jobs_mpc import prepare_job
        from casroll.ocp.robustness import PREPARE_PARTS

        prepare_job(cfg, tuple(arg.split(",")) if arg else PREPARE_PARTS)
    else:
        raise ValueError(f"prebuild: unknown job {kind!r}")


def _tag(record: logging.LogRecord) -> bool:
    """Mark the worker's log lines (``prebuild: ...``)."""
    record.msg = f"prebuild: {record.msg}"
    return True


def _terminate(signum, frame):  # the command stopped us: stop the compilers too
    raise KeyboardInterrupt


def _worker(cfg: dict, command: str, level: int, marker: str) -> None:
    signal.signal(signal.SIGTERM, _terminate)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C: the command stops us
    from casroll.base.progress import setup_logging

    setup_logging(quiet=level >= logging.WARNING, verbose=level <= logging.DEBUG)
    for name in ("casroll", "ocp"):
        for handler in logging.getLogger(name).handlers:
            handler.addFilter(_tag)
    tic, cpu0 = time.perf_counter(), _cpu()
    failed = False
    try:
        for kind, arg in JOBS[command]:
            try:
                build(cfg, kind, arg)
            except KeyboardInterrupt:
                raise
            except Exception as err:  # the command builds it itself
                failed = True
                what = f"{kind} {arg}".strip()
                log.warning("%s failed (%s); the command builds it itself", what, err)
    except KeyboardInterrupt:
        return
    wall, cpu = time.perf_counter() - tic, _cpu() - cpu0
    log.info(
        "the libraries of casroll %s ready after %.1f s (%.1f s CPU in this worker "
        "and its compilers)",
        command,
        wall,
        cpu,
    )
    if not failed:
        with contextlib.suppress(OSError):
            path = Path(marker)
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(json.dumps({"command": command, "wall_s": wall, "cpu_s": cpu}))
            os.replace(tmp, path)


def _cpu() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


@contextlib.contextmanager
def prebuild(cfg: dict, command: str) -> Iterator[multiprocessing.process.BaseProcess | None]:
    """Run the block with ``command``'s later libraries built by a worker meanwhile
    (module docstring). Yields the worker process, or None when there is nothing to
    build (no jobs, the marker present, ``CASROLL_PREBUILD=0``). On leaving the block the
    worker gets :data:`JOIN_S` s to finish (when the block ended normally), then is
    stopped (its compilers killed, nothing half-built left in the cache)."""
    jobs = JOBS.get(command)
    if not jobs or os.environ.get(ENV, "1").strip() == "0":
        yield None
        return
    marker = marker_path(cfg, command)
    if marker.is_file():
        yield None
        return
    level = min(logging.getLogger(n).getEffectiveLevel() for n in ("casroll", "ocp"))
    ctx = multiprocessing.get_context("spawn")
    proc = ctx.Process(
        target=_worker, args=(cfg, command, level, str(marker)), name="casroll-prebuild"
    )
    proc.daemon = True
    proc.start()
    log.info(
        "first use: building what casroll %s needs later in a second process (pid %d)",
        command,
        proc.pid,
    )
    ok = False
    try:
        yield proc
        ok = True
    finally:
        if proc.is_alive():
            proc.join(JOIN_S if ok else 0.0)
        if proc.is_alive():
            proc.terminate()
            proc.join(10.0)
        if proc.is_alive():
            proc.kill()
            proc.join()
