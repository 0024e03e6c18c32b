"""The law's arithmetic cut: the twist-coordinate lean law against the previous one.

``Tracker(twist=True)`` (the default) evaluates the lean law with free effectors in twist
coordinates with the surfaces' closed forms, a closed-form particular solution of the
object's balance and the internal-force directions in closed form;
``Tracker(twist=False)`` keeps the previous generalised-coordinate lean formulation, the
independent reference here (its own kinematics, constraint matrix, 6x6 Cholesky and
projector). On random consistent states with moving contacts the two agree to 1e-12
wherever the squeeze is feasible; where it falls back to the golden-section search, to
the search's resolution. Also: the operation counts that the cut is about, the general
inertia branches (a non-axisymmetric effector, an ellipsoid object without closed forms),
joint arms (two PUMA-like arms, two UR5s) and the compiled entries against the SX
virtual machine: the buffer entry bitwise, the extension entry (its own vectorised sine
and cosine) to 1e-12 and, on the fallback branch (libm's sine and cosine), bitwise.
"""

from __future__ import annotations

import collections
import math
import sysconfig
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import casroll as cr
from casroll.codegen import compiled_law
from casroll.codegen.functions import cse_function
from casroll.control.law import OUTPUT_I, OUTPUT_II, Tracker
from casroll.model.rigid import RigidBody
from casroll.model.system import paper_system
from casroll.scenario.tasks import centering_task

N = 40
OPS = {getattr(ca, n): n for n in dir(ca) if n.startswith("OP_")}


def _states(system, n: int, seed: int, obj_u=(1.2, 1.9)) -> np.ndarray:
    """``n`` consistent states around the paper's grasp, every velocity random."""
    rng = np.random.default_rng(seed)
    h = 0.5 * math.pi
    xs = []
    for _ in range(n):
        du = rng.uniform(-0.35, 0.35, 4)
        xs.append(
            system.consistent_state(
                rng.normal(0.0, 0.1, 3) + [0.0, 0.0, 0.5],
                rng.uniform(-0.5, 0.5, 3),
                [*rng.uniform(-0.05, 0.05, 2), rng.uniform(*obj_u), h + du[0], h + du[1]],
                [*rng.uniform(-0.05, 0.05, 2), rng.uniform(*obj_u), -h + du[2], -h + du[3]],
                rng.normal(0.0, 0.3, system.layout.nnu),
            )
        )
    return np.array(xs)


def _inputs(tracker: Tracker, X: np.ndarray, seed: int, mu: float) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    n = X.shape[0]
    Y, Yd = (np.array(a) for a in tracker.output_fn.map(n)(X.T))
    P = np.tile(tracker.params(mu=mu)[:, None], (1, n))
    return [
        X.T,
        Y + rng.normal(0, 0.01, Y.shape),
        Yd + rng.normal(0, 0.1, Yd.shape),
        rng.normal(0, 1.0, Y.shape),
        P,
    ]


def _close(actual, expected, rtol: float = 1e-12) -> None:
    actual, expected = np.asarray(actual, float), np.asarray(expected, float)
    scale = max(1.0, float(np.max(np.abs(expected))))
    np.testing.assert_allclose(actual, expected, rtol=rtol, atol=rtol * scale)


def _core(tracker: Tracker) -> ca.Function:
    """The law's core as generated: every quantity but the fallback search, after CSE."""
    L = tracker.lean_terms
    outs = [L.tau_a, L.t_s, L.lam_a, L.e_s, L.s_feas, L.cone_ok, *L.fallback]
    return cse_function("core", L.ins, outs)


def _counts(F: ca.Function) -> collections.Counter:
    return collections.Counter(OPS.get(F.instruction_id(k)) for k in range(F.n_instructions()))


@pytest.fixture(scope="module")
def system():
    return paper_system()


@pytest.fixture(scope="module")
def pair(system):
    return {
        out.name: (Tracker(system, out), Tracker(system, out, twist=False))
        for out in (OUTPUT_I, OUTPUT_II)
    }


@pytest.mark.parametrize("name", ["I", "II"])
def test_twist_law_equals_the_generalised_lean_law(system, pair, name):
    new, old = pair[name]
    X = _states(system, N, seed=5)
    args = _inputs(new, X, seed=6, mu=0.8)
    a = [np.array(v) for v in new.law.map(N)(*args)]
    b = [np.array(v) for v in old.law.map(N)(*args)]
    assert np.all(b[2] == 1)  # feasible squeeze everywhere: exact comparison
    for got, want in zip(a, b, strict=True):
        _close(got, want)
    _close(new.closed_loop.map(N)(*args), old.closed_loop.map(N)(*args))


def test_twist_law_on_the_fallback_branch(system, pair):
    """mu = 0.05: mostly no squeeze fits both cones; the least-bad squeeze is the same search on
    inputs equal to round-off, so the results agree to its resolution (and the torques
    that do not depend on the squeeze to 1e-12)."""
    new, old = pair["I"]
    X = _states(system, N, seed=7)
    args = _inputs(new, X, seed=8, mu=0.05)
    a = [np.array(v) for v in new.law.map(N)(*args)]
    b = [np.array(v) for v in old.law.map(N)(*args)]
    assert np.sum(b[2] == 0) >= N // 2 and np.array_equal(a[2], b[2])
    for got, want in zip(a[:2], b[:2], strict=True):
        _close(got, want, 1e-8)
    ln, lo = new.lean_terms, old.lean_terms
    f_new = ca.Function("f", list(ln.ins), [ln.tau_a, ln.t_s, ln.s_feas])
    f_old = ca.Function("f", list(lo.ins), [lo.tau_a, lo.t_s, lo.s_feas])
    for got, want in zip(f_new.map(N)(*args), f_old.map(N)(*args), strict=True):
        _close(got, want)


def test_the_cut_in_operations(pair):
    """What the cut is about, counted: instructions, divisions, square roots (trig is
    irreducible here: 15 angles, each sin and cos once)."""
    new, old = (_counts(_core(t)) for t in pair["I"])
    n_new, n_old = sum(new.values()), sum(old.values())
    assert n_new < 0.55 * n_old, (n_new, n_old)
    assert new["OP_DIV"] < 0.2 * old["OP_DIV"], (new["OP_DIV"], old["OP_DIV"])
    assert new["OP_SQRT"] < old["OP_SQRT"]
    assert new["OP_SIN"] == new["OP_COS"] == 15 == old["OP_SIN"]


def test_general_inertias_and_surfaces():
    """The twist form's general branches: an effector whose inertia has no symmetry axis
    (``R I R^T w`` by matvecs) and its centre of mass off the axis, and an ellipsoid
    object (no closed forms, non-isotropic inertia) against the generalised law."""
    body = RigidBody(
        1.2,
        ((0.004, 0.0005, 0.0), (0.0005, 0.003, 0.0002), (0.0, 0.0002, 0.006)),
        (0.002, -0.001, -0.006),
    )
    system = paper_system(obj=cr.Ellipsoid(0.11, 0.1, 0.09), effector1_body=body, name="gen")
    new, old = Tracker(system, OUTPUT_I), Tracker(system, OUTPUT_I, twist=False)
    n = 12
    X = _states(system, n, seed=9, obj_u=(1.35, 1.8))
    args = _inputs(new, X, seed=10, mu=0.8)
    b = [np.array(v) for v in old.law.map(n)(*args)]
    assert np.all(b[2] == 1)
    for got, want in zip((np.array(v) for v in new.law.map(n)(*args)), b, strict=True):
        _close(got, want)
    _close(new.closed_loop.map(n)(*args), old.closed_loop.map(n)(*args))


@pytest.mark.parametrize("scene", ["puma_pair", "ur5_pair"])
def test_joint_arms(scene):
    """Joint arms in the twist form: theta' and theta'' from the effector's twist and its
    rate through the arm's Jacobian, its own inverse dynamics, torques ``J^T`` of the
    contact wrench; against the generalised law at the task's configuration with random
    velocities and references."""
    from casroll.arms import scenes

    system = getattr(scenes, scene)()
    new, old = Tracker(system, OUTPUT_I), Tracker(system, OUTPUT_I, twist=False)
    assert sum(_counts(_core(new)).values()) < sum(_counts(_core(old)).values())
    x0 = np.asarray(centering_task(system).x0, float)
    rng = np.random.default_rng(12)
    p = new.params()
    for _ in range(3):
        x = x0.copy()
        x[system.layout.x["nu"]] = rng.normal(0.0, 0.2, system.layout.nnu)
        y, y1 = (np.array(a).ravel() for a in new.output_fn(x))
        args = (
            x,
            y + rng.normal(0, 0.01, y.size),
            y1 + rng.normal(0, 0.05, y.size),
            rng.normal(0, 0.5, y.size),
            p,
        )
        want = [np.array(v) for v in old.law(*args)]
        assert want[2] == 1
        for got, w in zip((np.array(v) for v in new.law(*args)), want, strict=True):
            _close(got, w)
        _close(new.closed_loop(*args), old.closed_loop(*args))


def test_compiled_entries_equal_the_vm(system, pair):
    tracker = pair["I"][0]
    law, buf = compiled_law(tracker), compiled_law(tracker, entry="buffer")
    assert law.path == buf.path == "compiled" and buf.entry == "buffer"
    if Path(sysconfig.get_paths()["include"], "Python.h").is_file():
        assert law.entry == "extension"  # the default wherever it can be built
    X = _states(system, 8, seed=11)
    fallback = 0
    for k in range(X.shape[0]):
        args = [a[:, 0] for a in _inputs(tracker, X[k : k + 1], seed=k, mu=0.05 + 0.1 * k)]
        want = [np.array(v).ravel() for v in tracker.law(*args)]
        for g, w in zip(buf(*args), want, strict=True):  # the buffer entry: bitwise
            np.testing.assert_array_equal(np.ravel(g), w)
        got = law(*args)  # the extension: its own sin and cos, within 1 ulp of libm's
        _close(got[0], want[0])
        _close(got[1], want[1])
        assert got[2] == want[2][0]
        if got[2] == 0.0:  # the fallback search: libm's sin and cos, bitwise
            for g, w in zip(got, want, strict=True):
                np.testing.assert_array_equal(np.ravel(g), w)
            fallback += 1
        again = law([*args[0]], *args[1:])  # any array-like is converted
        np.testing.assert_array_equal(again[0], got[0])
    assert 0 < fallback < X.shape[0]  # both branches seen
    tau, lam, ok = law(*args)
    assert tau.shape == (12,) and lam.shape == (8,) and isinstance(ok, float)
    with pytest.raises(ValueError, match="input 'x' needs 38x1 values"):
        law(args[0][:-1], *args[1:])  # index-ok: one entry short
    with pytest.raises(TypeError):
        law(*args[:4])


def test_the_extension_refills_only_results_nobody_holds(system, pair):
    """The extension entry fills a result it returned before again only when no caller
    holds its tuple or arrays (nor a view or a weak reference of them): every result a
    caller keeps keeps its values, a dropped one is reused."""
    import weakref

    tracker = pair["I"][0]
    law = compiled_law(tracker)
    X = _states(system, 6, seed=5)
    sets = [[a[:, 0] for a in _inputs(tracker, X[k : k + 1], seed=k, mu=0.8)] for k in range(6)]
    want = [[np.array(v).ravel() for v in tracker.law(*a)] for a in sets]

    def same(got, w):
        for g, v in zip(got, w, strict=True):
            _close(np.ravel(g), v)

    kept = [law(*a) for a in sets]  # more results than the pool holds, all kept
    for _ in range(3):
        for a, w in zip(sets, want, strict=True):
            got = law(*a)  # the previous result still held while this one is made
            same(got, w)
    for got, w in zip(kept, want, strict=True):
        same(got, w)
    view = law(*sets[0])[0][2:]  # a view pins its result
    wr_tau = law(*sets[1])
    ref = weakref.ref(wr_tau[1])  # so does a weak reference
    del wr_tau
    for _ in range(3):
        for a in sets[2:]:
            law(*a)
    _close(view, want[0][0][2:])
    if ref() is not None:
        _close(ref(), want[1][1])
    if law.entry == "extension":  # a dropped result is filled again
        first = law(*sets[3])
        ident = id(first[0])
        del first
        again = law(*sets[4])
        assert id(again[0]) == ident
        same(again, want[4])


def test_without_python_headers_the_buffer_entry(pair, monkeypatch, caplog):
    """No ``Python.h``: ``entry="auto"`` falls back to the buffer entry (logged, the same
    numbers), ``entry="extension"`` is a CompilerError naming the missing headers."""
    import logging

    from casroll.codegen import CompilerError

    tracker = pair["I"][0]
    paths = dict(sysconfig.get_paths(), include="/nonexistent-include")
    monkeypatch.setattr(sysconfig, "get_paths", lambda *a, **k: paths)
    with caplog.at_level(logging.INFO, logger="casroll.codegen"):
        law = compiled_law(tracker)
    assert law.path == "compiled" and law.entry == "buffer"
    assert "Python.h" in caplog.text and "buffer()" in caplog.text
    with pytest.raises(CompilerError, match=r"Python\.h"):
        compiled_law(tracker, entry="extension")
    with pytest.raises(ValueError, match="entry must be one of auto, extension, buffer"):
        compiled_law(tracker, entry="fast")
