"""casroll.sim.result.LazyMeta: a result's costlier facts computed when first read, once.

``Simulator.run`` defers ``max_cond_decoupling`` so; its value against the SVD of the
decoupling matrix at every stored state is checked in ``tests/test_simulate.py``.
"""

from __future__ import annotations

import copy
import json
import pickle

import pytest

from casroll.sim.result import LazyMeta


def _meta():
    calls = []

    def cond():
        calls.append(1)
        return 12.5

    return LazyMeta({"a": 1, "b": [2, 3]}, lazy={"cond": cond}), calls


def test_nothing_is_computed_until_read_and_then_once():
    meta, calls = _meta()
    assert "cond" in meta and len(meta) == 3 and not calls  # known, not computed
    meta["c"] = 4
    assert not calls
    assert meta["cond"] == 12.5 and meta.get("cond") == 12.5 and calls == [1]
    assert meta == {"a": 1, "b": [2, 3], "c": 4, "cond": 12.5} and calls == [1]


@pytest.mark.parametrize(
    "read",
    [
        lambda m: json.loads(json.dumps(m)),
        dict,
        lambda m: {**m},
        lambda m: dict(m.items()),
        copy.deepcopy,
        lambda m: pickle.loads(pickle.dumps(m)),
        lambda m: m.copy(),
        lambda m: {k: m[k] for k in list(m)},
    ],
)
def test_every_way_of_reading_it_sees_the_deferred_entry(read):
    meta, calls = _meta()
    assert read(meta) == {"a": 1, "b": [2, 3], "cond": 12.5}
    assert calls == [1]


def test_setting_or_deleting_it_first_never_computes_it():
    meta, calls = _meta()
    meta["cond"] = 7.0
    assert meta["cond"] == 7.0
    meta2, calls2 = _meta()
    del meta2["cond"]
    assert "cond" not in meta2 and dict(meta2) == {"a": 1, "b": [2, 3]}
    with pytest.raises(KeyError):
        meta2["cond"]
    assert not calls and not calls2
