"""The ``casroll`` console script: the user's jobs from the shell. No physics here.

Subcommands::

    casroll demo                 both paper tasks + a plan -> track comparison (main job)
    casroll simulate TASK        centering | grasp_adaptation
    casroll codegen              generate + compile the controller (reports cache hits)
    casroll plan                 solve the grasp-adaptation plan (IPOPT)
    casroll compare PLAN.npz     track a saved plan with model error, compare loci
    casroll bench                a quick timing table of the controller paths
    casroll sweep SWEEP.toml     a robustness sweep (local processes, or --dask ADDRESS)
    casroll mpc                  tracker / integral action / MPC + re-planning under model error

Common options: ``--config FILE.toml``, ``--set section.key=value`` (repeatable),
``--out DIR`` (default: a new folder under the system temp dir, never the cwd),
``-q/--quiet``, ``-v/--verbose``. Exit status 0 on success, 2 on a bad configuration or
input (nothing is written then), 1 on a failed computation.
"""

from __future__ import annotations

import argparse
import logging
import sys
import tempfile
import time
from pathlib import Path

from casroll.config import ConfigError, load_config
from casroll.progress import Steps, setup_logging

__all__ = ["main"]

log = logging.getLogger("casroll.cli")


def _out_dir(args, command: str) -> Path:
    if args.out is not None:
        return Path(args.out)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return Path(tempfile.gettempdir()) / "casroll-runs" / f"{command}-{stamp}"


def _prepare_out(path: Path) -> Path:
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".write_test"
        probe.write_text("")
        probe.unlink()
    except OSError as err:
        raise ConfigError(
            f"cannot write to the results folder {path}: {err.strerror or err}. "
            f"Choose another with --out DIR."
        ) from None
    return path


def _cmd_simulate(args, cfg, steps) -> int:
    from casroll.jobs import simulate_task, write_json

    out = _prepare_out(_out_dir(args, f"simulate-{args.task}"))
    summary = simulate_task(
        cfg, args.task, out, steps, figures=not args.no_figures, animation=args.animation
    )
    write_json(
        out / "summary.json", {"config": cfg, args.task: summary, "timings_s": steps.timings}
    )
    log.info("results in %s", out)
    print(out)
    return 0


def _cmd_demo(args, cfg, steps) -> int:
    from casroll.jobs import TASKS, simulate_task, write_json

    out = _prepare_out(_out_dir(args, "demo"))
    summary: dict = {"config": cfg}
    for name in TASKS:
        summary[name] = simulate_task(
            cfg, name, out, steps, figures=True, animation=not args.no_animation
        )
    try:
        from ocp.jobs import plan_track_compare
    except ImportError:  # pragma: no cover - ocp ships with casroll
        log.warning("ocp package not available: skipping the plan -> track comparison")
    else:
        summary["plan_track_compare"] = plan_track_compare(cfg, out, steps)
    summary["timings_s"] = steps.timings
    write_json(out / "summary.json", summary)
    log.info("results in %s", out)
    print(out)
    return 0


def _cmd_codegen(args, cfg, steps) -> int:
    from casroll.jobs_codegen import codegen_job

    out = Path(args.out) if args.out is not None else None
    info = codegen_job(cfg, out, steps)
    log.info("%s", info)
    print(info.get("library", ""))
    return 0


def _cmd_plan(args, cfg, steps) -> int:
    from ocp.jobs import plan_job

    out = _prepare_out(_out_dir(args, "plan"))
    path = plan_job(cfg, out, steps)
    print(path)
    return 0


def _cmd_compare(args, cfg, steps) -> int:
    from ocp.jobs import compare_job

    plan = Path(args.plan)
    if not plan.is_file():
        raise ConfigError(f"plan file {plan} does not exist (make one with 'casroll plan')")
    out = _prepare_out(_out_dir(args, "compare"))
    compare_job(cfg, plan, out, steps)
    print(out)
    return 0


def _cmd_bench(args, cfg, steps) -> int:
    from casroll.jobs_codegen import bench_table

    print(bench_table(cfg, steps))
    return 0


def _cmd_sweep(args, cfg, steps) -> int:
    from casroll.sweep.job import sweep_job

    out = _out_dir(args, "sweep")
    try:
        sweep_job(
            args.sweep,
            out,
            args.config,
            args.overrides,
            args.dask,
            args.workers,
            args.run,
            not args.no_figures,
            steps.console if steps.enabled else None,
        )
    except KeyboardInterrupt:
        log.error(
            "interrupted: finished runs are kept in %s; resume with the same command and --out %s",
            out,
            out,
        )
        return 130
    print(out)
    return 0


def _cmd_mpc(args, cfg, steps) -> int:
    from ocp.jobs_mpc import mpc_job, scenario_from_config

    scenario_from_config(cfg)  # bad input: exit 2 before anything is written
    out = _prepare_out(_out_dir(args, "mpc"))
    mpc_job(cfg, out, steps)
    print(out)
    return 0


def _parser() -> argparse.ArgumentParser:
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
    common.add_argument("--out", metavar="DIR", help="results folder (default: under the temp dir)")
    common.add_argument("-q", "--quiet", action="store_true", help="warnings and errors only")
    common.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    p = argparse.ArgumentParser(
        prog="casroll",
        description="Two-arm manipulation through 3-D rolling contacts (Sarkar, Yun & Kumar).",
    )
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", parents=[common], help="the main job: both paper tasks + a plan")
    d.add_argument("--no-animation", action="store_true", help="skip the GIF animations")
    s = sub.add_parser("simulate", parents=[common], help="simulate one paper task")
    s.add_argument("task", choices=["centering", "grasp_adaptation"])
    s.add_argument("--no-figures", action="store_true")
    s.add_argument("--animation", action="store_true", help="also write a GIF animation")
    sub.add_parser("codegen", parents=[common], help="generate and compile the controller")
    sub.add_parser("plan", parents=[common], help="plan a grasp adaptation (IPOPT)")
    c = sub.add_parser("compare", parents=[common], help="track a saved plan and compare")
    c.add_argument("plan", help="a plan .npz written by 'casroll plan'")
    sub.add_parser("bench", parents=[common], help="timing table of the controller paths")
    w = sub.add_parser("sweep", parents=[common], help="robustness sweep of the closed loop")
    w.add_argument("sweep", metavar="SWEEP.toml", help="the sweep declaration")
    w.add_argument("--dask", metavar="ADDRESS", help="tcp://host:8786, or 'local' (LocalCluster)")
    w.add_argument("--workers", type=int, help="processes (1: serial in this process)")
    w.add_argument("--run", type=int, metavar="K", help="re-run run K alone (row + trajectory)")
    w.add_argument("--no-figures", action="store_true")
    sub.add_parser("mpc", parents=[common], help="robustness scenario: tracker, +I, MPC+re-plan")
    return p


_COMMANDS = {
    "demo": _cmd_demo,
    "simulate": _cmd_simulate,
    "codegen": _cmd_codegen,
    "plan": _cmd_plan,
    "compare": _cmd_compare,
    "bench": _cmd_bench,
    "sweep": _cmd_sweep,
    "mpc": _cmd_mpc,
}


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    args = _parser().parse_args(argv)
    saved = {
        name: (lg.handlers[:], lg.level, lg.propagate)
        for name in ("casroll", "ocp")
        for lg in [logging.getLogger(name)]
    }
    console = setup_logging(args.quiet, args.verbose)
    steps = Steps(console=console, enabled=not args.quiet)
    try:
        # a sweep validates its own file, --config and --set (which may name sweep tables)
        cfg = load_config(args.config, args.overrides) if args.command != "sweep" else {}
        return _COMMANDS[args.command](args, cfg, steps)
    except ConfigError as err:
        log.error("%s", err)
        return 2
    except (ValueError, RuntimeError) as err:  # includes ocp.PlanError (a failed solve)
        log.error("%s: %s", type(err).__name__, err)
        return 1
    finally:
        # Leave logging as it was (main() may be called from Python, e.g. by tests).
        for name, (handlers, level, propagate) in saved.items():
            lg = logging.getLogger(name)
            lg.handlers[:] = handlers
            lg.setLevel(level)
            lg.propagate = propagate


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
