"""The ``casroll mpc`` job: the robustness scenario (:mod:`ocp.robustness`) from the configuration.

``[mpc]`` (``casroll/scenario/config.py``) holds the scenario's numbers; the true object mass is
``model.object_mass``, the model's friction ``control.mu`` (the true one ``mu_factor``
times it), the gains and the least normal force ``[control]``, the plan's grid ``plan.N``
and horizon ``plan.T``, the object's motion ``[grasp_adaptation]``. Writes ``table.md``
(the table) and ``mpc_robustness.png`` into the results folder and returns the summary
(the table's rows, re-plan statistics, timings) that the CLI writes as ``summary.json``.
"""

from __future__ import annotations

import logging
from dataclasses import fields
from pathlib import Path

from casroll.base.files import atomic_write
from casroll.base.progress import Steps
from casroll.scenario.config import ConfigError, build_system

from .arms_window import arms_window_applies
from .reduced import require_reducible
from .robustness import (
    ABLATION,
    CONTROLLERS,
    ESTIMATED,
    PREPARE_PARTS,
    Scenario,
    plot_scenario,
    prepare_scenario,
    run_scenario,
    scenario_json,
    summary_table,
)

__all__ = ["mpc_job", "prepare_job", "scenario_from_config"]

log = logging.getLogger(__name__)

_RENAME = {"cone_margin": "mpc_cone_margin"}


def scenario_from_config(cfg: dict) -> tuple[Scenario, tuple[str, ...]]:
    """The :class:`Scenario` and the controllers of ``cfg``; ConfigError if invalid."""
    m, c = cfg["mpc"], cfg["control"]
    kw = {_RENAME.get(k, k): v for k, v in m.items() if k != "controllers"}
    kw["push_force"] = tuple(kw["push_force"])
    kw.update(
        mass=cfg["model"]["object_mass"],
        mu_model=c["mu"],
        zeta=c["zeta"],
        settling_time=c["settling_time"],
        fn_min=c["fn_min"],
        cone_margin=c["cone_margin"],
        plan_N=cfg["plan"]["N"],
        T=cfg["plan"]["T"],
        shift=cfg["grasp_adaptation"]["shift"],
        move_time=cfg["grasp_adaptation"]["move_time"],
    )
    names = {f.name for f in fields(Scenario)}
    unknown = set(kw) - names
    if unknown:  # pragma: no cover - DEFAULTS and Scenario are kept in step
        raise ConfigError(f"[mpc]: keys without a scenario field: {sorted(unknown)}")
    which = tuple(w.strip() for w in m["controllers"].split(",") if w.strip())
    bad = [w for w in which if w not in (*CONTROLLERS, ESTIMATED, ABLATION)]
    if bad or not which:
        raise ConfigError(
            f"mpc.controllers: unknown {bad or 'empty list'}; use a comma-separated subset of "
            f"{', '.join((*CONTROLLERS, ESTIMATED, ABLATION))}"
        )
    if len(m["push_force"]) != 3:
        raise ConfigError(f"mpc.push_force must have 3 entries [N], got {m['push_force']}")
    try:
        sc = Scenario(**kw)
        from casroll.mpc import MpcQP

        MpcQP(
            sc.horizon,
            sc.step,
            1.0,
            1.0,
            mu=sc.mu_model * sc.mpc_cone_margin,
            fn_min=sc.fn_min,
            margin=sc.margin,
            mu_torsion=sc.mu_torsion,
            facets=sc.facets,
            solver=sc.solver,
        )
    except (ValueError, TypeError) as err:
        raise ConfigError(f"[mpc]: {err}") from None
    if sc.replan_reduced == "on" and sc.replan and {"mpc+replan", ESTIMATED} & set(which):
        system = build_system(cfg)  # only then: the arms' kinds decide
        try:
            if not arms_window_applies(system):  # URDF arms: ocp.arms_window
                require_reducible(system)
        except ValueError as err:
            raise ConfigError(
                f"mpc.replan_reduced = 'on' with model.arms = {cfg['model']['arms']}: {err}, "
                f"nor non-redundant joint-space arms (ocp.arms_window); use 'auto' (the full "
                f"window for them) or 'off'"
            ) from None
    return sc, which


def _systems(cfg: dict):
    """The scenario's ``make_system(mass, name)``: the configured model with that mass."""

    def make_system(mass, name):
        return build_system(cfg, object_mass=mass)

    return make_system


def prepare_job(cfg: dict, parts=PREPARE_PARTS) -> None:
    """Build (or load) every compiled library :func:`mpc_job` of ``cfg`` needs, without
    running an episode (:func:`ocp.robustness.prepare_scenario` with its ``parts``;
    ``casroll.cli.prebuild`` runs it in a second process while the command starts)."""
    sc, which = scenario_from_config(cfg)
    prepare_scenario(sc, which, make_system=_systems(cfg), parts=parts)


def mpc_job(cfg: dict, out: Path, steps: Steps | None = None) -> dict:
    """Run the scenario of ``cfg``; write the table and the figure to ``out``; return the
    summary (JSON-able)."""
    sc, which = scenario_from_config(cfg)

    res = run_scenario(sc, which, make_system=_systems(cfg), steps=steps)
    table = summary_table(res.rows)
    summary = scenario_json(res)
    atomic_write(out / "table.md", lambda tmp: Path(tmp).write_text(table + "\n"))
    plot_scenario(res, out / "mpc_robustness.png")
    log.info("robustness scenario (true mu %.3g):\n%s", sc.mu_true, table)
    return summary
