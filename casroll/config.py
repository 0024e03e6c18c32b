"""Run configuration: defaults, TOML files and ``section.key=value`` overrides, validated.

Every key has a default below; a TOML file or a ``--set`` flag may change any of them.
Unknown sections or keys and values of the wrong type are rejected with a message that
lists what is allowed, before anything is computed or written.
"""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path
from typing import Any

from casroll.geometry import Cylinder, Ellipsoid, Plane, Sphere, Surface, Torus
from casroll.rigid import RigidBody
from casroll.system import TwoArmSystem, paper_system

__all__ = ["DEFAULTS", "ConfigError", "build_system", "load_config", "surface_from_config"]


class ConfigError(ValueError):
    """A configuration file or override is invalid."""


DEFAULTS: dict[str, dict[str, Any]] = {
    "model": {
        "object": "sphere",  # sphere | ellipsoid | cylinder | torus
        "object_size": [0.1],  # sphere [r]; ellipsoid [a, b, c]; cylinder [r]; torus [R, r]
        "object_mass": 2.0,  # kg
        "effector": "plane",  # plane | sphere | cylinder | torus
        "effector_size": [],  # as object_size; empty for the plane
        "effector_mass": 1.0,  # kg
        "gravity": [0.0, 0.0, -9.81],  # m/s^2
    },
    "control": {
        "zeta": 0.65,
        "settling_time": 0.5,  # s (2 %)
        "fn_min": 1.0,  # N
        "mu": 0.5,
        "cone_margin": 0.9,  # the law keeps |Ft| <= cone_margin * mu * fn
    },
    "simulate": {
        "dt": 1e-3,  # s (RK4 step)
        "T": 3.0,  # s
        "method": "rk4",  # rk4 | cvodes
        "every": 10,  # keep every n-th step
        "compiled": "auto",  # auto (compiled if a C compiler works) | yes | no (SX VM)
        "control_rate": 0.0,  # Hz; 0 = continuous law, else sampled-data (zero-order hold)
    },
    "centering": {
        "offset1": [0.04, -0.03],  # m, initial contact on effector 1
        "offset3": [-0.03, 0.04],  # m, initial contact on effector 2
        "lift": 0.1,  # m
        "move_time": 2.0,  # s
    },
    "grasp_adaptation": {
        "lower": 0.5,  # rad the contacts roll down the ball
        "shift": 0.2,  # m sideways
        "move_time": 2.0,  # s
    },
    "plan": {
        "N": 40,
        "degree": 3,
        "scheme": "radau",  # radau | legendre
        "T": 3.0,  # s (the object moves for grasp_adaptation.move_time, then holds)
        "mass_error": 0.1,  # relative error of the tracker's object mass
    },
    "codegen": {
        "flags": "",  # "" = casroll.codegen.DEFAULT_FLAGS (per source group)
    },
    "mpc": {  # casroll mpc: the robustness scenario (ocp.robustness.Scenario)
        "mass_error": -0.2,  # the model's object mass = model.object_mass (1 + mass_error)
        "mu_factor": 0.9,  # true mu = mu_factor * control.mu
        "push_force": [0.0, 0.0, -5.0],  # N, world axes, through the object's centre
        "push_start": 1.0,  # s
        "push_duration": 0.05,  # s
        "noise_contact": 0.2e-3,  # m, along the surfaces
        "noise_position": 0.5e-3,  # m, object position
        "noise_angle": 0.5e-3,  # rad, object angles
        "seed": 1,
        "control_period": 1e-3,  # s (the controllers run sampled, torques held)
        "integral_time": 0.5,  # s, Ki = Kp / integral_time
        "integral_limit": 5.0,  # largest |Ki xi| (output acceleration units)
        "horizon": 10,  # MPC steps
        "step": 0.01,  # s, MPC step
        "cone_margin": 0.5,  # the MPC's design cone, fraction of control.mu
        "margin": 0.5,  # N, inside the MPC's friction pyramid
        "mu_torsion": 0.02,  # m, torsion cone |Mz| <= mu_torsion fn
        "facets": 8,  # sides of the friction pyramid
        "solver": "daqp",  # conic plugin: daqp | qpoases | osqp | highs | proxqp | ipqp
        "replan": True,
        "replan_period": 0.1,  # s, a whole number of control periods
        "replan_window": 1.0,  # s
        "replan_N": 20,  # intervals of the re-planned window
        "recovery_time": 0.5,  # s, the window's path returns to the task's path
        "controllers": "tracker,tracker+I,mpc+replan",  # + tracker+I@mpc_cone (ablation)
    },
    "crosscheck": {  # MuJoCo replay (casroll crosscheck; docs/crosscheck.md)
        "T": 0.0,  # s replayed from the start (0: the whole recording)
        "dt": 1e-4,  # s, MuJoCo time step
        "time_constant": 5e-4,  # s, contact solref time constant (>= 2 dt)
        "damping_ratio": 1.0,
        "impratio": 100.0,
        "solimp": [0.9, 0.95, 0.001, 0.5, 2.0],
        "cone": "elliptic",  # elliptic | pyramidal
        "condim": 4,  # 3 | 4 (soft finger) | 6
        "friction": 0.0,  # MuJoCo's Coulomb friction (0: control.mu, the model's)
        "torsional": 0.05,  # m, torsional friction (spin moment per newton of fn)
        "noslip_iterations": 0,
        "target_position": 1e-3,  # m
        "target_loci": 2e-3,  # m
        "target_normal_force": 0.05,  # relative
    },
}

_SURFACES = {
    "plane": (Plane, 0),
    "sphere": (Sphere, 1),
    "ellipsoid": (Ellipsoid, 3),
    "cylinder": (Cylinder, 1),
    "torus": (Torus, 2),
}


def _check_value(where: str, default: Any, value: Any) -> Any:
    if isinstance(default, bool):
        ok = isinstance(value, bool)
    elif isinstance(default, int):
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif isinstance(default, float):
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        if ok:
            value = float(value)
            ok = math.isfinite(value)
    elif isinstance(default, str):
        ok = isinstance(value, str)
    elif isinstance(default, list):
        ok = isinstance(value, list) and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value
        )
        if ok:
            value = [float(v) for v in value]
    else:  # pragma: no cover - all defaults are of the types above
        ok = True
    if not ok:
        raise ConfigError(
            f"{where}: expected a value like {default!r} ({type(default).__name__}), got {value!r}"
        )
    return value


def _merge(cfg: dict, data: dict, origin: str) -> None:
    for section, table in data.items():
        if section not in DEFAULTS:
            raise ConfigError(
                f"{origin}: unknown section [{section}]; valid sections: {', '.join(DEFAULTS)}"
            )
        if not isinstance(table, dict):
            raise ConfigError(f"{origin}: [{section}] must be a table of keys")
        for key, value in table.items():
            if key not in DEFAULTS[section]:
                raise ConfigError(
                    f"{origin}: unknown key {section}.{key}; valid keys of [{section}]: "
                    f"{', '.join(DEFAULTS[section])}"
                )
            cfg[section][key] = _check_value(
                f"{origin}: {section}.{key}", DEFAULTS[section][key], value
            )


def _parse_override(text: str) -> tuple[str, str, Any]:
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise ConfigError(f"override {text!r}: use section.key=value, e.g. control.mu=0.6")
    lhs, rhs = text.split("=", 1)
    section, key = lhs.strip().split(".", 1)
    try:
        value = tomllib.loads(f"v = {rhs.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = rhs.strip()  # a bare word is a string
    return section, key, value


def load_config(path: str | Path | None = None, overrides: list[str] | None = None) -> dict:
    """Defaults, updated by a TOML file and then by ``section.key=value`` overrides.

    Raises
    ------
    ConfigError
        Unreadable file, unknown section or key, wrong type, or an invalid model choice.
    """
    cfg = copy.deepcopy(DEFAULTS)
    if path is not None:
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text(encoding="utf-8-sig"))  # a BOM is harmless
        except FileNotFoundError:
            raise ConfigError(f"config file {p} does not exist") from None
        except IsADirectoryError:
            raise ConfigError(f"config file {p} is a folder, not a TOML file") from None
        except UnicodeDecodeError as err:
            raise ConfigError(
                f"config file {p} is not UTF-8 text (byte {err.start}): TOML files are UTF-8"
            ) from None
        except OSError as err:
            raise ConfigError(f"cannot read config file {p}: {err.strerror or err}") from None
        except tomllib.TOMLDecodeError as err:
            raise ConfigError(f"config file {p} is not valid TOML: {err}") from None
        _merge(cfg, data, str(p))
    for text in overrides or []:
        section, key, value = _parse_override(text)
        _merge(cfg, {section: {key: value}}, f"--set {text}")
    _validate(cfg)
    return cfg


def _validate(cfg: dict) -> None:
    m = cfg["model"]
    for which in ("object", "effector"):
        surface_from_config(m[which], m[f"{which}_size"], f"model.{which}")
    for key in ("object_mass", "effector_mass"):
        if m[key] <= 0:
            raise ConfigError(f"model.{key} must be positive, got {m[key]}")
    if len(m["gravity"]) != 3:
        raise ConfigError("model.gravity must have 3 components [m/s^2]")
    c = cfg["control"]
    if c["zeta"] <= 0 or c["settling_time"] <= 0 or c["mu"] <= 0 or c["fn_min"] < 0:
        raise ConfigError("control: need zeta > 0, settling_time > 0, mu > 0, fn_min >= 0")
    if not 0 < c["cone_margin"] <= 1:
        raise ConfigError("control.cone_margin must be in (0, 1]")
    s = cfg["simulate"]
    if s["dt"] <= 0 or s["T"] <= 0 or s["every"] < 1:
        raise ConfigError("simulate: need dt > 0, T > 0, every >= 1")
    if s["method"] not in ("rk4", "cvodes"):
        raise ConfigError(f"simulate.method must be 'rk4' or 'cvodes', got {s['method']!r}")
    if s["compiled"] not in ("auto", "yes", "no"):
        raise ConfigError(f"simulate.compiled must be 'auto', 'yes' or 'no', got {s['compiled']!r}")
    if s["control_rate"] < 0:
        raise ConfigError(
            f"simulate.control_rate must be 0 (continuous law) or a rate in Hz, "
            f"got {s['control_rate']}"
        )
    p = cfg["plan"]
    if p["scheme"] not in ("radau", "legendre"):
        raise ConfigError(f"plan.scheme must be 'radau' or 'legendre', got {p['scheme']!r}")
    if p["N"] < 2 or not 1 <= p["degree"] <= 9 or p["T"] <= 0:
        raise ConfigError("plan: need N >= 2, 1 <= degree <= 9, T > 0")
    if p["T"] < cfg["grasp_adaptation"]["move_time"]:
        raise ConfigError("plan.T must be at least grasp_adaptation.move_time")
    if not -0.9 < p["mass_error"] < 10:
        raise ConfigError("plan.mass_error is relative: need -0.9 < mass_error < 10")
    for task, keys in (("centering", ("offset1", "offset3")),):
        for k in keys:
            if len(cfg[task][k]) != 2:
                raise ConfigError(f"{task}.{k} must have 2 components [m]")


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


def build_system(cfg: dict, object_mass: float | None = None) -> TwoArmSystem:
    """The two-arm system described by ``cfg['model']`` (object mass may be overridden)."""
    m = cfg["model"]
    mass = m["object_mass"] if object_mass is None else object_mass
    obj = surface_from_config(m["object"], m["object_size"], "model.object")
    eff = surface_from_config(m["effector"], m["effector_size"], "model.effector")
    if m["object"] == "sphere":
        body = RigidBody.solid_sphere(mass, m["object_size"][0])
    else:
        # Inertia of the bounding ellipsoid of the size values (a documented approximation).
        a = (list(m["object_size"]) * 3)[:3]
        body = RigidBody(
            mass,
            (
                (0.2 * mass * (a[1] ** 2 + a[2] ** 2), 0, 0),
                (0, 0.2 * mass * (a[0] ** 2 + a[2] ** 2), 0),
                (0, 0, 0.2 * mass * (a[0] ** 2 + a[1] ** 2)),
            ),
        )
    return paper_system(
        obj=obj,
        obj_body=body,
        effector1=eff,
        effector2=surface_from_config(m["effector"], m["effector_size"], "model.effector"),
        effector_mass=m["effector_mass"],
        gravity=tuple(m["gravity"]),
        radius=m["object_size"][0] if m["object"] == "sphere" else 0.1,
    )
