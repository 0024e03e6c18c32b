"""casroll.codegen.trig: the sines and cosines of generated SX code in one vectorised loop.

Checked against numpy's (libm's) sine and cosine and CasADi's virtual machine; the
rollout's use of it (the law core called again with libm's where ``cone_ok == 0``) is
checked in ``tests/test_simulate_compiled.py`` (compiled rollouts against the VM on states
where the fallback squeeze runs).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from casroll.codegen.library import cached_library
from casroll.codegen.sources import c_sources
from casroll.codegen.trig import hoist_trig

N = 12  # angles: not a multiple of 8 (the loop is padded)


def _trig_function() -> ca.Function:
    a = ca.SX.sym("a", N)
    b = ca.vertsplit(ca.SX.sym("b", 2))
    a0, a1, a2 = ca.vertsplit(a)[:3]
    out = ca.vertcat(*[ca.sin(a[i]) for i in range(N)], *[ca.cos(a[i]) for i in range(N)])
    mixed = ca.sin(a0) * ca.cos(a1) + b[0] * ca.sin(a2 + b[-1])  # sin of a non-input
    return ca.Function("trig_probe", [a, ca.vertcat(*b)], [out, mixed], ["a", "b"], ["sc", "mixed"])


@pytest.fixture(scope="module")
def compiled(tmp_path_factory):
    F = _trig_function()
    lib = cached_library(
        "trig_probe",
        {"test": "trig"},
        lambda: {"functions": [F]},
        cache_dir=tmp_path_factory.mktemp("trig"),
        rewrite=lambda name, text: hoist_trig(text)[0] if name.endswith(".c") else text,
    )
    return F, lib


def test_the_generated_text_is_rewritten_only_where_it_reads_inputs():
    F = _trig_function()
    text = next(t for n, t in c_sources({"g": [F]}, "probe").items() if n.endswith(".c"))
    new, done = hoist_trig(text)
    assert done == {"trig_probe": N}
    assert "casroll_sincos(sc_x, sc_s, sc_c, 16)" in new
    assert new.count("=sin(") == 1  # the sine of x[2] + y[1] stays libm's
    # named functions only: another name leaves the text as it is
    assert hoist_trig(text, {"other"}) == (text, {})


def test_a_plain_function_never_reads_the_fallback_flag():
    """A read-out named ``plain`` (the simulator's per-state checks) takes the loop's
    values also after a law core in its fallback; the others follow the flag."""
    F = _trig_function()
    text = next(t for n, t in c_sources({"g": [F]}, "probe").items() if n.endswith(".c"))
    follows, _ = hoist_trig(text)
    plain, done = hoist_trig(text, None, {"trig_probe"})
    assert done == {"trig_probe": N}
    assert "if (mem || casroll_fallback) {" in follows
    assert "if (mem) {" in plain and "if (mem || casroll_fallback)" not in plain
    assert plain.replace("if (mem) {", "if (mem || casroll_fallback) {") == follows


def test_a_body_it_cannot_read_is_left_as_generated():
    F = _trig_function()
    text = next(t for n, t in c_sources({"g": [F]}, "probe").items() if n.endswith(".c"))
    head = text.index("/* trig_probe:(")
    body = text.index("  a0", head)  # the first statement after the declarations
    odd = text[:body] + "  for (;;) break;\n" + text[body:]  # not an SX statement
    assert hoist_trig(odd) == (odd, {})


def test_sines_and_cosines_within_one_ulp_of_libm(compiled):
    _, lib = compiled
    fast = lib.fast("trig_probe")
    rng = np.random.default_rng(0)
    angles = [
        rng.uniform(-np.pi, np.pi, N),
        rng.uniform(-50.0, 50.0, N),
        np.array([0.0, -0.0, np.pi / 4, np.pi / 2, np.pi, 1e-300, 3e4, -9e4, 1.5e5, 1e300, 7, 8]),
    ]
    for x in angles:
        sc, _ = fast(x, np.zeros(2))
        want = np.concatenate([np.sin(x), np.cos(x)])
        ulp = np.spacing(np.abs(want))
        assert np.all(np.abs(sc - want) <= ulp + 1e-300), np.max(np.abs(sc - want) / ulp)
    special = np.array([np.nan, np.inf, -np.inf] + [0.5] * (N - 3))
    sc, _ = fast(special, np.zeros(2))
    assert np.all(np.isnan(sc[[0, 1, 2, N, N + 1, N + 2]]))  # as libm: NaN, never a number


def test_the_rewritten_function_equals_the_virtual_machine(compiled):
    F, lib = compiled
    fast = lib.fast("trig_probe")
    rng = np.random.default_rng(1)
    for _ in range(20):
        x, y = rng.uniform(-4, 4, N), rng.uniform(-1, 1, 2)
        got = fast(x, y)
        want = [np.ravel(np.array(v)) for v in F(x, y)]
        for g, w in zip(got, want, strict=True):
            np.testing.assert_allclose(g, w, rtol=4e-16, atol=4e-16)
