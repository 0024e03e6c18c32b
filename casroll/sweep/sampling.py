"""Parameter values of run ``k`` of a sweep: seeded per index, so any run can be drawn alone.

* ``grid``: the Cartesian product of every grid parameter's values (declaration order,
  the last varying fastest); run ``k`` takes point ``k mod G`` (``runs`` is a multiple of
  ``G``, so every point gets ``runs / G`` draws of the other parameters).
* ``uniform`` (``low, high``), ``normal`` (``mean, std``, optionally truncated to
  ``[low, high]`` by inverse-CDF sampling) and ``choice`` (``values``, equally likely):
  ``u = rng.random()`` per parameter, in declaration order, from
  ``numpy.random.default_rng(SeedSequence([seed, k]))``.
* ``lhs`` (Latin hypercube over the ``runs``): parameter ``j``'s strata are a permutation
  of ``range(runs)`` from ``SeedSequence([seed, LHS_KEY, j])``; run ``k`` draws
  ``u = (perm[k] + v) / runs`` with ``v`` from its own generator. Marginal uniform
  (``low, high``) or normal (``mean, std``). Each stratum holds exactly one run.

The measurement noise of run ``k`` is ``default_rng(noise_seed(seed, k))``: its integer
seed is recorded in the table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from statistics import NormalDist

import numpy as np

from casroll.sweep.spec import PARAMETERS, SweepSpec, _grid_values

__all__ = ["LHS_KEY", "Sampler", "measurement_noise", "noise_seed"]

#: The Latin hypercube's key in ``SeedSequence([seed, LHS_KEY, j])`` ("LHS" in ASCII).
LHS_KEY = 0x4C4853
_EPS = 1e-15
_STD = NormalDist()


def noise_seed(seed: int, index: int) -> int:
    """The integer seed of run ``index``'s measurement noise (recorded per run)."""
    return int(np.random.SeedSequence([seed, index, 1]).generate_state(1, np.uint64)[0])


def _normal(u: float, mean: float, std: float, low=None, high=None) -> float:
    a = 0.0 if low is None else _STD.cdf((low - mean) / std)
    b = 1.0 if high is None else _STD.cdf((high - mean) / std)
    w = min(max(a + u * (b - a), _EPS), 1 - _EPS)
    v = mean + std * _STD.inv_cdf(w)
    if low is not None:
        v = max(v, low)
    if high is not None:
        v = min(v, high)
    return v


@dataclass(frozen=True, eq=False)
class Sampler:
    """Draws the parameter values of any run of ``spec`` (module docstring)."""

    spec: SweepSpec

    @cached_property
    def _grid(self) -> list[tuple[str, list[float]]]:
        return [(d.name, _grid_values(d)) for d in self.spec.parameters if d.dist == "grid"]

    def _point(self, index: int) -> tuple[float, ...]:
        """Grid point ``index mod G`` of the Cartesian product (the order of
        ``itertools.product``: the last parameter varying fastest), without building the
        product."""
        sizes = [len(v) for _, v in self._grid]
        rest = index % math.prod(sizes)
        digits = []
        for n in reversed(sizes):
            rest, r = divmod(rest, n)
            digits.append(r)
        return tuple(v[i] for (_, v), i in zip(self._grid, reversed(digits), strict=True))

    @cached_property
    def _perms(self) -> dict[str, np.ndarray]:
        out = {}
        lhs = [d for d in self.spec.parameters if d.dist == "lhs"]
        for j, d in enumerate(lhs):
            rng = np.random.default_rng(np.random.SeedSequence([self.spec.seed, LHS_KEY, j]))
            out[d.name] = rng.permutation(self.spec.runs)
        return out

    def values(self, index: int) -> dict[str, float]:
        """All parameters of run ``index``: defaults, ``[fixed]``, then the drawn ones."""
        spec = self.spec
        if not 0 <= index < spec.runs:
            raise IndexError(f"run {index} does not exist: the sweep has runs 0..{spec.runs - 1}")
        vals = {n: p.default for n, p in PARAMETERS.items()}
        vals.update(spec.fixed)
        if self._grid:
            point = self._point(index)
            vals.update({n: v for (n, _), v in zip(self._grid, point, strict=True)})
        rng = np.random.default_rng(np.random.SeedSequence([spec.seed, index]))
        for d in spec.parameters:
            a = d.args
            if d.dist == "grid":
                continue
            u = float(rng.random())
            if d.dist == "uniform":
                v = a["low"] + u * (a["high"] - a["low"])
            elif d.dist == "normal":
                v = _normal(u, a["mean"], a["std"], a.get("low"), a.get("high"))
            elif d.dist == "choice":
                v = a["values"][min(int(u * len(a["values"])), len(a["values"]) - 1)]
            else:  # lhs
                w = (float(self._perms[d.name][index]) + u) / spec.runs
                if "low" in a:
                    v = a["low"] + w * (a["high"] - a["low"])
                else:
                    v = _normal(w, a["mean"], a["std"])
            vals[d.name] = float(v)
        return vals


def measurement_noise(std: np.ndarray, seed: int, n_steps: int) -> np.ndarray:
    """A run's measurement noise: ``std[:, None]`` times standard normals of generator
    ``seed``, one column per control step (zeros when every ``std`` is 0)."""
    std = np.asarray(std, float)
    if not np.any(std):
        return np.zeros((std.size, n_steps))
    rng = np.random.default_rng(seed)
    return std[:, None] * rng.standard_normal((std.size, n_steps))
