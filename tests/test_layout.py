"""Named layouts (casroll.model.layout): every block of every vector, checked against the
system's own symbols and Functions (not against the layout's numbers)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from oracles import PAPER_LAYOUT

from casroll.control.law import OUTPUT_I, OUTPUT_II, Tracker
from casroll.model.layout import LAMBDA, Layout, vector
from casroll.model.system import paper_system


@pytest.fixture(scope="module")
def system():
    return paper_system()


def test_x_blocks_are_the_systems_symbols(system):
    L, s = system.layout, system.sym
    X = L.x
    for name, sym in (("q", s.q), ("U", s.U), ("nu", s.nu)):
        assert ca.is_equal(ca.simplify(s.x[X[name]] - sym), ca.SX.zeros(sym.shape[0]))
    # The object block of q is what the rolling kinematics move with nu's object rates.
    S1 = np.array(system.S1(np.zeros(L.nq) + 0.1, np.full(L.nU, 0.3)))
    assert np.allclose(S1[L.q["object"], L.nu["object_d"]], np.eye(6))
    assert (L.nq, L.nU, L.nnu, L.nx, L.ntau, L.nlam) == (18, 10, 10, 38, 12, 8)


def test_names_labels_and_lookups(system):
    L = system.layout
    assert L.x.index("u2") == L.x["U"].start + 2
    assert L.x.find("x2 [m]") == L.x.index("x2")
    assert L.x.find("nope") is None
    with pytest.raises(KeyError, match="no element 'nope'; elements: x1, y1"):
        L.x.index("nope")
    with pytest.raises(KeyError, match="no block 'arm3'; blocks: arm1, X2"):
        L.q["arm3"]
    assert L.U.labels[:3] == ("u1 [m]", "v1 [m]", "u2 [rad]")  # planes in m, sphere in rad
    assert L.tau.names[0] == "tau[x1]" and L.tau.units[3] == "N m"
    with pytest.raises(
        ValueError, match=r"must have shape \(10,\) = \[contact1 \(5\), contact2 \(5\)\]"
    ):
        L.U.check(np.zeros(9), "U")
    with pytest.raises(ValueError, match="duplicate element names"):
        vector("v", [("a", ("p", "p"), ("", ""))])


def test_lambda_layout_is_the_contact_force_function(system):
    """Contact forces: F1z < 0 for the squeeze at the equator (the law's own forces)."""
    from casroll.scenario.tasks import grasp_adaptation_task

    task = grasp_adaptation_task(system)
    tr = Tracker(system, OUTPUT_II)
    lam = np.array(tr.law(task.x0, *task.reference.at(0.0), tr.params())[1]).ravel()
    fn = -lam[LAMBDA.indices(("F1z", "F2z"))]
    assert np.all(fn > 20.0)  # m g / (2 * 0.45) = 21.8 N on the equator
    assert np.allclose(lam[LAMBDA["Ft1"]], [-9.81, 0.0], atol=1e-9)  # half the weight, up


def test_law_parameters_are_named(system):
    tr = Tracker(system, OUTPUT_I)
    P = tr.layout.params
    p = tr.params(mu=0.6, cone_margin=0.8, fn_min=2.0)
    assert P.names[-3:] == ("fn_min", "mu", "cone_margin")
    assert P.names[0] == "Kp[x2]" and P.names[10] == "Kd[x2]"
    assert p[P.index("mu")] == 0.6 and p[P.index("cone_margin")] == 0.8
    # The law's design cone is cone_margin * mu: the least-bad fallback gets exactly that.
    L = tr.lean_terms
    mu_d = ca.Function("mu_d", [L.ins[4]], [L.mu_d])
    assert float(mu_d(p)) == pytest.approx(0.48, rel=1e-15)


def test_results_carry_the_names(system, tmp_path):
    from casroll.scenario.tasks import centering_task
    from casroll.sim.simulator import SimResult, Simulator

    task = centering_task(system, T=0.02)
    tr = Tracker(system, OUTPUT_I)
    res = Simulator(tr, dt=1e-3).run(task.x0, task.reference, task.T, every=10)
    back = SimResult.load(res.save(tmp_path / "r.npz"))
    assert back.meta["layout"]["x"]["labels"] == list(system.layout.x.labels)
    assert np.array_equal(back.column("x", "u1"), res.x[:, system.layout.x.index("u1")])
    z1 = PAPER_LAYOUT["tau"]["tau[z1]"]  # stated apart from the layout that names it
    assert np.array_equal(back.column("tau", "tau[z1]"), res.tau[:, z1])
    with pytest.raises(KeyError, match="no column 'u9'"):
        back.column("x", "u9")


def test_layout_build_with_redundant_arms():
    L = Layout.build(
        (tuple(f"j{i}" for i in range(7)), ("rad",) * 7),
        (tuple(f"k{i}" for i in range(6)), ("rad",) * 6),
        ("m", "m", "rad", "rad", "rad") * 2,
        (1, 0),
    )
    assert (L.nq, L.nnu, L.nx, L.ntau) == (19, 11, 40, 13)
    assert L.nu["self1"] == slice(10, 11) and L.nu.size_of("self3") == 0
    assert L.nparams == 2 * 11 + 3
