"""Collocation schemes: the points and polynomial bases of one interval.

Collocation on one interval ``[t0, t0 + h]`` (scaled time ``s`` in ``[0, 1]``)
------------------------------------------------------------------------------
The state is the degree-``d`` polynomial through ``s_0 = 0`` and the ``d`` collocation
points ``s_1 .. s_d`` (Gauss-Legendre: all inside ``(0, 1)``; Radau IIA: ``s_d = 1``),
``x(s) = sum_j l_j(s) X_j`` with the Lagrange basis ``l_j`` of ``s_0 .. s_d``. Then

* ``C[j, r] = l_j'(s_r)``: ``x'(s_r) = sum_j C[j, r] X_j / h``  (matrix (d+1) x d),
* ``D[j] = l_j(1)``: the end value ``x(1) = sum_j D[j] X_j``  ((d+1),),
* ``B[r]``: interpolatory quadrature weights of the collocation points ``(d,)`` (the
  integrals of the degree ``d - 1`` Lagrange basis through ``s_1 .. s_d``).

:class:`Collocation` holds them; :mod:`ocp.collocation` transcribes a problem with it (and
re-exports it: ``from ocp.collocation import Collocation`` keeps working).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

__all__ = ["SCHEMES", "Collocation"]

#: The collocation schemes (Gauss-Legendre, Radau IIA points).
SCHEMES = ("legendre", "radau")


@dataclass(frozen=True)
class Collocation:
    """Collocation scheme of degree ``degree`` (1..9): Gauss-Legendre or Radau IIA.

    Attributes
    ----------
    points : (d,) collocation points ``s_1 .. s_d`` in ``(0, 1]``.
    tau_root : (d + 1,) ``[0, s_1, .., s_d]``.
    C : (d + 1, d) derivative matrix, ``B`` (d,) quadrature weights, ``D`` (d + 1,) end
        weights (see the module docstring).
    """

    degree: int = 3
    scheme: str = "radau"

    def __post_init__(self) -> None:
        if self.scheme not in SCHEMES:
            raise ValueError(f"unknown collocation scheme {self.scheme!r}: use one of {SCHEMES}")
        if not (isinstance(self.degree, (int, np.integer)) and 1 <= self.degree <= 9):
            raise ValueError(f"collocation degree must be an integer in 1..9, got {self.degree!r}")

    @property
    def d(self) -> int:
        return int(self.degree)

    @cached_property
    def points(self) -> np.ndarray:
        return np.array(ca.collocation_points(self.d, self.scheme), dtype=float)

    @cached_property
    def tau_root(self) -> np.ndarray:
        return np.concatenate([[0.0], self.points])

    @cached_property
    def _basis_polys(self) -> list[np.poly1d]:
        tr = self.tau_root
        polys = []
        for j in range(self.d + 1):
            p = np.poly1d([1.0])
            for r in range(self.d + 1):
                if r != j:
                    p = p * np.poly1d([1.0, -tr[r]]) / (tr[j] - tr[r])
            polys.append(p)
        return polys

    @cached_property
    def C(self) -> np.ndarray:
        return np.array(
            [[np.polyder(p)(s) for s in self.points] for p in self._basis_polys], dtype=float
        )

    @cached_property
    def D(self) -> np.ndarray:
        return np.array([p(1.0) for p in self._basis_polys], dtype=float)

    @cached_property
    def _point_polys(self) -> list[np.poly1d]:
        pts = self.points
        polys = []
        for j in range(self.d):
            p = np.poly1d([1.0])
            for r in range(self.d):
                if r != j:
                    p = p * np.poly1d([1.0, -pts[r]]) / (pts[j] - pts[r])
            polys.append(p)
        return polys

    @cached_property
    def B(self) -> np.ndarray:
        # Interpolatory quadrature on the collocation points (the degree d - 1 basis through
        # s_1 .. s_d). It equals the integral of l_1 .. l_d of the degree-d basis except for
        # Radau with d = 1, where that basis would put weight 1/2 on s = 0.
        return np.array([np.polyint(p)(1.0) for p in self._point_polys], dtype=float)

    def basis(self, s, derivative: int = 0) -> np.ndarray:
        """Lagrange basis ``l_j`` (or its ``derivative``-th derivative w.r.t. ``s``) at ``s``.

        Parameters
        ----------
        s : array (m,) of scaled times in ``[0, 1]``.

        Returns
        -------
        (m, d + 1) array; ``x(s) = basis(s) @ [X_0, .., X_d]``.
        """
        s = np.atleast_1d(np.asarray(s, dtype=float))
        return np.stack([np.polyder(p, derivative)(s) for p in self._basis_polys], axis=1)

    def point_basis(self, s, derivative: int = 0) -> np.ndarray:
        """Basis through the ``d`` collocation points only (degree ``d - 1``): (m, d).

        For quantities that live at the collocation points only (the algebraic ``w``).
        """
        s = np.atleast_1d(np.asarray(s, dtype=float))
        return np.stack([np.polyder(p, derivative)(s) for p in self._point_polys], axis=1)
