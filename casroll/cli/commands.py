"""The ``casroll`` subcommands (the CLI's command table): what each does, its own
options and the inputs it checks before a results folder exists. The driver -- parsing,
results folders, exit statuses, signals -- is :mod:`casroll.cli.driver`. No physics here.

Adding a subcommand: write ``_cmd_x(ctx) -> dict | None`` (the summary written to
``summary.json``; ``None`` for commands without a results folder), optionally a
``prepare`` that reads and checks the inputs before any folder is made, and add a
:class:`Command` to :data:`COMMANDS`.
"""

from __future__ import annotations

import argparse
import json
import logging
import shlex
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from casroll.base.files import atomic_write
from casroll.base.progress import Steps
from casroll.io.folders import ResultsFolder

__all__ = ["COMMANDS", "Command", "Context", "command_summary"]

log = logging.getLogger("casroll.cli.driver")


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


def command_summary(ctx: Context, **parts) -> dict:
    """The summary written to ``summary.json``: the configuration, ``parts``, timings."""
    return {"config": ctx.cfg, **parts, "timings_s": ctx.steps.timings}


def _prepare_viewer(args, cfg) -> None:
    """``--viewer html`` needs casroll[viewer]: a missing extra is bad input (exit 2)."""
    if getattr(args, "viewer", None) is not None:
        from casroll.show.viewer import require_meshcat

        require_meshcat()


def _viewer(ctx: Context, files: list[Path]) -> None:
    """``--viewer html``: a 3-D HTML animation beside each recording."""
    if getattr(ctx.args, "viewer", None) is None:
        return
    from casroll.io.recording import load_recording
    from casroll.scenario.config import build_system
    from casroll.show.viewer import write_html

    for path in files:
        write_html(build_system(ctx.cfg), load_recording(path), path.with_name(f"{path.stem}_3d"))


def _cmd_simulate(ctx: Context) -> dict:
    from casroll.cli.jobs import simulate_task

    a = ctx.args
    if a.task == "reorient":  # planned over the quaternion system, then tracked
        from casroll.ocp.jobs_reorient import reorient_task

        return command_summary(ctx, reorient=reorient_task(ctx.cfg, ctx.out, ctx.steps))
    s = simulate_task(
        ctx.cfg, a.task, ctx.out, ctx.steps, figures=not a.no_figures, animation=a.animation
    )
    _viewer(ctx, [ctx.out / f"{a.task}.npz"])
    return command_summary(ctx, **{a.task: s})


def _cmd_demo(ctx: Context) -> dict:
    from casroll.cli.jobs import TASKS, simulate_task
    from casroll.cli.prebuild import prebuild
    from casroll.ocp.jobs import plan_track_compare

    with prebuild(ctx.cfg, "demo"):  # first use: the later libraries built meanwhile
        parts = {
            name: simulate_task(
                ctx.cfg, name, ctx.out, ctx.steps, figures=True, animation=not ctx.args.no_animation
            )
            for name in TASKS
        }
        parts["plan_track_compare"] = plan_track_compare(ctx.cfg, ctx.out, ctx.steps)
    _viewer(ctx, [ctx.out / f"{name}.npz" for name in TASKS] + [ctx.out / "tracked.npz"])
    return command_summary(ctx, **parts)


def _cmd_codegen(ctx: Context) -> None:
    from casroll.cli.codegen import codegen_job, codegen_lines

    out = Path(ctx.args.out) if ctx.args.out is not None else None
    info = codegen_job(ctx.cfg, out, ctx.steps)
    for line in codegen_lines(info):
        log.info("%s", line)
    ctx.output = info.get("library", "")
    return None


def _cmd_plan(ctx: Context) -> dict:
    from casroll.ocp.jobs import plan_job

    path = plan_job(ctx.cfg, ctx.out, ctx.steps)
    ctx.output = str(path)
    plan = json.loads((ctx.out / "plan_summary.json").read_text())
    return command_summary(ctx, plan={"file": path.name, **plan})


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
    return command_summary(ctx, compare=s)


def _prepare_crosscheck(args, cfg) -> Any:
    from casroll.crosscheck.job import prepare

    return prepare(cfg, Path(args.recording))  # missing extra, bad file, other model: 2


def _cmd_crosscheck(ctx: Context) -> dict:
    """Exit 1 (report kept, marked INCOMPLETE) when MuJoCo diverged or is off target."""
    from casroll.crosscheck.job import crosscheck_job

    a = ctx.args
    s = crosscheck_job(ctx.cfg, Path(a.recording), ctx.out, ctx.steps, prepared=ctx.inputs)
    return command_summary(ctx, crosscheck={"status": s["status"], "verdict": s["verdict"]})


def _prepare_export(args, cfg) -> Any:
    from casroll.io.recording import check_model, load_recording
    from casroll.scenario.config import build_system

    rec = load_recording(args.recording)
    system = build_system(cfg, object_mass=rec.object_mass if rec.kind == "plan" else None)
    check_model(rec, system)
    return system, rec


def _cmd_export(ctx: Context) -> dict:
    from casroll.io.export import export

    files = export(*ctx.inputs, ctx.out)
    return command_summary(ctx, export={"files": [p.name for p in files]})


def _cmd_bench(ctx: Context) -> None:
    """The table on stdout; with ``--out DIR`` also ``DIR/bench.txt`` and ``summary.json``
    (the rows in microseconds per call). DIR is claimed first, as every command's results
    folder (new or empty, else exit 2 before anything is measured); a bench that fails or
    is interrupted leaves nothing there."""
    from casroll.cli.codegen import bench_rows, format_bench

    folder = None
    if ctx.args.out is not None:
        line = shlex.join(["casroll", *getattr(ctx.args, "argv", ["bench"])])
        folder = ResultsFolder.claim(ctx.args.out, "bench", line)
    try:
        rows = bench_rows(ctx.cfg, ctx.steps)
        ctx.output = format_bench(rows)
        if folder is not None:
            atomic_write(folder.path / "bench.txt", lambda t: Path(t).write_text(ctx.output + "\n"))
            us = [{"path": name, "us_per_call": 1e6 * t} for name, t in rows]
            folder.finish(command_summary(ctx, bench=us))
            log.info("results in %s", folder.path)
    except BaseException:
        if folder is not None:
            folder.discard()
        raise
    return None


def _prepare_mpc(args, cfg) -> Any:
    from casroll.ocp.jobs_mpc import scenario_from_config

    return scenario_from_config(cfg)  # ConfigError (exit 2) before any folder exists


def _cmd_mpc(ctx: Context) -> dict:
    from casroll.cli.prebuild import prebuild
    from casroll.ocp.jobs_mpc import mpc_job

    with prebuild(ctx.cfg, "mpc"):  # first use: the later libraries built meanwhile
        summary = mpc_job(ctx.cfg, ctx.out, ctx.steps)
    return command_summary(ctx, mpc=summary)


def _prepare_mujoco(args, cfg) -> Any:
    from casroll.cli.mujoco_job import prepare

    return prepare(args, cfg)  # missing extra, bad options, a scene MuJoCo cannot hold: 2


def _cmd_mujoco(ctx: Context) -> dict:
    """Exit 1 (results kept, marked INCOMPLETE) when a contact was lost in MuJoCo."""
    from casroll.cli.mujoco_job import mujoco_job

    s = mujoco_job(ctx.cfg, ctx.out, ctx.steps, prepared=ctx.inputs)
    return command_summary(ctx, **{ctx.args.task: s})


def _args_mujoco(p):
    from casroll.cli.mujoco_job import add_arguments

    add_arguments(p)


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
        if fresh and out.is_dir() and not any(out.iterdir()):
            out.rmdir()
        if not (out / "sweep.json").is_file():  # stopped before its first run: nothing kept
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
    p.add_argument("task", choices=["centering", "grasp_adaptation", "reorient"])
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


def _args_scene(p: argparse.ArgumentParser) -> None:
    from casroll.arms.spec import SCENES

    p.add_argument(
        "name",
        nargs="?",
        help=f"a shipped scene: {', '.join(SCENES)} (none: list them). Copy one to start "
        f"your own: casroll scene ur5 > my_scene.toml",
    )


def _cmd_scene(ctx: Context) -> None:
    """A shipped scene file on stdout (``casroll/data/scenes/NAME.toml``: the
    ``[model.arm1]`` / ``[model.arm2]`` tables of a named scene), or the list of them."""
    from casroll.arms.spec import SCENES, scene_text
    from casroll.base.errors import ConfigError

    for opt in ("config", "out"):
        if getattr(ctx.args, opt, None) is not None:
            raise ConfigError(
                f"casroll scene takes no --{opt}: it prints the scene on stdout; redirect it "
                f"(casroll scene ur5 > my_scene.toml)"
            )
    if ctx.args.overrides:
        raise ConfigError("casroll scene takes no --set: edit the printed file instead")
    if ctx.args.name is None:
        ctx.output = "\n".join(f"{n}  (casroll scene {n} > my_scene.toml)" for n in SCENES)
        return None
    ctx.output = scene_text(ctx.args.name).rstrip("\n")
    return None


#: The subcommands, in the order ``casroll --help`` lists them.
#:
#: :meta hide-value:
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
    Command(
        "bench",
        "timing table of the controller paths",
        _cmd_bench,
        results=False,  # a folder only with --out (claimed by the command)
        out_help="also write the table (bench.txt) and summary.json to DIR: a new or empty "
        "folder (default: print the table only)",
    ),
    Command(
        "mpc",
        "robustness scenario: tracker, +integral, MPC + re-planning",
        _cmd_mpc,
        prepare=_prepare_mpc,
    ),
    Command(
        "mujoco",
        "MuJoCo as the plant: a paper task, track PLAN.npz, robustness (casroll[mujoco])",
        _cmd_mujoco,
        _args_mujoco,
        prepare=_prepare_mujoco,
    ),
    Command(
        "scene",
        "print a shipped scene file (two arms from URDFs) to copy and edit",
        _cmd_scene,
        _args_scene,
        results=False,
        config=False,
        out_help="(not used: the scene is printed on stdout)",
    ),
]
