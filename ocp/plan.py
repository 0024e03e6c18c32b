"""A solved (or last-iterate) plan: arrays on the collocation grid, evaluation, save/load.

Layout (``N`` intervals, ``d`` collocation points each, ``K = N d``)
--------------------------------------------------------------------
* ``t`` (N + 1,): node times [s]; ``t_colloc`` (K,): collocation times, interval-major.
* ``X`` (N + 1, nx): node states ``z = [q, U, nu]`` (the system's layout, 38 for the
  paper's set-up, named in ``meta['layout']``); ``Xc`` (K, nx): states at the collocation
  points.
* ``a`` (K, nnu): accelerations ``nu'``; ``lam`` (K, 8): contact forces of the arms on the
  object ``[F1x, F1y, F1z, M1z, F2x, F2y, F2z, M2z]`` [N, N m]; ``tau`` (K, ntau): the arms'
  inputs (joint torques for joint-space arms) from inverse dynamics -- all at the
  collocation points.
* ``V``, ``lam_x``, ``lam_g``: the raw NLP primal and dual vectors (exact warm starts).
* ``meta``: JSON-able facts (scheme, degree, N, T, IPOPT status, iterations, times,
  cost, the problem's description with the planning model's definition and hash:
  ``meta["problem"]["model"]``, ``meta["problem"]["model_hash"]``, see
  :mod:`casroll.model.identity`).

A plan remembers the model it was made for: :meth:`Plan.model_changes` lists how another
model differs from it and :meth:`Plan.check_model` refuses one that does
(:class:`PlanModelError`). :meth:`Plan.load` reads only what :meth:`Plan.save` wrote: a
missing, truncated or foreign file, or arrays of inconsistent shapes, raise
:class:`~casroll.base.files.InputError` with a one-line message.

Between the points the state is the collocation polynomial of its interval
(:meth:`Plan.state`; an interval owns its end time, so derivatives are left-continuous);
``a`` is the derivative of the ``nu`` polynomial (:meth:`Plan.accel`) and ``lam`` is
interpolated by the degree ``d - 1`` polynomial through the collocation points.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from casroll.base.files import InputError, load_npz, save_npz
from casroll.model.identity import recorded_model_changes
from casroll.model.layout import LAMBDA

from .collocation import Collocation

__all__ = ["PLAN_FORMAT", "Plan", "PlanModelError"]

_ARRAYS = ("t", "t_colloc", "X", "Xc", "a", "lam", "tau", "V", "lam_x", "lam_g")
#: Layout version of plan files (``meta["plan_format"]``; files without it are version 1).
PLAN_FORMAT = 1
_HINT = "Make a plan with 'casroll plan'."


class PlanModelError(InputError):
    """A plan is used with a model other than the one it was made for."""


def _finite(obj):
    """``obj`` with non-finite floats replaced by ``None`` (strict JSON)."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


@dataclass
class Plan:
    """Result of :func:`ocp.solve.solve` (see the module docstring for the arrays)."""

    t: np.ndarray
    t_colloc: np.ndarray
    X: np.ndarray
    Xc: np.ndarray
    a: np.ndarray
    lam: np.ndarray
    tau: np.ndarray
    V: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    meta: dict = field(default_factory=dict)

    # ------------------------------------------------------------------ facts
    @property
    def N(self) -> int:
        return len(self.t) - 1

    @property
    def T(self) -> float:
        return float(self.t[-1] - self.t[0])

    @property
    def collocation(self) -> Collocation:
        return Collocation(int(self.meta["degree"]), str(self.meta["scheme"]))

    @property
    def success(self) -> bool:
        return bool(self.meta.get("success", False))

    @property
    def cost(self) -> float:
        return float(self.meta.get("cost", np.nan))

    @property
    def fn(self) -> np.ndarray:
        """Normal forces (K, 2) [N] at the collocation points."""
        return -self.lam[:, LAMBDA.indices(("F1z", "F2z"))]

    @property
    def model_definition(self) -> dict | None:
        """Definition of the model the plan was made for (:mod:`casroll.model.identity`), or
        ``None`` for plans made before plans recorded it."""
        return self.meta.get("problem", {}).get("model")

    @property
    def model_hash(self) -> str | None:
        return self.meta.get("problem", {}).get("model_hash")

    def model_changes(self, system) -> list[str]:
        """How ``system`` differs from the plan's model, one line per difference (empty:
        the same model): :func:`casroll.model.identity.recorded_model_changes`, the rule
        ``casroll crosscheck`` and ``export`` apply to plan files too."""
        changes = recorded_model_changes(self.model_definition, system, ("plan", "this model"))
        if changes is None:
            return ["the plan records no model (it was made before plans recorded theirs)"]
        return changes

    def check_model(self, system, where: str = "this plan") -> None:
        """Raise :class:`PlanModelError` unless ``system`` is the plan's model."""
        changes = self.model_changes(system)
        if changes:
            raise PlanModelError(
                f"{where} was made for another model: {'; '.join(changes)}. Plan again with "
                f"this model, or ask for the model error on purpose "
                f"('casroll compare --allow-model-mismatch')."
            )

    def cone_margin(self, mu: float | None = None) -> np.ndarray:
        """``mu fn - |Ft|`` (K, 2) [N] at the collocation points (``mu`` of the problem)."""
        mu = float(self.meta["problem"]["mu"]) if mu is None else mu
        ft = np.hypot(
            self.lam[:, LAMBDA.indices(("F1x", "F2x"))], self.lam[:, LAMBDA.indices(("F1y", "F2y"))]
        )
        return mu * self.fn - ft

    # ------------------------------------------------------------------ evaluation
    def _locate(self, t) -> tuple[np.ndarray, np.ndarray, float]:
        """Interval ``k`` and scaled time ``s`` of each time; interval ``k`` owns
        ``(t_k, t_k+1]`` (its end point, a Radau collocation point, included)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        h = self.T / self.N
        k = np.clip(np.ceil((t - self.t[0]) / h - 1e-9).astype(int) - 1, 0, self.N - 1)
        s = np.clip((t - self.t[k]) / h, 0.0, 1.0)
        return k, s, h

    def _nodes(self) -> np.ndarray:
        """``[X_k, Xc_k1 .. Xc_kd]`` of every interval: (N, d + 1, 38)."""
        d = self.collocation.d
        Xc = self.Xc.reshape(self.N, d, -1)
        return np.concatenate([self.X[: self.N, None, :], Xc], axis=1)

    def state(self, t, derivative: int = 0) -> np.ndarray:
        """State polynomial (or its time derivative) at times ``t``: (len(t), 38)."""
        k, s, h = self._locate(t)
        B = self.collocation.basis(s, derivative) / h**derivative  # (m, d + 1)
        return np.einsum("mj,mjn->mn", B, self._nodes()[k])

    def accel(self, t) -> np.ndarray:
        """``a = nu'`` (len(t), nnu): the derivative of the ``nu`` polynomial."""
        return self.state(t, 1)[:, self.block("nu")]

    def block(self, name: str) -> slice:
        """The slice of a named block of the state (``meta['layout']``; plans written
        before layouts were stored have the paper's 38-state layout)."""
        blocks = self.meta.get("layout", {}).get("x", {}).get("blocks")
        if blocks is None:
            from casroll.model.system import paper_system

            return paper_system().layout.x[name]
        if name not in blocks:
            raise KeyError(f"the plan's state has no block {name!r}; blocks: {', '.join(blocks)}")
        i, j = blocks[name]
        return slice(i, j)

    def forces(self, t) -> np.ndarray:
        """Contact forces (len(t), 8) by the polynomial through the collocation points."""
        c = self.collocation
        k, s, _ = self._locate(t)
        lam = self.lam.reshape(self.N, c.d, -1)
        return np.einsum("mj,mjn->mn", c.point_basis(s), lam[k])

    # ------------------------------------------------------------------ io
    def save(self, path) -> Path:
        """Write the plan to ``path`` (.npz; ``meta`` as a strict-JSON string, non-finite
        numbers as ``null``) atomically: a temporary file in the same folder, then
        ``os.replace``."""
        path = Path(path)
        arrays = {k: np.asarray(getattr(self, k)) for k in _ARRAYS}
        meta = {"plan_format": PLAN_FORMAT, **self.meta}
        arrays["meta"] = np.array(json.dumps(_finite(meta), allow_nan=False))
        return save_npz(path, arrays)

    @staticmethod
    def load(path) -> Plan:
        """Read a plan written by :meth:`save`.

        Raises
        ------
        casroll.base.files.InputError
            Not a plan file (missing, folder, truncated, damaged, another kind of
            ``.npz``), a plan of a newer format, or arrays whose shapes do not fit.
        """
        p = Path(path)
        d = load_npz(p, what="plan file", hint=_HINT)
        if "x" in d and "y_ref" in d:
            raise InputError(f"{p} is a simulation result (casroll simulate), not a plan. {_HINT}")
        missing = [k for k in (*_ARRAYS, "meta") if k not in d]
        if missing:
            raise InputError(
                f"{p} is not a plan file: it lacks {', '.join(missing)}"
                f" (it holds {', '.join(sorted(d)) or 'nothing'}). {_HINT}"
            )
        try:
            meta = json.loads(str(d["meta"]))
        except ValueError as err:
            raise InputError(
                f"{p}: the plan's metadata is not valid JSON ({err}). {_HINT}"
            ) from None
        plan = Plan(**{k: d[k] for k in _ARRAYS}, meta=meta)
        problem = plan._layout_problem()
        if problem:
            raise InputError(f"{p} is not a valid plan: {problem}. {_HINT}")
        plan.meta.pop("plan_format", None)  # a property of the file, not of the plan
        return plan

    def _layout_problem(self) -> str | None:
        """What is inconsistent in the arrays and meta (``None``: nothing)."""
        meta = self.meta
        if not isinstance(meta, dict):
            return "its metadata is not a JSON object"
        fmt = meta.get("plan_format", 1)
        if not isinstance(fmt, int) or fmt > PLAN_FORMAT:
            return f"plan format {fmt!r} is newer than this casroll reads ({PLAN_FORMAT})"
        for key in ("scheme", "degree"):
            if key not in meta:
                return f"its metadata lacks {key!r}"
        try:
            c = self.collocation
        except (TypeError, ValueError) as err:
            return f"bad collocation in its metadata ({err})"
        if self.t.ndim != 1 or self.t.size < 2:
            return f"t must be a vector of at least 2 node times, got shape {self.t.shape}"
        N, K = self.t.size - 1, (self.t.size - 1) * c.d
        for k in ("X", "Xc", "a", "lam", "tau"):
            if getattr(self, k).ndim != 2:
                return f"{k} must be a 2-D array, got shape {getattr(self, k).shape}"
        nx = self.X.shape[1]  # 38 for the paper's set-up; other arms have other layouts
        want = {
            "t_colloc": (K,),
            "X": (N + 1, nx),
            "Xc": (K, nx),
            "a": (K, self.a.shape[1]),
            "lam": (K, 8),
            "tau": (K, self.tau.shape[1]),
        }
        for k, shape in want.items():
            got = getattr(self, k).shape
            if got != shape:
                return f"{k} has shape {got}, expected {shape} (N = {N}, degree {c.d})"
        for k in ("V", "lam_x", "lam_g"):
            if getattr(self, k).ndim != 1:
                return f"{k} must be a vector"
        if self.lam_x.size != self.V.size:
            return "lam_x and V have different sizes"
        if not (np.all(np.isfinite(self.t)) and np.all(np.diff(self.t) > 0)):
            return "its node times t are not finite and increasing"
        return None
