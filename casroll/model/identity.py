"""What a model is made of, as JSON, and its hash: to tell whether two models are the same.

A plan, a simulation or a compiled library made for one model must not be used silently
with another. :func:`model_definition` describes a :class:`~casroll.model.system.TwoArmSystem`
by its physics (the three surfaces with their chart expressions, the object's mass
properties, the arms and gravity; not the Function-name prefix), :func:`model_hash` is
the SHA-256 of its canonical JSON, and :func:`definition_changes` lists the differences
of two definitions in words ("object: Sphere(radius=0.15) (plan) != Sphere(radius=0.1)
(here)").

**The one identity rule** (:func:`recorded_model_changes`), used by every consumer of a
saved plan or run (``Plan.model_changes`` / ``check_model`` for ``casroll compare``,
``casroll.io.recording.model_mismatch`` / ``check_model`` for ``crosscheck`` and
``export``): a file that records its model's definition was made with ``system`` exactly
when that definition is ``system``'s (equal hashes; else the differences are named). The
file's numbers are not asked: a plan satisfies the model's contact constraints only to
its collocation's accuracy (3.4e-4 m of gap at the collocation points of a valid
``plan.N = 10`` plan), so a residual test refused plans of this very model. Only a file
that records no model (a run saved through the API, files from before models were
recorded) leaves the question open (``None``); :mod:`casroll.io.recording` then tests a
run by its physics and refuses a plan, as ``Plan.check_model`` does.
"""

from __future__ import annotations

import hashlib
import json

__all__ = [
    "definition_changes",
    "definition_hash",
    "model_definition",
    "model_hash",
    "recorded_model_changes",
]

#: Bump when the definition's layout changes (older records then compare as different).
DEFINITION_FORMAT = 1


def _surface(s) -> dict:
    return {
        "repr": repr(s),
        "chart": str(s.chart),
        "flip_normal": bool(getattr(s, "flip_normal", False)),
    }


def _arm(arm) -> dict | str:
    """An arm's definition: its own ``definition()`` where it has one (a URDF arm: the
    parsed chain's content, not the file's path), else its ``repr``."""
    definition = getattr(arm, "definition", None)
    return definition() if callable(definition) else repr(arm)


def model_definition(system) -> dict:
    """JSON-able description of the physics of ``system`` (a ``TwoArmSystem``)."""
    b = system.obj_body
    return {
        "format": DEFINITION_FORMAT,
        "effector1": _surface(system.effector1),
        "object": _surface(system.obj),
        "effector2": _surface(system.effector2),
        "object_body": {
            "mass": float(b.mass),
            "inertia": [[float(v) for v in row] for row in b.inertia],
            "com": [float(v) for v in b.com],
        },
        "arm1": _arm(system.arm1),
        "arm2": _arm(system.arm2),
        "gravity": [float(v) for v in system.gravity],
    }


def definition_hash(definition: dict) -> str:
    """SHA-256 (hex) of the canonical JSON of a definition."""
    text = json.dumps(definition, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def model_hash(system) -> str:
    """:func:`definition_hash` of :func:`model_definition`."""
    return definition_hash(model_definition(system))


def flatten(d, prefix: str = "") -> dict:
    """``{"a.b": v}`` for a nested dict ``{"a": {"b": v}}`` (keys joined with dots)."""
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _rounded(v):
    if isinstance(v, float):
        return float(f"{v:.6g}")
    if isinstance(v, (list, tuple)):
        return [_rounded(x) for x in v]
    return v


def _short(v, n: int = 80) -> str:
    s = v if isinstance(v, str) else json.dumps(_rounded(v))
    return s if len(s) <= n else s[: n - 3] + "..."


def definition_changes(a: dict, b: dict, names: tuple[str, str] = ("a", "b")) -> list[str]:
    """The differences of two definitions, one line each, e.g.
    ``"object: Sphere(radius=0.15) (plan) != Sphere(radius=0.1) (here)"``.

    A surface whose ``repr`` differs is reported once (not its chart as well).
    """
    lines = []
    # An entry recorded in another form (an arm's repr in older records, a definition
    # here) is one difference, not one per key of the new form.
    reshaped = {k for k in set(a) & set(b) if isinstance(a[k], dict) != isinstance(b[k], dict)}
    for k in sorted(reshaped):
        lines.append(f"{k}: {_short(a[k])} ({names[0]}) != {_short(b[k])} ({names[1]})")
    fa = flatten({k: v for k, v in a.items() if k not in reshaped})
    fb = flatten({k: v for k, v in b.items() if k not in reshaped})
    for key in sorted(set(fa) | set(fb)):
        va, vb = fa.get(key, "(none)"), fb.get(key, "(none)")
        if va == vb:
            continue
        if key.endswith(".chain_sha256") and any(
            k.startswith(key.rsplit(".", 1)[0] + ".") and fa.get(k) != fb.get(k)
            for k in set(fa) | set(fb)
            if not k.endswith(".chain_sha256")
        ):
            continue  # the content's hash: its changed entries are named instead
        surface = key.rsplit(".", 1)[0]
        if key.endswith(".chart") and fa.get(surface + ".repr") != fb.get(surface + ".repr"):
            continue
        label = key.removesuffix(".repr")
        lines.append(f"{label}: {_short(va)} ({names[0]}) != {_short(vb)} ({names[1]})")
    return lines


def recorded_model_changes(
    recorded: dict | None, system, names: tuple[str, str] = ("file", "here")
) -> list[str] | None:
    """How ``system`` differs from a file's recorded model definition: ``[]`` the same
    model, one line per difference otherwise, ``None`` when the file records no
    definition (the module docstring's one identity rule: the definition decides, by its
    hash; the differences are named by :func:`definition_changes`)."""
    if not isinstance(recorded, dict):
        return None
    here = model_definition(system)
    if definition_hash(recorded) == definition_hash(here):
        return []
    return definition_changes(recorded, here, names) or ["the model hashes differ"]
