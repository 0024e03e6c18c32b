"""The planner's large per-interval Functions compiled as pieces (ocp.compiled): the pieces'
outputs stack to the Function's own (SX against SX, exactly), the compiled assembly has
the Function's signature and equals the SX Function to round-off, and a second build
loads the pieces from the cache. A small stand-in Function (a Jacobian's nonzeros, like the
``jac`` block) keeps the compile to a second."""

from __future__ import annotations

import itertools

import casadi as ca
import numpy as np
import pytest

from ocp import compiled


@pytest.fixture(scope="module")
def block():
    z, p = ca.SX.sym("zi", 12), ca.SX.sym("p", 3)
    g = ca.vertcat(*[ca.sin(z[i] * p[i % 3]) * ca.exp(z[(i + 1) % 12]) for i in range(12)])
    g = ca.vertcat(g, ca.sumsqr(z) * p[0], ca.cos(ca.dot(z[:3], p)))
    J = ca.jacobian(g, z)
    nz = ca.vertcat(*[J.nz[k] for k in range(J.nnz())])
    return ca.Function("toy_interval_jac", [z, p], [nz], ["zi", "p"], ["jac"])


def test_pieces_stack_to_the_function(block):
    parts = compiled.split_function(block, 4)
    assert len(parts) == 4
    assert next(a for a, _, _ in parts) == 0 and parts[-1][1] == block.nnz_out(0)
    assert all(b == a2 for (_, b, _), (a2, _, _) in itertools.pairwise(parts))
    assert all(P.n_instructions() < block.n_instructions() for _, _, P in parts)
    rng = np.random.default_rng(3)
    args = [rng.standard_normal(12), rng.standard_normal(3)]
    want = np.array(block(*args)).ravel()
    got = np.concatenate([np.array(P(*args)).ravel() for _, _, P in parts])
    assert np.array_equal(got, want)
    # one piece: itself
    assert compiled.split_function(block, 1)[0][2] is block


def test_compiled_pieces_equal_the_sx_function(block, tmp_path):
    size = block.n_instructions()
    pieces = {"jac": size // 3 + 1}
    built = compiled.compile_blocks(
        {"jac": block}, "toy_plan", cache_dir=tmp_path, quiet=True, pieces=pieces
    )
    assert not built.cache_hit and built.pieces["jac"] == 3
    assert built.timings["files"] == built.pieces["jac"] and built.timings["compiler_cpu_s"] > 0
    F = built.functions["jac"]
    assert F.name() == block.name() and F.name_in() == block.name_in()
    assert F.sparsity_out(0) == block.sparsity_out(0)
    rng = np.random.default_rng(4)
    for _ in range(3):
        args = [rng.standard_normal(12), rng.standard_normal(3)]
        want, got = np.array(block(*args)).ravel(), np.array(F(*args)).ravel()
        assert np.max(np.abs(got - want)) <= 1e-12 * max(1.0, np.max(np.abs(want)))
    M = F.map(5)  # as the NLP uses it
    Z, P = rng.standard_normal((12, 5)), rng.standard_normal((3, 1))
    assert np.allclose(np.array(M(Z, P)), np.array(block.map(5)(Z, P)), rtol=0, atol=1e-12)
    again = compiled.compile_blocks(
        {"jac": block}, "toy_plan", cache_dir=tmp_path, quiet=True, pieces=pieces
    )
    assert again.cache_hit and again.pieces == built.pieces
