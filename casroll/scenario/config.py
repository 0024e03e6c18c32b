"""Run configuration: defaults, TOML files and ``section.key=value`` overrides, validated.

Every key has a default below; a TOML file or a ``--set`` flag may change any of them.
Unknown sections or keys and values of the wrong type are rejected with a message that
lists what is allowed, before anything is computed or written.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from casroll.base.defaults import DEFAULTS
from casroll.base.errors import ConfigError
from casroll.base.toml import known_keys, like, parse_override, read_toml
from casroll.control.law import Gains, Tracker
from casroll.control.preflight import check_run_args, rk4_gain_check, zoh_gain_check
from casroll.model import solids
from casroll.model.geometry import Cylinder, Ellipsoid, Plane, Sphere, Surface, Torus
from casroll.model.rigid import RigidBody, check_inertia
from casroll.model.system import TwoArmSystem, paper_system
from casroll.model.user_chart import UserChart, solid_body
from casroll.scenario.tasks import (
    EQUATOR_U,
    TASK_EFFECTORS,
    TASK_OBJECTS,
    TASK_SURFACES_WHY,
    TASKS,
)

__all__ = [
    "DEFAULTS",
    "MPC_RANGES",
    "ConfigError",
    "build_system",
    "check_mpc_values",
    "check_mujoco_values",
    "load_config",
    "object_chart",
    "object_surface",
    "surface_from_config",
]


_SURFACES = {
    "plane": (Plane, 0),
    "sphere": (Sphere, 1),
    "ellipsoid": (Ellipsoid, 3),
    "cylinder": (Cylinder, 1),
    "torus": (Torus, 2),
}


#: The ``[model]`` tables of a scene's arms (``model.arms = "scene"``,
#: :mod:`casroll.arms.spec`).
ARM_TABLES = ("arm1", "arm2")


def _merge_arm(cfg: dict, arms: dict, key: str, value: Any, origin: str, base: Path) -> None:
    """``[model.armK]`` (a table from a file) or ``model.armK.sub.key`` (an override) into
    ``arms`` (raw tables and the folder their relative ``urdf`` starts from)."""
    name, _, sub = key.partition(".")
    if not sub:
        if not isinstance(value, dict):
            raise ConfigError(
                f"{origin}: model.{name} must be a table ([model.{name}] with urdf, tip, ...)"
            )
        arms[name] = (copy.deepcopy(value), base)
        return
    table, _ = arms.setdefault(name, ({}, base))
    *path, last = sub.split(".")
    for k in path:
        table = table.setdefault(k, {})
        if not isinstance(table, dict):
            raise ConfigError(
                f"{origin}: model.{name}.{k} is {table!r}, not a table: give "
                f"[model.{name}.{k}] as a table in the file to set its keys"
            )
    if last == "urdf" and isinstance(value, str) and not value.startswith("casroll:"):
        value = str(Path(value).expanduser().resolve())  # an override: from the cwd
    table[last] = value


#: The keys of an object chart's table (``[model.object]``, :func:`object_chart`).
CHART_KEYS = ("chart", "parameters", "domain", "flip_normal", "name")


def _merge_chart(cfg: dict, key: str, value: Any, origin: str) -> None:
    """``[model.object]`` (a chart table from a file) or ``model.object.key`` (an override
    of one of its keys) into ``cfg["model"]["object"]``."""
    m = cfg["model"]
    _, _, sub = key.partition(".")
    if not sub:
        m["object"] = copy.deepcopy(value)
        return
    if not isinstance(m["object"], dict):
        m["object"] = {}
    table = m["object"]
    *path, last = sub.split(".")
    for k in path:
        table = table.setdefault(k, {})
        if not isinstance(table, dict):
            raise ConfigError(f"{origin}: model.object.{k} is not a table")
    table[last] = value


def _merge(
    cfg: dict, data: dict, origin: str, arms: dict | None = None, base: Path | None = None
) -> None:
    known_keys(origin, data, DEFAULTS, kind="section", prefix="[", suffix="]")
    for section, table in data.items():
        if not isinstance(table, dict):
            raise ConfigError(f"{origin}: [{section}] must be a table of keys")
        if section == "model" and arms is not None:
            for key in [k for k in table if k.partition(".")[0] in ARM_TABLES]:
                _merge_arm(cfg, arms, key, table[key], origin, base or Path.cwd())
            table = {k: v for k, v in table.items() if k.partition(".")[0] not in ARM_TABLES}
        if section == "model":  # [model.object] as a table: a chart (object_chart)
            chart = [k for k in table if k.startswith("object.")]
            if isinstance(table.get("object"), dict):
                chart.insert(0, "object")
            for key in chart:
                _merge_chart(cfg, key, table[key], origin)
            table = {k: v for k, v in table.items() if k not in chart}
        known_keys(origin, table, DEFAULTS[section], prefix=f"{section}.")
        for key, value in table.items():
            cfg[section][key] = like(f"{origin}: {section}.{key}", DEFAULTS[section][key], value)


def _parse_override(text: str) -> tuple[str, str, Any]:
    keys, value = parse_override(text)
    return keys[0], ".".join(keys[1:]), value


def load_config(
    path: str | Path | None = None,
    overrides: list[str] | None = None,
    tasks: tuple[str, ...] = TASKS,
) -> dict:
    """Defaults, updated by a TOML file and then by ``section.key=value`` overrides.

    ``tasks``: the paper tasks the configuration will run (default both, which every CLI
    job but ``codegen`` runs); the model's object and effector must be ones they can use.
    Pass ``()`` for a configuration that runs no task.

    Raises
    ------
    ConfigError
        Unreadable file, unknown section or key, wrong type, a non-finite number (also
        inside a list), a value out of range, an object or effector the tasks cannot use,
        mass properties that cannot be derived, a step RK4 is unstable with.
    """
    cfg = copy.deepcopy(DEFAULTS)
    arms: dict = {}  # [model.arm1] / [model.arm2]: raw tables, the folder of their urdf
    if path is not None:
        base = Path(path).expanduser().resolve().parent
        _merge(cfg, read_toml(path, "config file"), str(Path(path)), arms, base)
    for text in overrides or []:
        section, key, value = _parse_override(text)
        _merge(cfg, {section: {key: value}}, f"--set {text}", arms)
    _validate_arms(cfg, arms)
    _validate(cfg, tuple(tasks))
    return cfg


def _validate_arms(cfg: dict, arms: dict) -> None:
    """``model.arms = "scene"`` with both arm tables, each a valid
    :class:`~casroll.arms.spec.ArmSpec`; stored in ``cfg["model"]`` with the ``urdf``
    resolved (an absolute path, or ``casroll:NAME``)."""
    m = cfg["model"]
    if arms and m["arms"] != "scene":
        given = ", ".join(f"[model.{k}]" for k in sorted(arms))
        raise ConfigError(
            f"{given} given with model.arms = {m['arms']!r}: a scene's arm tables need "
            f'model.arms = "scene" (or drop the tables to use the named arms)'
        )
    if m["arms"] != "scene":
        return
    missing = [k for k in ARM_TABLES if k not in arms]
    if missing:
        raise ConfigError(
            f'model.arms = "scene" needs the tables [model.arm1] and [model.arm2]; missing: '
            f"{', '.join(f'[model.{k}]' for k in missing)} (start from 'casroll scene ur5')"
        )
    from casroll.arms.spec import spec_from_table

    for k in ARM_TABLES:
        table, base = arms[k]
        spec = spec_from_table(table, f"model.{k}", base, f"{k}")
        stored = copy.deepcopy(table)
        if not str(table["urdf"]).startswith("casroll:"):
            stored["urdf"] = str(spec.urdf)
        m[k] = stored


def _need(ok: bool, where: str, what: str, value: Any) -> None:
    if not ok:
        raise ConfigError(f"{where} must be {what}, got {value!r}")


def object_chart(m: Mapping[str, Any]) -> UserChart | None:
    """The object's chart when ``m = cfg["model"]`` gives it as a table (``[model.object]``
    with ``chart``, ``parameters``, ``domain``, ``flip_normal``, ``name``), else None.

    Raises
    ------
    ConfigError
        An unknown key, or a chart :class:`~casroll.model.user_chart.UserChart` refuses
        (one line naming the key and the fix).
    """
    table = m["object"]
    if not isinstance(table, dict):
        return None
    known_keys("model.object", table, CHART_KEYS, prefix="model.object.")
    if "chart" not in table:
        raise ConfigError(
            'model.object: a chart table needs chart = ["x(u, v)", "y(u, v)", "z(u, v)"] '
            '(or model.object = "sphere" for a built-in)'
        )
    kw = {k: table[k] for k in ("parameters", "domain", "flip_normal", "name") if k in table}
    try:
        return UserChart(
            tuple(table["chart"]) if isinstance(table["chart"], list) else table["chart"],
            where="model.object",
            **kw,
        )
    except ValueError as err:
        raise ConfigError(str(err)) from None


def object_surface(m: Mapping[str, Any]) -> Surface:
    """The object's surface of ``m = cfg["model"]``: a built-in by name and
    ``object_size``, or the chart of a ``[model.object]`` table (:func:`object_chart`)."""
    chart = object_chart(m)
    if chart is not None:
        return chart.surface
    return surface_from_config(m["object"], m["object_size"], "model.object")


def _task_start_points() -> list[tuple[float, float]]:
    """The object chart points where the paper tasks start their contacts (1, 2)."""
    from casroll.model.layout import ARM_POSE, POSE_UNITS, Layout

    arms = [(tuple(f"{n}_arm{k}" for n in ARM_POSE.names), POSE_UNITS) for k in (1, 2)]
    U = Layout.build(*arms, ("",) * len(EQUATOR_U)).U
    start = np.asarray(EQUATOR_U, float)
    return [tuple(float(x) for x in start[U[b]]) for b in ("U2", "U4")]


def _check_chart_start(chart: UserChart, tasks: tuple[str, ...]) -> None:
    """The paper tasks put the contacts at fixed object chart points: regular there."""
    names = " and ".join(tasks)
    for k, (u, v) in enumerate(_task_start_points(), start=1):
        try:
            chart.check_regular(u, v)
        except ValueError as err:
            raise ConfigError(
                f"{err}; the {names} task{'s' if len(tasks) > 1 else ''} start contact {k} "
                f"at the object chart's (u, v) = ({u:.6g}, {v:.6g}), the +-y sides of the "
                f"built-in sphere chart: write the chart so that it is regular there, like "
                f"that one (r sin u cos v, r sin u sin v, r cos u)"
            ) from None


def _validate(cfg: dict, tasks: tuple[str, ...]) -> None:
    m = cfg["model"]
    chart = object_chart(m)
    for which in ("object", "effector") if chart is None else ("effector",):
        if not isinstance(m[which], str) or m[which] not in _SURFACES:
            raise ConfigError(
                f"model.{which}: unknown surface {m[which]!r}; choose one of {', '.join(_SURFACES)}"
                + (
                    " (or give the object as a [model.object] chart table)"
                    if which == "object"
                    else ""
                )
            )
    if tasks:
        _check_task_surfaces(m, tasks)
        if chart is not None:
            _check_chart_start(chart, tasks)
    if chart is not None:
        m["object"] = chart.table()  # normalised: numbers for the domain
    object_surface(m)
    surface_from_config(m["effector"], m["effector_size"], "model.effector")
    for key in ("object_mass", "effector_mass"):
        _need(m[key] > 0, f"model.{key}", "positive [kg]", m[key])
    _need(len(m["gravity"]) == 3, "model.gravity", "3 numbers [m/s^2]", m["gravity"])
    for key in ("object_inertia", "effector_inertia"):
        v = sorted(m[key])
        _need(
            len(v) in (0, 3) and all(x > 0 for x in v),
            f"model.{key}",
            "[] (derived from the solid) or 3 positive principal moments [Ixx, Iyy, Izz] [kg m^2]",
            m[key],
        )
        if v:  # the one rule of possible inertia (RigidBody's, the URDF reader's)
            try:
                check_inertia(
                    np.diag(v),
                    f"model.{key}",
                    "give moments with the two smaller adding up to at least the largest "
                    "(a thin plate's Izz = Ixx + Iyy is the limit), or [] to derive them",
                    given=m[key],
                )
            except ValueError as err:
                raise ConfigError(str(err)) from None
    _need(
        len(m["plate_size"]) == 3 and all(x > 0 for x in m["plate_size"]),
        "model.plate_size",
        "3 positive lengths [lx, ly, thickness] [m]",
        m["plate_size"],
    )
    try:
        _bodies(cfg, m["object_mass"])
    except ValueError as err:
        raise ConfigError(str(err)) from None
    from casroll.arms.scenes import ARMS

    if m["arms"] not in ARMS:
        raise ConfigError(f"model.arms must be one of {', '.join(ARMS)}, got {m['arms']!r}")
    c = cfg["control"]
    _need(c["zeta"] > 0, "control.zeta", "positive", c["zeta"])
    _need(c["settling_time"] > 0, "control.settling_time", "positive [s]", c["settling_time"])
    _need(c["mu"] > 0, "control.mu", "positive", c["mu"])
    _need(c["fn_min"] >= 0, "control.fn_min", ">= 0 [N]", c["fn_min"])
    _need(0 < c["cone_margin"] <= 1, "control.cone_margin", "in (0, 1]", c["cone_margin"])
    for key, v in cfg["checks"].items():
        _need(v > 0, f"checks.{key}", "positive", v)
    s = cfg["simulate"]
    _need(s["dt"] > 0, "simulate.dt", "positive [s]", s["dt"])
    _need(s["T"] > 0, "simulate.T", "positive [s]", s["T"])
    if s["compiled"] not in ("auto", "yes", "no"):
        raise ConfigError(f"simulate.compiled must be 'auto', 'yes' or 'no', got {s['compiled']!r}")
    if s["control_rate"] < 0:
        raise ConfigError(
            f"simulate.control_rate must be 0 (continuous law) or a rate in Hz, "
            f"got {s['control_rate']}"
        )
    if s["control_rate"] > 0 and s["method"] != "rk4":
        raise ConfigError(
            f"simulate.control_rate = {s['control_rate']:g} Hz (sampled-data control) needs "
            f"simulate.method = 'rk4', got {s['method']!r}: drop one of the two"
        )
    try:
        step = 1.0 / s["control_rate"] if s["control_rate"] > 0 else s["dt"]
        if s["control_rate"] > 0:
            n = step / s["dt"]
            if round(n) < 1 or abs(n - round(n)) > 1e-9 * max(1.0, n):
                raise ValueError(
                    f"the control period 1/{s['control_rate']:g} Hz = {step:.6g} s must be a "
                    f"whole number of steps dt = {s['dt']:g} s"
                )
        check_run_args(step, s["T"], s["every"], s["method"])
        if s["method"] == "rk4":  # refuse an unstable step now; warn at the run
            params = Tracker.params(Gains(c["zeta"], c["settling_time"]), c["fn_min"], c["mu"])
            if s["control_rate"] > 0:
                zoh_gain_check(params, 1.0 / s["control_rate"], quiet=True)
            else:
                rk4_gain_check(params, s["dt"], quiet=True)
    except ValueError as err:
        raise ConfigError(f"simulate: {err}") from None
    p = cfg["plan"]
    if p["scheme"] not in ("radau", "legendre"):
        raise ConfigError(f"plan.scheme must be 'radau' or 'legendre', got {p['scheme']!r}")
    if p["N"] < 2 or not 1 <= p["degree"] <= 9 or p["T"] <= 0:
        raise ConfigError("plan: need N >= 2, 1 <= degree <= 9, T > 0")
    if p["T"] < cfg["grasp_adaptation"]["move_time"]:
        raise ConfigError("plan.T must be at least grasp_adaptation.move_time")
    if not -0.9 < p["mass_error"] < 10:
        raise ConfigError("plan.mass_error is relative: need -0.9 < mass_error < 10")
    half = 0.5 * min(m["plate_size"][:2]) if m["effector"] == "plane" else float("inf")
    _need(
        0 <= p["edge_margin"] < half,
        "plan.edge_margin",
        f">= 0 and below half the plate (model.plate_size {m['plate_size'][:2]} m) [m]",
        p["edge_margin"],
    )
    for task, keys in (("centering", ("offset1", "offset3")),):
        for k in keys:
            if len(cfg[task][k]) != 2:
                raise ConfigError(f"{task}.{k} must have 2 components [m]")
            half = [0.5 * v for v in m["plate_size"][:2]]
            if m["effector"] == "plane" and any(
                abs(o) > h for o, h in zip(cfg[task][k], half, strict=True)
            ):
                raise ConfigError(
                    f"{task}.{k} = {cfg[task][k]} puts the contact off the effector's plate "
                    f"(model.plate_size {m['plate_size'][:2]} m: |offset| <= {half})"
                )
    for task in ("centering", "grasp_adaptation"):
        mt = cfg[task]["move_time"]
        _need(mt >= 0, f"{task}.move_time", ">= 0 [s]", mt)
    r = cfg["task"]  # casroll simulate reorient (ocp.jobs_reorient)
    _need(
        len(r["rotation"]) == 4 and any(v != 0 for v in r["rotation"][:3]),
        "task.rotation",
        "[ax, ay, az, angle_deg]: a non-zero world axis and an angle in degrees",
        r["rotation"],
    )
    for key in ("rolls", "intervals_per_roll"):
        _need(isinstance(r[key], int) and r[key] >= 1, f"task.{key}", "an integer >= 1", r[key])
    for key in ("speed", "dt"):
        _need(r[key] > 0, f"task.{key}", "positive", r[key])
    check_mpc_values(cfg["mpc"])
    check_mujoco_values(cfg["mujoco"])


def check_mujoco_values(m: Mapping[str, Any]) -> None:
    """``[mujoco]`` (``casroll mujoco``): ranges, and times that are whole numbers of
    MuJoCo's 0.1 ms step (the tactile ring buffer and the zero-order hold count steps)."""
    step = 1e-4
    for key, ok, what in (
        ("tactile_noise", _at_least_zero, ">= 0 [m]"),
        ("latency", lambda v: _at_least_zero(v) and v <= 1.0, "in [0, 1] [s]"),
        ("seed", _integer(0), "an integer >= 0"),
        ("object_mass_scale", _positive, "a number > 0 (the plant's mass / the model's)"),
        ("friction_scale", _positive, "a number > 0 (MuJoCo's friction / control.mu)"),
        ("control_rate", lambda v: _positive(v) and v <= 1e4, "a rate in (0, 10000] [Hz]"),
        ("skip", _at_least_zero, ">= 0 [s]"),
    ):
        _need(ok(m[key]), f"mujoco.{key}", what, m[key])
    for key, n in (
        ("latency", m["latency"] / step),
        ("control_rate", 1 / m["control_rate"] / step),
    ):
        if abs(n - round(n)) > 1e-6 * max(1.0, n):
            raise ConfigError(
                f"mujoco.{key} = {m[key]!r} must make a whole number of MuJoCo steps of "
                f"{step:g} s (latency a multiple of 0.1 ms; control period 1/rate likewise)"
            )


def _real(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _positive(v: Any) -> bool:
    return _real(v) and v > 0


def _at_least_zero(v: Any) -> bool:
    return _real(v) and v >= 0


def _integer(low: int, high: float = math.inf) -> Callable[[Any], bool]:
    def ok(v: Any) -> bool:
        return isinstance(v, int) and not isinstance(v, bool) and low <= v <= high

    return ok


#: The range of every numeric ``[mpc]`` key (the robustness scenario,
#: ``ocp.robustness.Scenario``, checks its fields with the same table). The choices of the
#: string keys (``solver``, ``replan_scheme``, ``replan_tail``, ``replan_reduced``,
#: ``controllers``), ``replan_reduced_pivot_order`` and the relations between keys and
#: other sections (``replan_period`` a whole number of ``control_period``, ``plan.T`` too;
#: the horizon within the plan; the push within the episode) are checked by the scenario
#: (``casroll mpc`` does so before any folder or planning).
#:
#: :meta hide-value:
MPC_RANGES: dict[str, tuple[Callable[[Any], bool], str]] = {
    "mass_error": (
        lambda v: _real(v) and v > -1,
        "> -1 (the model's object mass is model.object_mass (1 + mass_error))",
    ),
    "mu_factor": (_positive, "positive (the true friction is mu_factor control.mu)"),
    "push_force": (
        lambda v: len(v) == 3 and all(_real(x) for x in v),
        "3 finite numbers [N] (world axes)",
    ),
    "push_start": (_at_least_zero, ">= 0 [s]"),
    "push_duration": (_at_least_zero, ">= 0 [s]"),
    "noise_contact": (_at_least_zero, "a standard deviation >= 0 [m]"),
    "noise_position": (_at_least_zero, "a standard deviation >= 0 [m]"),
    "noise_angle": (_at_least_zero, "a standard deviation >= 0 [rad]"),
    "seed": (_integer(0), "an integer >= 0 (the seed of numpy's random generator)"),
    "control_period": (_positive, "positive [s]"),
    "integral_time": (_positive, "positive [s] (Ki = Kp / integral_time)"),
    "integral_limit": (_positive, "positive (the largest |Ki xi|, output acceleration units)"),
    "horizon": (_integer(1), "an integer >= 1 (MPC steps)"),
    "step": (_positive, "positive [s]"),
    "cone_margin": (
        lambda v: _real(v) and 0 < v <= 1,
        "in (0, 1] (the MPC's design cone, a fraction of control.mu)",
    ),
    "margin": (_at_least_zero, ">= 0 [N]"),
    "mu_torsion": (_positive, "positive [m]"),
    "facets": (_integer(3), "an integer >= 3 (sides of the friction pyramid)"),
    "replan_period": (_positive, "positive [s]"),
    "replan_window": (_positive, "positive [s]"),
    "replan_N": (_integer(2), "an integer >= 2"),
    "recovery_time": (_positive, "positive [s]"),
    "replan_tol": (_positive, "positive"),
    "replan_constr_viol_tol": (_positive, "positive"),
    "replan_mu_init": (_positive, "positive"),
    "replan_max_iter": (_integer(1), "an integer >= 1"),
    "replan_feas_tol": (_positive, "positive"),
    "replan_degree": (_integer(1, 9), "an integer in 1..9"),
}


def check_mpc_values(values: Mapping[str, Any], names: Mapping[str, str] | None = None) -> None:
    """Raise :class:`ConfigError` (one line naming the key) unless every numeric ``[mpc]``
    key in ``values`` is in its range (:data:`MPC_RANGES`). ``names`` maps a key to the
    name shown (default ``mpc.<key>``)."""
    for key, (ok, what) in MPC_RANGES.items():
        if key in values and not ok(values[key]):
            name = (names or {}).get(key, f"mpc.{key}")
            raise ConfigError(f"{name} must be {what}, got {values[key]!r}")


def _check_task_surfaces(m: dict, tasks: tuple[str, ...]) -> None:
    names = " and ".join(tasks)
    for which, usable in (("object", TASK_OBJECTS), ("effector", TASK_EFFECTORS)):
        if which == "object" and isinstance(m["object"], dict):
            continue  # a chart: judged by its start points (_check_chart_start)
        if m[which] not in usable:
            raise ConfigError(
                f"model.{which} = {m[which]!r} cannot be used by the {names} task"
                f"{'s' if len(tasks) > 1 else ''}: {TASK_SURFACES_WHY[which]}; usable "
                f"{which} types: {', '.join(usable)}"
            )


def surface_from_config(kind: str, size: list[float], where: str = "surface") -> Surface:
    """A built-in surface by name and size list (see ``DEFAULTS['model']``)."""
    if kind not in _SURFACES:
        raise ConfigError(
            f"{where}: unknown surface {kind!r}; choose one of {', '.join(_SURFACES)}"
        )
    make, n = _SURFACES[kind]
    if len(size) != n:
        raise ConfigError(f"{where}: a {kind} takes {n} size value(s), got {size}")
    try:
        return make(*size)
    except ValueError as err:
        raise ConfigError(f"{where}: {err}") from None


def _bodies(cfg: dict, mass: float) -> dict:
    """The bodies' keyword arguments of :func:`paper_system` for ``cfg['model']``."""
    m = cfg["model"]
    out: dict[str, Any] = {"plate": tuple(m["plate_size"])}
    if m["object_inertia"]:  # explicit; scaled with the mass under a mass error
        scale = mass / m["object_mass"]
        out["obj_body"] = RigidBody(mass, np.diag(m["object_inertia"]) * scale)
    elif (chart := object_chart(m)) is not None:  # the solid the closed chart bounds
        out["obj_body"] = solid_body(chart, mass)
    else:
        obj = surface_from_config(m["object"], m["object_size"], "model.object")
        out["obj_body"] = solids.object_body(obj, mass)
    for k in (1, 2):
        eff = surface_from_config(m["effector"], m["effector_size"], "model.effector")
        if m["effector_inertia"]:
            com = (0.0, 0.0, -0.5 * m["plate_size"][2]) if m["effector"] == "plane" else (0, 0, 0)
            body = RigidBody(m["effector_mass"], np.diag(m["effector_inertia"]), com)
        else:
            body = solids.effector_body(eff, m["effector_mass"], out["plate"], f"effector{k}_body")
        out[f"effector{k}_body"] = body
    return out


def build_system(cfg: dict, object_mass: float | None = None) -> TwoArmSystem:
    """The two-arm system described by ``cfg['model']`` (object mass may be overridden).

    Mass properties follow the surfaces (:mod:`casroll.model.solids`) unless
    ``model.object_inertia`` / ``model.effector_inertia`` give them (principal moments
    about the centre of mass: the object frame's origin, an effector's frame origin or,
    for a plane, the plate's centre ``thickness/2`` behind the face).
    """
    m = cfg["model"]
    mass = m["object_mass"] if object_mass is None else object_mass
    kw = {
        "obj": object_surface(m),
        "effector1": surface_from_config(m["effector"], m["effector_size"], "model.effector"),
        "effector2": surface_from_config(m["effector"], m["effector_size"], "model.effector"),
        "gravity": tuple(m["gravity"]),
    }
    try:
        kw.update(_bodies(cfg, mass))
        if m["arms"] == "free":
            return paper_system(**kw)
        from casroll.arms import scenes  # URDF arms need the optional adam-robotics

        if m["arms"] == "scene":  # [model.arm1] / [model.arm2] (load_config checked them)
            from casroll.arms.spec import spec_from_table

            specs = [spec_from_table(m[k], f"model.{k}", None, k) for k in ARM_TABLES]
            return scenes.scene_system(*specs, **kw)

        # The effector bodies (the plates) become the arms' payloads.
        return scenes.arms_system(m["arms"], **kw)
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise ConfigError(f"model.arms = {m['arms']!r}: {err}") from None
    except ValueError as err:
        raise ConfigError(str(err)) from None
