"""A surface chart written as text, ``"a*cos(v)*sin(u)"``, parsed safely into CasADi SX,
and the mass properties of the uniform solid a closed chart bounds.

Parsing (:func:`parse_expression`)
----------------------------------
The text is read by Python's ``ast`` module in ``eval`` mode and then *walked*, never
evaluated: each node must be one of a whitelist, and becomes the SX expression it stands
for. Allowed are numbers (ints and floats; not booleans or complex numbers), the chart
coordinates ``u`` and ``v``, the names the caller declares (a chart's ``parameters``), the
constants ``pi`` and ``e``, the operators ``+ - * / **`` and unary ``+``/``-``,
parentheses, and calls of the functions in :data:`FUNCTIONS` by name with positional
arguments. Anything else (an attribute ``x.y``, a subscript, a call of anything but a
listed function, keywords, a comparison, ``^``, a lambda, a string ...) is refused by a
one-line ``ValueError`` that names the text, the construct and the fix.

Charts (:class:`UserChart`)
---------------------------
Three such expressions ``(x, y, z)(u, v)``, numeric ``parameters``, a ``domain`` of
``(u, v)`` and an optional ``flip_normal``: :meth:`UserChart.surface` is the
:class:`~casroll.model.geometry.Surface` of those expressions with the parameters
substituted, so every derived quantity (metric, curvature and torsion forms, ...) comes
from the same derivation as for the built-in surfaces. Written as the built-in chart, a
sphere or an ellipsoid reproduces :func:`~casroll.model.geometry.Sphere` /
:func:`~casroll.model.geometry.Ellipsoid` (checked to 1e-12 in ``tests/test_user_chart.py``).

Mass properties (:func:`solid_body`)
------------------------------------
When the chart over its domain is a closed surface, the uniform solid it bounds has, by the
divergence theorem (``n dA = +-(x_u x x_v) du dv``, outward),

* volume ``V = surface integral of x n_x`` (likewise ``y n_y`` and ``z n_z``: all three
  must agree, a check that the surface is closed),
* first moments ``int x_i dV = surface integral of x_i^2 / 2 n_i``,
* second moments ``int x_i^2 dV = surface integral of x_i^3 / 3 n_i`` and
  ``int x_i x_j dV = surface integral of x_i^2 x_j / 2 n_i``,

integrated by Gauss-Legendre quadrature in ``u`` and ``v`` over the domain
(:data:`QUADRATURE_POINTS` per coordinate, compared with half as many: the two must agree
to :data:`QUADRATURE_TOL`, else the chart is not smooth enough over its domain and the
inertia must be given). The inertia ``I = rho int (|x|^2 1 - x x^T) dV`` is moved to the
centre of mass (``rho = m / V``). *Closed* is checked at the domain's edges: each pair of
opposite edges either collapses to points (the poles of a sphere chart) or coincides
point by point (a periodic coordinate: ``v`` of a sphere, both of a torus). A chart whose
solid comes out with a negative volume has a normal pointing into it (set
``flip_normal``).
"""

from __future__ import annotations

import ast
import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from casroll.model.geometry import Surface
from casroll.model.rigid import RigidBody

__all__ = [
    "CONSTANTS",
    "FUNCTIONS",
    "QUADRATURE_POINTS",
    "QUADRATURE_TOL",
    "SolidMoments",
    "UserChart",
    "closed_edges",
    "parse_expression",
    "parse_number",
    "solid_body",
    "solid_moments",
]

#: The functions a chart expression may call: name -> (SX function, number of arguments).
FUNCTIONS: dict[str, tuple[Callable, int]] = {
    "sin": (ca.sin, 1),
    "cos": (ca.cos, 1),
    "tan": (ca.tan, 1),
    "asin": (ca.asin, 1),
    "acos": (ca.acos, 1),
    "atan": (ca.atan, 1),
    "atan2": (ca.atan2, 2),
    "sinh": (ca.sinh, 1),
    "cosh": (ca.cosh, 1),
    "tanh": (ca.tanh, 1),
    "exp": (ca.exp, 1),
    "log": (ca.log, 1),
    "sqrt": (ca.sqrt, 1),
    "hypot": (lambda a, b: ca.sqrt(a * a + b * b), 2),
}
#: Named constants every expression may use.
CONSTANTS: dict[str, float] = {"pi": math.pi, "e": math.e}
#: The chart coordinates.
COORDINATES = ("u", "v")

_BINARY = {
    ast.Add: lambda a, b: a + b,
    ast.Sub: lambda a, b: a - b,
    ast.Mult: lambda a, b: a * b,
    ast.Div: lambda a, b: a / b,
    ast.Pow: lambda a, b: a**b,
}
_UNARY = {ast.USub: lambda a: -a, ast.UAdd: lambda a: a}
#: What a refused node is, for the message.
_WHAT = {
    ast.Attribute: "attribute access (x.y)",
    ast.Subscript: "indexing (x[i])",
    ast.Compare: "a comparison",
    ast.BoolOp: "a boolean operator",
    ast.IfExp: "a conditional expression",
    ast.Lambda: "a lambda",
    ast.List: "a list",
    ast.Tuple: "a tuple",
    ast.Dict: "a dict",
    ast.Set: "a set",
    ast.JoinedStr: "an f-string",
    ast.NamedExpr: "an assignment (:=)",
    ast.ListComp: "a comprehension",
    ast.GeneratorExp: "a generator",
    ast.Starred: "a starred argument",
}
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
#: Gauss-Legendre points per chart coordinate of the mass-property quadrature.
QUADRATURE_POINTS = 96
#: Largest relative difference of the quadrature with half as many points.
QUADRATURE_TOL = 1e-9


def _allowed_names(symbols: Mapping[str, object]) -> str:
    return ", ".join([*symbols, *CONSTANTS])


def parse_expression(text: str, symbols: Mapping[str, ca.SX | float], where: str) -> ca.SX:
    """The SX expression ``text`` stands for (module docstring); ``symbols`` maps the
    names it may use (besides :data:`CONSTANTS`) to SX symbols or numbers; ``where`` starts
    every message (e.g. ``"model.object.chart[0]"``).

    Raises
    ------
    ValueError
        One line: the text, what is not allowed in it and the fix.
    """
    if not isinstance(text, str):
        raise ValueError(
            f'{where}: expected an expression as a string, like "0.1*sin(u)*cos(v)", got {text!r}'
        )
    if not text.strip():
        raise ValueError(f'{where}: the expression is empty; write one, like "0.1*cos(u)"')
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as err:
        col = f" at column {err.offset}" if err.offset else ""
        raise ValueError(
            f"{where}: {text!r} is not an expression ({err.msg}{col}); write it like "
            f'"a*sin(u)*cos(v)" with + - * / ** and parentheses'
        ) from None

    def fail(what: str, fix: str) -> ValueError:
        return ValueError(f"{where}: {text!r}: {what} is not allowed; {fix}")

    funcs = ", ".join(FUNCTIONS)

    def walk(node: ast.AST) -> ca.SX:
        if isinstance(node, ast.Expression):
            return walk(node.body)
        if isinstance(node, ast.Constant):
            value = node.value
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise fail(f"the constant {value!r}", "use numbers (like 0.1 or 2)")
            if not math.isfinite(float(value)):
                raise fail(f"the number {value!r}", "use finite numbers")
            return ca.SX(float(value))
        if isinstance(node, ast.Name):
            if node.id in symbols:
                return ca.SX(symbols[node.id])
            if node.id in CONSTANTS:
                return ca.SX(CONSTANTS[node.id])
            if node.id in FUNCTIONS:
                raise fail(f"the function name {node.id!r} without a call", f"write {node.id}(...)")
            raise ValueError(
                f"{where}: {text!r}: unknown name {node.id!r}; use {_allowed_names(symbols)}, "
                f"or declare {node.id!r} among the parameters"
            )
        if isinstance(node, ast.BinOp):
            op = _BINARY.get(type(node.op))
            if op is None:
                hint = " (for a power write **)" if isinstance(node.op, ast.BitXor) else ""
                raise fail(
                    f"the operator {type(node.op).__name__}{hint}",
                    "use + - * / ** and parentheses",
                )
            return op(walk(node.left), walk(node.right))
        if isinstance(node, ast.UnaryOp):
            op = _UNARY.get(type(node.op))
            if op is None:
                raise fail(f"the operator {type(node.op).__name__}", "use unary - or +")
            return op(walk(node.operand))
        if isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name):
                raise fail(
                    f"a call of {ast.unparse(node.func)!r}",
                    f"call only the functions {funcs} by their plain name",
                )
            name = node.func.id
            if name not in FUNCTIONS:
                raise fail(f"a call of {name!r}", f"call only the functions {funcs}")
            if node.keywords:
                raise fail(f"a keyword argument in {name}(...)", "pass arguments by position")
            fn, nargs = FUNCTIONS[name]
            if len(node.args) != nargs:
                raise fail(
                    f"{name}(...) with {len(node.args)} argument(s)",
                    f"{name} takes {nargs}",
                )
            return fn(*(walk(a) for a in node.args))
        what = _WHAT.get(type(node), f"the construct {type(node).__name__}")
        raise fail(
            what,
            f"use numbers, {_allowed_names(symbols)}, + - * / **, parentheses and the "
            f"functions {funcs}",
        )

    return walk(tree)


def parse_number(value: str | float, parameters: Mapping[str, float], where: str) -> float:
    """A number, or an expression of numbers, :data:`CONSTANTS` and ``parameters`` (like
    ``"2*pi"``), as a finite float."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        out = float(value)
    else:
        e = parse_expression(value, dict(parameters), where)
        if not e.is_constant():
            raise ValueError(f"{where}: {value!r} must be a number (no u or v)")
        out = float(ca.evalf(e))
    if not math.isfinite(out):
        raise ValueError(f"{where}: {value!r} is not a finite number")
    return out


# ---------------------------------------------------------------------- the chart
@dataclass(frozen=True)
class UserChart:
    """A chart given as three expressions of ``u, v`` (module docstring).

    Parameters
    ----------
    chart : three strings
        ``x, y, z`` of the surface point in the body frame [m], e.g.
        ``("a*sin(u)*cos(v)", "b*sin(u)*sin(v)", "c*cos(u)")``.
    parameters : mapping of name to number
        Constants the expressions use (identifiers other than ``u``, ``v``, the
        :data:`CONSTANTS` and the :data:`FUNCTIONS`).
    domain : ``((u0, u1), (v0, v1))``, optional
        The chart's domain (numbers); needed for the mass properties of the solid.
    flip_normal : bool
        As :class:`~casroll.model.geometry.Surface`'s (``x_u x x_v`` points into the body).
    name : str
        The surface's name (prefix of its Function names).
    where : str
        Where the chart came from, the start of every message (e.g. ``"model.object"``).
    """

    chart: tuple[str, str, str]
    parameters: Mapping[str, float] = field(default_factory=dict)
    domain: tuple[tuple[float, float], tuple[float, float]] | None = None
    flip_normal: bool = False
    name: str = "user_chart"
    where: str = "chart"

    def __post_init__(self) -> None:
        w = self.where
        chart = self.chart
        if isinstance(chart, str) or not isinstance(chart, (list, tuple)) or len(chart) != 3:
            raise ValueError(
                f'{w}.chart must be three expressions ["x(u, v)", "y(u, v)", "z(u, v)"], '
                f"got {chart!r}"
            )
        object.__setattr__(self, "chart", tuple(chart))
        if not isinstance(self.parameters, Mapping):
            raise ValueError(f"{w}.parameters must be a table of name = number")
        params = {}
        reserved = {*COORDINATES, *CONSTANTS, *FUNCTIONS}
        for k, val in self.parameters.items():
            if not (isinstance(k, str) and _NAME.fullmatch(k)) or k in reserved:
                raise ValueError(
                    f"{w}.parameters: {k!r} cannot be a parameter name; use an identifier "
                    f"other than {', '.join(sorted(reserved))}"
                )
            ok = isinstance(val, (int, float)) and not isinstance(val, bool)
            if not (ok and math.isfinite(float(val))):
                raise ValueError(f"{w}.parameters.{k} must be a finite number, got {val!r}")
            params[k] = float(val)
        object.__setattr__(self, "parameters", params)
        if self.domain is not None:
            d = self.domain
            ok = isinstance(d, (list, tuple)) and len(d) == 2
            ok = ok and all(isinstance(r, (list, tuple)) and len(r) == 2 for r in d)
            if not ok:
                raise ValueError(f"{w}.domain must be [[u0, u1], [v0, v1]], got {d!r}")
            dom = tuple(
                tuple(parse_number(x, params, f"{w}.domain[{i}][{j}]") for j, x in enumerate(r))
                for i, r in enumerate(d)
            )
            for (lo, hi), c in zip(dom, COORDINATES, strict=True):
                if not lo < hi:
                    raise ValueError(f"{w}.domain: the {c} range needs {c}0 < {c}1, got {lo}, {hi}")
            object.__setattr__(self, "domain", dom)
        if not isinstance(self.flip_normal, bool):
            raise ValueError(f"{w}.flip_normal must be true or false, got {self.flip_normal!r}")
        if not (isinstance(self.name, str) and re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", self.name)):
            raise ValueError(
                f"{w}.name {self.name!r} must be letters, digits and underscores, starting "
                f"with a letter"
            )
        self.surface  # noqa: B018 - parse now: every fault is reported on construction

    @cached_property
    def surface(self) -> Surface:
        """The :class:`~casroll.model.geometry.Surface` of the expressions."""
        u, v = ca.SX.sym("u"), ca.SX.sym("v")
        symbols = {"u": u, "v": v, **self.parameters}
        xyz = [
            parse_expression(text, symbols, f"{self.where}.chart[{i}]")
            for i, text in enumerate(self.chart)
        ]
        try:
            return Surface(
                ca.vertcat(*xyz),
                u,
                v,
                self.name,
                flip_normal=self.flip_normal,
                domain=self.domain,
                params=dict(self.parameters),
            )
        except ValueError as err:
            raise ValueError(f"{self.where}.chart: {err}") from None

    def check_regular(self, u: float, v: float, why: str = "") -> None:
        """Raise ``ValueError`` (naming ``where`` and ``why``) if the chart is singular or
        not finite at ``(u, v)``."""
        try:
            self.surface.check_regular(u, v)
        except ValueError as err:
            raise ValueError(f"{self.where}.chart{why}: {err}") from None

    def table(self) -> dict:
        """The chart as a configuration table (what ``[model.object]`` holds)."""
        out: dict = {"chart": list(self.chart), "parameters": dict(self.parameters)}
        if self.domain is not None:
            out["domain"] = [list(r) for r in self.domain]
        out["flip_normal"] = self.flip_normal
        out["name"] = self.name
        return out


# ---------------------------------------------------------------------- closed solids
def _points(surface: Surface, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.array(surface.point.map(u.size)(u[None, :], v[None, :]), float).T


def closed_edges(surface: Surface, domain, n: int = 17) -> str | None:
    """Why the chart over ``domain`` is not a closed surface (None when it is): each pair
    of opposite edges must collapse to points or coincide point by point."""
    (u0, u1), (v0, v1) = domain
    s = (np.arange(n) + 0.5) / n
    us, vs = u0 + (u1 - u0) * s, v0 + (v1 - v0) * s
    inner = _points(surface, *(a.ravel() for a in np.meshgrid(us, vs)))
    scale = max(float(np.ptp(inner, axis=0).max()), 1e-300)
    tol = 1e-9 * scale
    for c, lo, hi, along in (("u", u0, u1, vs), ("v", v0, v1, us)):
        if c == "u":
            a = _points(surface, np.full(n, lo), along)
            b = _points(surface, np.full(n, hi), along)
        else:
            a = _points(surface, along, np.full(n, lo))
            b = _points(surface, along, np.full(n, hi))
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            return f"the chart is not finite on the edge {c} = {lo:.6g} or {c} = {hi:.6g}"
        collapsed = np.ptp(a, axis=0).max() <= tol and np.ptp(b, axis=0).max() <= tol
        glued = np.abs(a - b).max() <= tol
        if not (collapsed or glued):
            return (
                f"its edges {c} = {lo:.6g} and {c} = {hi:.6g} neither shrink to points nor "
                f"meet each other (an open surface)"
            )
    return None


@dataclass(frozen=True)
class SolidMoments:
    """Volume [m^3], centroid (3,) [m] and second moments ``int x x^T dV`` (3, 3) [m^5]
    of the solid a closed chart bounds; ``volumes`` are the three flux estimates of the
    volume (``x n_x``, ``y n_y``, ``z n_z``); ``quadrature_error`` the relative change
    from half the quadrature points."""

    volume: float
    centroid: np.ndarray
    second: np.ndarray
    volumes: tuple[float, float, float]
    quadrature_error: float


def _moments(surface: Surface, domain, n: int) -> np.ndarray:
    """``[V_x, V_y, V_z, S_x, S_y, S_z, vec(Q)]`` by n x n Gauss-Legendre points."""
    (u0, u1), (v0, v1) = domain
    g, w = np.polynomial.legendre.leggauss(n)
    us, wu = u0 + (u1 - u0) * (g + 1) / 2, w * (u1 - u0) / 2
    vs, wv = v0 + (v1 - v0) * (g + 1) / 2, w * (v1 - v0) / 2
    U, V = np.meshgrid(us, vs, indexing="ij")
    W = np.outer(wu, wv).ravel()
    out = surface.basis.map(U.size)(U.ravel()[None, :], V.ravel()[None, :])
    xu, xv = (np.array(a, float).T for a in out[:2])
    p = _points(surface, U.ravel(), V.ravel())
    N = np.cross(xu, xv) * (-1.0 if surface.flip_normal else 1.0)  # outward n dA / du dv
    N = N * W[:, None]
    vols = np.einsum("ki,ki->i", p, N)  # int x_i n_i dA for each i
    first = 0.5 * np.einsum("ki,ki->i", p**2, N)
    Q = np.empty((3, 3))
    for i in range(3):
        Q[i, i] = np.sum(p[:, i] ** 3 / 3 * N[:, i])
        for j in range(3):
            if j != i:
                Q[i, j] = np.sum(p[:, i] ** 2 * p[:, j] / 2 * N[:, i])
    Q = 0.5 * (Q + Q.T)  # (i, j) from n_i and (j, i) from n_j: equal for a closed surface
    return np.concatenate([vols, first, Q.ravel()])


def solid_moments(surface: Surface, domain, where: str = "chart") -> SolidMoments:
    """The moments of the uniform solid the closed chart bounds (module docstring).

    Raises
    ------
    ValueError
        The chart is not closed over ``domain``, its normal points into the solid, or the
        quadrature does not converge (one line starting with ``where``).
    """
    ask = "give the inertia (model.object_inertia = [Ixx, Iyy, Izz] about the centre of mass)"
    why = closed_edges(surface, domain)
    if why is not None:
        raise ValueError(
            f"{where}: casroll derives the mass properties only of a closed surface, and over "
            f"its domain {list(map(list, domain))} {why}; give the domain on which the chart "
            f"closes, or {ask}"
        )
    fine = _moments(surface, domain, QUADRATURE_POINTS)
    coarse = _moments(surface, domain, QUADRATURE_POINTS // 2)
    if not np.all(np.isfinite(fine)):
        raise ValueError(f"{where}: the chart is not finite over its domain; {ask}")
    scale = np.abs(fine).max()
    err = float(np.abs(fine - coarse).max() / max(scale, 1e-300))
    vols = fine[:3]
    V = float(vols.mean())
    if err > QUADRATURE_TOL:
        raise ValueError(
            f"{where}: the volume integrals do not converge (relative change {err:.2g} "
            f"between {QUADRATURE_POINTS // 2} and {QUADRATURE_POINTS} points per "
            f"coordinate): the chart is not smooth over its domain; {ask}"
        )
    if np.abs(vols - V).max() > 1e-9 * abs(V):
        raise ValueError(
            f"{where}: the three flux estimates of the volume differ ({vols.tolist()} m^3): "
            f"the surface is not closed; {ask}"
        )
    if V <= 0:
        raise ValueError(
            f"{where}: the chart's normal x_u x x_v points into the solid it bounds (volume "
            f"{V:.3g} m^3 by the outward flux); set flip_normal = true"
        )
    return SolidMoments(
        volume=V,
        centroid=fine[3:6] / V,
        second=fine[6:].reshape(3, 3),
        volumes=tuple(float(x) for x in vols),
        quadrature_error=err,
    )


def solid_body(chart: UserChart, mass: float) -> RigidBody:
    """The uniform solid of ``mass`` [kg] the closed chart bounds: centre of mass and
    inertia about it, in the chart's frame (module docstring)."""
    if chart.domain is None:
        raise ValueError(
            f"{chart.where}: a domain [[u0, u1], [v0, v1]] is needed to derive the mass "
            f'properties of the solid (e.g. [[0, "pi"], ["-pi", "pi"]] for a sphere '
            f"chart); or give model.object_inertia = [Ixx, Iyy, Izz]"
        )
    m = solid_moments(chart.surface, chart.domain, chart.where)
    rho = mass / m.volume
    Qo = rho * m.second  # int x x^T dm about the origin
    I_o = np.trace(Qo) * np.eye(3) - Qo
    c = m.centroid
    I_c = I_o - mass * (float(c @ c) * np.eye(3) - np.outer(c, c))
    I_c = 0.5 * (I_c + I_c.T)
    # Round-off off the diagonal of a symmetric solid: exactly zero below 1e-13 relative.
    small = np.abs(I_c) <= 1e-13 * np.abs(np.diag(I_c)).max()
    I_c[small & ~np.eye(3, dtype=bool)] = 0.0
    size = math.sqrt(float(np.trace(m.second)) / m.volume)  # the solid's radius of gyration
    c = np.where(np.abs(c) <= 1e-13 * size, 0.0, c)
    try:
        return RigidBody(mass, I_c, tuple(c))
    except ValueError as err:
        raise ValueError(f"{chart.where}: {err}") from None
