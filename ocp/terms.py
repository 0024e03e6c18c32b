"""User-defined planning terms: extra costs and constraints as functions of the named point.

A :class:`CostTerm` adds ``weight * int_0^T c(pt) dt`` to the planner's cost (integrated by
the collocation quadrature, like the built-in terms); a :class:`Constraint` keeps
``lower <= h(pt) <= upper`` at every collocation point. ``c`` and ``h`` are Python
functions of one argument, the :class:`PlanPoint` ``pt``: the planner's variables at one
collocation point, by name (never by index), as CasADi SX expressions::

    from ocp.terms import Constraint, CostTerm

    squeeze = CostTerm("squeeze_to_20N", lambda pt: (pt["contact1.fn"] - 20.0) ** 2, 1e-3)
    low = Constraint("ball_above_0.45", lambda pt: pt["object.position"][2], lower=0.45,
                     upper=float("inf"))
    problem = grasp_adaptation_problem(system, costs=(squeeze,), constraints=(low,))

With ``at=`` (a time in ``[0, T]`` [s], or :data:`AT_END` for the final node) a cost term
adds ``weight * c(pt)`` at that one time (a terminal cost with ``"end"``) and a
constraint holds at that time only, as rows of their own after every other row of the NLP
(:func:`single_time_nlp`; ``pt`` is the solution's polynomial at that time)::

    final = CostTerm("final_height", lambda pt: pt["object.position"][2] ** 2, 1.0, at="end")
    place = Constraint("place", lambda pt: pt["u2"], lower=1.9, upper=1.9, at=0.5)

The point's entries (:meth:`PlanPoint.names` lists them all for a system):

* the state, every block and element of ``system.layout.x``: ``pt["X2"]`` (object
  position), ``pt["Phi2"]``, ``pt["U1"]``, ``pt["u2"]``, ``pt["arm1"]`` (arm 1's
  coordinates), ``pt["nu"]``, ``pt["x2'"]``, ...;
* ``pt["a"]`` and ``pt["a.<block or element of nu>"]``: the accelerations ``a = nu'``
  (``pt["a.X2d"]`` the object's acceleration);
* ``pt["lambda"]`` and ``pt["lambda.<block or element>"]``: the contact forces
  (``pt["lambda.F1z"]``, ``pt["lambda.Ft2"]``);
* ``pt["tau"]`` and ``pt["tau.<block or element>"]``: the arms' inputs by inverse
  dynamics (``pt["tau.arm1"]``: arm 1's joint torques);
* ``pt["t"]`` the time [s];
* readable aliases: ``object.position`` (``X2``), ``object.rpy`` (``Phi2``),
  ``object.velocity`` (``X2d``), ``object.rpy_rate`` (``Phi2d``),
  ``object.acceleration`` (``a.X2d``), ``contact1.fn`` / ``contact2.fn`` (the compressive
  normal forces ``-F1z``, ``-F2z`` [N]).

Checked when the problem is made (:class:`~ocp.problem.GraspPlanProblem`), each failure
one line naming the term: an unknown entry (with the valid kinds), a function that raises,
a result that is not SX or numbers, or uses symbols of its own, the shape (a cost is a
scalar; a constraint a vector whose size matches its bounds), bounds with NaN or
``lower > upper``, duplicate names, and a value that is not finite at the plan's start (the
initial state, ``a = 0``, a squeeze of ``fn_min`` plus the weight, ``t = 0``). The plan's
``meta["cost_terms"]`` lists each cost term by its name next to the built-in ones, and a
constraint's rows are named ``constraint 'NAME'`` (``... row i`` for a vector) in the
planner's violation and binding reports.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass

import casadi as ca
import numpy as np

from casroll.model.layout import LAMBDA

__all__ = [
    "AT_END",
    "Constraint",
    "CostTerm",
    "PlanPoint",
    "check_terms",
    "cost_values",
    "single_cost_values",
    "single_time_nlp",
    "single_time_rows",
    "single_time_terms",
    "term_bounds",
    "term_rows",
    "terms_function",
]

#: Names the planner's own cost terms carry (``Plan.meta["cost_terms"]``).
BUILTIN_COSTS = ("force", "moment", "accel", "turn")

#: Readable names: alias -> (vector, block or element).
ALIASES = {
    "object.position": ("x", "X2"),
    "object.rpy": ("x", "Phi2"),
    "object.velocity": ("x", "X2d"),
    "object.rpy_rate": ("x", "Phi2d"),
    "object.acceleration": ("a", "X2d"),
}


#: ``at=`` of a term at the final node (the state at ``T``).
AT_END = "end"


def _at(kind: str, name: str, at):
    """``at`` checked: None, :data:`AT_END` or a finite time >= 0 (as a float)."""
    if at is None or at == AT_END:
        return at
    ok = isinstance(at, (int, float, np.number)) and not isinstance(at, bool)
    if not (ok and math.isfinite(at) and at >= 0):
        raise ValueError(
            f"{kind} {name!r}: at must be a time >= 0 [s] or {AT_END!r} (the final node), "
            f"got {at!r}"
        )
    return float(at)


def _running(terms) -> tuple:
    """The terms of every collocation point (no ``at``)."""
    return tuple(t for t in terms if getattr(t, "at", None) is None)


def _single(terms) -> tuple:
    """The terms at one time (``at`` given)."""
    return tuple(t for t in terms if getattr(t, "at", None) is not None)


def _name(kind: str, name) -> str:
    if not (isinstance(name, str) and name.strip()):
        raise ValueError(f"{kind}: name must be a non-empty string, got {name!r}")
    return name


@dataclass(frozen=True)
class CostTerm:
    """A running cost ``weight * c(pt)`` integrated over the horizon (module docstring).

    Parameters
    ----------
    name : str
        Its name in ``Plan.meta["cost_terms"]`` and in messages.
    fn : callable
        ``pt -> c``: a scalar SX expression of the :class:`PlanPoint`.
    weight : float
        A finite number ``>= 0``.
    at : float or "end", optional
        A time [s] in ``[0, T]``, or ``"end"`` (the final node): the cost ``weight * c(pt)``
        of the point at that one time (a terminal cost with ``"end"``) instead of the
        integral (:data:`AT_END`; module docstring).
    """

    name: str
    fn: Callable
    weight: float = 1.0
    at: float | str | None = None

    def __post_init__(self) -> None:
        _name("CostTerm", self.name)
        if not callable(self.fn):
            raise ValueError(f"cost term {self.name!r}: fn must be a function of the point")
        w = self.weight
        ok = isinstance(w, (int, float, np.number)) and not isinstance(w, bool)
        if not (ok and math.isfinite(w) and w >= 0):
            raise ValueError(f"cost term {self.name!r}: weight must be a finite number >= 0")
        object.__setattr__(self, "weight", float(w))
        object.__setattr__(self, "at", _at("cost term", self.name, self.at))


@dataclass(frozen=True)
class Constraint:
    """``lower <= h(pt) <= upper`` at every collocation point (module docstring).

    Parameters
    ----------
    name : str
        Its rows' name in the planner's reports.
    fn : callable
        ``pt -> h``: an SX expression (scalar or vector) of the :class:`PlanPoint`.
    lower, upper : float or sequence
        Bounds (broadcast to the size of ``h``; ``-inf`` / ``inf`` for none); equal bounds
        make an equality.
    at : float or "end", optional
        A time [s] in ``[0, T]``, or ``"end"`` (the final node): the constraint holds at
        that one time only (its own NLP rows) instead of at every collocation point.
    """

    name: str
    fn: Callable
    lower: float | tuple = -math.inf
    upper: float | tuple = 0.0
    at: float | str | None = None

    def __post_init__(self) -> None:
        _name("Constraint", self.name)
        if not callable(self.fn):
            raise ValueError(f"constraint {self.name!r}: fn must be a function of the point")
        object.__setattr__(self, "at", _at("constraint", self.name, self.at))
        for what in ("lower", "upper"):
            v = np.atleast_1d(np.asarray(getattr(self, what), dtype=float))
            if v.ndim != 1 or np.any(np.isnan(v)):
                raise ValueError(
                    f"constraint {self.name!r}: {what} must be a number or a vector without "
                    f"NaN, got {getattr(self, what)!r}"
                )
            object.__setattr__(self, what, tuple(float(x) for x in v))

    def bounds(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``(lower, upper)`` broadcast to ``n`` rows (``ValueError`` if they do not fit)."""
        out = []
        for what in ("lower", "upper"):
            v = np.asarray(getattr(self, what))
            if v.size not in (1, n):
                raise ValueError(
                    f"constraint {self.name!r}: {what} has {v.size} entries, the constraint "
                    f"{n} rows: give one bound or {n}"
                )
            out.append(np.broadcast_to(v, (n,)).astype(float))
        lo, hi = out
        if np.any(lo > hi):
            i = int(np.flatnonzero(lo > hi)[0])
            raise ValueError(
                f"constraint {self.name!r}: lower {lo[i]:g} > upper {hi[i]:g} (row {i}): "
                "swap them or widen the bounds"
            )
        if np.all(np.isinf(lo) & np.isinf(hi)):
            raise ValueError(f"constraint {self.name!r} has no finite bound: give lower or upper")
        return lo, hi


class PlanPoint(Mapping):
    """The planner's variables at one collocation point, by name (module docstring).

    Built from SX ``z`` (the state, ``layout.x``), ``a`` (``layout.nu``), ``lam`` (8),
    ``t`` and a function ``tau_of() -> tau`` (the arms' inverse dynamics, evaluated on
    first use). Looking up an unknown name raises a ``KeyError`` naming the valid kinds.
    """

    def __init__(self, layout, z, a, lam, t, tau_of: Callable[[], ca.SX]) -> None:
        self._layout = layout
        self._vec = {"x": z, "a": a, "lambda": lam, "t": t}
        self._tau_of = tau_of
        self._tau = None

    def _vector(self, kind: str):
        if kind == "tau" and self._tau is None:
            self._tau = self._tau_of()
        return self._tau if kind == "tau" else self._vec[kind]

    def _layouts(self) -> dict:
        L = self._layout
        return {"x": L.x, "a": L.nu, "lambda": LAMBDA, "tau": L.tau}

    def _lookup(self, kind: str, part: str | None):
        V = self._layouts()[kind]
        v = self._vector(kind)
        if part is None:
            return v
        if part in V.block_names:
            return v[V[part]]
        i = V.find(part)
        return None if i is None else v[i]

    def __getitem__(self, name: str):
        if not isinstance(name, str):
            raise KeyError(f"plan point entries are named by strings, got {name!r}")
        if name == "t":
            return self._vec["t"]
        if name in ("contact1.fn", "contact2.fn"):
            return -self._lookup("lambda", "F1z" if name == "contact1.fn" else "F2z")
        if name in ALIASES:
            return self._lookup(*ALIASES[name])
        kind, _, part = name.partition(".")
        if kind in ("a", "lambda", "tau"):
            out = self._lookup(kind, part or None)
        else:
            out = self._lookup("x", name)
        if out is None:
            raise KeyError(
                f"the plan point has no entry {name!r}: use a block or element of the state "
                f"({', '.join(self._layout.x.block_names[:6])}, ..., u1, x2', ...), "
                "a[.NU_BLOCK], lambda[.F1z ...], tau[.arm1 ...], t, or "
                f"{', '.join([*ALIASES, 'contact1.fn', 'contact2.fn'])}"
            )
        return out

    def names(self) -> tuple[str, ...]:
        """Every name the point answers to."""
        L = self._layouts()
        out = ["t", *ALIASES, "contact1.fn", "contact2.fn"]
        out += list(L["x"].block_names) + list(L["x"].names)
        for kind in ("a", "lambda", "tau"):
            V = L[kind]
            out += [kind] + [f"{kind}.{n}" for n in (*V.block_names, *V.names)]
        return tuple(dict.fromkeys(out))

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __len__(self) -> int:
        return len(self.names())


def _as_sx(kind: str, name: str, value) -> ca.SX:
    """A term's value as an SX column, or a one-line ``ValueError``."""
    if isinstance(value, ca.SX):
        return ca.vec(value)
    if isinstance(value, ca.MX):
        raise ValueError(
            f"{kind} {name!r} returned an MX expression: build it from the point's SX entries"
        )
    if isinstance(value, (list, tuple)):
        return ca.vec(ca.vertcat(*[_as_sx(kind, name, v) for v in value]))
    if isinstance(value, ca.DM):
        return ca.vec(ca.SX(value))
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(
            f"{kind} {name!r} must return an SX expression of the point (or numbers), got "
            f"{type(value).__name__}"
        ) from None
    return ca.SX(ca.DM(arr.reshape(-1, 1)))


def _evaluate(kind: str, term, pt: PlanPoint) -> ca.SX:
    try:
        value = term.fn(pt)
    except KeyError as err:
        msg = err.args[0] if err.args else str(err)
        raise ValueError(f"{kind} {term.name!r}: {msg}") from None
    except Exception as err:  # the user's function failed on the symbolic point
        raise ValueError(
            f"{kind} {term.name!r} failed on the plan point: {type(err).__name__}: {err}"
        ) from None
    return _as_sx(kind, term.name, value)


_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
#: problem -> [(term, Function (z, a, lam, t) -> value)] of the terms at one time.
_SINGLE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def terms_function(problem, arm_forces: Callable | None = None) -> ca.Function:
    """``<system>_plan_user_terms``: ``(z, a, lam, t) -> (L, g, costs)``: the weighted sum
    of the problem's running cost terms, its running constraints' rows stacked in order,
    and each running cost term's unweighted value (one row per term); the terms at one
    time (``at=``) are checked here too and kept for :func:`single_time_nlp`.
    ``arm_forces`` ``(z, a, lam) -> tau`` (default: :class:`~ocp.model.PlanningModel`'s)
    gives the point's ``tau``. Built and checked once per problem."""
    if problem in _CACHE:
        return _CACHE[problem]
    L = problem.system.layout
    z, a = ca.SX.sym("z", L.nx), ca.SX.sym("a", L.nnu)
    lam, t = ca.SX.sym("lam", LAMBDA.size), ca.SX.sym("t")
    if arm_forces is None:

        def arm_forces(z_, a_, lam_):
            from .model import PlanningModel

            return PlanningModel(problem.system).arm_forces(z_, a_, lam_)

    pt = PlanPoint(L, z, a, lam, t, lambda: arm_forces(z, a, lam))
    names: set[str] = set()
    costs, rows, sizes, single = [], [], {}, []
    for kind, terms in (("cost term", problem.costs), ("constraint", problem.constraints)):
        want = CostTerm if kind == "cost term" else Constraint
        for term in terms:
            if not isinstance(term, want):
                raise ValueError(
                    f"GraspPlanProblem: {kind}s must be ocp.terms.{want.__name__}, got "
                    f"{type(term).__name__}"
                )
            if term.name in names or (kind == "cost term" and term.name in BUILTIN_COSTS):
                raise ValueError(
                    f"{kind} {term.name!r}: the name is taken (the planner's cost terms are "
                    f"{', '.join(BUILTIN_COSTS)}): give every term its own name"
                )
            names.add(term.name)
            if term.at is not None and term.at != AT_END and term.at > problem.T + 1e-12:
                raise ValueError(
                    f"{kind} {term.name!r}: at = {term.at:g} s is after the horizon T = "
                    f"{problem.T:g} s: give a time in [0, T] or at={AT_END!r}"
                )
            v = _evaluate(kind, term, pt)
            if kind == "cost term":
                if v.numel() != 1:
                    raise ValueError(
                        f"cost term {term.name!r} must be a scalar, got {v.numel()} entries"
                    )
            else:
                if v.numel() == 0:
                    raise ValueError(f"constraint {term.name!r} has no rows")
                term.bounds(v.numel())  # sizes and order of the bounds
            sizes[term.name] = v.numel()
            if term.at is not None:
                F_term = _function(f"{problem.system.name}_plan_term", z, a, lam, t, v)
                single.append((term, F_term))
            elif kind == "cost term":
                costs.append(v)
            else:
                rows.append(v)
    run_costs = _running(problem.costs)
    c = ca.vertcat(*costs) if costs else ca.SX(0, 1)
    w = ca.DM([term.weight for term in run_costs]) if costs else ca.DM(0, 1)
    total = ca.dot(w, c) if costs else ca.SX(0)
    g = ca.vertcat(*rows) if rows else ca.SX(0, 1)
    F = _function(f"{problem.system.name}_plan_user_terms", z, a, lam, t, total, g, c)
    _SIZES[problem] = sizes
    _SINGLE[problem] = single
    _check_finite(problem, F)
    _CACHE[problem] = F
    return F


def _function(name, z, a, lam, t, *outs) -> ca.Function:
    """``(z, a, lam, t) -> outs``, or a one-line error when a term has symbols of its own."""
    out_names = ["L", "g", "costs"] if len(outs) == 3 else ["value"]
    try:
        return ca.Function(name, [z, a, lam, t], list(outs), ["z", "a", "lam", "t"], out_names)
    except RuntimeError as err:
        if "free" not in str(err):
            raise
        raise ValueError(
            "a user cost term or constraint uses symbols that are not entries of the plan "
            "point: build it from pt[...] only"
        ) from None


def _check_finite(problem, F: ca.Function) -> None:
    """Every term finite at the plan's start (module docstring)."""
    L = problem.system.layout
    lam = np.zeros(LAMBDA.size)
    lam[LAMBDA.indices(("F1z", "F2z"))] = -(problem.fn_min + problem.weight)
    start = (problem.initial_state, np.zeros(L.nnu), lam, 0.0)
    _, g, c = (np.array(v, float).ravel() for v in F(*start))
    where = "at the plan's start (initial state, a = 0, t = 0): make it finite there"
    for term, v in zip(_running(problem.costs), c, strict=True):
        if not math.isfinite(v):
            raise ValueError(f"cost term {term.name!r} is {v} {where}")
    k = 0
    for term in _running(problem.constraints):
        n = _SIZES[problem][term.name]
        bad = np.flatnonzero(~np.isfinite(g[k : k + n]))
        if bad.size:
            raise ValueError(f"constraint {term.name!r} is {g[k + int(bad[0])]} {where}")
        k += n
    for term, Ft in _SINGLE[problem]:
        v = np.array(Ft(*start), float).ravel()
        if not np.all(np.isfinite(v)):
            kind = "cost term" if isinstance(term, CostTerm) else "constraint"
            raise ValueError(f"{kind} {term.name!r} is {v[~np.isfinite(v)][0]} {where}")


_SIZES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _sizes(problem) -> dict[str, int]:
    """Each constraint's number of rows (builds the terms once)."""
    if problem not in _SIZES:
        terms_function(problem)
    return _SIZES[problem]


def term_rows(problem) -> list[str]:
    """The user constraints' row names, stacked in order: ``constraint 'NAME'`` or
    ``constraint 'NAME' row i``."""
    out: list[str] = []
    if not _running(problem.constraints):
        return out
    sizes = _sizes(problem)
    for term in _running(problem.constraints):
        n, base = sizes[term.name], f"constraint {term.name!r}"
        out += [base] if n == 1 else [f"{base} row {i}" for i in range(n)]
    return out


def term_bounds(problem) -> tuple[np.ndarray, np.ndarray]:
    """``(lower, upper)`` of the user constraints' rows, stacked in order."""
    if not _running(problem.constraints):
        return np.zeros(0), np.zeros(0)
    sizes = _sizes(problem)
    lo, hi = [np.zeros(0)], [np.zeros(0)]
    for term in _running(problem.constraints):
        a, b = term.bounds(sizes[term.name])
        lo.append(a)
        hi.append(b)
    return np.concatenate(lo), np.concatenate(hi)


def check_terms(problem) -> None:
    """Build and check the problem's user terms now (module docstring); nothing without."""
    if problem.costs or problem.constraints:
        terms_function(problem)


def cost_values(planner, Xc, A, Lam, weights) -> dict[str, float]:
    """Each user cost term (weighted) integrated with the quadrature ``weights`` (one per
    collocation point) along a solution: ``{name: value}`` (empty without any)."""
    pb = planner.problem
    run = _running(pb.costs)
    if not run:
        return {}
    K = Xc.shape[1]
    t = planner.transcription.t_colloc(pb.T)
    c = np.array(terms_function(pb).map(K)(Xc, A, Lam, t.reshape(1, -1))[2], float)
    c = c.reshape(len(run), K)
    return {term.name: float(term.weight * weights @ c[i]) for i, term in enumerate(run)}


def single_time_terms(problem) -> tuple:
    """The problem's terms at one time (``at=``), costs first, each as given."""
    return (*_single(problem.costs), *_single(problem.constraints))


def _where(tr, T: float, at) -> tuple[int, float, float]:
    """``(interval k, local time s in [0, 1], time [s])`` of ``at`` on the grid: a node
    ``t_k`` (k >= 1) is the end ``s = 1`` of interval ``k - 1``; ``t = 0`` the start of
    interval 0."""
    t = T if at == AT_END else min(float(at), T)
    h = T / tr.N
    k = min(tr.N - 1, max(0, math.ceil(t / h - 1e-9) - 1))
    return k, min(1.0, max(0.0, t / h - k)), t


def _lagrange(nodes: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray]:
    """Values and derivatives at ``s`` of the Lagrange basis of ``nodes``."""
    val, der = np.zeros(nodes.size), np.zeros(nodes.size)
    for j in range(nodes.size):
        others = np.delete(nodes, j)
        p = np.poly1d(others, r=True) / np.prod(nodes[j] - others)
        val[j], der[j] = p(s), np.polyder(p)(s) if nodes.size > 1 else 0.0
    return val, der


def single_time_rows(problem, transcription) -> tuple[list[str], np.ndarray, np.ndarray]:
    """``(names, lower, upper)`` of the rows of the constraints at one time, stacked in
    order after every other row of the NLP (``constraint 'NAME' at t = 0.5 s[ row i]``)."""
    names: list[str] = []
    lo, hi = [np.zeros(0)], [np.zeros(0)]
    if not _single(problem.constraints):
        return names, np.zeros(0), np.zeros(0)
    sizes = _sizes(problem)
    for term in _single(problem.constraints):
        n = sizes[term.name]
        t = _where(transcription, problem.T, term.at)[2]
        base = f"constraint {term.name!r} at t = {t:g} s"
        names += [base] if n == 1 else [f"{base} row {i}" for i in range(n)]
        a, b = term.bounds(n)
        lo.append(a)
        hi.append(b)
    return names, np.concatenate(lo), np.concatenate(hi)


def _point_at(planner, V, at):
    """``(z, a, lam, t)`` of the solution polynomial at ``at`` (SX of the NLP vector ``V``):
    the state interpolated through the interval's node and collocation points, ``a`` the
    derivative of its ``nu`` part, ``lam`` interpolated through the collocation points'
    forces (at a Radau node: the last point's, exactly)."""
    tr, pb = planner.transcription, planner.problem
    k, s, t = _where(tr, pb.T, at)
    d, h = tr.d, pb.T / tr.N
    X, Xc, W = tr.unpack(V)
    pts = np.asarray(tr.collocation.points, dtype=float)
    Xall = [X[:, k]] + [Xc[:, k * d + r] for r in range(d)]
    val, der = _lagrange(np.concatenate([[0.0], pts]), s)
    z = sum(float(val[j]) * Xall[j] for j in range(d + 1))
    zp = sum(float(der[j]) * Xall[j] for j in range(d + 1)) / h
    lv, _ = _lagrange(pts, s)
    lam = sum(float(lv[r]) * W[:, k * d + r] for r in range(d))
    return z, zp[planner.layout.x["nu"]], lam, t


def single_time_nlp(planner, base: dict) -> dict:
    """``base`` (:meth:`~ocp.collocation.Transcription.nlp`) with the problem's terms at
    one time added: their weighted costs to ``f`` and the constraints' rows after the other
    rows of ``g`` (:func:`single_time_rows`), with the gradient, Jacobian and Hessian of
    the Lagrangian extended by exact SX derivatives of the new pieces. ``base`` itself when
    the problem has none."""
    pb, tr = planner.problem, planner.transcription
    terms = single_time_terms(pb)
    if not terms:
        return base
    terms_function(pb)  # builds the per-term Functions (_SINGLE)
    fn = {id(term): F for term, F in _SINGLE[pb]}
    Vs = ca.SX.sym("V", tr.n_var)
    cost, rows, values = ca.SX(0), [], []
    for term in terms:
        v = fn[id(term)](*_point_at(planner, Vs, term.at))
        if isinstance(term, CostTerm):
            cost += term.weight * v
            values.append(v)
        else:
            rows.append(v)
    gq = ca.vertcat(*rows) if rows else ca.SX(0, 1)
    lf, lg = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", gq.numel())
    name = f"{pb.system.name}_plan_single"
    Q = ca.Function(name, [Vs], [cost, gq])
    Qg = ca.Function(f"{name}_jac", [Vs], [ca.gradient(cost, Vs), ca.jacobian(gq, Vs)])
    lag = lf * cost + ca.dot(lg, gq)
    Qh = ca.Function(f"{name}_hess", [Vs, lf, lg], [ca.triu(ca.hessian(lag, Vs)[0])])
    nlp, der = base["nlp"], base["derivatives"]
    V, P = nlp["x"], nlp["p"]
    n_con = nlp["g"].numel()
    c_V, g_V = Q(V)
    f = nlp["f"] + c_V
    g = ca.vertcat(nlp["g"], g_V)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", n_con + gq.numel())
    f0, grad0 = der["grad_f"](V, P)
    g0, jac0 = der["jac_g"](V, P)
    H0 = der["hess_lag"](V, P, lam_f, lam_g[:n_con])
    gradq, jacq = Qg(V)
    Hq = Qh(V, lam_f, lam_g[n_con:])
    fns = {
        "grad_f": ca.Function(
            "nlp_grad_f", [V, P], [f0 + c_V, grad0 + gradq], ["x", "p"], ["f", "grad_f_x"]
        ),
        "jac_g": ca.Function(
            "nlp_jac_g",
            [V, P],
            [ca.vertcat(g0, g_V), ca.vertcat(jac0, jacq)],
            ["x", "p"],
            ["g", "jac_g_x"],
        ),
        "hess_lag": ca.Function(
            "nlp_hess_l",
            [V, P, lam_f, lam_g],
            [H0 + Hq],
            ["x", "p", "lam_f", "lam_g"],
            ["triu_hess_gamma_x_x"],
        ),
    }
    out = {"nlp": {"x": V, "p": P, "f": f, "g": g}, "derivatives": fns}
    each = ca.vertcat(*values) if values else ca.SX(0, 1)
    out["single_costs"] = ca.Function(f"{name}_costs", [Vs], [each])
    return out


def single_cost_values(planner, V) -> dict[str, float]:
    """Each cost term at one time (weighted) at the solution ``V``: ``{name: value}``."""
    costs = _single(planner.problem.costs)
    if not costs:
        return {}
    c = np.array(planner._nlp["single_costs"](V), float).ravel()
    return {term.name: float(term.weight * c[i]) for i, term in enumerate(costs)}
