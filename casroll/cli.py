"""The ``casroll`` console script: the user's jobs from the shell. No physics here.

Subcommands::

    casroll demo                 both paper tasks + a plan -> track comparison (main job)
    casroll simulate TASK        centering | grasp_adaptation
    casroll codegen              generate + compile the controller (reports cache hits)
    casroll plan                 solve the grasp-adaptation plan (IPOPT)
    casroll compare PLAN.npz     track a saved plan with model error, compare loci
    casroll crosscheck RUN.npz   replay a run or plan in MuJoCo and compare (casroll[mujoco])
    casroll export RUN.npz       a run or plan as CSV and JSON (names, units)
    casroll sweep SWEEP.toml     a robustness sweep (local processes, or --dask ADDRESS)
    casroll mpc                  tracker / integral action / MPC + re-planning under model error
    casroll bench                a quick timing table of the controller paths

Common options: ``--config FILE.toml``, ``--set section.key=value`` (repeatable),
``--out DIR``, ``-q/--quiet``, ``-v/--verbose``.

Results folders (:mod:`casroll.results`): without ``--out`` each run gets a new unique
folder under ``<tmp>/casroll-runs``; ``--out DIR`` must be new or empty (a folder that
holds files is refused). ``summary.json`` is written last; until then the folder holds
the marker ``INCOMPLETE``.

Exit status (:func:`exit_status`, the one place that maps errors to statuses): 0 success;
2 bad input -- configuration, files, folders, a plan for another model -- and then
nothing is written; 1 a failed computation (what was finished is kept, marked
``INCOMPLETE``) or a failed write (disk full: the run's files are removed); 130
interrupted (Ctrl-C), 143 terminated (SIGTERM), the run's files removed. Errors are one
line on stderr, ``casroll: error: ...``; ``-v`` adds the traceback.

Adding a subcommand: write ``_cmd_x(ctx) -> dict | None`` (the summary written to
``summary.json``; ``None`` for commands without a results folder), optionally a
``prepare`` that reads and checks the inputs before any folder is made, and add a
:class:`Command` to :data:`COMMANDS`.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import json
import logging
import os
import re
import shlex
import signal
import sys
import threading
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from casroll.config import ConfigError, load_config
from casroll.files import InputError
from casroll.progress import Steps, setup_logging
from casroll.results import ResultsFolder, default_base

__all__ = ["COMMANDS", "Command", "Context", "exit_status", "main"]

log = logging.getLogger("casroll.cli")

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_TERMINATED = 0, 1, 2, 130, 143


class Terminated(BaseException):
    """SIGTERM arrived (raised by the CLI's handler, like KeyboardInterrupt for SIGINT)."""


# ====================================================================== commands
@dataclass
class Context:
    """What a command gets: arguments, configuration, progress, its results folder (if
    any), the inputs its ``prepare`` returned, and ``output``, the line printed on
    success (default: the results folder)."""

    args: argparse.Namespace
    cfg: dict
    steps: Steps
    out: Path | None = None
    inputs: Any = None
    output: str | None = None


@dataclass(frozen=True)
class Command:
    """One subcommand.

    ``run(ctx)`` does the work and returns the summary (written as ``summary.json``,
    last) or ``None``; ``prepare(args, cfg)`` reads and checks the inputs before any
    results folder exists (raise ``ConfigError``/``InputError`` for bad input);
    ``arguments(parser)`` adds the command's own options; ``results`` says whether the
    command gets a results folder (``--out``); ``config=False`` leaves ``--config`` and
    ``--set`` to the command (``ctx.cfg`` is then empty).
    """

    name: str
    help: str
    run: Callable[[Context], dict | None]
    arguments: Callable[[argparse.ArgumentParser], None] | None = None
    prepare: Callable[[argparse.Namespace, dict], Any] | None = None
    results: bool = True
    config: bool = True
    out_help: str = field(default="")


def _summary(ctx: Context, **parts) -> dict:
    return {"config": ctx.cfg, **parts, "timings_s": ctx.steps.timings}


def _prepare_viewer(args, cfg) -> None:
    """``--viewer html`` needs casroll[viewer]: a missing extra is bad input (exit 2)."""
    if getattr(args, "viewer", None) is not None:
        from casroll.viewer import require_meshcat

        require_meshcat()


def _viewer(ctx: Context, files: list[Path]) -> None:
    """``--viewer html``: a 3-D HTML animation beside each recording."""
    if getattr(ctx.args, "viewer", None) is None:
        return
    from casroll.config import build_system
    from casroll.recording import load_recording
    from casroll.viewer import write_html

    for path in files:
        write_html(build_system(ctx.cfg), load_recording(path), path.with_name(f"{path.stem}_3d"))


def _cmd_simulate(ctx: Context) -> dict:
    from casroll.jobs import simulate_task

    a = ctx.args
    s = simulate_task(
        ctx.cfg, a.task, ctx.out, ctx.steps, figures=not a.no_figures, animation=a.animation
    )
    _viewer(ctx, [ctx.out / f"{a.task}.npz"])
    return _summary(ctx, **{a.task: s})


def _cmd_demo(ctx: Context) -> dict:
    from casroll.jobs import TASKS, simulate_task
    from casroll.ocp.jobs import plan_track_compare

    parts = {
        name: simulate_task(
            ctx.cfg, name, ctx.out, ctx.steps, figures=True, animation=not ctx.args.no_animation
        )
        for name in TASKS
    }
    parts["plan_track_compare"] = plan_track_compare(ctx.cfg, ctx.out, ctx.steps)
    _viewer(ctx, [ctx.out / f"{name}.npz" for name in TASKS] + [ctx.out / "tracked.npz"])
    return _summary(ctx, **parts)


def _cmd_codegen(ctx: Context) -> None:
    from casroll.jobs_codegen import codegen_job

    out = Path(ctx.args.out) if ctx.args.out is not None else None
    info = codegen_job(ctx.cfg, out, ctx.steps)
    log.info("%s", info)
    ctx.output = info.get("library", "")
    return None


def _cmd_plan(ctx: Context) -> dict:
    from casroll.ocp.jobs import plan_job

    path = plan_job(ctx.cfg, ctx.out, ctx.steps)
    ctx.output = str(path)
    plan = json.loads((ctx.out / "plan_summary.json").read_text())
    return _summary(ctx, plan={"file": path.name, **plan})


def _prepare_compare(args, cfg) -> Any:
    from casroll.ocp.jobs import load_plan_for, planning_model

    _prepare_viewer(args, cfg)
    model = planning_model(cfg)
    plan, _ = load_plan_for(Path(args.plan), model, args.allow_model_mismatch, warn=False)
    return plan


def _cmd_compare(ctx: Context) -> dict:
    from casroll.ocp.jobs import compare_job

    s = compare_job(ctx.cfg, ctx.inputs, ctx.out, ctx.steps, ctx.args.allow_model_mismatch)
    s["plan"] = str(ctx.args.plan)
    _viewer(ctx, [ctx.out / "tracked.npz"])
    return _summary(ctx, compare=s)


def _prepare_crosscheck(args, cfg) -> Any:
    from casroll.crosscheck.job import prepare

    return prepare(cfg, Path(args.recording))  # missing extra, bad file, other model: 2


def _cmd_crosscheck(ctx: Context) -> dict:
    """Exit 1 (report kept, marked INCOMPLETE) when MuJoCo diverged or is off target."""
    from casroll.crosscheck.job import crosscheck_job

    a = ctx.args
    s = crosscheck_job(ctx.cfg, Path(a.recording), ctx.out, ctx.steps, prepared=ctx.inputs)
    return _summary(ctx, crosscheck={"status": s["status"], "verdict": s["verdict"]})


def _prepare_export(args, cfg) -> Any:
    from casroll.config import build_system
    from casroll.recording import check_model, load_recording

    rec = load_recording(args.recording)
    system = build_system(cfg, object_mass=rec.object_mass if rec.kind == "plan" else None)
    check_model(rec, system)
    return system, rec


def _cmd_export(ctx: Context) -> dict:
    from casroll.export import export

    files = export(*ctx.inputs, ctx.out)
    return _summary(ctx, export={"files": [p.name for p in files]})


def _cmd_bench(ctx: Context) -> None:
    from casroll.jobs_codegen import bench_table

    ctx.output = bench_table(ctx.cfg, ctx.steps)
    return None


def _prepare_mpc(args, cfg) -> Any:
    from casroll.ocp.jobs_mpc import scenario_from_config

    return scenario_from_config(cfg)  # ConfigError (exit 2) before any folder exists


def _cmd_mpc(ctx: Context) -> dict:
    from casroll.ocp.jobs_mpc import mpc_job

    return _summary(ctx, mpc=mpc_job(ctx.cfg, ctx.out, ctx.steps))


def _cmd_sweep(ctx: Context) -> None:
    """A sweep keeps its own folder: resumable with the same ``--out``; another sweep's
    folder is refused (``casroll.sweep.store``). Without ``--out``: a new unique folder."""
    from casroll.sweep.job import sweep_job

    a = ctx.args
    fresh = a.out is None
    out = ResultsFolder.fresh_path("sweep") if fresh else Path(a.out)
    try:
        sweep_job(
            a.sweep,
            out,
            a.config,
            a.overrides,
            a.dask,
            a.workers,
            a.run,
            not a.no_figures,
            ctx.steps.console if ctx.steps.enabled else None,
        )
    except KeyboardInterrupt:
        if fresh and not any(out.iterdir()):
            out.rmdir()
            raise
        raise KeyboardInterrupt(
            f"finished runs are kept in {out}; resume with the same command and --out {out}"
        ) from None
    except BaseException:
        if fresh and out.is_dir() and not any(out.iterdir()):
            out.rmdir()  # bad input: nothing written
        raise
    ctx.output = str(out)
    return None


def _args_sweep(p):
    p.add_argument("sweep", metavar="SWEEP.toml", help="the sweep declaration")
    p.add_argument("--dask", metavar="ADDRESS", help="tcp://host:8786, or 'local' (LocalCluster)")
    p.add_argument("--workers", type=int, help="processes (1: serial in this process)")
    p.add_argument("--run", type=int, metavar="K", help="re-run run K alone (row + trajectory)")
    p.add_argument("--no-figures", action="store_true")


def _args_viewer(p):
    p.add_argument(
        "--viewer", choices=["html"], help="also write a 3-D HTML animation (casroll[viewer])"
    )


def _args_recording(p):
    p.add_argument("recording", help="a run .npz ('casroll simulate') or a plan .npz")


def _args_demo(p):
    p.add_argument("--no-animation", action="store_true", help="skip the GIF animations")
    _args_viewer(p)


def _args_simulate(p):
    p.add_argument("task", choices=["centering", "grasp_adaptation"])
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--animation", action="store_true", help="also write a GIF animation")
    _args_viewer(p)


def _args_compare(p):
    p.add_argument("plan", help="a plan .npz written by 'casroll plan'")
    _args_viewer(p)
    p.add_argument(
        "--allow-model-mismatch",
        action="store_true",
        help="track a plan made for another model on purpose (the differences are "
        "listed in the summary); without it such a plan is refused (exit status 2)",
    )


COMMANDS: list[Command] = [
    Command(
        "demo",
        "the main job: both paper tasks + a plan",
        _cmd_demo,
        _args_demo,
        prepare=_prepare_viewer,
    ),
    Command(
        "simulate",
        "simulate one paper task",
        _cmd_simulate,
        _args_simulate,
        prepare=_prepare_viewer,
    ),
    Command(
        "codegen",
        "generate and compile the controller",
        _cmd_codegen,
        results=False,
        out_help="output folder of the generated code (a cache: reused when it matches)",
    ),
    Command("plan", "plan a grasp adaptation (IPOPT)", _cmd_plan),
    Command(
        "compare",
        "track a saved plan and compare",
        _cmd_compare,
        _args_compare,
        prepare=_prepare_compare,
    ),
    Command(
        "crosscheck",
        "replay a run or plan in MuJoCo and compare",
        _cmd_crosscheck,
        _args_recording,
        prepare=_prepare_crosscheck,
    ),
    Command(
        "export",
        "a run or plan as CSV and JSON",
        _cmd_export,
        _args_recording,
        prepare=_prepare_export,
    ),
    Command(
        "sweep",
        "robustness sweep of the closed loop",
        _cmd_sweep,
        _args_sweep,
        results=False,  # its own resumable folder (casroll.sweep.store)
        config=False,  # validates its own file, --config and --set (sweep tables too)
        out_help="sweep folder: a new one, or the same sweep's to resume (default: new)",
    ),
    Command("bench", "timing table of the controller paths", _cmd_bench, results=False),
    Command(
        "mpc",
        "robustness scenario: tracker, +integral, MPC + re-planning",
        _cmd_mpc,
        prepare=_prepare_mpc,
    ),
]

_EPILOG = f"""\
results: without --out each run writes to a new folder under {default_base()}
(printed at the end); --out DIR must be a new or empty folder (one that holds files is
refused). summary.json is written last; while the run works the folder holds the marker
file INCOMPLETE.

exit status: 0 done; 2 bad input (configuration, files, folders, a plan for another
model: nothing is written); 1 failed computation (finished results kept, marked
INCOMPLETE) or failed write (the run's files removed); 130 interrupted (Ctrl-C) and
143 terminated (SIGTERM), the run's files removed. Details: docs/bad_input_cli.md.
"""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="casroll",
        description="Two-arm manipulation through 3-D rolling contacts (Sarkar, Yun & Kumar).",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for cmd in COMMANDS:
        common = argparse.ArgumentParser(add_help=False)
        common.add_argument("--config", metavar="FILE", help="TOML configuration file")
        common.add_argument(
            "--set",
            dest="overrides",
            action="append",
            default=[],
            metavar="SECTION.KEY=VALUE",
            help="override one configuration value",
        )
        common.add_argument(
            "--out",
            metavar="DIR",
            help=cmd.out_help
            or (
                "results folder: new or empty (default: a new folder under the temp dir)"
                if cmd.results
                else "output folder"
            ),
        )
        talk = common.add_mutually_exclusive_group()
        talk.add_argument("-q", "--quiet", action="store_true", help="warnings and errors only")
        talk.add_argument("-v", "--verbose", action="store_true", help="debug logging, tracebacks")
        sp = sub.add_parser(
            cmd.name,
            parents=[common],
            help=cmd.help,
            epilog=_EPILOG if cmd.results else None,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        if cmd.arguments is not None:
            cmd.arguments(sp)
    return p


# ====================================================================== errors
_CASADI_WHERE = re.compile(r"(\.\.\./)?casadi/\S+\.(cpp|hpp):\d+:\s*")


def _one_line(text: str, limit: int = 600) -> str:
    """``text`` on one line: CasADi's source locations dropped, whitespace collapsed."""
    text = _CASADI_WHERE.sub("", str(text))
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _os_message(err: OSError, folder: Path | None) -> str:
    what = err.strerror or str(err)
    where = err.filename if err.filename is not None else folder
    writing = err.errno in (errno.ENOSPC, errno.EROFS, errno.EDQUOT, errno.EFBIG)
    if where is None:
        return f"{'write' if writing else 'input/output'} error: {what}"
    return f"cannot {'write' if writing else 'read or write'} {where}: {what}"


def exit_status(
    err: BaseException, signalled: int | None = None, folder: Path | None = None
) -> tuple[int, str]:
    """The exit status and one-line message for an exception that ended a run.

    ``signalled`` is the signal the CLI saw during the run (SIGINT, SIGTERM), if any: a
    library that turned the interruption into some other error (CasADi does) still
    exits as interrupted. ``folder`` (the results folder) names where a write failed
    when the error does not say.
    """
    if signalled == signal.SIGTERM or isinstance(err, Terminated):
        return EXIT_TERMINATED, "terminated (SIGTERM)"
    if signalled == signal.SIGINT or isinstance(err, KeyboardInterrupt):
        said = _one_line(err) if isinstance(err, KeyboardInterrupt) and err.args else ""
        return EXIT_INTERRUPTED, "interrupted (Ctrl-C)" + (f": {said}" if said else "")
    if isinstance(err, (ConfigError, InputError)):
        return EXIT_BAD_INPUT, _one_line(err)
    if isinstance(err, OSError):
        return EXIT_FAILED, _one_line(_os_message(err, folder))
    if isinstance(err, MemoryError):
        return EXIT_FAILED, "out of memory (try a smaller problem: simulate.T, plan.N)"
    if isinstance(err, (ValueError, RuntimeError, ArithmeticError)):  # includes PlanError
        return EXIT_FAILED, _one_line(err)
    return EXIT_FAILED, _one_line(
        f"internal error, please report it: {type(err).__name__}: {err} "
        f"(run with -v for the traceback)"
    )


@contextlib.contextmanager
def _signals() -> Iterator[dict]:
    """Record SIGINT/SIGTERM while a run works (and raise, to stop it) -- in the main
    thread only; the previous handlers come back afterwards."""
    seen: dict = {"signal": None}
    if threading.current_thread() is not threading.main_thread():
        yield seen
        return

    def on_int(signum, frame):
        seen["signal"] = seen["signal"] or signum
        raise KeyboardInterrupt

    def on_term(signum, frame):
        seen["signal"] = seen["signal"] or signum
        raise Terminated

    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    signal.signal(signal.SIGINT, on_int)
    signal.signal(signal.SIGTERM, on_term)
    try:
        yield seen
    finally:
        for s, h in old.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)


@contextlib.contextmanager
def _no_interrupts() -> Iterator[None]:
    """Hold SIGINT/SIGTERM off while a failed run cleans up (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    for s in old:
        signal.signal(s, signal.SIG_IGN)
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)


def _print_stdout(text: str) -> None:
    try:
        print(text, flush=True)
    except BrokenPipeError:  # e.g. `casroll ... | head -c0`: nobody reads; not an error
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())


def _error(message: str) -> None:
    print(f"casroll: error: {message}", file=sys.stderr, flush=True)


# ====================================================================== main
def _fail(err: BaseException, args, folder: ResultsFolder | None, seen: dict) -> int:
    """Report ``err`` (one line), clean up the results folder; returns the exit status."""
    code, message = exit_status(err, seen["signal"], folder.path if folder else None)
    if folder is not None:
        if code == EXIT_FAILED and not isinstance(err, OSError):
            folder.mark_failed(message)
            message += f" (finished results kept in {folder.path}, marked INCOMPLETE)"
        else:
            folder.discard()
            if code != EXIT_BAD_INPUT:
                message += f"; removed the unfinished results {folder.path}"
    if args.verbose and code not in (EXIT_INTERRUPTED, EXIT_TERMINATED):
        traceback.print_exception(err, file=sys.stderr)
    _error(message)
    return code


def _run(cmd: Command, args, steps: Steps, seen: dict) -> int:
    folder: ResultsFolder | None = None
    try:
        cfg = load_config(args.config, args.overrides) if cmd.config else {}
        inputs = cmd.prepare(args, cfg) if cmd.prepare is not None else None
        if cmd.results:
            line = shlex.join(["casroll", *args.argv])
            folder = (
                ResultsFolder.new(cmd.name, command_line=line)
                if args.out is None
                else ResultsFolder.claim(args.out, cmd.name, line)
            )
        ctx = Context(args, cfg, steps, folder.path if folder else None, inputs)
        summary = cmd.run(ctx)
        if folder is not None:
            folder.finish(summary if summary is not None else _summary(ctx))
            log.info("results in %s", folder.path)
        output = ctx.output if ctx.output is not None else (str(folder.path) if folder else "")
    except (Exception, KeyboardInterrupt, Terminated) as err:
        while True:  # a second Ctrl-C before the handlers are off must not skip the cleanup
            try:
                with _no_interrupts():
                    return _fail(err, args, folder, seen)
            except (KeyboardInterrupt, Terminated) as again:
                sig = signal.SIGTERM if isinstance(again, Terminated) else signal.SIGINT
                seen["signal"] = seen["signal"] or sig
    if output:
        _print_stdout(output)
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    args = _parser().parse_args(argv)
    args.argv = argv
    cmd = next(c for c in COMMANDS if c.name == args.command)
    saved = {
        name: (lg.handlers[:], lg.level, lg.propagate)
        for name in ("casroll", "ocp")
        for lg in [logging.getLogger(name)]
    }
    console = setup_logging(args.quiet, args.verbose)
    steps = Steps(console=console, enabled=not args.quiet)
    try:
        with _signals() as seen:
            return _run(cmd, args, steps, seen)
    except KeyboardInterrupt:  # between the handlers' install and the run (rare)
        _error("interrupted (Ctrl-C)")
        return EXIT_INTERRUPTED
    finally:
        # Leave logging as it was (main() may be called from Python, e.g. by tests).
        for name, (handlers, level, propagate) in saved.items():
            lg = logging.getLogger(name)
            lg.handlers[:] = handlers
            lg.setLevel(level)
            lg.propagate = propagate


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
