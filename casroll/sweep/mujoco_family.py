"""The scenario family with MuJoCo as the true plant, slip measured by MuJoCo.

A family file with ``[family] plant = "mujoco"`` (:mod:`casroll.sweep.family`) runs every
draw's scenario through :func:`casroll.mujoco.robust.run_robustness` (``casroll mujoco
robustness``) instead of casroll's rigid rolling plant: the same draws (mass error, friction
error, push, noise seed), the same offline plan on the draw's model and the same
controllers, but MuJoCo's soft contact as the truth. casroll's plant cannot slide, so there
success is a cone margin of the true forces; MuJoCo's contact forces never leave its
elliptic cone (a sliding contact sits on its edge), so here success is what MuJoCo
measures (``[success]``, per contact and MuJoCo step after the start-up ``[mujoco]
skip``):

* ``max_cone_use`` (default 0.999): ``|Ft| / (mu_true fn)`` from MuJoCo's contact forces
  (``mj_contactForce``) with MuJoCo's own, true, friction coefficient stays below it (a
  sliding contact is at 1.000);
* ``max_slip_distance`` [mm] (0.1, the MuJoCo loop's slip target): MuJoCo's tangential slip
  distance of the material points over the run (soft-contact creep is 0.01-0.02 mm in the
  tuned scenario's 3 s);
* ``max_slip_speed`` [mm/s] (10): MuJoCo's largest tangential slip speed (creep peaks at
  1.8 mm/s in the tuned scenario, a sliding contact at 60-90 mm/s);
* ``min_normal_force`` [N] (0) and ``max_dropout_steps`` (0): the least normal force stays
  above it and no MuJoCo step misses a contact; a contact missing for one control period
  ends the run (``lost``).

A draw's row per controller (:func:`mujoco_rows`) has the scalar figures the family's
summary reads (``min_cone_margin_N``, ``min_normal_force_N``: the least over both contacts)
and the per-contact ones (``*_per_contact``), ``status`` (:func:`classify_mujoco_row`:
``ok``, ``slip``, ``contact_lost``, ``error``) and ``why`` (the criteria it failed).
``[mujoco] state``: ``"true"`` (default: MuJoCo's state with the scenario's measurement
noise, as ``casroll mujoco robustness``) or ``"ekf"`` (the EKF from effector and tactile
sensing, ``--estimator``; the tactile pads' noise drawn from the draw's noise seed).
"""

from __future__ import annotations

import math
from typing import Any

from casroll.scenario.config import ConfigError

__all__ = [
    "MUJOCO_OPTIONS",
    "MUJOCO_SUCCESS",
    "check_mujoco_table",
    "classify_mujoco_row",
    "mujoco_rows",
]

#: ``[success]`` of a family on the MuJoCo plant (module docstring).
MUJOCO_SUCCESS: dict[str, float] = {
    "max_cone_use": 0.999,
    "max_slip_distance": 0.1,
    "max_slip_speed": 10.0,
    "min_normal_force": 0.0,
    "max_dropout_steps": 0.0,
}
#: ``[mujoco]`` of a family file: how the controllers read the state, the start-up [s] left
#: out of the force figures.
MUJOCO_OPTIONS: dict[str, Any] = {"state": "true", "skip": 0.01}
_STATES = ("true", "ekf")


def check_mujoco_table(table: Any, error=ConfigError) -> dict:
    """The ``[mujoco]`` table with its defaults, checked (``error`` on a bad value)."""
    if not isinstance(table, dict):
        raise error("[mujoco] must be a table (state, skip)")
    out = dict(MUJOCO_OPTIONS)
    for k, v in table.items():
        if k not in MUJOCO_OPTIONS:
            raise error(f"[mujoco] {k}: unknown key; valid: {', '.join(MUJOCO_OPTIONS)}")
        out[k] = v
    if out["state"] not in _STATES:
        raise error(f"[mujoco] state = {out['state']!r}; use one of {', '.join(_STATES)}")
    s = out["skip"]
    if isinstance(s, bool) or not isinstance(s, (int, float)) or not (0 <= s < math.inf):
        raise error(f"[mujoco] skip = {s!r}: a start-up time >= 0 [s]")
    out["skip"] = float(s)
    return out


def _flat(row: dict) -> dict:
    """A :func:`casroll.mujoco.robust.run_robustness` row with the family's scalars."""
    out = dict(row)
    lost = row.get("lost")
    per = (
        "min_cone_margin_N",
        "min_normal_force_N",
        "max_cone_use",
        "slip_distance_mm",
        "max_slip_speed_mm_s",
        "dropout_steps",
        "peak_normal_force_N",
    )
    for k in per:
        out[f"{k}_per_contact"] = list(row[k])
    big = ("max_cone_use", "slip_distance_mm", "max_slip_speed_mm_s", "peak_normal_force_N")
    for k in per:
        out[k] = (max if k in big else min)(row[k])
    out["dropout_steps"] = int(max(row["dropout_steps"]))
    out["lost"] = None if lost is None else lost["message"]
    out["lost_t_s"] = None if lost is None else float(lost["t"])
    out["lost_contact"] = None if lost is None else int(lost["contact"])
    return out


def classify_mujoco_row(row: dict, success: dict) -> tuple[str, list[str]]:
    """``(status, why)`` of a flattened row against ``success`` (:data:`MUJOCO_SUCCESS`):
    ``contact_lost`` (lost, a dropout or the least normal force at or below its bound)
    before ``slip`` (cone use, slip distance or slip speed at or above theirs); ``why``
    names every criterion that failed."""
    if row.get("error"):
        return "error", ["error"]
    lost, slip = [], []
    if row["lost"] is not None:
        lost.append("lost")
    if row["dropout_steps"] > success["max_dropout_steps"]:
        lost.append("dropout")
    if not row["min_normal_force_N"] > success["min_normal_force"]:
        lost.append("normal_force")
    if not row["max_cone_use"] < success["max_cone_use"]:
        slip.append("cone")
    if not row["slip_distance_mm"] <= success["max_slip_distance"]:
        slip.append("slip_distance")
    if not row["max_slip_speed_mm_s"] <= success["max_slip_speed"]:
        slip.append("slip_speed")
    status = "contact_lost" if lost else "slip" if slip else "ok"
    return status, lost + slip


def mujoco_rows(sc, which, options: dict, compiled: bool | None = None) -> list[dict]:
    """The flattened rows of the controllers ``which`` on the scenario ``sc`` with MuJoCo as
    the plant (``options``: the checked ``[mujoco]`` table)."""
    from casroll.mujoco.robust import run_robustness
    from casroll.mujoco.sensors import SensorSettings

    ekf = options["state"] == "ekf"
    res = run_robustness(
        sc,
        tuple(which),
        estimator=ekf,
        # the pads' defaults (0.5 mm, 1 ms), their noise drawn from the draw's seed
        sensors=SensorSettings(seed=sc.seed, hold=sc.control_period) if ekf else None,
        skip=options["skip"],
        compiled=compiled,
    )
    rows = []
    for r in res.rows:
        row = _flat(r)
        row["plant"] = "mujoco"
        row["state"] = options["state"]
        row["mujoco_cpu_s"] = r["cpu_time_s"]
        rows.append(row)
    return rows
