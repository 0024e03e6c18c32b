"""A solved (or last-iterate) plan: arrays on the collocation grid, evaluation, save/load.

Layout (``N`` intervals, ``d`` collocation points each, ``K = N d``)
----------------------------------------------------------------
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
  cost, the problem's description).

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

from casroll.layout import LAMBDA
from casroll.simulate import save_npz
from ocp.collocation import Collocation

__all__ = ["Plan"]

_ARRAYS = ("t", "t_colloc", "X", "Xc", "a", "lam", "tau", "V", "lam_x", "lam_g")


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
            from casroll.system import paper_system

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
        arrays["meta"] = np.array(json.dumps(_finite(self.meta), allow_nan=False))
        return save_npz(path, arrays)

    @staticmethod
    def load(path) -> Plan:
        """Read a plan written by :meth:`save`."""
        with np.load(Path(path), allow_pickle=False) as d:
            missing = [k for k in (*_ARRAYS, "meta") if k not in d.files]
            if missing:
                raise ValueError(f"{path}: not a plan file (missing {missing})")
            return Plan(**{k: d[k] for k in _ARRAYS}, meta=json.loads(str(d["meta"])))
