"""Symbolic linear algebra shared by the law, the generated dynamics and the sweep's plant.

The dynamics are solved in closed form on SX expressions (no iterative solver): Gram
matrices ``A^T B`` built entry by entry (each symmetric entry once) and factored by
Cholesky. :func:`reduced_solve` is the forward dynamics in the independent velocities,
``S1^T M S1 nu' = S1^T f``; :func:`spd_solve` any symmetric positive definite solve
(e.g. the contact forces ``(A A^T) lambda = A r``).
"""

from __future__ import annotations

import casadi as ca

__all__ = ["gram", "reduced_solve", "spd_solve"]


def gram(A: ca.SX, B: ca.SX | None = None) -> ca.SX:
    """``A^T B`` (``B = A`` by default) when symmetric: each entry computed once."""
    B = A if B is None else B
    n = A.shape[1]
    G = ca.SX(n, n)
    for i in range(n):
        for j in range(i, n):
            G[i, j] = ca.dot(A[:, i], B[:, j])
            if j > i:
                G[j, i] = G[i, j]
    return G


def spd_solve(G: ca.SX, rhs: ca.SX) -> ca.SX:
    """``G^-1 rhs`` for a symmetric positive definite ``G``: Cholesky ``R^T R = G``, then
    two triangular solves."""
    R = ca.chol(G)
    return ca.solve(R, ca.solve(R.T, rhs))


def reduced_solve(S1: ca.SX, M: ca.SX, f: ca.SX) -> ca.SX:
    """``(S1^T M S1)^-1 S1^T f``: accelerations ``nu'`` of the independent velocities under
    the generalised forces ``f`` (one column per right-hand side), with ``q' = S1 nu`` and
    the mass matrix ``M`` (an ``nnu x nnu`` Cholesky factor)."""
    return spd_solve(gram(S1, M @ S1), S1.T @ f)
