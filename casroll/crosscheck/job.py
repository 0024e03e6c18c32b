"""``casroll crosscheck RUN.npz`` (or ``PLAN.npz``): the job behind the CLI command.

Reads the recording, checks that it was made with the configured model and that its motion
follows from its forces (:mod:`casroll.crosscheck.motion`), writes the MJCF
(``crosscheck_scene.xml``), replays it in MuJoCo, and writes ``crosscheck_summary.json``,
``crosscheck.npz`` (the error series) and two figures into the results folder. A plan is
checked against the model it was planned with (its recorded object mass).

Raises :class:`CrosscheckError` (exit status 1) *after* writing the report when MuJoCo
diverged or differs beyond the targets.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from casroll.base.files import atomic_write, save_npz
from casroll.base.progress import Steps
from casroll.crosscheck.motion import check_motion
from casroll.crosscheck.replay import replay
from casroll.crosscheck.report import Targets, compare, plot_comparison
from casroll.crosscheck.scene import ContactSettings
from casroll.io.recording import Recording, RecordingError, check_model, load_recording
from casroll.model.system import TwoArmSystem
from casroll.scenario.config import ConfigError, build_system

__all__ = ["CrosscheckError", "crosscheck", "crosscheck_job", "settings_from_config"]

log = logging.getLogger(__name__)


class CrosscheckError(RuntimeError):
    """MuJoCo diverged, or differs from casroll beyond the targets (report written)."""


def settings_from_config(cfg: dict) -> tuple[ContactSettings, Targets]:
    """The replay settings and targets of ``cfg['crosscheck']`` (validated: ConfigError)."""
    c = cfg["crosscheck"]
    settings = ContactSettings(
        dt=c["dt"],
        time_constant=c["time_constant"],
        damping_ratio=c["damping_ratio"],
        impratio=c["impratio"],
        solimp=tuple(c["solimp"]),
        cone=c["cone"],
        condim=c["condim"],
        friction=c["friction"] if c["friction"] > 0 else cfg["control"]["mu"],
        torsional=c["torsional"],
        noslip_iterations=c["noslip_iterations"],
    )
    if c["T"] < 0:
        raise ConfigError(f"crosscheck.T must be >= 0 (0: the whole recording), got {c['T']}")
    t = Targets(c["target_position"], c["target_loci"], c["target_normal_force"])
    if min(t.position, t.loci, t.normal_force) <= 0:
        raise ConfigError("crosscheck: the targets must be positive")
    return settings, t


def crosscheck(
    system: TwoArmSystem,
    rec: Recording,
    settings: ContactSettings | None = None,
    targets: Targets | None = None,
):
    """Replay ``rec`` in MuJoCo and compare: returns ``(Replay, Comparison)``.

    Raises :class:`~casroll.io.recording.RecordingError` when the recorded motion does not
    follow from the recorded forces (:func:`casroll.crosscheck.motion.check_motion`).
    """
    check_motion(system, rec)
    settings = settings or ContactSettings()
    targets = targets or Targets()
    rp = replay(system, rec, settings)
    return rp, compare(system, rec, rp, settings, targets)


def _system_for(cfg: dict, rec: Recording) -> TwoArmSystem:
    mass = rec.object_mass if rec.kind == "plan" else None
    if mass is not None:
        log.info("plan: the model it was planned with has a %.6g kg object", mass)
    return build_system(cfg, object_mass=mass)


def prepare(cfg: dict, path: Path) -> tuple[TwoArmSystem, Recording, ContactSettings, Targets]:
    """Everything checked before a file is written (bad input raises ConfigError)."""
    settings, targets = settings_from_config(cfg)
    from casroll.crosscheck.replay import require_mujoco

    require_mujoco()  # a missing extra is reported before any work
    rec = load_recording(path)
    system = _system_for(cfg, rec)
    L = system.layout
    for name, arr, n in (("x", rec.x, L.nx), ("tau", rec.tau, L.ntau)):
        if arr.shape[1] != n:
            raise RecordingError(
                f"{path}: its {name} has {arr.shape[1]} entries, this model's {n} "
                f"(model.arms = {cfg['model']['arms']!r}): a recording of other arms; give "
                f"the configuration it was made with"
            )
    check_model(rec, system)
    check_motion(system, rec)
    T = cfg["crosscheck"]["T"]
    if T > 0:
        rec = rec.head(T)
    return system, rec, settings, targets


def crosscheck_job(
    cfg: dict, path: Path, out: Path, steps: Steps | None = None, prepared=None
) -> dict:
    """Run the cross-check of the recording at ``path``; returns the summary dict."""
    steps = steps or Steps(enabled=False)
    out = Path(out)
    system, rec, settings, targets = prepared or prepare(cfg, Path(path))
    with steps(
        f"crosscheck: MuJoCo replay of {rec.T:g} s ({int(round(rec.T / settings.dt))} steps)"
    ):
        rp, cmp = crosscheck(system, rec, settings, targets)
    atomic_write(out / "crosscheck_scene.xml", lambda tmp: Path(tmp).write_text(rp.xml))
    arrays = {"t": cmp.t, **{k: np.asarray(v) for k, v in cmp.series.items()}}
    save_npz(out / "crosscheck.npz", arrays)
    with steps("crosscheck: figures"):
        figures = [p.name for p in plot_comparison(cmp, rec, out)]
    summary = dict(cmp.summary)
    summary["files"] = ["crosscheck_scene.xml", "crosscheck.npz", *figures]
    text = json.dumps(_finite(summary), indent=2, sort_keys=True, allow_nan=False)
    atomic_write(out / "crosscheck_summary.json", lambda tmp: Path(tmp).write_text(text + "\n"))
    for line in summary_lines(summary):
        log.info("%s", line)
    if summary["status"] != "agrees":
        raise CrosscheckError(f"{summary['verdict']} (report in {out})")
    return summary


def _finite(obj):
    """``obj`` as strict JSON: numpy scalars and arrays as Python, non-finite as None."""
    if isinstance(obj, dict):
        return {str(k): _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, np.ndarray)):
        return [_finite(v) for v in obj]
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer, int)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        return float(obj) if np.isfinite(obj) else None
    return obj


def summary_lines(summary: dict) -> list[str]:
    """A short table of the checks for the log."""
    lines = [summary["verdict"], *summary.get("notes", [])]
    units = {"object_position": "mm", "contact_loci": "mm", "normal_force": "relative"}
    for name, c in summary["checks"].items():
        v = "n/a" if c["value"] is None else f"{c['value']:.4g}"
        label = f"{name} [{units.get(name, '')}]"
        ok = "ok" if c["ok"] else "NO"
        lines.append(f"  {label:<26} {v:>10}  (target {c['target']:g})  {ok}")
    creep = ", ".join("n/a" if v is None else f"{v:.4g}" for v in summary["metrics"]["creep_mm"])
    lines.append(f"  {'creep [mm]':<26} {creep}")
    return lines
