"""Differential geometry of parametric surfaces, derived symbolically with CasADi.

A :class:`Surface` is a regular chart ``f(u, v) -> R^3`` in the body frame of the body it
belongs to. Everything else -- natural basis, unit outward normal, metric, its square
root, second fundamental form, Christoffel symbols, torsion (connection) form, curvature
-- is derived from ``f`` by symbolic differentiation and exposed as named
``casadi.Function`` objects.

Conventions (those of Sarkar, Yun & Kumar 1997, checked numerically in ``tests/``)
----------------------------------------------------------------------------------
* ``x_u = df/du``, ``x_v = df/dv``; the unit normal ``n = x_u x x_v / |x_u x x_v|`` must
  point *out of* the body (``flip_normal=True`` reverses it for a chart that does not).
* Contact frame at a point: ``e1 = x_u / |x_u|``, ``e2 = n x e1``, ``n``; it is
  orthonormal and right-handed for any chart, orthogonal or not (Gram-Schmidt).
* Square root of the metric ``B`` (called ``sqrtG``): the 2x2 matrix with
  ``[x_u x_v] = [e1 e2] B``, i.e. ``B = [[e1.x_u, e1.x_v], [e2.x_u, e2.x_v]]``. It is
  upper triangular and ``G = B^T B`` (the paper's footnote: ``G = P P^T`` with
  ``P = B^T``). On an orthogonal chart ``B = diag(|x_u|, |x_v|)``, the paper's formula.
  The tangent velocity of a point moving on the surface, in the contact frame, is
  ``B [u', v']``. With ``flip_normal=True`` the frame's ``e2`` is opposite to ``x_v``, so
  ``B[1, 1] < 0``: still ``G = B^T B``, and the kinematics hold unchanged.
* Second fundamental form with the paper's sign: ``L_ij = n . x_ij`` (outward ``n``), so a
  convex body has negative ``L`` (sphere: ``L = diag(-rho, -rho sin^2 u)``).
  ``H = B^-T L B^-1`` is the curvature form in the contact frame (minus Montana's ``K``).
* Torsion form ``T`` (1x2): ``T [u', v'] = e2 . d(e1)/dt``, the rotation rate of the frame
  about ``n``. On an orthogonal chart ``T = sigma Gamma`` of the paper, with
  ``sigma = sqrt(g22 / g11)`` and ``Gamma = [Gamma^2_11, Gamma^2_12]``.

Units: lengths in metres (whatever the chart uses), angles in radians.
"""

from __future__ import annotations

import math
import numbers
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

__all__ = [
    "Cylinder",
    "Ellipsoid",
    "Plane",
    "Sphere",
    "Surface",
    "Torus",
]

#: Below this value of ``|x_u x x_v|`` (relative to ``|x_u| |x_v|`` and to the chart
#: scale) a point is reported as a singular point of the chart.
SINGULAR_TOL = 1e-9


#: Declarations (constant curvature, closed forms) already checked, by chart and options.
_CHECKED: set = set()


def _cross(a: ca.SX, b: ca.SX) -> ca.SX:
    return ca.vertcat(
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    )


def check_name(name: str, what: str) -> None:
    """Raise ``ValueError`` unless ``name`` can prefix a casadi Function name."""
    if not (isinstance(name, str) and re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", name)):
        raise ValueError(
            f"{what}: name {name!r} is not usable as a Function name; use letters, digits "
            f"and underscores, starting with a letter (e.g. 'plane_sphere')"
        )


def _inv2(m: ca.SX) -> ca.SX:
    """Closed-form inverse of a 2x2 SX matrix (keeps expressions small)."""
    det = m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]
    return (
        ca.vertcat(
            ca.horzcat(m[1, 1], -m[0, 1]),
            ca.horzcat(-m[1, 0], m[0, 0]),
        )
        / det
    )


@dataclass(frozen=True, eq=False)
class Surface:
    """A regular parametric surface ``f(u, v)`` fixed in the frame of its body.

    Parameters
    ----------
    chart : casadi.SX, shape (3, 1)
        Point of the surface in body coordinates as an expression of ``u`` and ``v`` [m].
    u, v : casadi.SX
        The two chart coordinates: pure scalar symbols.
    name : str
        Used in Function names and error messages.
    flip_normal : bool
        Use ``-x_u x x_v`` as the outward normal (for charts whose cross product points
        into the body).
    domain : tuple of (lo, hi) pairs, optional
        Where the chart is regular (informative; used in error messages and plots).
    params : dict
        The numeric parameters of a built-in (radius, ...), for reproducibility.
    constant_curvature : bool
        Declares the curvature form ``H`` constant over the chart (plane, sphere,
        cylinder): its rates (:attr:`rates`) are then exactly zero instead of a
        third-derivative expression that only evaluates to round-off. Checked on
        construction at sample points of the chart (a ``ValueError`` if ``H`` varies).
    closed_form : callable, optional
        ``(u, v, flip_normal) -> dict`` of some of the quantities of :meth:`symbolic` (e.g. ``p``,
        ``frame``, ``sqrtG``, ``H``, ``T``) in closed form, cheaper than their derivation;
        used by ``symbolic(u, v, closed_form=True)`` (the plant's fast path). Checked on
        construction against the derivation at sample points of the domain (a
        ``ValueError`` beyond 1e-12 relative).

    Examples
    --------
    >>> import casadi as ca
    >>> u, v = ca.SX.sym("u"), ca.SX.sym("v")
    >>> paraboloid = Surface(ca.vertcat(u, v, 0.5 * (u**2 + v**2)), u, v, "paraboloid",
    ...                      flip_normal=True)
    """

    chart: ca.SX
    u: ca.SX
    v: ca.SX
    name: str = "surface"
    flip_normal: bool = False
    domain: tuple[tuple[float, float], tuple[float, float]] | None = None
    params: dict = field(default_factory=dict)
    constant_curvature: bool = False
    closed_form: Callable[[ca.SX, ca.SX, bool], dict] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        check_name(self.name, "Surface")
        for label, s in (("u", self.u), ("v", self.v)):
            if not isinstance(s, ca.SX) or s.numel() != 1 or not s.is_symbolic():
                raise ValueError(
                    f"Surface {self.name!r}: chart coordinate {label} must be a scalar "
                    f"casadi.SX symbol, e.g. {label} = casadi.SX.sym('{label}'); got {s!r}"
                )
        if ca.is_equal(self.u, self.v):
            raise ValueError(f"Surface {self.name!r}: u and v must be two different symbols")
        chart = self.chart
        if isinstance(chart, (list, tuple)):
            chart = ca.vertcat(*chart)
        if not isinstance(chart, ca.SX):
            raise ValueError(
                f"Surface {self.name!r}: the chart must be a casadi.SX expression of u and v, "
                f"got {type(chart).__name__}"
            )
        if chart.numel() != 3 or min(chart.shape) != 1:
            raise ValueError(
                f"Surface {self.name!r}: the chart must be a 3-vector (x, y, z) of u and v, "
                f"got shape {chart.shape}"
            )
        chart = ca.reshape(chart, 3, 1)
        extra = sorted(
            s.name()
            for s in ca.symvar(chart)
            if not (ca.is_equal(s, self.u) or ca.is_equal(s, self.v))
        )
        if extra:
            raise ValueError(
                f"Surface {self.name!r}: the chart depends on symbols {extra} besides u and v; "
                f"substitute numbers for parameters before building the surface"
            )
        jac = ca.jacobian(chart, ca.vertcat(self.u, self.v))
        for k, label in enumerate(("u", "v")):
            if jac[:, k].nnz() == 0 or all(jac[i, k].is_zero() for i in range(3)):
                raise ValueError(
                    f"Surface {self.name!r}: the chart does not depend on {label}; a surface "
                    f"needs two independent coordinates (this is a curve, not a surface)"
                )
        object.__setattr__(self, "chart", chart)
        if self.constant_curvature or self.closed_form is not None:
            # The same chart and declarations were checked before (the built-ins are made
            # many times per process): checked once.
            key = (str(self.chart), str(self.u), str(self.v), self.flip_normal, self.domain)
            key += (self.constant_curvature, self.closed_form)
            try:
                known = key in _CHECKED
            except TypeError:  # an unhashable closed form: check every time
                key, known = None, False
            if not known:
                if self.constant_curvature:
                    self._check_constant_curvature()
                if self.closed_form is not None:
                    self._check_closed_form()
                if key is not None:
                    _CHECKED.add(key)

    def _sample_points(self) -> tuple[np.ndarray, np.ndarray]:
        """A 5 x 5 grid inside the domain (or ``(0, pi)`` for an unbounded coordinate)."""
        grid = np.array([0.37, 0.81, 1.23, 1.94, 2.61])
        us = vs = grid
        if self.domain is not None:
            (a, b), (c, d) = self.domain
            lo_u, hi_u = (a, b) if math.isfinite(a) and math.isfinite(b) else (0.0, math.pi)
            lo_v, hi_v = (c, d) if math.isfinite(c) and math.isfinite(d) else (0.0, math.pi)
            us = lo_u + (hi_u - lo_u) * grid / math.pi
            vs = lo_v + (hi_v - lo_v) * grid / math.pi
        U, V = np.meshgrid(us, vs, indexing="ij")
        return U.ravel(), V.ravel()

    def _at_samples(self, exprs: list) -> list[np.ndarray]:
        """Each SX expression of ``(u, v)``, flattened, at the sample points: (points, n)."""
        flat = [ca.vec(ca.SX(e)) for e in exprs]
        F = ca.Function("samples", [self.u, self.v], flat)
        us, vs = self._sample_points()
        out = F.map(len(us))(us[None, :], vs[None, :])
        out = [out] if len(flat) == 1 else list(out)
        return [np.array(o, float).T for o in out]

    def _check_closed_form(self) -> None:
        """The closed forms must equal the derivation (1e-12 relative, sample points)."""
        closed = self.closed_form(self.u, self.v, self.flip_normal)
        unknown = sorted(set(closed) - set(self._sym))
        if unknown:
            raise ValueError(
                f"Surface {self.name!r}: closed_form gives unknown quantities {unknown}; "
                f"known: {sorted(self._sym)}"
            )
        keys = sorted(closed)
        for k in keys:
            if ca.SX(closed[k]).shape != self._sym[k].shape:
                raise ValueError(
                    f"Surface {self.name!r}: closed_form[{k!r}] has shape "
                    f"{ca.SX(closed[k]).shape}, the chart's {self._sym[k].shape}"
                )
        vals = self._at_samples([closed[k] for k in keys] + [self._sym[k] for k in keys])
        us, vs = self._sample_points()
        for k, a, b in zip(keys, vals[: len(keys)], vals[len(keys) :], strict=True):
            ok = np.all(np.isfinite(b), axis=1)  # regular points of the chart
            tol = 1e-12 * (1.0 + np.abs(b).max(axis=1, keepdims=True))
            bad = ok & np.any(np.abs(a - b) > tol + 1e-12 * np.abs(b), axis=1)
            if np.any(bad):
                i = int(np.argmax(bad))
                raise ValueError(
                    f"Surface {self.name!r}: closed_form[{k!r}] differs from the chart's "
                    f"derivation at (u, v) = ({us[i]:.3g}, {vs[i]:.3g}): {a[i].tolist()} "
                    f"vs {b[i].tolist()}"
                )

    def _check_constant_curvature(self) -> None:
        """``H`` must not change along the chart where it is regular (sample points)."""
        H = self._sym["H"]
        h, du, dv = self._at_samples([H, ca.jacobian(H, self.u), ca.jacobian(H, self.v)])
        d = np.abs(np.hstack([du, dv])).max(axis=1)
        ok = np.all(np.isfinite(h), axis=1) & np.isfinite(d)
        bad = ok & (d > 1e-9 * (1.0 + np.abs(h).max(axis=1)))
        if np.any(bad):
            i = int(np.argmax(bad))
            us, vs = self._sample_points()
            raise ValueError(
                f"Surface {self.name!r}: constant_curvature=True but the curvature "
                f"form H varies (|dH| = {d[i]:.3g} at (u, v) = ({us[i]:.3g}, "
                f"{vs[i]:.3g})); leave constant_curvature False for this chart"
            )

    # ------------------------------------------------------------------ symbolic core
    @cached_property
    def _sym(self) -> dict[str, ca.SX]:
        """All derived quantities as SX expressions of (u, v)."""
        u, v, f = self.u, self.v, self.chart
        xu = ca.jacobian(f, u)
        xv = ca.jacobian(f, v)
        xuu = ca.jacobian(xu, u)
        xuv = ca.jacobian(xu, v)
        xvv = ca.jacobian(xv, v)
        c = _cross(xu, xv)
        area = ca.norm_2(c)
        n = (-c if self.flip_normal else c) / area
        e1 = xu / ca.norm_2(xu)
        e2 = _cross(n, e1)
        g11, g12, g22 = ca.dot(xu, xu), ca.dot(xu, xv), ca.dot(xv, xv)
        G = ca.vertcat(ca.horzcat(g11, g12), ca.horzcat(g12, g22))
        B = ca.vertcat(
            ca.horzcat(ca.dot(e1, xu), ca.dot(e1, xv)),
            ca.horzcat(0, ca.dot(e2, xv)),
        )
        L = ca.vertcat(
            ca.horzcat(ca.dot(n, xuu), ca.dot(n, xuv)),
            ca.horzcat(ca.dot(n, xuv), ca.dot(n, xvv)),
        )
        Binv = _inv2(B)
        H = Binv.T @ L @ Binv
        Ginv = _inv2(G)
        # Christoffel symbols of the first kind [ij, l] = x_ij . x_l; second kind by G^-1.
        first = {
            (1, 1): ca.vertcat(ca.dot(xuu, xu), ca.dot(xuu, xv)),
            (1, 2): ca.vertcat(ca.dot(xuv, xu), ca.dot(xuv, xv)),
            (2, 2): ca.vertcat(ca.dot(xvv, xu), ca.dot(xvv, xv)),
        }
        second = {ij: Ginv @ val for ij, val in first.items()}
        # Gamma[k] is the 2x2 matrix Gamma^k_ij.
        gam = []
        for k in range(2):
            gam.append(
                ca.vertcat(
                    ca.horzcat(second[(1, 1)][k], second[(1, 2)][k]),
                    ca.horzcat(second[(1, 2)][k], second[(2, 2)][k]),
                )
            )
        # Torsion (connection) form: e2 . d e1 = T [du, dv].
        T = ca.horzcat(ca.dot(e2, ca.jacobian(e1, u)), ca.dot(e2, ca.jacobian(e1, v)))
        gauss = (L[0, 0] * L[1, 1] - L[0, 1] ** 2) / (g11 * g22 - g12**2)
        mean = 0.5 * ca.trace(Ginv @ L)
        frame = ca.horzcat(e1, e2, n)
        return {
            "p": f,
            "xu": xu,
            "xv": xv,
            "n": n,
            "e1": e1,
            "e2": e2,
            "frame": frame,
            "G": G,
            "sqrtG": B,
            "L": L,
            "H": H,
            "Gamma1": gam[0],
            "Gamma2": gam[1],
            "T": T,
            "gauss": gauss,
            "mean": mean,
            "area": area,
        }

    def _function(self, label: str, outs: list[str]) -> ca.Function:
        s = self._sym
        return ca.Function(
            f"{self.name}_{label}",
            [self.u, self.v],
            [s[o] for o in outs],
            ["u", "v"],
            outs,
        )

    # ------------------------------------------------------------------ named Functions
    @cached_property
    def point(self) -> ca.Function:
        """``(u, v) -> p``: the surface point in body coordinates, (3,) [m]."""
        return self._function("point", ["p"])

    @cached_property
    def basis(self) -> ca.Function:
        """``(u, v) -> (xu, xv, n)``: natural basis (3,) each and unit outward normal."""
        return self._function("basis", ["xu", "xv", "n"])

    @cached_property
    def frame(self) -> ca.Function:
        """``(u, v) -> frame``: 3x3 rotation ``[e1 e2 n]`` of the contact frame in the body."""
        return self._function("frame", ["frame"])

    @cached_property
    def metric(self) -> ca.Function:
        """``(u, v) -> (G, sqrtG)``: metric (2x2) and its triangular square root ``B``."""
        return self._function("metric", ["G", "sqrtG"])

    @cached_property
    def second_form(self) -> ca.Function:
        """``(u, v) -> (L, H)``: second fundamental form and curvature form (2x2 each)."""
        return self._function("second_form", ["L", "H"])

    @cached_property
    def christoffel(self) -> ca.Function:
        """``(u, v) -> (Gamma1, Gamma2)``: Christoffel symbols ``Gamma^k_ij`` (2x2 per k)."""
        return self._function("christoffel", ["Gamma1", "Gamma2"])

    @cached_property
    def torsion(self) -> ca.Function:
        """``(u, v) -> T``: torsion form (1x2), ``T [u', v']`` = frame spin about ``n``."""
        return self._function("torsion", ["T"])

    @cached_property
    def curvature(self) -> ca.Function:
        """``(u, v) -> (gauss, mean)``: Gaussian and mean curvature (paper's sign) [1/m^2, 1/m]."""
        return self._function("curvature", ["gauss", "mean"])

    @cached_property
    def all(self) -> ca.Function:
        """Every quantity at once (see the keys of :meth:`evaluate`)."""
        return self._function("all", list(self._sym))

    # ------------------------------------------------------------------ helpers
    def symbolic(self, u: ca.SX, v: ca.SX, closed_form: bool = False) -> dict[str, ca.SX]:
        """All quantities as SX expressions of other symbols ``u``, ``v`` (inlined); with
        ``closed_form`` those the surface has in closed form from it (equal to round-off,
        fewer operations; checked on construction)."""
        outs = dict(self.all(u=u, v=v))
        if closed_form and self.closed_form is not None:
            closed = self.closed_form(u, v, self.flip_normal)
            outs.update({k: ca.SX(e) for k, e in closed.items()})
        return outs

    @cached_property
    def rates(self) -> ca.Function:
        """``(u, v, ud, vd) -> (H_dot, sqrtG_dot)``: the rates of ``H`` and ``B`` (2x2 each)
        of a point moving on the chart at ``(u', v') = (ud, vd)`` (their ``(u, v)``
        derivatives along it; third derivatives of the chart for ``H``)."""
        s, uv = self._sym, ca.vertcat(self.u, self.v)
        ud, vd = ca.SX.sym("ud"), ca.SX.sym("vd")
        d = ca.vertcat(ud, vd)
        outs = [ca.jtimes(s[k], uv, d) for k in ("H", "sqrtG")]
        if self.constant_curvature:  # declared and checked: exactly zero
            outs[0] = ca.SX.zeros(2, 2)
        return ca.Function(
            f"{self.name}_rates",
            [self.u, self.v, ud, vd],
            outs,
            ["u", "v", "ud", "vd"],
            ["H_dot", "sqrtG_dot"],
        )

    def rates_symbolic(self, u, v, ud, vd) -> dict[str, ca.SX]:
        """:attr:`rates` as SX expressions of other symbols (inlined): keys ``H``,
        ``sqrtG``."""
        Hd, Bd = self.rates(u, v, ud, vd)
        return {"H": Hd, "sqrtG": Bd}

    def evaluate(self, u: float, v: float) -> dict[str, np.ndarray]:
        """All quantities at a numeric point, as numpy arrays (checks regularity first)."""
        self.check_regular(u, v)
        return {k: np.array(val) for k, val in self.all(u=u, v=v).items()}

    @cached_property
    def _check_fn(self) -> ca.Function:
        """``(u, v) -> [p; xu; xv; vec(H); T^T]`` (15): what :meth:`check_regular` reads."""
        s = self._sym
        out = ca.vertcat(s["p"], s["xu"], s["xv"], ca.vec(s["H"]), ca.vec(s["T"]))
        return ca.Function(f"{self.name}_check", [self.u, self.v], [out], ["u", "v"], ["c"])

    def check_regular(self, u: float, v: float) -> None:
        """Raise ``ValueError`` if the chart is singular or undefined at ``(u, v)``.

        The message names the surface and the point and says what is wrong: a point or a
        derivative of the chart that is not finite there (NaN or inf: e.g. the square
        root of a negative number in a user's chart), or which coordinate degenerates
        and why (at a pole of the sphere chart ``x_v`` vanishes so ``v`` is no
        coordinate there), or curvature and torsion forms (second derivatives) that are
        not finite at a regular point.
        """
        c = np.array(self._check_fn(u, v), dtype=float).ravel()
        p, xu, xv, H, T = c[0:3], c[3:6], c[6:9], c[9:13].reshape(2, 2).T, c[13:15]
        where = f"(u, v) = ({u:.6g}, {v:.6g})"
        dom = f"; the chart is regular on {self.domain}" if self.domain else ""
        for val, what in ((p, "its point f(u, v)"), (xu, "x_u = df/du"), (xv, "x_v = df/dv")):
            if not np.all(np.isfinite(val)):
                raise ValueError(
                    f"Surface {self.name!r}: the chart is not defined at {where}: {what} = "
                    f"{val.tolist()} is not finite (e.g. the square root or logarithm of a "
                    f"negative number in the chart); use contact coordinates where the chart "
                    f"is defined{dom}"
                )
        nu, nv = float(np.linalg.norm(xu)), float(np.linalg.norm(xv))
        cross = (
            xu[1] * xv[2] - xu[2] * xv[1],
            xu[2] * xv[0] - xu[0] * xv[2],
            xu[0] * xv[1] - xu[1] * xv[0],
        )
        area = math.sqrt(sum(x * x for x in cross))
        scale = max(nu, nv, 1e-300)
        if nv <= SINGULAR_TOL * scale or (nu == 0 and nv == 0):
            raise ValueError(
                f"Surface {self.name!r}: singular chart at {where}: x_v = df/dv vanishes "
                f"(|x_v| = {nv:.3g}), so v is not a coordinate there (e.g. a pole){dom}"
            )
        if nu <= SINGULAR_TOL * scale:
            raise ValueError(
                f"Surface {self.name!r}: singular chart at {where}: x_u = df/du vanishes "
                f"(|x_u| = {nu:.3g}), so u is not a coordinate there{dom}"
            )
        if area <= SINGULAR_TOL * nu * nv:
            raise ValueError(
                f"Surface {self.name!r}: singular chart at {where}: x_u and x_v are parallel "
                f"(|x_u x x_v| = {area:.3g}), so the normal is undefined{dom}"
            )
        for a, what in ((H, "curvature form H"), (T, "torsion form T")):
            if not np.all(np.isfinite(a)):
                raise ValueError(
                    f"Surface {self.name!r}: the chart's second derivatives are not finite at "
                    f"{where}: its {what} = {a.tolist()} (e.g. the square root of a quantity "
                    f"that vanishes there); use contact coordinates where the chart is smooth"
                    f"{dom}"
                )

    def regularity(self, u: ca.SX, v: ca.SX) -> ca.SX:
        """``sin`` of the angle between ``x_u`` and ``x_v`` times their relative size.

        A dimensionless measure in (0, 1] that tends to 0 at a singular point of the chart;
        used by simulations to stop before a contact reaches one.
        """
        s = self.symbolic(u, v)
        nu, nv = ca.norm_2(s["xu"]), ca.norm_2(s["xv"])
        return s["area"] / (nu * nv) * ca.fmin(nu, nv) / ca.fmax(nu, nv)

    def __repr__(self) -> str:
        extra = ", ".join(f"{k}={v}" for k, v in self.params.items())
        return f"{self.name.capitalize()}({extra})" if extra else f"Surface({self.name!r})"


def _positive(name: str, **values: float) -> None:
    for key, val in values.items():
        ok = isinstance(val, numbers.Real) and not isinstance(val, bool)
        if not (ok and math.isfinite(float(val)) and float(val) > 0):
            raise ValueError(f"{name}: {key} must be a positive finite number, got {val!r}")


def _syms() -> tuple[ca.SX, ca.SX]:
    return ca.SX.sym("u"), ca.SX.sym("v")


def Plane() -> Surface:
    """The plane ``(u, v) -> (u, v, 0)`` with normal ``+z`` (the paper's flat effector)."""
    u, v = _syms()
    return Surface(ca.vertcat(u, v, 0), u, v, "plane", params={}, constant_curvature=True)


def Sphere(radius: float) -> Surface:
    """Sphere ``(r sin u cos v, r sin u sin v, r cos u)``; singular at the poles u = 0, pi."""
    _positive("Sphere", radius=radius)
    u, v = _syms()
    r = float(radius)
    f = ca.vertcat(r * ca.sin(u) * ca.cos(v), r * ca.sin(u) * ca.sin(v), r * ca.cos(u))
    return Surface(
        f,
        u,
        v,
        "sphere",
        domain=((0.0, math.pi), (-math.inf, math.inf)),
        params={"radius": r},
        constant_curvature=True,
        closed_form=_SphereClosedForm(r),
    )


@dataclass(frozen=True)
class _SphereClosedForm:
    """The sphere chart's frame, metric factor, curvature and torsion forms in closed form
    (on its domain ``0 < u < pi``; ``s = -1`` with a flipped normal, else 1): ``e1 = x_u /
    r``, ``n = s p / r``, ``e2 = s (-sin v, cos v, 0)``, ``B = diag(r, s r sin u)``,
    ``H = -s I / r``, ``T = s [0, cos u]``."""

    radius: float

    def __call__(self, u, v, flip_normal: bool) -> dict:
        r, sg = self.radius, -1.0 if flip_normal else 1.0
        su, cu, sv, cv = ca.sin(u), ca.cos(u), ca.sin(v), ca.cos(v)
        e1 = ca.vertcat(cu * cv, cu * sv, -su)
        n = ca.vertcat(su * cv, su * sv, cu)
        e2 = ca.vertcat(-sv, cv, 0)
        return {
            "p": ca.vertcat(r * su * cv, r * su * sv, r * cu),
            "frame": ca.horzcat(e1, sg * e2, sg * n),
            "sqrtG": ca.vertcat(ca.horzcat(r, 0), ca.horzcat(0, sg * r * su)),
            "H": ca.SX(-sg / r * ca.DM.eye(2)),
            "T": ca.horzcat(0, sg * cu),
        }


def Ellipsoid(a: float, b: float, c: float) -> Surface:
    """Ellipsoid ``(a sin u cos v, b sin u sin v, c cos u)``; not orthogonal when a != b."""
    _positive("Ellipsoid", a=a, b=b, c=c)
    u, v = _syms()
    a, b, c = float(a), float(b), float(c)
    f = ca.vertcat(a * ca.sin(u) * ca.cos(v), b * ca.sin(u) * ca.sin(v), c * ca.cos(u))
    return Surface(
        f,
        u,
        v,
        "ellipsoid",
        domain=((0.0, math.pi), (-math.inf, math.inf)),
        params={"a": float(a), "b": float(b), "c": float(c)},
    )


def Cylinder(radius: float) -> Surface:
    """Circular cylinder about the body z axis: ``(r cos u, r sin u, v)``, normal outward."""
    _positive("Cylinder", radius=radius)
    u, v = _syms()
    r = float(radius)
    f = ca.vertcat(r * ca.cos(u), r * ca.sin(u), v)
    return Surface(f, u, v, "cylinder", params={"radius": r}, constant_curvature=True)


def Torus(R: float, r: float) -> Surface:
    """Torus ``((R + r cos v) cos u, (R + r cos v) sin u, r sin v)`` about the body z axis.

    ``u`` runs around the axis, ``v`` around the tube. This is the textbook chart with u and
    v swapped, so that ``x_u x x_v`` points out of the body. Requires ``R > r > 0``.
    """
    _positive("Torus", R=R, r=r)
    if not r < R:
        raise ValueError(f"Torus: need R > r for a ring torus, got R={R}, r={r}")
    u, v = _syms()
    R, r = float(R), float(r)
    f = ca.vertcat((R + r * ca.cos(v)) * ca.cos(u), (R + r * ca.cos(v)) * ca.sin(u), r * ca.sin(v))
    return Surface(f, u, v, "torus", params={"R": float(R), "r": float(r)})
