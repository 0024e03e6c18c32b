"""The global (quaternion) law in MuJoCo's loop (casroll.mujoco.global_loop) against the
global simulator.

MuJoCo integrates its own free bodies with soft contacts (an independent simulator of the
same scene); casroll's loop is ``GlobalSimulator`` (RK4 at a quarter period, the law held
at 1 kHz). Checked on 60 ms of the tumble (``tumble_motion``: the paper's ball turning
between the plates with gravity, tracked by ``GlobalTracker`` with the cone squeeze), in
which both object contacts switch from the sphere's polar chart to its x-polar chart at
41 ms:

* the state rebuilt from MuJoCo's bodies at the start (MuJoCo's quaternions, the contact
  fit, ``xi = S1 nu``) is the global state to 1e-9;
* the switches are made by the global simulator's rule on MuJoCo's state, at the same
  contact points, within one control period of the simulator's;
* the two loops agree within the two-contact loop's targets (object 0.5 mm, loci 1 mm,
  normal forces 2 %, MuJoCo's slip 0.1 mm, no contact lost); copies with the object 0.6 mm
  off, or with the switched contacts read through their old chart, fail the comparison;
* ``casroll mujoco reorient``: bad input exits 2 with one line and nothing written.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

pytest.importorskip("mujoco")

from casroll.cli.driver import main
from casroll.control.global_law import GlobalTracker
from casroll.model.system import paper_system
from casroll.mujoco.global_loop import (
    GlobalMujocoLoop,
    GlobalStateReader,
    compare_global,
    global_casroll_loop,
)
from casroll.sim.global_sim import GlobalSimulator, tumble_motion

T = 0.06  # s: 60 control periods; the object contacts switch chart at 41 ms


@pytest.fixture(scope="module")
def loops():
    rpy = paper_system(name="gmj")  # gravity on: the plates hold the ball by friction
    sim = GlobalSimulator(rpy, dt=2.5e-4, compiled="no")
    x0, _, ref = tumble_motion(sim, pitch_rate=math.pi / 2)

    def tracker():
        return GlobalTracker(ref.outputs, kp=400.0, kd=40.0, squeeze="cone", fn_min=1.0, mu=0.45)

    g = global_casroll_loop(sim, tracker(), x0, T)
    m = GlobalMujocoLoop(sim, tracker()).run(x0, T, mu=0.5)
    return sim, x0, g, m


def test_the_start_is_rebuilt_from_mujocos_bodies(loops):
    sim, x0, g, m = loops
    assert np.abs(m.x[0] - x0).max() < 1e-9
    assert np.abs(g.x[0] - x0).max() < 1e-15
    # the reader alone, from the bodies' poses and twists of x0 (xi = S1 nu)
    gs = sim.system_for()
    X, Sp = gs.state_layout, gs.speeds
    xi = np.array(gs.S1(x0[X["q"]], x0[X["U"]]), float) @ x0[X["nu"]]
    bodies = [
        (x0[X[f"X{b}"]], -x0[X[f"Q{b}"]], xi[Sp[f"v{b}"]], xi[Sp[f"w{b}"]]) for b in (1, 2, 3)
    ]  # MuJoCo's sign of a quaternion may differ: the reader keeps the previous state's
    x = GlobalStateReader(sim).state(bodies, x0, (0, 0, 0, 0))
    assert np.abs(x - x0).max() < 1e-9


def test_the_charts_switch_as_the_global_simulator_switches_them(loops):
    _, _, g, m = loops
    assert [(s.surface, s.i, s.j) for s in m.switches] == [
        (s.surface, s.i, s.j) for s in g.switches
    ]
    assert len(m.switches) == 2  # both object contacts, polar -> x-polar
    for a, b in zip(m.switches, g.switches, strict=True):
        assert 0 <= a.t - b.t < 1e-3 + 1e-12  # at the first control sample after it
        assert max(a.jump_point, a.jump_normal, a.jump_force) < 1e-9
    assert m.charts[-1].tolist() == [0, 1, 0, 1]


def test_the_loops_agree_within_the_two_contact_targets(loops):
    sim, _, g, m = loops
    cmp = compare_global(sim, m, g)
    assert cmp["ok"], cmp["checks"]
    assert cmp["object_angle_mrad"] < 1.0
    assert max(cmp["normal_force_rel"]) < 0.02
    assert m.lost is None and m.contacts.found[1:].all()
    assert m.cone_margin[m.contacts.t >= 0.01].min() > 0  # inside MuJoCo's cones


def test_perturbed_copies_fail_the_comparison(loops):
    sim, _, g, m = loops
    X = sim.system_for().state_layout
    off = copy.deepcopy(m)
    off.x[30:, X["X2"].start] += 6e-4  # the object 0.6 mm off from t = 30 ms
    cmp = compare_global(sim, off, g)
    assert not cmp["ok"] and not cmp["checks"]["object_position"]["ok"]
    assert cmp["checks"]["contact_loci"]["ok"]
    wrong = copy.deepcopy(m)
    wrong.charts[:, 1] = 0  # the switched contact's coordinates read in the old chart
    cmp = compare_global(sim, wrong, g)
    assert not cmp["checks"]["contact_loci"]["ok"] and cmp["loci_mm"][1] > 10.0


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        (["/nonexistent/reorient_plan.npz"], "/nonexistent/reorient_plan.npz"),
        (["--estimator"], "--estimator not used"),
    ],
)
def test_cli_bad_input_exit_2_nothing_written(tmp_path, capsys, extra, words):
    out = tmp_path / "run"
    assert main(["mujoco", "reorient", *extra, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and err.count("\n") == 0, err
    assert not out.exists()


def test_the_reference_sampled_on_the_control_grid_is_the_reference(loops):
    from casroll.mujoco.global_loop import _OnGrid

    sim, _, _, _ = loops
    _, _, ref = tumble_motion(sim, pitch_rate=math.pi / 2)
    ts = 1e-3 * np.arange(61)
    grid = _OnGrid(ref, ts)  # sampled at once (TumbleReference.many)
    assert grid.rows is not None
    for t in (0.0, 0.017, 0.041, 0.06, 0.0415):  # the last one off the grid: a call
        a, b = grid(t), ref(t)
        for f in ("X2", "R2", "U1", "U3", "nu", "nud"):
            assert np.abs(np.asarray(getattr(a, f)) - np.asarray(getattr(b, f))).max() < 1e-12
