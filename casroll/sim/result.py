"""The result of a closed-loop run (:class:`SimResult`): arrays on the output grid, the
constraint residuals and a JSON-able ``meta``; saved atomically to ``.npz``.

Made by :meth:`casroll.sim.simulator.Simulator.run` (also importable from
``casroll.sim.simulator``) and read back by :meth:`SimResult.load`.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from casroll.base.files import save_npz

__all__ = ["LazyMeta", "SimResult"]


class LazyMeta(dict):
    """A ``meta`` dict whose costlier entries are computed on first use.

    ``LazyMeta(values, lazy={key: function})``: each ``function()`` is called (once) the
    first time its key is read in any way -- ``meta[key]``, ``get``, ``in``, iteration,
    ``items``, ``len``, ``dict(meta)``, ``json.dumps``, ``==``, copies --, and its value
    stored like any other; until then nothing is computed. An entry set before it is read
    replaces the function. (``Simulator.run`` defers the decoupling matrix's condition
    number over the stored states so -- about 2 ms of a 3 s run, read by few callers --,
    the arms' least singularity measures, and the stored states' residuals: a result's
    ``residuals`` is one of these, evaluated for all five on the first read.)
    """

    def __init__(self, values=(), lazy: dict[str, Callable[[], object]] | None = None):
        super().__init__(values)
        self._lazy = dict(lazy or {})

    def _force(self, key=None) -> None:
        keys = list(self._lazy) if key is None else [key] if key in self._lazy else []
        for k in keys:
            fn = self._lazy.pop(k)
            super().__setitem__(k, fn())

    def __missing__(self, key):
        if key in self._lazy:
            self._force(key)
            return super().__getitem__(key)
        raise KeyError(key)

    def __setitem__(self, key, value) -> None:
        self._lazy.pop(key, None)
        super().__setitem__(key, value)

    def __delitem__(self, key) -> None:
        if key in self._lazy:  # never computed, so not stored either
            del self._lazy[key]
            return
        super().__delitem__(key)

    def __contains__(self, key) -> bool:
        return key in self._lazy or super().__contains__(key)

    def get(self, key, default=None):
        """The value of ``key`` (computed first if deferred), else ``default``."""
        self._force(key)
        return super().get(key, default)

    def pop(self, key, *default):
        """Remove ``key`` and return its value (computed first if deferred)."""
        self._force(key)
        return super().pop(key, *default)

    def setdefault(self, key, default=None):
        """As ``dict.setdefault``, a deferred value computed first."""
        self._force(key)
        return super().setdefault(key, default)

    def __iter__(self):
        self._force()
        return super().__iter__()

    def __len__(self) -> int:
        return super().__len__() + sum(k not in dict.keys(self) for k in self._lazy)

    def keys(self):
        """The keys, every deferred value computed first."""
        self._force()
        return super().keys()

    def items(self):
        """The items, every deferred value computed first."""
        self._force()
        return super().items()

    def values(self):
        """The values, every deferred value computed first."""
        self._force()
        return super().values()

    def copy(self) -> dict:
        """A plain ``dict`` of every entry, deferred ones computed."""
        self._force()
        return dict(super().items())

    def __eq__(self, other) -> bool:
        self._force()
        if isinstance(other, LazyMeta):
            other._force()
        return dict.__eq__(self, other)

    __hash__ = None

    def __repr__(self) -> str:
        self._force()
        return dict.__repr__(self)

    def __reduce__(self):
        self._force()
        return (dict, (dict(super().items()),))


@dataclass
class SimResult:
    """A closed-loop run on the grid ``t`` (K,). Arrays are indexed ``[k, ...]``.

    Attributes
    ----------
    t : (K,) [s]
    x : (K, nx) state ``[q, U, nu]`` (38 for the paper's set-up)
    y, ydot : (K, ny) output and its rate
    y_ref, ydot_ref, yddot_ref : (K, ny) reference
    tau : (K, ntau) the arms' inputs (joint torques, or the free effectors' forces)
    lam : (K, 8) contact forces of the arms on the object (see ``casroll.control.forces``)
    cone_ok : (K,) 1 where the squeeze could satisfy both friction cones
    residuals : dict of (K, n) consistency residuals (gap, normal, psi, slip, spin); from
        ``Simulator.run`` evaluated when first read (its checks have held every state of
        the run to the tolerances already)
    meta : dict of JSON-able facts (output, gains, integrator, wall time, ...); ``layout``
        names every column (:meth:`casroll.model.layout.Layout.describe`; :meth:`column`)
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    ydot: np.ndarray
    y_ref: np.ndarray
    ydot_ref: np.ndarray
    yddot_ref: np.ndarray
    tau: np.ndarray
    lam: np.ndarray
    cone_ok: np.ndarray
    residuals: dict[str, np.ndarray] = field(default_factory=dict)
    meta: dict = field(default_factory=dict)

    def column(self, array: str, name: str) -> np.ndarray:
        """One named column, e.g. ``column("x", "u1")`` or ``column("tau", "tau[x1]")``.

        ``array`` is ``"x"``, ``"y"``, ``"tau"`` or ``"lam"`` (names in ``meta['layout']``).
        """
        key = {"lam": "lambda"}.get(array, array)
        labels = self.meta.get("layout", {}).get(key, {}).get("labels")
        if labels is None:
            raise KeyError(f"this result has no layout for {array!r}")
        names = [lab.split(" [")[0] for lab in labels]
        if name not in names:
            raise KeyError(f"no column {name!r} in {array}; columns: {', '.join(names)}")
        return getattr(self, array)[:, names.index(name)]

    @property
    def error(self) -> np.ndarray:
        """Tracking error ``y_ref - y`` (K, 10)."""
        return self.y_ref - self.y

    def max_residuals(self) -> dict[str, float]:
        return {k: float(np.max(np.abs(v))) for k, v in self.residuals.items()}

    def save(self, path) -> Path:
        """Write ``.npz`` (arrays and ``meta`` as JSON) atomically; returns the path."""
        path = Path(path)
        arrays = {
            k: getattr(self, k)
            for k in (
                "t",
                "x",
                "y",
                "ydot",
                "y_ref",
                "ydot_ref",
                "yddot_ref",
                "tau",
                "lam",
                "cone_ok",
            )
        }
        arrays.update({f"res_{k}": v for k, v in self.residuals.items()})
        arrays["meta"] = np.array(json.dumps(self.meta))
        return save_npz(path, arrays)

    @staticmethod
    def load(path) -> SimResult:
        with np.load(path, allow_pickle=False) as d:
            res = {k[4:]: d[k] for k in d.files if k.startswith("res_")}
            kw = {k: d[k] for k in d.files if not k.startswith("res_") and k != "meta"}
            return SimResult(**kw, residuals=res, meta=json.loads(str(d["meta"])))
