"""``casroll mujoco TASK``: a paper task with MuJoCo as the plant (the job behind the command).

:func:`prepare` applies the command's options to ``cfg['mujoco']``, validates them, builds
the system and the task and checks the scene (an arm with no kinematic tree, a surface
MuJoCo cannot represent, a missing ``mujoco`` package: exit 2, before any folder exists);
:func:`mujoco_job` runs :func:`casroll.mujoco.run.run_task` and writes ``<task>.npz``,
``<task>_contacts.npz``, ``<task>_casroll.npz`` and ``<task>_summary.json``. A lost contact
raises :class:`GraspLostError` *after* writing them (exit 1, the folder marked INCOMPLETE).
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

from casroll.base.files import atomic_write
from casroll.base.progress import Steps

__all__ = ["GraspLostError", "add_arguments", "mujoco_job", "prepare", "summary_lines"]

log = logging.getLogger(__name__)

#: The command's options -> the ``[mujoco]`` keys they set.
OPTIONS = {
    "tactile_noise": "tactile_noise",
    "latency": "latency",
    "object_mass_scale": "object_mass_scale",
    "friction_scale": "friction_scale",
    "seed": "seed",
}
#: The options that set the tactile pads (read by the estimator only).
PAD_OPTIONS = ("tactile_noise", "latency", "seed")


class GraspLostError(RuntimeError):
    """A contact was lost in MuJoCo (the results up to then are written)."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("task", choices=["centering", "grasp_adaptation"])
    state = p.add_mutually_exclusive_group()
    state.add_argument(
        "--estimator",
        dest="estimator",
        action="store_true",
        default=None,
        help="the law reads the EKF's estimate from effector and tactile sensing (default; "
        "mujoco.estimator)",
    )
    state.add_argument(
        "--true-state",
        dest="estimator",
        action="store_false",
        help="the law reads the state reconstructed from MuJoCo's bodies",
    )
    p.add_argument("--tactile-noise", type=float, metavar="M", help="tactile noise [m] (5e-4)")
    p.add_argument("--latency", type=float, metavar="S", help="tactile latency [s] (1e-3)")
    p.add_argument("--seed", type=int, metavar="N", help="seed of the tactile noise (0)")
    p.add_argument(
        "--object-mass-scale",
        type=float,
        metavar="S",
        help="the plant's object mass and inertia / the model's (1: no model error)",
    )
    p.add_argument(
        "--friction-scale", type=float, metavar="S", help="MuJoCo's friction / control.mu (1)"
    )


def prepare(args: argparse.Namespace, cfg: dict):
    """The options into ``cfg['mujoco']``, checked; the task prepared (bad input: exit 2)."""
    from casroll.mujoco.loop import require_mujoco
    from casroll.mujoco.run import prepare_task
    from casroll.scenario.config import ConfigError, check_mujoco_values

    require_mujoco()  # a missing extra is reported before any work
    m = cfg["mujoco"]
    if args.estimator is not None:
        m["estimator"] = bool(args.estimator)
    for opt, key in OPTIONS.items():
        v = getattr(args, opt, None)
        if v is not None:
            m[key] = v
    names = {k: f"--{k.replace('_', '-')}" for k in OPTIONS}
    unused = [names[k] for k in PAD_OPTIONS if getattr(args, k, None) is not None]
    if not m["estimator"] and unused:  # they set the tactile pads, which only the EKF reads
        raise ConfigError(
            f"{', '.join(unused)} set(s) the tactile pads of the estimator, which the law does "
            f"not read with --true-state (mujoco.estimator = false): drop {', '.join(unused)} "
            f"or use --estimator"
        )
    try:
        check_mujoco_values(m)
    except Exception as err:  # name the option, not the key, when the option set it
        text = str(err)
        for key, flag in names.items():
            if getattr(args, key, None) is not None:
                text = text.replace(f"mujoco.{key}", flag)
        raise type(err)(text) from None
    return prepare_task(cfg, args.task)


def summary_lines(s: dict) -> list[str]:
    """The summary as a few readable lines for the log."""
    lines = [f"{s['task']}: {s['T']:g} s, the law reads the {s['state']} state"]
    v = s["versus_casroll"]
    if v is not None:
        rel = [x for x in v["normal_force_rel"] if x is not None]
        fn = [x for x in v["normal_force_N"] if x is not None]
        force = (
            f"normal force max {100 * max(rel):.3g} % ({max(fn):.3g} N)"
            if rel
            else f"normal force not compared (the run ended within the {v['skip_s']:g} s start-up)"
        )
        lines.append(
            f"  vs casroll's loop: object {v['object_position_mm']:.4g} mm / "
            f"{v['object_angle_mrad']:.4g} mrad, loci max {max(v['loci_mm']):.4g} mm, {force}"
        )
    c = s["contacts"]
    slip = " / ".join(f"{d:.3g}" for d in c["slip_distance_mm"])
    lost = "none" if c["lost"] is None else c["lost"]["message"]
    lines.append(f"  MuJoCo slip distance {slip} mm (contact 1 / 2); contact lost: {lost}")
    e = s["estimation"]
    if e is not None:
        lines.append(
            f"  estimation error max: object {e['object_position_mm']:.3g} mm / "
            f"{e['object_angle_mrad']:.3g} mrad, contact points "
            f"{max(e['contact_points_mm']):.3g} mm"
        )
    rtf = s["real_time_factor"]
    lines.append(f"  {s['wall_time_s']:.3g} s wall, real-time factor {rtf:.3g}")
    return lines


def mujoco_job(cfg: dict, out: Path, steps: Steps | None = None, prepared=None) -> dict:
    """Run the prepared task; write the files and ``<task>_summary.json``; returns the
    summary (raises :class:`GraspLostError` after writing when a contact was lost)."""
    from casroll.mujoco.run import run_task

    steps = steps or Steps(enabled=False)
    out = Path(out)
    tr = run_task(prepared=prepared, steps=steps)
    files = [p.name for p in tr.save(out)]
    summary = dict(tr.summary)
    summary["files"] = [*files, f"{tr.name}_summary.json"]
    text = json.dumps(summary, indent=2, sort_keys=True, allow_nan=False)
    atomic_write(out / f"{tr.name}_summary.json", lambda t: Path(t).write_text(text + "\n"))
    for line in summary_lines(summary):
        log.info("%s", line)
    if tr.lost is not None:
        raise GraspLostError(f"{tr.name}: the grasp was lost: {tr.lost['message']}")
    return summary
