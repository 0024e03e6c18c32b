"""Atlases: several charts of one surface, and switching a contact between them.

A chart of a closed surface has singular points (the sphere chart's poles ``u = 0, pi``,
where ``x_v = 0``). An :class:`Atlas` holds charts that together cover the surface, each a
:class:`~casroll.model.geometry.Surface` in the same body frame with the same outward
normal, and the inverse of each chart (a body point to its ``(u, v)``). A contact moves
to another chart before it nears a singular point of its own:

* **Switch rule** (:meth:`Atlas.choose`): when the regularity measure of the chart in
  use (:meth:`Surface.regularity`, 1 on a regular orthogonal chart, 0 at a singular
  point) falls below ``switch_below``, the contact moves to the chart with the largest
  measure there. The atlas is checked on construction to *cover* the surface with a
  margin: at sample points of every chart, some chart's measure is at least
  ``cover_factor * switch_below``, so a switch always lands well inside a chart
  (hysteresis: no switching back and forth).
* **Re-expression** (:meth:`Atlas.switch`): the same body point in the new chart's
  coordinates (its inverse), the angle of contact ``psi`` increased by the angle
  ``alpha`` from the old chart's ``e1`` to the new one's about the surface's normal
  (for either body of the contact: ``cos psi = e1_eff . e1_obj``,
  ``sin psi = -e1_eff . e2_obj``, and turning one frame by ``alpha`` about its own
  outward normal turns ``psi`` by ``alpha``), and a chart rate ``(u', v')`` by the
  transition's Jacobian (same tangent velocity). The body point, the contact frame
  up to its turn about the normal, and so the contact forces in the world, are the same
  to round-off (``tests/test_atlas.py``).

Built-ins (:func:`atlas_for`): the sphere and the ellipsoid get their polar chart
(poles on the body z axis, the surface the system was built with, chart 0) and the polar
chart about the body x axis (the same chart with the axes turned cyclically, a
rotation, so the normal stays outward); the worst point of the pair has measure
``1/sqrt(2)`` on the sphere. The torus, the plane and the cylinder have charts without
singular points, and their atlas is that one chart (their angles simply wrap).

A user chart declares its atlas by building one: ``Atlas((chart_a, chart_b),
inverses=(inv_a, inv_b))`` with ``inv(p) -> (u, v)`` for a body point ``p`` on the
surface (or ``None``: then a Gauss-Newton projection from the nearest of a grid of the
chart's points).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from casroll.model.geometry import Sphere, Surface, check_name
from casroll.model.solids import builtin_kind

__all__ = ["Atlas", "atlas_for", "ellipsoid_atlas", "sphere_atlas"]

#: An inverse of a chart: a body point (3,) on the surface -> its ``(u, v)``.
Inverse = Callable[[np.ndarray], tuple[float, float]]


def _polar_inverse(a: float, b: float, c: float, axis: str) -> Inverse:
    """The inverse of the polar chart of an ellipsoid with semi-axes ``(a, b, c)`` along
    the body's x, y, z, poles on the body ``axis`` (``"z"``: the Ellipsoid chart;
    ``"x"``: the chart with the axes turned cyclically, :func:`_x_polar_chart`)."""

    def inv(p: np.ndarray) -> tuple[float, float]:
        x, y, z = float(p[0]) / a, float(p[1]) / b, float(p[2]) / c
        if axis == "z":
            return math.atan2(math.hypot(x, y), z), math.atan2(y, x)
        return math.atan2(math.hypot(y, z), x), math.atan2(z, y)

    return inv


def _x_polar_chart(a: float, b: float, c: float, name: str) -> Surface:
    """``(a cos u, b sin u cos v, c sin u sin v)``: the polar chart about the body x axis
    (the z-polar chart of semi-axes ``(b, c, a)`` turned by the cyclic rotation
    ``(x, y, z) -> (z, x, y)``; outward normal)."""
    u, v = ca.SX.sym("u"), ca.SX.sym("v")
    f = ca.vertcat(a * ca.cos(u), b * ca.sin(u) * ca.cos(v), c * ca.sin(u) * ca.sin(v))
    return Surface(
        f,
        u,
        v,
        name,
        domain=((0.0, math.pi), (-math.inf, math.inf)),
        params={"a": a, "b": b, "c": c},
        constant_curvature=(a == b == c),
    )


@dataclass(frozen=True, eq=False)
class Atlas:
    """Charts of one surface, their inverses and the switch rule (module doc).

    Parameters
    ----------
    charts : tuple of Surface
        Chart 0 first (the surface a system is built with); all in the same body frame,
        with the same outward normal where they overlap (checked).
    inverses : tuple of callables or None
        Per chart, ``p (3,) -> (u, v)`` of a body point on the surface; ``None`` for a
        Gauss-Newton projection.
    switch_below : float
        A contact switches chart when its chart's regularity falls below this (0, 1).
    cover_factor : float
        The covering check's margin (> 1): every sampled point has a chart whose
        regularity is at least ``cover_factor * switch_below``.
    name : str
    """

    charts: tuple[Surface, ...]
    inverses: tuple[Inverse | None, ...] = ()
    switch_below: float = 0.5
    cover_factor: float = 1.2
    name: str = "atlas"
    _grid: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        check_name(self.name, "Atlas")
        charts = tuple(self.charts)
        if not charts or not all(isinstance(c, Surface) for c in charts):
            raise ValueError(f"Atlas {self.name!r}: charts must be one or more casroll Surfaces")
        object.__setattr__(self, "charts", charts)
        inv = tuple(self.inverses) if self.inverses else (None,) * len(charts)
        if len(inv) != len(charts):
            raise ValueError(
                f"Atlas {self.name!r}: {len(charts)} charts but {len(inv)} inverses; give "
                f"one per chart (None for a numerical one)"
            )
        object.__setattr__(self, "inverses", inv)
        sb, cf = self.switch_below, self.cover_factor
        if not (isinstance(sb, (int, float)) and 0 < sb < 1):
            raise ValueError(f"Atlas {self.name!r}: switch_below must be in (0, 1), got {sb!r}")
        if not (isinstance(cf, (int, float)) and cf >= 1 and sb * cf < 1):
            raise ValueError(
                f"Atlas {self.name!r}: cover_factor must be >= 1 with "
                f"cover_factor * switch_below < 1, got {cf!r}"
            )
        if len(charts) > 1:
            self._check()

    # ------------------------------------------------------------------ numbers
    @cached_property
    def _regularity(self) -> tuple[ca.Function, ...]:
        out = []
        for k, c in enumerate(self.charts):
            out.append(ca.Function(f"{self.name}_reg{k}", [c.u, c.v], [c.regularity(c.u, c.v)]))
        return tuple(out)

    def regularity(self, i: int, u: float, v: float) -> float:
        """Chart ``i``'s regularity measure at ``(u, v)`` (:meth:`Surface.regularity`)."""
        r = float(self._regularity[i](u, v))
        return r if math.isfinite(r) else 0.0

    def point(self, i: int, u: float, v: float) -> np.ndarray:
        """The body point (3,) of chart ``i`` at ``(u, v)``."""
        return np.array(self.charts[i].point(u, v), float).ravel()

    def locate(self, i: int, p) -> tuple[float, float]:
        """``(u, v)`` of the body point ``p`` in chart ``i`` (its inverse, or Gauss-Newton)."""
        p = np.asarray(p, float).reshape(3)
        inv = self.inverses[i]
        if inv is not None:
            u, v = inv(p)
            return float(u), float(v)
        return self._project(i, p)

    def _project(self, i: int, p: np.ndarray) -> tuple[float, float]:
        c = self.charts[i]
        if i not in self._grid:
            (a, b), (cc, d) = c.domain if c.domain is not None else ((-math.pi, math.pi),) * 2
            a, b = (a, b) if math.isfinite(a) and math.isfinite(b) else (-math.pi, math.pi)
            cc, d = (cc, d) if math.isfinite(cc) and math.isfinite(d) else (-math.pi, math.pi)
            us, vs = np.meshgrid(np.linspace(a, b, 41), np.linspace(cc, d, 41), indexing="ij")
            pts = np.array(c.point.map(us.size)(us.ravel()[None], vs.ravel()[None]), float)
            self._grid[i] = (us.ravel(), vs.ravel(), pts.T)
            J = ca.jacobian(c.chart, ca.vertcat(c.u, c.v))
            self._grid[(i, "J")] = ca.Function("J", [c.u, c.v], [c.chart, J])
        us, vs, pts = self._grid[i]
        k = int(np.argmin(np.linalg.norm(pts - p, axis=1)))
        uv = np.array([us[k], vs[k]])
        fJ = self._grid[(i, "J")]
        for _ in range(60):
            f, J = (np.array(a, float) for a in fJ(uv[0], uv[1]))
            step = np.linalg.lstsq(J, p - f.ravel(), rcond=None)[0]
            uv = uv + step
            if np.linalg.norm(step) < 1e-15 * (1 + np.linalg.norm(uv)):
                break
        return float(uv[0]), float(uv[1])

    def choose(self, i: int, u: float, v: float) -> int:
        """The chart a contact at ``(u, v)`` of chart ``i`` should use: ``i`` while its
        regularity is at least ``switch_below``, else the most regular chart there."""
        if len(self.charts) == 1 or self.regularity(i, u, v) >= self.switch_below:
            return i
        p = self.point(i, u, v)
        best, best_r = i, self.regularity(i, u, v)
        for j in range(len(self.charts)):
            if j != i:
                r = self.regularity(j, *self.locate(j, p))
                if r > best_r:
                    best, best_r = j, r
        return best

    @cached_property
    def _frame_fns(self) -> tuple[ca.Function, ...]:
        """Per chart ``(u, v) -> (frame (3x3), [x_u, x_v] (3x2))`` (one call)."""
        out = []
        for k, c in enumerate(self.charts):
            s = c._sym
            out.append(ca.Function(f"{self.name}_frames{k}", [c.u, c.v],
                                   [s["frame"], ca.horzcat(s["xu"], s["xv"])]))  # fmt: skip
        return tuple(out)

    def _frames(self, i: int, u: float, v: float) -> tuple[np.ndarray, np.ndarray]:
        self.charts[i].check_regular(u, v)  # as Surface.evaluate: a clear error there
        F, J = self._frame_fns[i](u, v)
        return np.array(F, float), np.array(J, float)

    def switch(
        self, i: int, j: int, u: float, v: float, psi: float, rate: Sequence[float] | None = None
    ) -> tuple[float, float, float, np.ndarray | None]:
        """Re-express a contact on chart ``i`` at ``(u, v)`` with angle ``psi`` in chart ``j``.

        Returns ``(u', v', psi', rate')``: the same body point in chart ``j``, ``psi``
        plus the turn ``alpha`` of the contact frame about the normal
        (``e1_j = cos alpha e1_i + sin alpha e2_i``), and ``rate`` (this surface's
        ``(u, v)'``, if given) mapped by the transition's Jacobian. ``ValueError`` if the
        point is not on chart ``j`` or the two normals differ there.
        """
        p = self.point(i, u, v)
        uj, vj = self.locate(j, p)
        pj = self.point(j, uj, vj)
        scale = 1.0 + float(np.abs(p).max())
        if np.abs(pj - p).max() > 1e-9 * scale:
            raise ValueError(
                f"Atlas {self.name!r}: chart {j} does not reach the point {p.round(9).tolist()} "
                f"of chart {i} (nearest {pj.round(9).tolist()}); its inverse is wrong"
            )
        Fi, Ji = self._frames(i, u, v)
        Fj, Jj = self._frames(j, uj, vj)
        if np.abs(Fi[:, 2] - Fj[:, 2]).max() > 1e-9:
            raise ValueError(
                f"Atlas {self.name!r}: charts {i} and {j} have opposite or different normals "
                f"at {p.round(9).tolist()}; every chart's normal must point out of the body"
            )
        alpha = math.atan2(float(Fj[:, 0] @ Fi[:, 1]), float(Fj[:, 0] @ Fi[:, 0]))
        new_rate = None
        if rate is not None:
            t = Ji @ np.asarray(rate, float).reshape(2)  # body velocity of the point
            new_rate = np.linalg.lstsq(Jj, t, rcond=None)[0]
        return uj, vj, psi + alpha, new_rate

    # ------------------------------------------------------------------ checks
    def _check(self) -> None:
        """Normals agree and the charts cover the surface with a margin (sample points)."""
        grid = np.linspace(0.04, 0.96, 9)
        need = self.cover_factor * self.switch_below
        for i, c in enumerate(self.charts):
            (a, b), (cc, d) = c.domain if c.domain is not None else ((0.0, math.pi),) * 2
            a, b = (a, b) if math.isfinite(a) and math.isfinite(b) else (-math.pi, math.pi)
            cc, d = (cc, d) if math.isfinite(cc) and math.isfinite(d) else (-math.pi, math.pi)
            for su in grid:
                for sv in grid:
                    u, v = a + (b - a) * su, cc + (d - cc) * sv
                    if self.regularity(i, u, v) >= need:
                        continue
                    p = self.point(i, u, v)
                    best = 0.0
                    for j in range(len(self.charts)):
                        if j != i:
                            uj, vj = self.locate(j, p)
                            if np.abs(self.point(j, uj, vj) - p).max() > 1e-9 * (
                                1 + np.abs(p).max()
                            ):
                                raise ValueError(
                                    f"Atlas {self.name!r}: the inverse of chart {j} misses "
                                    f"the point {p.round(6).tolist()} of chart {i}"
                                )
                            best = max(best, self.regularity(j, uj, vj))
                    if best < need:
                        raise ValueError(
                            f"Atlas {self.name!r}: the charts do not cover the surface with "
                            f"the margin: at {p.round(6).tolist()} (chart {i} at ({u:.3g}, "
                            f"{v:.3g})) no chart has regularity >= {need:.3g} (best "
                            f"{best:.3g}); add a chart or lower switch_below"
                        )
                    # the normals of the two best charts agree (switch() checks each use)
                    j = max(
                        (k for k in range(len(self.charts)) if k != i),
                        key=lambda k: self.regularity(k, *self.locate(k, p)),
                    )
                    self.switch(i, j, u, v, 0.0)


def ellipsoid_atlas(surface: Surface, name: str = "ellipsoid_atlas") -> Atlas:
    """The two polar charts of a built-in ellipsoid (or sphere): ``surface`` itself (poles
    on the body z axis) and the polar chart about the body x axis."""
    kind = builtin_kind(surface)
    if kind == "sphere":
        r = surface.params["radius"]
        a = b = c = r
    elif kind == "ellipsoid":
        a, b, c = (surface.params[k] for k in ("a", "b", "c"))
    else:
        raise ValueError(
            f"ellipsoid_atlas: {surface!r} is not a built-in sphere or ellipsoid; build an "
            f"Atlas of its charts"
        )
    if surface.flip_normal:
        raise ValueError("ellipsoid_atlas: the object's normal must point out of it")
    other = _x_polar_chart(a, b, c, f"{surface.name}_xpolar")
    inv = (_polar_inverse(a, b, c, "z"), _polar_inverse(a, b, c, "x"))
    return Atlas((surface, other), inv, name=name)


def sphere_atlas(radius: float, name: str = "sphere_atlas") -> Atlas:
    """The two polar charts of a sphere of ``radius`` (:func:`ellipsoid_atlas`)."""
    return ellipsoid_atlas(Sphere(radius), name)


def atlas_for(surface: Surface) -> Atlas:
    """The built-in atlas of a surface: two polar charts for a sphere or ellipsoid, the
    surface alone for one whose chart has no singular point (plane, cylinder, torus) or
    any other (a user chart declares its own :class:`Atlas`)."""
    if builtin_kind(surface) in ("sphere", "ellipsoid") and not surface.flip_normal:
        return ellipsoid_atlas(surface, f"{surface.name}_atlas")
    return Atlas((surface,), name=f"{surface.name}_atlas")
