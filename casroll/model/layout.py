"""Named layouts of the system's vectors: every block and element of ``q, U, nu, x, tau,
lambda``, the outputs ``y`` and the law parameters, with slices and labels.

One :class:`Layout` per system (``TwoArmSystem.layout``; a tracker's adds the output names,
``Tracker.layout``). Every module reads indices from it instead of writing them: ::

    L = system.layout
    x[L.x["object"]]           # the object pose (6) in a state
    x[L.x.index("u1")]         # one element by name
    L.x.labels                 # "x1 [m]", ..., "psi2 [rad]", "x2' [m/s]", ...
    L.tau["arm1"]              # arm 1's inputs
    p[L.params.index("mu")]    # the law's friction coefficient

(after python-control's named signals, ``state_index`` / ``find_state``, and opty's
documented vector layouts.)

The vectors (``n1``, ``n3`` the coordinates of arm 1 and arm 2, ``r1``, ``r3`` their
degrees of redundancy -- 6 and 0 for the paper's free effectors):

========== ============================================================================
``q``      ``[arm1 (n1), X2 (3), Phi2 (3), arm2 (n3)]``; block ``object`` = X2 + Phi2
``U``      ``[u1, v1, u2, v2, psi1, u3, v3, u4, v4, psi2]``; blocks ``U1..U4``,
           ``contact1`` (0:5), ``contact2`` (5:10)
``nu``     ``[X2' (3), Phi2' (3), U1' (2), U3' (2), self1 (r1), self3 (r3)]`` (the
           independent velocities; ``self`` the arms' self-motion rates)
``x``      ``[q, U, nu]``; every block of ``q``, ``U``, ``nu`` by the same name
``tau``    ``[arm1 (n1), arm2 (n3)]``: the arms' inputs (joint torques, or the free
           effector's generalised forces: blocks ``arm1_force`` (3, N) and
           ``arm1_torque`` (3, the RPY generalised torque, N m); same for arm2)
``lam``    ``[F1x, F1y, F1z, M1z, F2x, F2y, F2z, M2z]``: force and normal moment of each arm
           on the object in the object's contact frame (``Fz < 0`` pushes)
``y``      the tracker's outputs (as many as ``nu``)
``params`` ``[Kp (ny), Kd (ny), fn_min, mu, cone_margin]``: the law keeps
           ``fn >= fn_min`` and ``|Ft| <= cone_margin mu fn`` (the design margin
           ``cone_margin`` inside the real cone of friction coefficient ``mu``)
========== ============================================================================
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

__all__ = [
    "ARM_POSE",
    "LAMBDA",
    "POSE_UNITS",
    "TWIST",
    "Layout",
    "Vector",
    "contact_vector",
    "vector",
]

#: The units of a pose's coordinates (origin, roll-pitch-yaw): a free effector's.
POSE_UNITS = ("m", "m", "m", "rad", "rad", "rad")


@dataclass(frozen=True)
class Vector:
    """The layout of one vector: element names, units and named blocks.

    Attributes
    ----------
    name : str
        ``"q"``, ``"x"``, ...
    names : tuple of str
        One unique bare name per element (``"x2"``, ``"u1"``, ``"F1z"``).
    units : tuple of str
        One unit per element (``"m"``, ``"rad"``, ``"N"``, ``""`` for none).
    blocks : tuple of (str, int, int)
        Named blocks ``(name, start, stop)``; blocks may overlap (``object`` covers ``X2``
        and ``Phi2``).
    """

    name: str
    names: tuple[str, ...]
    units: tuple[str, ...]
    blocks: tuple[tuple[str, int, int], ...] = ()

    def __post_init__(self) -> None:
        if len(self.units) != len(self.names):
            raise ValueError(
                f"layout {self.name}: {len(self.names)} names, {len(self.units)} units"
            )
        if len(set(self.names)) != len(self.names):
            dup = sorted({n for n in self.names if self.names.count(n) > 1})
            raise ValueError(f"layout {self.name}: duplicate element names {dup}")
        seen = set()
        for b, i, j in self.blocks:
            if b in seen:
                raise ValueError(f"layout {self.name}: duplicate block {b!r}")
            if not 0 <= i <= j <= len(self.names):
                raise ValueError(f"layout {self.name}: block {b!r} ({i}:{j}) out of range")
            seen.add(b)

    # ------------------------------------------------------------------ size, labels
    @property
    def size(self) -> int:
        return len(self.names)

    def __len__(self) -> int:
        return len(self.names)

    @property
    def labels(self) -> tuple[str, ...]:
        """``"name [unit]"`` per element (``"name"`` without a unit)."""
        return tuple(f"{n} [{u}]" if u else n for n, u in zip(self.names, self.units, strict=True))

    @property
    def block_names(self) -> tuple[str, ...]:
        return tuple(b for b, _, _ in self.blocks)

    # ------------------------------------------------------------------ look-ups
    def __getitem__(self, block: str) -> slice:
        """The slice of a named block (``KeyError`` naming the valid blocks)."""
        for b, i, j in self.blocks:
            if b == block:
                return slice(i, j)
        raise KeyError(
            f"layout {self.name}: no block {block!r}; blocks: {', '.join(self.block_names)}"
        )

    def __contains__(self, block: str) -> bool:
        return block in self.block_names

    def find(self, name: str) -> int | None:
        """Index of the element ``name`` (bare name or label), or None."""
        if name in self.names:
            return self.names.index(name)
        labels = self.labels
        return labels.index(name) if name in labels else None

    def index(self, name: str) -> int:
        """Index of the element ``name``; ``KeyError`` naming the valid names."""
        i = self.find(name)
        if i is None:
            raise KeyError(
                f"layout {self.name}: no element {name!r}; elements: {', '.join(self.names)}"
            )
        return i

    def indices(self, names: Iterable[str]) -> list[int]:
        """Indices of several elements, in the order given."""
        return [self.index(n) for n in names]

    def size_of(self, block: str) -> int:
        s = self[block]
        return s.stop - s.start

    def names_of(self, block: str) -> tuple[str, ...]:
        return self.names[self[block]]

    def labels_of(self, block: str) -> tuple[str, ...]:
        return self.labels[self[block]]

    def split(self, v) -> dict[str, np.ndarray]:
        """``{block: v[..., block]}`` of an array whose last axis has this layout."""
        a = np.asarray(v)
        if a.shape[-1] != self.size:
            raise ValueError(f"layout {self.name}: expected {self.size} entries, got {a.shape}")
        return {b: a[..., i:j] for b, i, j in self.blocks}

    def check(self, v, what: str | None = None) -> np.ndarray:
        """``v`` as a float vector of this size, or a ``ValueError`` naming the layout."""
        a = np.asarray(v, dtype=float)
        if a.shape != (self.size,):
            raise ValueError(
                f"{what or self.name} must have shape ({self.size},) = "
                f"[{', '.join(f'{b} ({j - i})' for b, i, j in self._top())}], got {a.shape}"
            )
        return a

    def _top(self):
        """The non-overlapping blocks that tile the vector (for messages), in order."""
        out, k = [], 0
        for b, i, j in sorted(self.blocks, key=lambda t: (t[1], -(t[2] - t[1]))):
            if i == k and j > i:
                out.append((b, i, j))
                k = j
        return out if k == self.size else [(self.name, 0, self.size)]

    def describe(self) -> dict:
        """JSON-able: labels and blocks (for result files)."""
        return {
            "labels": list(self.labels),
            "blocks": {b: [i, j] for b, i, j in self.blocks},
        }


def vector(name: str, parts: Sequence[tuple[str, Sequence[str], Sequence[str]]], groups=()):
    """A :class:`Vector` from consecutive blocks ``(block, names, units)``.

    ``groups`` are extra blocks ``(name, first_block, last_block)`` spanning consecutive
    blocks (e.g. ``("object", "X2", "Phi2")``). Empty blocks are kept (size 0).
    """
    names, units, blocks = [], [], []
    for b, ns, us in parts:
        i = len(names)
        names += list(ns)
        units += list(us)
        blocks.append((b, i, len(names)))
    span = {b: (i, j) for b, i, j in blocks}
    for g, first, last in groups:
        blocks.append((g, span[first][0], span[last][1]))
    return Vector(name, tuple(names), tuple(units), tuple(blocks))


def _concat(name: str, vectors: Sequence[Vector]) -> Vector:
    names, units, blocks = [], [], []
    for v in vectors:
        k = len(names)
        blocks.append((v.name, k, k + v.size))
        blocks += [(b, k + i, k + j) for b, i, j in v.blocks]
        names += v.names
        units += v.units
    return Vector(name, tuple(names), tuple(units), tuple(blocks))


def contact_vector(units: Sequence[str]) -> Vector:
    """The two-contact coordinate vector ``U`` (10): ``U1, U2, psi1`` of contact 1 and
    ``U3, U4, psi2`` of contact 2 (the paper's order), with their ``units``."""
    Un = ("u1", "v1", "u2", "v2", "psi1", "u3", "v3", "u4", "v4", "psi2")
    Uu = tuple(units)
    return vector(
        "U",
        [
            ("U1", Un[0:2], Uu[0:2]),
            ("U2", Un[2:4], Uu[2:4]),
            ("psi1", Un[4:5], Uu[4:5]),
            ("U3", Un[5:7], Uu[5:7]),
            ("U4", Un[7:9], Uu[7:9]),
            ("psi2", Un[9:10], Uu[9:10]),
        ],
        groups=[("contact1", "U1", "psi1"), ("contact2", "U3", "psi2")],
    )


@dataclass(frozen=True)
class Layout:
    """The named layout of a system's vectors (module docstring).

    Attributes
    ----------
    q, U, nu, x, tau, lam : Vector
    y : Vector
        The outputs (generic names ``y0 ..`` for a system; a tracker names them).
    params : Vector
        The law's parameters ``[Kp, Kd, fn_min, mu, cone_margin]``.
    """

    q: Vector
    U: Vector
    nu: Vector
    tau: Vector
    lam: Vector
    y: Vector
    params: Vector

    @cached_property
    def x(self) -> Vector:
        # built once per layout (a frozen Vector): hot loops read ``layout.x[...]`` per step
        return _concat("x", (self.q, self.U, self.nu))

    @property
    def pose(self) -> Vector:
        """The object pose ``[X2 (3), Phi2 (3)]`` on its own (object paths, goals)."""
        sub = self.q["object"]
        return Vector(
            "pose",
            self.q.names[sub],
            self.q.units[sub],
            tuple(
                (b, i - sub.start, j - sub.start)
                for b, i, j in self.q.blocks
                if b in ("X2", "Phi2")
            ),
        )

    @property
    def nq(self) -> int:
        return self.q.size

    @property
    def nU(self) -> int:
        return self.U.size

    @property
    def nnu(self) -> int:
        return self.nu.size

    @property
    def nx(self) -> int:
        return self.q.size + self.U.size + self.nu.size

    @property
    def ntau(self) -> int:
        return self.tau.size

    @property
    def nlam(self) -> int:
        return self.lam.size

    @property
    def ny(self) -> int:
        return self.y.size

    @property
    def nparams(self) -> int:
        return self.params.size

    @staticmethod
    def build(
        arm1: tuple[Sequence[str], Sequence[str]],
        arm2: tuple[Sequence[str], Sequence[str]],
        U_units: Sequence[str],
        self_motion: tuple[int, int] = (0, 0),
    ) -> Layout:
        """The layout of a two-arm system.

        ``arm1``, ``arm2``: ``(coordinate names, units)`` of each arm; ``U_units`` (10) the
        units of the contact coordinates; ``self_motion`` the arms' degrees of redundancy.
        """
        (n1, u1), (n3, u3) = arm1, arm2
        q = vector(
            "q",
            [
                ("arm1", n1, u1),
                ("X2", ("x2", "y2", "z2"), ("m",) * 3),
                ("Phi2", ("roll2", "pitch2", "yaw2"), ("rad",) * 3),
                ("arm2", n3, u3),
            ],
            groups=[("object", "X2", "Phi2")],
        )
        Uu = tuple(U_units)
        U = contact_vector(Uu)
        r1, r3 = self_motion
        nu = vector(
            "nu",
            [
                ("X2d", ("x2'", "y2'", "z2'"), ("m/s",) * 3),
                ("Phi2d", ("roll2'", "pitch2'", "yaw2'"), ("rad/s",) * 3),
                ("U1d", ("u1'", "v1'"), tuple(f"{u}/s" for u in Uu[0:2])),
                ("U3d", ("u3'", "v3'"), tuple(f"{u}/s" for u in Uu[5:7])),
                ("self1", tuple(f"s1_{i}" for i in range(r1)), ("rad/s",) * r1),
                ("self3", tuple(f"s3_{i}" for i in range(r3)), ("rad/s",) * r3),
            ],
            groups=[("object_d", "X2d", "Phi2d")],
        )
        tau_parts, tau_groups = [], []
        for arm, names, units in (("arm1", n1, u1), ("arm2", n3, u3)):
            tn, tu = tuple(f"tau[{n}]" for n in names), tuple(_force_unit(u) for u in units)
            if tuple(units) == POSE_UNITS:  # a free effector: force, then RPY torque
                tau_parts += [(f"{arm}_force", tn[:3], tu[:3]), (f"{arm}_torque", tn[3:], tu[3:])]
                tau_groups.append((arm, f"{arm}_force", f"{arm}_torque"))
            else:
                tau_parts.append((arm, tn, tu))
        tau = vector("tau", tau_parts, groups=tau_groups)
        lam = LAMBDA
        ny = nu.size
        y = vector("y", [("y", tuple(f"y{i}" for i in range(ny)), ("",) * ny)])
        return Layout(q, U, nu, tau, lam, y, _params(y))

    def with_outputs(self, names: Sequence[str], units: Sequence[str]) -> Layout:
        """This layout with the outputs (and the gains) named."""
        if len(names) != self.nnu:
            raise ValueError(
                f"a tracker needs as many outputs as independent velocities ({self.nnu}), "
                f"got {len(names)}"
            )
        y = vector("y", [("y", tuple(names), tuple(units))])
        return Layout(self.q, self.U, self.nu, self.tau, self.lam, y, _params(y))

    def describe(self) -> dict:
        """JSON-able names of every vector (stored with results and plans)."""
        return {
            v.name: v.describe()
            for v in (self.q, self.U, self.nu, self.x, self.tau, self.lam, self.y, self.params)
        }


#: The contact forces (8), the same for every system: force and normal moment of each arm
#: on the object in the object's contact frame (blocks ``Ft1`` tangential force, ``Fn1``
#: normal component ``F1z = -fn``, ``Mz1`` normal moment, ``contact1``; same for 2).
LAMBDA = vector(
    "lambda",
    [
        ("Ft1", ("F1x", "F1y"), ("N", "N")),
        ("Fn1", ("F1z",), ("N",)),
        ("Mz1", ("M1z",), ("N m",)),
        ("Ft2", ("F2x", "F2y"), ("N", "N")),
        ("Fn2", ("F2z",), ("N",)),
        ("Mz2", ("M2z",), ("N m",)),
    ],
    groups=[("contact1", "Ft1", "Mz1"), ("contact2", "Ft2", "Mz2")],
)


def _force_unit(coordinate_unit: str) -> str:
    return {"m": "N", "rad": "N m"}.get(coordinate_unit, "")


def _params(y: Vector) -> Vector:
    """``[Kp (ny), Kd (ny), fn_min, mu, cone_margin]`` named after the outputs."""
    n = y.size
    return vector(
        "params",
        [
            ("Kp", tuple(f"Kp[{m}]" for m in y.names), ("1/s^2",) * n),
            ("Kd", tuple(f"Kd[{m}]" for m in y.names), ("1/s",) * n),
            ("fn_min", ("fn_min",), ("N",)),
            ("mu", ("mu",), ("",)),
            ("cone_margin", ("cone_margin",), ("",)),
        ],
    )


#: A free effector's coordinates (``RigidEffector``): origin ``X`` [m], then roll-pitch-yaw
#: ``Phi`` [rad].
ARM_POSE = vector(
    "pose",
    [("X", ("x", "y", "z"), ("m",) * 3), ("Phi", ("roll", "pitch", "yaw"), ("rad",) * 3)],
)
#: A twist ``[v; w]`` (an arm's ``J theta'``): velocity of the frame origin, angular velocity.
TWIST = vector(
    "twist",
    [("v", ("vx", "vy", "vz"), ("m/s",) * 3), ("w", ("wx", "wy", "wz"), ("rad/s",) * 3)],
)
