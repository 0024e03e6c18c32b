"""An arm of a scene as data: :class:`ArmSpec`, from Python or from a ``[model.armK]`` table.

A spec says which URDF chain an arm is and where it stands; :meth:`ArmSpec.arm` builds the
:class:`~casroll.arms.urdf.URDFArm`. The named URDF scenes are specs
(:func:`casroll.arms.scenes.named_specs`), and the files ``casroll/data/scenes/*.toml``
(printed by ``casroll scene NAME``) are the same specs as configuration tables, so a copy
of one is the start of a scene of your own::

    [model]
    arms = "scene"

    [model.arm1]
    urdf = "my_arm.urdf"            # relative to this file; "casroll:NAME" = a shipped URDF
    tip = "tool0"                   # the flange link (the chain ends there)
    root = "base_link"              # the link fixed in the world
    base_position = [0.0, 0.8, 0.5] # m, the root's origin in the world
    base_rpy = [0.0, 0.0, 1.5708]   # rad, the root's roll-pitch-yaw
    effector_xyz = [0.0, 0.0, 0.01] # m, the effector frame (contact face) from the tip
    effector_rpy = [0.0, 0.0, 0.0]  # rad
    home = [0.3, -2.8, -1.4, -1.5, -1.3, -0.2]  # rad, where the numerical IK starts
    name = "my_arm_1"               # an identifier (prefix of the arm's Function names)
    # payload = "effector"          # default: the [model] effector's body (the plate)
    # [model.arm1.payload]          # or a plate: size = [lx, ly, thickness], mass = 1.0
    #                               # or a body: mass, inertia = [Ixx, Iyy, Izz] or 6
    #                               #   entries [ixx, ixy, ixz, iyy, iyz, izz], com = [x, y, z]
    # [model.arm1.joint_limits]     # rad, replacing the URDF's
    # elbow_joint = [-3.0, 3.0]

Every bad key, type or path is a one-line :class:`~casroll.base.errors.ConfigError`
naming the key (``model.arm1.base_rpy: ...``), checked through :mod:`casroll.base.toml`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from casroll.base.errors import ConfigError
from casroll.base.toml import known_keys, like, number
from casroll.model.rigid import RigidBody, check_inertia

__all__ = [
    "EFFECTOR",
    "SCENES",
    "ArmSpec",
    "payload_from_table",
    "scene_file",
    "scene_text",
    "spec_from_table",
]

#: ``ArmSpec.payload`` default: the system's effector body (the ``[model]`` plate).
EFFECTOR = "effector"
#: The prefix of a URDF shipped with casroll in a ``urdf`` key (``"casroll:ur5_robot.urdf"``).
SHIPPED = "casroll:"

_SCENES_DIR = Path(__file__).resolve().parent.parent / "data" / "scenes"
#: The scene files shipped in ``casroll/data/scenes`` (``casroll scene NAME``).
SCENES = ("ur5", "panda")

_KEYS = (
    "urdf",
    "tip",
    "root",
    "base_position",
    "base_rpy",
    "effector_xyz",
    "effector_rpy",
    "payload",
    "home",
    "posture",
    "joint_limits",
    "name",
)


@dataclass(frozen=True)
class ArmSpec:
    """One URDF arm of a scene (fields as :class:`~casroll.arms.urdf.URDFArm`'s).

    ``payload`` is :data:`EFFECTOR` (the system's effector body, which
    :func:`casroll.scenario.config.build_system` derives from ``model.effector_mass`` and
    ``model.plate_size``), ``None`` (nothing on the flange) or a
    :class:`~casroll.model.rigid.RigidBody` in the effector frame. ``joint_limits`` is a
    tuple of ``(joint, lower, upper)`` [rad] (a tuple, so the spec stays hashable).
    """

    urdf: str | Path
    tip: str
    root: str = "base_link"
    base_position: tuple = (0.0, 0.0, 0.0)
    base_rpy: tuple = (0.0, 0.0, 0.0)
    effector_xyz: tuple = (0.0, 0.0, 0.0)
    effector_rpy: tuple = (0.0, 0.0, 0.0)
    payload: RigidBody | str | None = EFFECTOR
    home: tuple | None = None
    posture: tuple | None = None
    joint_limits: tuple = field(default=())
    name: str = "urdf_arm"

    def arm(self, effector_body: RigidBody | None = None):
        """The :class:`~casroll.arms.urdf.URDFArm`; ``effector_body`` is the payload when
        ``payload`` is :data:`EFFECTOR`."""
        from casroll.arms.urdf import URDFArm

        payload = effector_body if self.payload == EFFECTOR else self.payload
        return URDFArm(
            resolve_urdf(self.urdf),
            tip=self.tip,
            root=self.root,
            base_position=tuple(self.base_position),
            base_rpy=tuple(self.base_rpy),
            payload=payload,
            effector_xyz=tuple(self.effector_xyz),
            effector_rpy=tuple(self.effector_rpy),
            joint_limits={j: (lo, hi) for j, lo, hi in self.joint_limits} or None,
            home=None if self.home is None else tuple(self.home),
            posture=None if self.posture is None else tuple(self.posture),
            name=self.name,
        )


def resolve_urdf(urdf: str | Path, base: Path | None = None) -> Path:
    """``casroll:NAME`` -> the shipped URDF; a relative path -> under ``base`` (default:
    the working folder)."""
    text = str(urdf)
    if text.startswith(SHIPPED):
        from casroll.arms.urdf_chain import data_file

        return data_file(text[len(SHIPPED) :])
    p = Path(text).expanduser()
    return p if p.is_absolute() or base is None else (base / p).resolve()


def _vec3(where: str, value: Any) -> tuple[float, float, float]:
    v = like(where, [0.0], value)
    if len(v) != 3:
        raise ConfigError(f"{where}: expected 3 numbers, got {value!r}")
    return tuple(v)


def _text(where: str, value: Any, what: str) -> str:
    if not isinstance(value, str) or not value:
        raise ConfigError(f"{where}: expected {what} (a string), got {value!r}")
    return value


def payload_from_table(where: str, value: Any) -> RigidBody | str | None:
    """``"effector"``, ``"none"`` or a table (a plate: ``size``, ``mass``; a body:
    ``mass``, ``inertia``, ``com``) -> :attr:`ArmSpec.payload`."""
    if value == EFFECTOR:
        return EFFECTOR
    if value == "none":
        return None
    if not isinstance(value, dict):
        raise ConfigError(
            f'{where}: expected "effector" (the [model] effector\'s body), "none" or a table '
            f"(size = [lx, ly, thickness] and mass for a plate; mass, inertia and com for a "
            f"body), got {value!r}"
        )
    if "size" in value:
        known_keys(where, value, ("size", "mass"), prefix=f"{where}.")
        size = _vec3(f"{where}.size", value["size"])
        if not all(s > 0 for s in size):
            raise ConfigError(f"{where}.size: expected 3 positive lengths [m], got {size}")
        m = number(f"{where}.mass", value.get("mass", 1.0))
        if not m > 0:
            raise ConfigError(f"{where}.mass: expected a positive mass [kg], got {m!r}")
        lx, ly, t = size
        return RigidBody.box(m, lx, ly, t, com=(0.0, 0.0, -t / 2))
    known_keys(where, value, ("mass", "inertia", "com"), prefix=f"{where}.")
    for key in ("mass", "inertia"):
        if key not in value:
            raise ConfigError(
                f"{where}: a body needs mass and inertia (or size and mass for a plate); "
                f"{where}.{key} is missing"
            )
    m = number(f"{where}.mass", value["mass"])
    if not m > 0:
        raise ConfigError(f"{where}.mass: expected a positive mass [kg], got {m!r}")
    inertia = like(f"{where}.inertia", [0.0], value["inertia"])
    if len(inertia) == 3:
        tensor = np.diag(inertia)
    elif len(inertia) == 6:
        ixx, ixy, ixz, iyy, iyz, izz = inertia
        tensor = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    else:
        raise ConfigError(
            f"{where}.inertia: expected [Ixx, Iyy, Izz] or [ixx, ixy, ixz, iyy, iyz, izz] "
            f"[kg m^2] about the centre of mass, got {value['inertia']!r}"
        )
    try:
        check_inertia(tensor, f"{where}.inertia", "fix the payload's inertia", given=inertia)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    com = _vec3(f"{where}.com", value.get("com", [0.0, 0.0, 0.0]))
    return RigidBody(m, tensor, com)


def spec_from_table(table: Any, where: str, base: Path | None, name: str) -> ArmSpec:
    """A ``[model.armK]`` table -> :class:`ArmSpec` (``where``: ``"model.arm1"``; ``base``:
    the folder relative ``urdf`` paths start from; ``name``: the default arm name). The URDF
    is read and its chain checked now (a missing file, an unknown root or tip, ...)."""
    if not isinstance(table, dict):
        raise ConfigError(f"{where} must be a table of keys ([{where}]), got {table!r}")
    known_keys(where, table, _KEYS, prefix=f"{where}.")
    for key in ("urdf", "tip"):
        if key not in table:
            raise ConfigError(
                f"{where}.{key} is missing: an arm needs urdf (the file) and tip (the flange link)"
            )
    urdf_text = _text(f"{where}.urdf", table["urdf"], "a path to a URDF file")
    try:
        urdf = resolve_urdf(urdf_text, base)
    except ValueError as err:
        raise ConfigError(f"{where}.urdf: {err}") from None
    if not urdf.is_file():
        rel = "" if Path(urdf_text).is_absolute() else f" (relative to {base or Path.cwd()})"
        raise ConfigError(
            f"{where}.urdf: {urdf} is not a file{rel}; give the URDF's path relative to "
            f"the config file, or casroll:NAME for a shipped URDF"
        )
    kw: dict[str, Any] = {"urdf": urdf, "tip": _text(f"{where}.tip", table["tip"], "a link")}
    if "root" in table:
        kw["root"] = _text(f"{where}.root", table["root"], "a link")
    for key in ("base_position", "base_rpy", "effector_xyz", "effector_rpy"):
        if key in table:
            kw[key] = _vec3(f"{where}.{key}", table[key])
    for key in ("home", "posture"):
        if key in table:
            kw[key] = tuple(like(f"{where}.{key}", [0.0], table[key]))
    if "payload" in table:
        kw["payload"] = payload_from_table(f"{where}.payload", table["payload"])
    limits = table.get("joint_limits", {})
    if not isinstance(limits, dict):
        raise ConfigError(
            f"{where}.joint_limits: expected a table of joint = [lower, upper] [rad], "
            f"got {limits!r}"
        )
    rows = []
    for joint, val in limits.items():
        lo_hi = like(f"{where}.joint_limits.{joint}", [0.0], val)
        if len(lo_hi) != 2 or not lo_hi[0] < lo_hi[1]:
            raise ConfigError(
                f"{where}.joint_limits.{joint}: expected [lower, upper] [rad] with lower < "
                f"upper, got {val!r}"
            )
        rows.append((joint, *lo_hi))
    kw["joint_limits"] = tuple(rows)
    arm_name = _text(f"{where}.name", table.get("name", name), "an identifier")
    if not arm_name.isidentifier():
        raise ConfigError(
            f"{where}.name: {arm_name!r} is not an identifier (letters, digits, _; "
            f"it prefixes the arm's Function names)"
        )
    kw["name"] = arm_name
    spec = ArmSpec(**kw)
    try:  # read the URDF and check the chain, home and posture now (no adam yet)
        arm = spec.arm(None)
        if spec.posture is not None and arm.redundancy >= 1:
            arm.posture_weights()
    except ValueError as err:
        msg = str(err)
        key = "urdf"
        for k, marks in (
            ("tip", (f"no link {spec.tip!r}", f"{spec.tip!r} is not below")),
            ("root", (f"no link {spec.root!r}", "revolute joints (")),
            ("home", ("home needs",)),
            ("posture", ("posture needs",)),
            ("joint_limits", ("joint_limits: ", "joint_limits[")),
        ):
            if any(m in msg for m in marks):
                key = k
                break
        # The URDF's own <limit>: the fix in a scene file is the override table.
        msg = re.sub(
            r"URDFArm\(joint_limits=\{'(\w+)': \(lower, upper\)\}\)",
            lambda m: f"[{where}.joint_limits] {m.group(1)} = [lower, upper]",
            msg,
        )
        raise ConfigError(f"{where}.{key}: {msg}") from None
    if spec.posture is not None and arm.redundancy < 1:  # was dropped silently
        raise ConfigError(
            f"{where}.posture: the chain has {arm.n} joints and no redundancy, so there is no "
            f"posture output to weight (a 7-joint arm has one): drop posture"
        )
    return spec


def scene_file(name: str) -> Path:
    """The shipped scene file ``casroll/data/scenes/NAME.toml``."""
    if name not in SCENES:
        raise ConfigError(f"no shipped scene {name!r}; shipped scenes: {', '.join(SCENES)}")
    return _SCENES_DIR / f"{name}.toml"


def scene_text(name: str) -> str:
    """The text of a shipped scene file (what ``casroll scene NAME`` prints)."""
    return scene_file(name).read_text(encoding="utf-8")
