"""Symbolic linear algebra shared by the law, the generated dynamics and the sweep's plant.

The dynamics are solved in closed form on SX expressions (no iterative solver): Gram
matrices ``A^T B`` built entry by entry (each symmetric entry once) and factored by
Cholesky. :func:`reduced_solve` is the forward dynamics in the independent velocities,
``S1^T M S1 nu' = S1^T f``; :func:`spd_solve` any symmetric positive definite solve
(e.g. the contact forces ``(A A^T) lambda = A r``).
"""

from __future__ import annotations

import casadi as ca

__all__ = ["gram", "ldl_solve", "reduced_solve", "spd_solve"]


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


def ldl_solve(G: ca.SX, rhs: ca.SX) -> ca.SX:
    """``G^-1 rhs`` (one column) for a symmetric positive definite ``G``: ``G = L D L^T``
    with a unit lower triangular ``L``, no square roots and one reciprocal per pivot (the
    plant's 6 x 6 solve: fewer and cheaper operations on the critical path than
    :func:`spd_solve`; the same values to round-off)."""
    n = G.shape[0]
    if G.shape != (n, n) or rhs.shape != (n, 1):
        raise ValueError(f"ldl_solve: need G (n x n) and rhs (n x 1), got {G.shape}, {rhs.shape}")
    L = [[None] * n for _ in range(n)]
    d, inv = [None] * n, [None] * n
    for j in range(n):
        dj = G[j, j]
        for k in range(j):
            dj = dj - L[j][k] * L[j][k] * d[k]
        d[j], inv[j] = dj, 1 / dj
        for i in range(j + 1, n):
            a = G[i, j]
            for k in range(j):
                a = a - L[i][k] * L[j][k] * d[k]
            L[i][j] = a * inv[j]
    z = []
    for i in range(n):  # L z = rhs
        zi = rhs[i]
        for k in range(i):
            zi = zi - L[i][k] * z[k]
        z.append(zi)
    y = [None] * n
    for i in reversed(range(n)):  # L^T y = D^-1 z
        yi = z[i] * inv[i]
        for k in range(i + 1, n):
            yi = yi - L[k][i] * y[k]
        y[i] = yi
    return ca.vertcat(*y)


def reduced_solve(S1: ca.SX, M: ca.SX, f: ca.SX) -> ca.SX:
    """``(S1^T M S1)^-1 S1^T f``: accelerations ``nu'`` of the independent velocities under
    the generalised forces ``f`` (one column per right-hand side), with ``q' = S1 nu`` and
    the mass matrix ``M`` (an ``nnu x nnu`` Cholesky factor)."""
    return spd_solve(gram(S1, M @ S1), S1.T @ f)
