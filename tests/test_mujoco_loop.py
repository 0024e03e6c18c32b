"""casroll's law with MuJoCo as the plant (issue 24, stage 1): free effectors, the state
read from MuJoCo, slip and contact loss measured at every MuJoCo step.

References are independent of the code under test: casroll's own sampled-data closed
loop (the Simulator, RK4) for the tracking comparison; casroll's consistent states (built
forwards from chosen contact coordinates) for the state reconstruction (the inverse
direction); a plant with 10 % less object mass, and one with too little friction, for
checks that must see model error and slip.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from casroll.control.law import Tracker  # noqa: E402
from casroll.model.rigid import W_rpy, rot_rpy  # noqa: E402
from casroll.model.system import paper_system  # noqa: E402
from casroll.mujoco.compare import casroll_loop, compare_loops  # noqa: E402
from casroll.mujoco.loop import LoopSettings, MujocoLoop, _rot  # noqa: E402
from casroll.mujoco.scene import PlantModel, build_model  # noqa: E402
from casroll.mujoco.state import StateReader, world_twist_rates  # noqa: E402
from casroll.scenario.tasks import centering_task, grasp_adaptation_task  # noqa: E402

T = 0.3


@pytest.fixture(scope="module")
def centering():
    system = paper_system()
    task = centering_task(system)
    tracker = Tracker(system, task.output)
    ref = casroll_loop(tracker, task.x0, task.reference, T, 1000.0, compiled=False)
    return system, task, tracker, ref


def _run(tracker, task, plant=None, T=T):
    settings = LoopSettings(plant=plant or PlantModel())
    return MujocoLoop(tracker, settings).run(task.x0, task.reference, T)


@pytest.fixture(scope="module")
def centering_exact(centering):
    system, task, tracker, ref = centering
    run = _run(tracker, task)
    return run, compare_loops(system, run, ref)


def test_rotation_and_rate_maps_match_casroll():
    rng = np.random.default_rng(3)
    for _ in range(5):
        phi = rng.uniform(-1.2, 1.2, 3)
        phid = rng.normal(size=3)
        assert np.allclose(_rot(phi), np.array(rot_rpy(phi)), atol=1e-14)
        W = np.array(W_rpy(phi)).reshape(3, 3)
        assert np.allclose(world_twist_rates(phi, phid), W @ phid, atol=1e-14)


@pytest.mark.parametrize("make", [centering_task, grasp_adaptation_task])
def test_state_reader_inverts_consistent_states(make):
    """Poses and twists of a consistent state (made forwards from chosen U) give back U,
    psi and nu: the chart inverse and the least-squares nu, against casroll's forward map."""
    system = paper_system()
    L = system.layout
    x0 = make(system).x0
    rng = np.random.default_rng(7)
    U = x0[L.x["U"]].copy()
    U += rng.uniform(-0.02, 0.02, U.size)
    nu = rng.normal(scale=0.1, size=L.nnu)
    x = system.consistent_state(
        [0.01, -0.02, 0.5], [0.1, -0.2, 0.3], U[L.U["contact1"]], U[L.U["contact2"]], nu
    )
    q = x[L.x["q"]]
    qd = np.array(system.S1(q, x[L.x["U"]])) @ x[L.x["nu"]]
    poses, twists = [], []
    for b in ("arm1", "object", "arm2"):
        s = L.q[b]
        phi = q[s][3:]
        poses.append((q[s][:3], _rot(phi)))
        twists.append((qd[s][:3], world_twist_rates(phi, qd[s][3:])))
    guess = x.copy()
    guess[L.x["U"]] += 0.01  # start the Newton fit away from the answer
    xr, fits = StateReader(system).state(poses, twists, guess)
    assert np.max(np.abs(xr - x)) < 1e-9
    assert max(abs(f.gap) for f in fits) < 1e-12


def test_scene_is_the_model(centering):
    """MuJoCo's bodies carry casroll's masses and inertias (scaled when asked)."""
    system, task, _, _ = centering
    X = system.layout.x
    loci = {
        "effector1": task.x0[None, X["U1"]],
        "object": np.vstack([task.x0[X["U2"]], task.x0[X["U4"]]]),
        "effector2": task.x0[None, X["U3"]],
    }
    from casroll.crosscheck.scene import ContactSettings

    model, _, _ = build_model(system, loci, ContactSettings(friction=0.5), PlantModel(0.9, 2.0))
    ob = system.obj_body
    i = model.body("object").id
    assert model.body_mass[i] == pytest.approx(0.9 * ob.mass, rel=1e-12)
    assert np.allclose(
        np.sort(model.body_inertia[i]), 0.9 * np.sort(np.linalg.eigvalsh(ob.inertia))
    )
    e = model.body("effector1").id
    assert model.body_mass[e] == pytest.approx(system.arm1.body.mass, rel=1e-12)
    assert np.allclose(model.pair_friction[:, :3], [[1.0, 1.0, 0.1]] * 2)
    assert list(model.pair_dim) == [4, 4]
    assert np.allclose(model.opt.gravity, system.gravity)


def test_centering_tracks_casroll_within_targets(centering_exact):
    run, cmp = centering_exact
    assert run.lost is None
    assert cmp["ok"], cmp["checks"]
    # Measured (0.3 s, default settings): object 1.7 um, loci 0.14 mm, fn 1.3 %, slip 11 um.
    assert cmp["object_position_mm"] < 0.01
    assert max(cmp["loci_mm"]) < 0.3
    assert max(cmp["normal_force_rel"]) < 0.02
    assert max(cmp["slip_distance_mm"]) < 0.03
    # the run is saved like others: the SimResult loads, the contact log names its units
    assert run.result.meta["contacts"]["steps_lost"] == [0, 0]


def test_grasp_adaptation_tracks_casroll_within_targets():
    system = paper_system()
    task = grasp_adaptation_task(system)
    tracker = Tracker(system, task.output)
    ref = casroll_loop(tracker, task.x0, task.reference, T, 1000.0, compiled=False)
    run = _run(tracker, task)
    cmp = compare_loops(system, run, ref)
    assert cmp["ok"], cmp["checks"]
    # Measured: object 1.5 um, loci 0.05 mm, fn 0.04 %, slip 8 um.
    assert cmp["object_position_mm"] < 0.01
    assert max(cmp["loci_mm"]) < 0.1
    assert max(cmp["normal_force_rel"]) < 0.002


def test_no_slip_with_ten_times_the_friction(centering, centering_exact):
    """With 10x the model's friction MuJoCo's contacts do not slide: the slip left is the
    soft contact's creep (solref, impratio), the same as at the model's friction -- no
    Coulomb sliding was hidden in it."""
    _, task, tracker, _ = centering
    run = _run(tracker, task, PlantModel(friction_scale=10.0))
    slip = max(run.contacts.summary()["slip_distance_mm"])
    assert run.lost is None
    assert slip < 0.02  # mm over 0.3 s (measured 0.011)
    nominal = max(centering_exact[0].contacts.summary()["slip_distance_mm"])
    assert slip <= nominal * (1 + 1e-6)


def test_slip_measure_sees_too_little_friction(centering, centering_exact):
    """The measure is not blind: at 0.3x the model's friction the contacts slide (slip
    speed more than 10x that of the exact plant) and the grasp is lost, named."""
    _, task, tracker, _ = centering
    run = _run(tracker, task, PlantModel(friction_scale=0.3), T=0.05)
    nominal = max(centering_exact[0].contacts.summary()["max_slip_speed_mm_s"])
    assert max(run.contacts.summary()["max_slip_speed_mm_s"]) > 10 * nominal
    assert run.lost is not None and run.lost["contact"] in (1, 2)
    assert f"contact {run.lost['contact']} lost at t =" in run.lost["message"]


def test_mass_error_is_seen(centering, centering_exact):
    """A 10 % lighter object in MuJoCo (the law's model unchanged) moves the reported
    object difference more than 10x above the exact-model figure."""
    system, task, tracker, ref = centering
    exact = centering_exact[1]
    run = _run(tracker, task, PlantModel(object_mass_scale=0.9))
    cmp = compare_loops(system, run, ref)
    assert cmp["object_position_mm"] > 10 * exact["object_position_mm"]
    assert max(cmp["normal_force_rel"]) > 2 * max(exact["normal_force_rel"])
    assert not cmp["ok"]  # measured 3.5 mm against the 0.5 mm target
    assert math.isfinite(cmp["object_position_mm"])


def test_saved_run_loads(tmp_path, centering_exact):
    from casroll.sim.result import SimResult

    run = centering_exact[0]
    paths = run.save(tmp_path)
    back = SimResult.load(paths[0])
    assert np.array_equal(back.x, run.result.x)
    assert back.meta["plant"] == "mujoco"
    with np.load(paths[1]) as d:
        assert np.array_equal(d["slip_speed"], run.contacts.slip_speed)
        assert "slip_distance" in d.files


def test_bad_input_refused(centering):
    _, task, tracker, _ = centering
    with pytest.raises(ValueError, match="object_mass_scale must be a finite number > 0"):
        PlantModel(object_mass_scale=-1)
    with pytest.raises(ValueError, match="whole number of MuJoCo steps"):
        MujocoLoop(tracker, LoopSettings(control_rate=3000.0)).run(task.x0, task.reference, 0.01)
    with pytest.raises(ValueError, match="whole number of control periods"):
        MujocoLoop(tracker).run(task.x0, task.reference, 0.0105)
