"""Reference trajectories for the outputs: quintic (minimum-jerk) moves, steps, samples.

A reference gives ``(y, y', y'')`` (10 each) at a time ``t`` [s], numerically
(:meth:`Quintic.at`, vectorised over a time grid by :meth:`Quintic.sample`) and, for the
adaptive integrator, symbolically (:meth:`Quintic.sym`).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

__all__ = ["Quintic", "Sampled"]


def _blend(s):
    """Minimum-jerk blend on [0, 1] and its first two derivatives w.r.t. s.

    ``10 s^3 - 15 s^4 + 6 s^5``, ``30 s^2 - 60 s^3 + 30 s^4``, ``60 s - 180 s^2 + 120 s^3``
    in Horner form (products instead of powers: the simulator samples it every step).
    """
    s2 = s * s
    return (
        s2 * s * (10 + s * (-15 + 6 * s)),
        30 * s2 * (1 + s * (-2 + s)),
        60 * s * (1 + s * (-3 + 2 * s)),
    )


@dataclass(frozen=True)
class Quintic:
    """Each component moves from ``start`` to ``goal`` on ``[t0, t1]`` by a quintic.

    Parameters
    ----------
    start, goal : array (n,)
    t0, t1 : array (n,) or float
        Start and end time of each component's move [s]; ``t1 == t0`` is a step at ``t0``
        (``y = goal`` for ``t >= t0``), the classic test of the error dynamics.
    """

    start: tuple
    goal: tuple
    t0: tuple
    t1: tuple

    @staticmethod
    def make(start, goal, t0=0.0, t1=0.0) -> Quintic:
        start = np.asarray(start, float).ravel()
        goal = np.asarray(goal, float).ravel()
        n = start.size
        if goal.size != n:
            raise ValueError(f"Quintic: start has {n} entries, goal {goal.size}")
        t0 = np.broadcast_to(np.asarray(t0, float), (n,)).copy()
        t1 = np.broadcast_to(np.asarray(t1, float), (n,)).copy()
        if np.any(t1 < t0):
            raise ValueError("Quintic: every move needs t1 >= t0")
        return Quintic(tuple(start), tuple(goal), tuple(t0), tuple(t1))

    @property
    def n(self) -> int:
        return len(self.start)

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(y, y', y'')`` at time ``t``."""
        y, yd, ydd = np.split(self.sample([t])[:, 0], 3)
        return y, yd, ydd

    def sample(self, t) -> np.ndarray:
        """Stacked ``[y; y'; y'']`` at each time of ``t``: array (3 n, len(t)).

        Vectorised over ``t``; the same values as :meth:`at` at each time.
        """
        t = np.ravel(np.asarray(t, float))[None, :]
        n = self.n
        y0, y1 = np.array(self.start), np.array(self.goal)
        out = np.zeros((3 * n, t.size))
        out[:n] = y0[:, None]  # a component that does not move: y = start, y' = y'' = 0
        t0s, t1s = np.array(self.t0), np.array(self.t1)
        moving = y1 != y0
        # The blend depends on a component's (t0, t1) only: evaluated once per distinct
        # pair, for the components that move (the same operations per element as one
        # expression over all components).
        for a, b in {(t0s[i], t1s[i]) for i in np.nonzero(moving)[0]}:
            rows = np.nonzero(moving & (t0s == a) & (t1s == b))[0]
            dy = (y1[rows] - y0[rows])[:, None]
            if b - a <= 0:  # a step at a
                out[rows] = y0[rows, None] + dy * (t >= a).astype(float)
                continue
            dur = b - a
            s = np.clip((t - a) / dur, 0, 1)
            bl, db, ddb = _blend(s)
            inside = (t > a) & (t < b)
            out[rows] = y0[rows, None] + dy * bl
            out[n + rows] = np.where(inside, dy * db / dur, 0.0)
            out[2 * n + rows] = np.where(inside, dy * ddb / dur**2, 0.0)
        return out

    def sym(self, t: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
        """``(y, y', y'')`` as SX expressions of a time symbol ``t``."""
        ys, yds, ydds = [], [], []
        for y0, y1, a, b in zip(self.start, self.goal, self.t0, self.t1, strict=True):
            if b <= a:
                ys.append(ca.if_else(t >= a, y1, y0))
                yds.append(ca.SX(0))
                ydds.append(ca.SX(0))
                continue
            s = ca.fmin(ca.fmax((t - a) / (b - a), 0), 1)
            bl, db, ddb = _blend(s)
            inside = ca.logic_and(t > a, t < b)
            ys.append(y0 + (y1 - y0) * bl)
            yds.append(ca.if_else(inside, (y1 - y0) * db / (b - a), 0))
            ydds.append(ca.if_else(inside, (y1 - y0) * ddb / (b - a) ** 2, 0))
        return ca.vertcat(*ys), ca.vertcat(*yds), ca.vertcat(*ydds)


@dataclass(frozen=True, eq=False)
class Sampled:
    """A reference given on a time grid (e.g. a plan), with cubic Hermite interpolation.

    Parameters
    ----------
    t : array (K,)
        Increasing times [s].
    y, yd, ydd : arrays (n, K)
        Values and first two derivatives. ``y`` and ``yd`` are interpolated by cubic
        Hermite polynomials (exact for cubics), ``ydd`` linearly. Outside ``[t0, tK]`` the
        reference holds its end values with zero derivatives.
    """

    t: np.ndarray
    y: np.ndarray
    yd: np.ndarray
    ydd: np.ndarray

    def __post_init__(self) -> None:
        t = np.asarray(self.t, float)
        if t.ndim != 1 or t.size < 2 or np.any(np.diff(t) <= 0):
            raise ValueError("Sampled: t must be an increasing 1-D grid of 2 or more times")
        for name in ("y", "yd", "ydd"):
            a = np.asarray(getattr(self, name), float)
            if a.ndim != 2 or a.shape[1] != t.size:
                raise ValueError(f"Sampled: {name} must have shape (n, {t.size}), got {a.shape}")

    @property
    def n(self) -> int:
        return np.asarray(self.y).shape[0]

    def at(self, t: float):
        """``(y, y', y'')`` at ``t``: cubic Hermite in ``y`` (its derivative for ``y'``),
        linear in ``y''``, held with zero rates outside the grid (:meth:`sample` at one
        time)."""
        r = self.sample([t])[:, 0]
        n = self.n
        return r[:n], r[n : 2 * n], r[2 * n :]

    def sample(self, t) -> np.ndarray:
        """Stacked ``[y; y'; y'']`` at each time of ``t``: array (3 n, len(t)).

        Vectorised over ``t`` (:meth:`at` is this at one time).
        """
        tt = np.ravel(np.asarray(t, float))
        T = np.asarray(self.t, float)
        Y, Yd, Ydd = (np.asarray(a, float) for a in (self.y, self.yd, self.ydd))
        k = np.clip(np.searchsorted(T, tt) - 1, 0, T.size - 2)
        h = T[k + 1] - T[k]
        s = (tt - T[k]) / h
        h00, h10, h01, h11 = (
            2 * s**3 - 3 * s**2 + 1,
            s**3 - 2 * s**2 + s,
            -2 * s**3 + 3 * s**2,
            s**3 - s**2,
        )
        Y0, Y1, D0, D1 = Y[:, k], Y[:, k + 1], Yd[:, k], Yd[:, k + 1]
        y = h00 * Y0 + h10 * h * D0 + h01 * Y1 + h11 * h * D1
        d00, d10, d01, d11 = (
            6 * s**2 - 6 * s,
            3 * s**2 - 4 * s + 1,
            -6 * s**2 + 6 * s,
            3 * s**2 - 2 * s,
        )
        yd = (d00 * Y0 + d01 * Y1) / h + d10 * D0 + d11 * D1
        ydd = (1 - s) * Ydd[:, k] + s * Ydd[:, k + 1]
        for mask, j in ((tt < T[0], 0), (tt > T[-1], -1)):  # held outside the grid, rates zero
            if mask.any():
                y[:, mask] = Y[:, [j]]
                yd[:, mask] = 0.0
                ydd[:, mask] = 0.0
        return np.vstack([y, yd, ydd])
