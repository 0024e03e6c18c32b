"""The compiled KKT kernel (ocp.kkt_ldl.KKTKernel) against dense linear algebra.

A small NLP's KKT pattern (with supernodes of several columns) as
:class:`~ocp.window_newton.WindowNewton` builds it (a fixed variable, equality and
inequality rows), filled with random values: the kernel's assembly equals the numpy
scatter it replaces (bitwise); its count of negative pivots is the count of negative
eigenvalues of the dense matrix (numpy's ``eigvalsh``), also when it ends early at a
limit; its solve is numpy's dense solve, in both forms (supernodal and row by row); its
refinement removes the regularisation it is told of; a zero pivot is reported; the
direction's vector algebra in C equals the numpy form bitwise; and a Newton solve through
the kernel equals the one through QDLDL.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from casroll.ocp.window_newton import WindowNewton

pytest.importorskip("qdldl")

N_V, N_G = 14, 9


def _nlp():
    v = ca.SX.sym("v", N_V)
    p = ca.SX.sym("p", 1)
    f = ca.sumsqr(v - 0.3) + ca.sum1(v[:4] * v[1:5]) + p * ca.sum1(ca.sin(v))
    g = ca.vertcat(
        *[v[i] + v[i + 1] ** 2 - v[i + 3] for i in range(6)],
        ca.sumsqr(v[6:10]),
        v[10] * v[11] - v[12],
        v[13] - v[0],
    )
    lf, lg = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", g.numel())
    H = ca.triu(ca.hessian(lf * f + ca.dot(lg, g), v)[0])
    return {
        "jac_g": ca.Function("jac_g", [v, p], [g, ca.jacobian(g, v)]),
        "grad_f": ca.Function("grad_f", [v, p], [f, ca.gradient(f, v)]),
        "hess_lag": ca.Function("hess_lag", [v, p, lf, lg], [H]),
    }


@pytest.fixture(scope="module")
def pattern():
    wn = WindowNewton(_nlp(), mu=1e-8, tol=1e-9, max_iter=30)
    fixed = np.zeros(N_V, bool)
    fixed[3] = True
    pat = wn._pattern(~fixed)
    assert pat.kernel is not None, "no compiled kernel (a C compiler is needed)"
    assert pat.kernel.n_supernodes < pat.kernel.n  # some supernodes hold several columns
    return wn, pat


def _values(wn, pat, rng, scale_h=1.0):
    H = scale_h * rng.normal(size=wn._hr.size)
    J = rng.normal(size=wn._jr.size)
    xd = rng.uniform(0.5, 2.0, pat.free.size)
    cd = -rng.uniform(1e-3, 1.0, wn.m)
    return H, xd, J, cd


def _dense(wn, pat, H, xd, J, cd) -> np.ndarray:
    """The matrix by the numpy scatter (the path the kernel replaces), dense."""
    src = np.concatenate([H[pat.hsel], xd, J[pat.jsel], cd])
    U = pat.upper.copy()
    U.data[:] = pat.scatter @ src
    K = U.toarray()
    return K + np.triu(K, 1).T, U


@pytest.mark.parametrize("supernodal", [True, False])
def test_assembly_inertia_and_solve_against_dense(pattern, supernodal):
    """Both forms of the factorisation: supernodal (the default) and row by row."""
    wn, pat = pattern
    K = pat.kernel if supernodal else wn._kernel(pat, supernodal=False)
    assert K.supernodal == supernodal
    rng = np.random.default_rng(7)
    for trial in range(6):  # indefinite Hessian blocks too: the inertia varies
        H, xd, J, cd = _values(wn, pat, rng, scale_h=0.3 + trial)
        Kd, U = _dense(wn, pat, H, xd, J, cd)
        neg = K.factorise(H, xd, J, cd)
        # the permuted nonzeros are the scatter's values, bitwise
        assert np.array_equal(np.sort(K.Ax), np.sort(U.data))
        assert neg == int(np.sum(np.linalg.eigvalsh(Kd) < 0))
        # the early end once the negative pivots exceed a limit, the count at the limit
        assert K.factorise(H, xd, J, cd, neg - 1) == -2
        assert K.factorise(H, xd, J, cd, neg) == neg
        b = rng.normal(size=Kd.shape[0])
        x = K.solve(b, 0, 1e-12)
        ref = np.linalg.solve(Kd, b)
        assert np.abs(x - ref).max() <= 1e-9 * max(1.0, np.abs(ref).max())


def test_refinement_removes_the_regularisation(pattern):
    wn, pat = pattern
    K = pat.kernel
    rng = np.random.default_rng(11)
    H, xd, J, cd = _values(wn, pat, rng)
    n = pat.free.size + wn.m
    reg = np.zeros(n)
    reg[: pat.free.size] = 1e-6
    reg[pat.free.size :] = -1e-5
    K.set_reg(reg)
    try:
        Kd, _ = _dense(wn, pat, H, xd, J, cd)
        assert K.factorise(H, xd, J, cd) >= 0
        b = rng.normal(size=n)
        ref = np.linalg.solve(Kd - np.diag(reg), b)
        plain = K.solve(b, 0, 1e-12)
        refined = K.solve(b, 10, 1e-14)
        assert np.abs(plain - ref).max() > 1e-8  # the regularisation matters unrefined
        assert np.abs(refined - ref).max() <= 1e-11 * max(1.0, np.abs(ref).max())
    finally:
        K.set_reg(np.zeros(n))
        pat.reg_key = b""


def test_a_zero_pivot_is_reported(pattern):
    wn, pat = pattern
    K = pat.kernel
    rng = np.random.default_rng(5)
    H, xd, J, cd = _values(wn, pat, rng)
    H[:] = 0.0
    xd[:] = 0.0  # no curvature, no diagonal: the first free variable's pivot is zero
    assert K.factorise(H, xd, J, cd) == -1
    H, xd, J, cd = _values(wn, pat, rng)
    assert K.factorise(H, xd, J, cd) >= 0  # and the next factorisation is sound


def test_newton_solve_through_the_kernel_equals_qdldl():
    """The same small NLP solved by the Newton steps with the kernel and with QDLDL:
    the same steps, the same point to round-off."""
    d = _nlp()
    args = {
        "x0": np.linspace(0.1, 0.5, N_V),
        "lam_x0": np.zeros(N_V),
        "lam_g0": np.zeros(N_G),
        "lbx": np.r_[np.full(3, -1.0), 0.2, np.full(N_V - 4, -1.0)],
        "ubx": np.r_[np.full(3, 1.0), 0.2, np.full(N_V - 4, 1.0)],
        "lbg": np.r_[np.zeros(6), -np.inf, 0.0, 0.0],
        "ubg": np.r_[np.zeros(6), 1.0, 0.0, 0.0],
        "p": [0.5],
    }
    out = []
    for kernel in (True, False):
        wn = WindowNewton(d, mu=1e-8, tol=1e-10, max_iter=40, kernel=kernel)
        res = wn.solve(**args)
        assert res.passed, res.reason
        assert (next(iter(wn._patterns.values())).kernel is not None) == kernel
        out.append(res)
    a, b = out
    assert a.iterations == b.iterations and a.corrections == b.corrections
    assert np.abs(a.x - b.x).max() < 1e-9
    assert np.abs(a.lam_g - b.lam_g).max() < 1e-7


def test_direction_in_c_equals_numpy(pattern):
    """The direction's vector algebra in the kernel's C (ipm_rhs, ipm_post) against the
    numpy form on the same system solve: the same numbers to the last bit, for the
    scalar barrier targets and for per-entry ones (the second-order correction's)."""
    from types import SimpleNamespace

    from casroll.ocp.window_newton import REFINE_STEPS, REFINE_TOL

    wn, pat = pattern
    K = pat.kernel
    rng = np.random.default_rng(3)
    H, xd, J, cd = _values(wn, pat, rng)
    assert K.factorise(H, xd, J, cd) >= 0
    nf, m = pat.free.size, wn.m
    ineq = np.array([6, 7])  # the NLP's inequality rows (one with an infinite bound)
    ni = ineq.size
    hl, hu = rng.random(nf) < 0.7, rng.random(nf) < 0.5
    gl, gu = np.array([False, True]), np.array([True, True])
    pos = lambda k: rng.uniform(1e-6, 1.0, k)  # noqa: E731
    dl, du = np.where(hl, pos(nf), 1.0), np.where(hu, pos(nf), 1.0)
    sdl, sdu = np.where(gl, pos(ni), 1.0), np.where(gu, pos(ni), 1.0)
    c = SimpleNamespace(
        gf=rng.normal(size=nf), g=rng.normal(size=m), lbg=rng.normal(size=m),
        s=rng.normal(size=ni), ineq=ineq, sig_s=pos(ni), nf=nf, m=m, dl=dl, du=du,
        sdl=sdl, sdu=sdu, zl=np.where(hl, pos(nf), 0.0), zu=np.where(hu, pos(nf), 0.0),
        vl=np.where(gl, pos(ni), 0.0), vu=np.where(gu, pos(ni), 0.0), hl=hl, hu=hu,
        gl=gl, gu=gu, has_all=np.concatenate([hl, hu, gl, gu]), ptrs=None,
    )  # fmt: skip
    mu = wn.mu
    for targets in ((mu, mu, mu, mu), (pos(nf), pos(nf), pos(ni), pos(ni))):
        ref = wn._direction_numpy(c, *targets, lambda r: K.solve(r, REFINE_STEPS, REFINE_TOL))
        got = wn._direction_kernel(c, K, *targets)
        assert ref[0] < 1.0 and ref[1] < 1.0  # the fraction to the boundary cuts both
        for a, b in zip(ref, got, strict=True):
            assert np.array_equal(np.asarray(a), np.asarray(b))


def test_without_a_compiler_qdldl_factorises(monkeypatch, caplog):
    """No working C compiler: the kernel is not built, one warning names why, and the
    Newton steps run on QDLDL (the same small NLP solved)."""
    monkeypatch.setenv("CC", "/nonexistent/cc")
    monkeypatch.setattr(WindowNewton, "_warned", False)
    wn = WindowNewton(_nlp(), mu=1e-8, tol=1e-9, max_iter=30)
    fixed = np.zeros(N_V, bool)
    with caplog.at_level("WARNING", logger="ocp.window_newton"):
        pat = wn._pattern(~fixed)
    assert pat.kernel is None
    assert "KKT kernel is not compiled" in caplog.text and "nonexistent" in caplog.text
    res = wn.solve(
        np.linspace(0.1, 0.5, N_V), np.zeros(N_V), np.zeros(N_G), -np.ones(N_V),
        np.ones(N_V), np.r_[np.zeros(6), -np.inf, 0.0, 0.0], np.r_[np.zeros(6), 1.0, 0.0, 0.0],
        [0.5],
    )  # fmt: skip
    assert res.passed, res.reason
