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

Results folders (:mod:`casroll.io.folders`): without ``--out`` each run gets a new unique
folder under ``<tmp>/casroll-runs``; ``--out DIR`` must be new or empty (a folder that
holds files is refused). ``summary.json`` is written last; until then the folder holds
the marker ``INCOMPLETE``.

Exit status (:func:`exit_status`, the one place that maps errors to statuses): 0 success;
2 bad input -- configuration, files, folders, a plan for another model -- and then
nothing is written; 1 a failed computation (what was finished is kept, marked
``INCOMPLETE``) or a failed write (disk full: the run's files are removed); 130
interrupted (Ctrl-C), 143 terminated (SIGTERM), the run's files removed. Errors are one
line on stderr, ``casroll: error: ...``; ``-v`` adds the traceback.

The subcommands themselves (:class:`Command`, :data:`COMMANDS`, one ``_cmd_x`` each) are
in :mod:`casroll.cli.commands`; this module is the driver.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import logging
import os
import re
import shlex
import signal
import sys
import threading
import traceback
from collections.abc import Iterator
from pathlib import Path

from casroll.base import interrupts
from casroll.base.files import InputError
from casroll.base.interrupts import Terminated
from casroll.base.progress import Steps, setup_logging
from casroll.base.version import __version__
from casroll.cli.commands import COMMANDS, Command, Context, command_summary
from casroll.io.folders import ResultsFolder, default_base
from casroll.scenario.config import ConfigError, load_config

__all__ = ["COMMANDS", "Command", "Context", "exit_status", "main"]

log = logging.getLogger("casroll.cli.driver")

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_TERMINATED = 0, 1, 2, 130, 143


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


def _casadi_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("casadi")
    except PackageNotFoundError:  # pragma: no cover - casadi is a core dependency
        return "not installed"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="casroll",
        description="Two-arm manipulation through 3-D rolling contacts (Sarkar, Yun & Kumar).",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--version",
        action="version",
        version=(
            f"casroll {__version__} (casadi {_casadi_version()}, Python {sys.version.split()[0]})"
        ),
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
def _signals() -> Iterator[None]:
    """Record SIGINT/SIGTERM while a run works (in :mod:`casroll.base.interrupts`) and
    raise, to stop it -- in the main thread only; the previous handlers come back
    afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_int(signum, frame):
        interrupts.note(signum)
        raise KeyboardInterrupt

    def on_term(signum, frame):
        interrupts.note(signum)
        raise Terminated

    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    interrupts.clear()
    signal.signal(signal.SIGINT, on_int)
    signal.signal(signal.SIGTERM, on_term)
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)
        interrupts.clear()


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
def _fail(err: BaseException, args, folder: ResultsFolder | None) -> int:
    """Report ``err`` (one line), clean up the results folder; returns the exit status."""
    code, message = exit_status(err, interrupts.pending(), folder.path if folder else None)
    if folder is not None:
        if code == EXIT_FAILED and not isinstance(err, OSError):
            folder.mark_failed(message)
            kept = [p for p in folder.path.iterdir() if p != folder.marker]
            if kept:
                message += f" (finished results kept in {folder.path}, marked INCOMPLETE)"
            else:  # the job writes at its end: say so rather than promise results
                message += (
                    f" (no results were finished: {folder.path} holds only the marker "
                    f"INCOMPLETE, which says why)"
                )
        else:
            folder.discard()
            if code != EXIT_BAD_INPUT:
                message += f"; removed the unfinished results {folder.path}"
    if args.verbose and code not in (EXIT_INTERRUPTED, EXIT_TERMINATED):
        traceback.print_exception(err, file=sys.stderr)
    _error(message)
    return code


def _run(cmd: Command, args, steps: Steps) -> int:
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
        # A signal whose exception a library swallowed (a C call that checks for signals and
        # clears the error) still stops the run: it was seen, so the run is not finished.
        interrupts.check()
        if folder is not None:
            folder.finish(summary if summary is not None else command_summary(ctx))
            log.info("results in %s", folder.path)
        output = ctx.output if ctx.output is not None else (str(folder.path) if folder else "")
    except (Exception, KeyboardInterrupt, Terminated) as err:
        while True:  # a second Ctrl-C before the handlers are off must not skip the cleanup
            try:
                with _no_interrupts():
                    return _fail(err, args, folder)
            except (KeyboardInterrupt, Terminated) as again:
                sig = signal.SIGTERM if isinstance(again, Terminated) else signal.SIGINT
                interrupts.note(sig)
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
        with _signals():
            return _run(cmd, args, steps)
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
