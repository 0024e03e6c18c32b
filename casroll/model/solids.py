"""Mass properties that follow the surfaces: the uniform solids the built-in surfaces bound.

A built-in surface (:func:`~casroll.model.geometry.Sphere`, ``Ellipsoid``, ``Torus``, ``Plane``,
``Cylinder``) is recognised by its name and parameters, *and* its chart is compared with
the built-in's at a few points, so a user chart that only borrows a name is not mistaken
for one. The bodies (uniform density, centre of mass and inertia in the surface's frame;
closed forms in :class:`~casroll.model.rigid.RigidBody`):

========================  =====================================================
surface                   solid
========================  =====================================================
sphere ``r``              ball, ``I = 2/5 m r^2``
ellipsoid ``a, b, c``     solid ellipsoid, ``I = m/5 diag(b^2+c^2, a^2+c^2, a^2+b^2)``
torus ``R, r``            solid ring torus, ``Izz = m (R^2 + 3/4 r^2)``,
                          ``Ixx = Iyy = m (R^2/2 + 5/8 r^2)``
plane (effector only)     the plate ``lx x ly x thickness`` behind the face (on the
                          side opposite the outward normal; COM ``thickness/2``
                          behind it), default 0.2 x 0.2 x 0.01 m
cylinder (effector only)  the solid cylinder of radius ``r`` and the plate's length
                          ``lx`` (0.2 m) along the axis, centred at ``v = 0``
========================  =====================================================

No solid is implied -- and :func:`object_body` / :func:`effector_body` raise a
``ValueError`` asking for the mass properties -- by a plane or a cylinder (infinite) as
the object, a user chart, or a sphere/ellipsoid/torus/cylinder effector whose normal
points into it (a concave cup or pipe: its material is outside the surface).

Orientation: a sphere, ellipsoid or torus *object* whose normal points into the solid
(e.g. ``flip_normal=True``) is refused by :func:`check_object_surface`: the object would
be the space outside the surface, and every contact force would come out with the wrong
sign. For a user chart casroll cannot tell inside from outside; ``Simulator.run`` refuses
a grasp where squeezing does not press on both contacts (which an inward normal gives)
and the law's ``cone_ok`` is 0 whenever a contact pulls.
"""

from __future__ import annotations

import math

import numpy as np

from casroll.base.defaults import DEFAULTS
from casroll.model.geometry import Cylinder, Ellipsoid, Plane, Sphere, Surface, Torus
from casroll.model.rigid import RigidBody

__all__ = ["builtin_kind", "check_object_surface", "effector_body", "object_body", "outward"]

_BUILDERS = {
    "sphere": (lambda p: Sphere(p["radius"]), ("radius",)),
    "ellipsoid": (lambda p: Ellipsoid(p["a"], p["b"], p["c"]), ("a", "b", "c")),
    "torus": (lambda p: Torus(p["R"], p["r"]), ("R", "r")),
    "plane": (lambda p: Plane(), ()),
    "cylinder": (lambda p: Cylinder(p["radius"]), ("radius",)),
}
#: Regular sample points (u, v) of each built-in chart.
_POINTS = ((1.0, 0.5), (2.0, -1.3), (0.4, 2.9))


def builtin_kind(surface: Surface) -> str | None:
    """``'sphere'``, ``'ellipsoid'``, ``'torus'``, ``'plane'`` or ``'cylinder'`` when
    ``surface`` is that built-in chart (possibly with a flipped normal); else ``None``."""
    entry = _BUILDERS.get(surface.name)
    if entry is None or set(surface.params) != set(entry[1]):
        return None
    try:
        ref = entry[0](surface.params)
    except (TypeError, ValueError):
        return None
    for u, v in _POINTS:
        a = np.ravel(np.array(surface.point(u, v), float))
        b = np.ravel(np.array(ref.point(u, v), float))
        if not np.allclose(a, b, rtol=1e-12, atol=1e-12 * (1 + np.abs(b).max())):
            return None
    return surface.name


def outward(surface: Surface) -> bool | None:
    """Whether a built-in surface's unit normal points out of its solid (for a plane: along
    +z, the side away from the plate); ``None`` for a user chart."""
    kind = builtin_kind(surface)
    if kind is None:
        return None
    u, v = _POINTS[0]
    p = np.ravel(np.array(surface.point(u, v), float))
    n = np.ravel(np.array(surface.basis(u, v)[2], float))
    pr = surface.params
    if kind == "sphere":
        d = p
    elif kind == "ellipsoid":
        d = p / np.array([pr["a"], pr["b"], pr["c"]]) ** 2
    elif kind == "torus":
        phi = math.atan2(p[1], p[0])
        d = p - pr["R"] * np.array([math.cos(phi), math.sin(phi), 0.0])
    elif kind == "cylinder":
        d = np.array([p[0], p[1], 0.0])
    else:  # plane
        d = np.array([0.0, 0.0, 1.0])
    return bool(np.dot(n, d) > 0)


def check_object_surface(surface: Surface) -> None:
    """Refuse a closed built-in object surface whose normal points into its solid."""
    kind = builtin_kind(surface)
    if kind in ("sphere", "ellipsoid", "torus") and not outward(surface):
        raise ValueError(
            f"object surface {surface!r}: its normal points into the {kind} (flip_normal="
            f"{surface.flip_normal}); the object would be the space outside it and every "
            f"contact force would have the wrong sign. Use the built-in chart as it is (its "
            f"normal points out)."
        )


def _ask(what: str, surface: Surface, why: str, arg: str) -> ValueError:
    return ValueError(
        f"{what} surface {surface!r}: {why}, so casroll cannot derive its mass properties; "
        f"give them: {arg}=RigidBody(mass, inertia, com) (inertia about the centre of mass "
        f"in the surface's frame), or in a config model.{what}_inertia = [Ixx, Iyy, Izz]"
    )


def object_body(surface: Surface, mass: float) -> RigidBody:
    """The uniform solid bounded by a built-in object surface, of ``mass`` [kg]."""
    check_object_surface(surface)
    kind, p = builtin_kind(surface), surface.params
    if kind == "sphere":
        return RigidBody.solid_sphere(mass, p["radius"])
    if kind == "ellipsoid":
        return RigidBody.solid_ellipsoid(mass, p["a"], p["b"], p["c"])
    if kind == "torus":
        return RigidBody.solid_torus(mass, p["R"], p["r"])
    why = {
        "plane": "a plane bounds no finite solid",
        "cylinder": "an infinite cylinder bounds no finite solid",
        None: "it is a user chart (no solid is implied)",
    }[kind]
    raise _ask("object", surface, why, "obj_body")


def effector_body(
    surface: Surface,
    mass: float,
    plate: tuple[float, float, float] = tuple(DEFAULTS["model"]["plate_size"]),
    arg: str = "effector_body",
) -> RigidBody:
    """The uniform solid of an effector surface, of ``mass`` [kg] (see the module table).

    A plane is the plate ``plate = (lx, ly, thickness)`` [m] behind its face: its centre of
    mass ``thickness/2`` behind the contact face, on the side opposite the normal.
    """
    kind = builtin_kind(surface)
    if kind == "plane":
        lx, ly, t = (float(v) for v in plate)
        if not all(math.isfinite(v) and v > 0 for v in (lx, ly, t)):
            raise ValueError(f"plate size must be 3 finite lengths > 0 [m], got {plate!r}")
        side = 1.0 if outward(surface) else -1.0
        return RigidBody.box(mass, lx, ly, t, com=(0.0, 0.0, -side * 0.5 * t))
    if kind is None:
        raise _ask("effector", surface, "it is a user chart (no solid is implied)", arg)
    if not outward(surface):
        raise _ask("effector", surface, "its normal points into it (a concave cup)", arg)
    if kind == "cylinder":
        lx = float(plate[0])
        if not (math.isfinite(lx) and lx > 0):
            raise ValueError(f"plate size must be 3 finite lengths > 0 [m], got {plate!r}")
        return RigidBody.solid_cylinder(mass, surface.params["radius"], lx)
    return object_body(surface, mass)
