"""Joint-space arms in MuJoCo's loop: MuJoCo's own dynamics of the arms built from casroll's
chains (URDF or closed form) against casroll's (adam's CRBA and RNEA, the PUMA-like arm's
Lagrangian), and a short closed loop of two UR5s against casroll's own loop."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

mj = pytest.importorskip("mujoco")

from casroll.arms import scenes  # noqa: E402
from casroll.control.law import Tracker  # noqa: E402
from casroll.crosscheck.scene import SceneError  # noqa: E402
from casroll.model.system import paper_system  # noqa: E402
from casroll.mujoco.compare import (  # noqa: E402
    JOINT_ARM_TARGETS,
    casroll_loop,
    compare_loops,
    loop_targets,
)
from casroll.mujoco.loop import MujocoLoop, loop_contact_settings  # noqa: E402
from casroll.mujoco.run import check_scene  # noqa: E402
from casroll.mujoco.scene import START_GAP, PlantDrive, arm_chain, build_model  # noqa: E402
from casroll.mujoco.state import StateReader  # noqa: E402
from casroll.scenario.tasks import centering_task, grasp_adaptation_task  # noqa: E402


def _loci(system, x0):
    X = system.layout.x
    return {
        "effector1": np.vstack([x0[X["U1"]]]),
        "object": np.vstack([x0[X["U2"]], x0[X["U4"]]]),
        "effector2": np.vstack([x0[X["U3"]]]),
    }


def _num(v) -> np.ndarray:
    return np.array(ca.evalf(ca.DM(v)) if isinstance(v, ca.SX) else v, float)


@pytest.fixture(scope="module", params=["ur5", "puma", "panda"])
def plant(request):
    """(system, task, model, data, drive) for the arms of ``model.arms``."""
    system = scenes.arms_system(request.param)
    task = centering_task(system)
    model, _, _ = build_model(system, _loci(system, task.x0), loop_contact_settings(0.5))
    return system, task, model, mj.MjData(model), PlantDrive(model, system)


def _states(system, task, n=3):
    """The task's start, with joint rates drawn at random (the arms' own rates: the
    object's state is irrelevant to the arm blocks of M and the bias)."""
    rng = np.random.default_rng(7)
    out = []
    for _ in range(n):
        x = task.x0.copy()
        x[system.layout.x["nu"]] = 0.5 * rng.standard_normal(system.layout.nnu)
        out.append(x)
    return out


def test_the_chain_is_the_arm(plant):
    """Every hinge of the model is one of the arm's coordinates, in their order, with a
    torque motor, and no joint limit, damping, armature or friction."""
    system, _, model, _, _ = plant
    assert model.nu == system.layout.ntau
    for k, arm in enumerate(system.arms):
        chain = arm_chain(arm, k + 1)
        assert len(chain.joints) == arm.n
        for name in chain.joints:
            j = model.joint(f"arm{k + 1}_{name}")
            assert j.type[0] == mj.mjtJoint.mjJNT_HINGE
            assert not model.jnt_limited[j.id]
            assert np.all(model.dof_damping[j.dofadr] == 0)
            assert np.all(model.dof_armature[j.dofadr] == 0)
            assert np.all(model.dof_frictionloss[j.dofadr] == 0)
            a = model.actuator(f"arm{k + 1}_{name}")
            assert a.trnid[0] == j.id and a.gear[0] == 1.0 and not model.actuator_ctrllimited[a.id]
    # the arms' total masses (links + plate) are MuJoCo's subtree masses
    for k, arm in enumerate(system.arms):
        root = model.body(f"arm{k + 1}_{arm_chain(arm, k + 1).links[0].name}").id
        if hasattr(arm, "total_mass"):  # the PUMA-like arm (link 6 carries the plate)
            want = arm.total_mass
        else:  # adam's total mass of the reduced chain (with the plate payload)
            want = float(arm._model((0.0, 0.0, 0.0)).get_total_mass())
        assert model.body_subtreemass[root] == pytest.approx(want, rel=1e-12)


def test_mass_matrix_bias_and_kinematics_agree_with_casroll(plant):
    """M (mj_fullM), the bias (qfrc_bias = C theta' + G), the effector frame (MuJoCo's FK)
    and its Jacobian (mj_jacBody) against casroll's arm at three states."""
    system, task, model, data, drive = plant
    M = np.zeros((model.nv, model.nv))
    for x in _states(system, task):
        drive.set_state(mj, data, x)
        mj.mj_forward(model, data)
        mj.mj_fullM(model, data, M)
        for i, arm in ((0, system.arm1), (2, system.arm2)):
            qa, va = drive.hinges[i]
            th, thd = data.qpos[qa], data.qvel[va]
            Mc, V, G = (_num(a) for a in arm.terms(ca.DM(th), ca.DM(thd), system.gravity))
            scale = np.abs(Mc).max()
            assert np.abs(M[np.ix_(va, va)] - Mc).max() <= 1e-9 * scale
            h = (V + G).ravel()
            assert np.abs(data.qfrc_bias[va] - h).max() <= 1e-9 * np.abs(h).max()
            # the arm's block is decoupled from the rest (a tree of its own)
            others = np.setdiff1d(np.arange(model.nv), va)
            assert np.all(M[np.ix_(va, others)] == 0)
            p, R = (_num(a) for a in arm.effector_pose(ca.DM(th)))
            b = drive.bid[i]
            assert np.abs(data.xpos[b] - p.ravel()).max() <= 1e-12
            assert np.abs(data.xmat[b].reshape(3, 3) - R).max() <= 1e-12
            jp, jr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
            mj.mj_jacBody(model, data, jp, jr, b)
            J = _num(
                arm.jacobian(th) if hasattr(arm, "mass_matrix") else arm.geometric_jacobian(th)
            )
            assert np.abs(np.vstack([jp[:, va], jr[:, va]]) - J).max() <= 1e-12


def test_the_torques_reach_the_joints(plant):
    """The motors apply the law's torques: MuJoCo's joint accelerations for held torques
    (no contact yet) solve casroll's M theta'' + h = tau."""
    system, task, model, data, drive = plant
    L = system.layout
    x = _states(system, task, 1)[0]
    drive.set_state(mj, data, x)
    tau = np.random.default_rng(3).uniform(-5, 5, L.ntau)
    drive.apply(data, tau, x)
    model.opt.disableflags |= int(mj.mjtDisableBit.mjDSBL_CONTACT)
    try:
        mj.mj_forward(model, data)
    finally:
        model.opt.disableflags &= ~int(mj.mjtDisableBit.mjDSBL_CONTACT)
    for i, blk, arm in ((0, "arm1", system.arm1), (2, "arm2", system.arm2)):
        qa, va = drive.hinges[i]
        th, thd = data.qpos[qa], data.qvel[va]
        Mc, V, G = (_num(a) for a in arm.terms(ca.DM(th), ca.DM(thd), system.gravity))
        want = np.linalg.solve(Mc, tau[L.tau[blk]] - (V + G).ravel())
        assert np.abs(data.qacc[va] - want).max() <= 1e-8 * max(1.0, np.abs(want).max())


def test_the_state_read_is_the_start(plant):
    """casroll's state read back from MuJoCo's joints and bodies at the start is ``x0``."""
    system, task, _, data, drive = plant
    x = _states(system, task, 1)[0]
    drive.set_state(mj, data, x)
    poses, twists, joints = drive.read(mj, data)
    xr, fits = StateReader(system).state(poses, twists, x, joints)
    assert np.abs(xr - x).max() <= 1e-9
    assert max(abs(f.gap) for f in fits) <= 1e-12


# ------------------------------------------------------------------ the closed loop
@pytest.fixture(scope="module")
def ur5_loops():
    """Both paper tasks with two UR5s from the shipped URDF, 0.2 s, MuJoCo's true state,
    and casroll's own sampled-data loop of the same tasks (1 kHz)."""
    system = scenes.ur5_pair()
    out = {}
    for make in (centering_task, grasp_adaptation_task):
        task = make(system)
        tracker = Tracker(system, task.output)
        run = MujocoLoop(tracker).run(task.x0, task.reference, 0.2)
        ref = casroll_loop(tracker, task.x0, task.reference, 0.2, 1000.0)
        out[task.name] = (run, ref)
    return system, out


@pytest.mark.parametrize("task", ["centering", "grasp_adaptation"])
def test_two_ur5s_in_mujoco_follow_casroll_s_loop(ur5_loops, task):
    """Within twice the free effectors' targets (object 1 mm, loci 2 mm, normal force 4 %,
    slip 0.2 mm, no contact lost), and MuJoCo is not casroll (the difference is not nil)."""
    system, loops = ur5_loops
    run, ref = loops[task]
    assert loop_targets(system) == JOINT_ARM_TARGETS
    c = compare_loops(system, run, ref)
    assert c["T"] == pytest.approx(0.2)
    assert c["ok"], c["checks"]
    assert c["checks"]["object_position"]["target"] == 1.0
    assert 1e-7 < c["object_position_mm"] < 1.0
    assert max(c["loci_mm"]) < 2.0 and max(c["normal_force_rel"]) < 0.04
    assert 0 < max(c["slip_distance_mm"]) < 0.2 and run.lost is None
    assert run.contacts.found[1:].all()  # MuJoCo holds both contacts at every step
    L = system.layout
    fn = -run.result.lam[:, [L.lam.index("F1z"), L.lam.index("F2z")]]
    assert fn[-1].min() > 1.0  # a squeeze, not a touch
    # the joint torques the plant got are the law's (recorded), finite and moving
    assert np.all(np.isfinite(run.result.tau))
    assert np.ptp(run.result.tau[:, L.tau["arm1"]], axis=0).max() > 1e-3


def test_start_gap_is_no_force(ur5_loops):
    """The pairs' margin equals their gap: MuJoCo reports the start's contacts (FK leaves
    them ~1e-16 m apart) and a contact acts below margin - gap = 0, as without them."""
    system, loops = ur5_loops
    model, _, _ = build_model(
        system, _loci(system, centering_task(system).x0), loop_contact_settings(0.5)
    )
    assert np.all(model.pair_margin == START_GAP) and np.all(model.pair_gap == START_GAP)
    run, _ = loops["centering"]
    assert run.contacts.found[0].all()  # found at the very first step
    assert run.contacts.penetration[-1].min() > 0  # and pressed in since


# ------------------------------------------------------------------ refused
class _Opaque:
    """An arm casroll can simulate (it delegates to a UR5) but whose kinematic tree the
    plant cannot see: neither a free effector nor a URDF or PUMA-like joint arm."""

    def __init__(self, arm) -> None:
        self._arm = arm

    def __getattr__(self, key):
        if key in ("reduced_urdf", "to_urdf", "body"):
            raise AttributeError(key)
        return getattr(self._arm, key)


def test_an_arm_without_a_tree_is_refused_by_name():
    system = paper_system(name="opaque", arm1=_Opaque(scenes.ur5(+1)), arm2=scenes.ur5(-1))
    task = centering_task(scenes.ur5_pair())  # same layout and start (arm 1 delegates)
    with pytest.raises(SceneError, match=r"arm 1 \(_Opaque\) is neither a free effector nor a"):
        check_scene(system, task)


# ------------------------------------------------------------------ the robot's sensing
def test_two_ur5s_with_the_estimator_in_the_loop():
    """The law reads the EKF's estimate from the joint encoders and the tactile pads
    (0.5 mm, 1 ms): the estimate stays within the issue's 0.5 mm / 5 mrad of MuJoCo's
    state, and the loop within the doubled targets of casroll's."""
    from casroll.estimator.ekf import EKFNoise, RollingEKF
    from casroll.mujoco.run import estimation_errors
    from casroll.mujoco.sensors import EstimatorSource, SensorSettings, TactilePads

    system = scenes.ur5_pair()
    task = centering_task(system)
    tracker = Tracker(system, task.output)
    pads = TactilePads(system, loop_contact_settings(1.0).dt, SensorSettings(5e-4, 1e-3, 0))
    ekf = RollingEKF(system, 1e-3, latency=1e-3, noise=EKFNoise(tactile=5e-4))
    source = EstimatorSource(ekf, pads, task.x0)
    run = MujocoLoop(tracker).run(task.x0, task.reference, 0.05, state_source=source)
    assert run.lost is None and run.result.meta["state"] == "estimated"
    L = system.layout
    # the encoders the filter read are MuJoCo's joints: the estimate's arm block follows
    # them, not exactly (measured 29 urad: the default noises weigh the one-period
    # prediction, 0.1 urad, above the encoders, 1 urad, so the estimate carries the
    # rolling model's drift from MuJoCo's motion; the same with the contact conditions
    # at MuJoCo's 1.5 um)
    arms = np.r_[np.arange(L.nx)[L.x["arm1"]], np.arange(L.nx)[L.x["arm2"]]]
    d = np.abs(run.x_law[:, arms] - run.result.x[:, arms])
    assert d[0].max() < 1e-9 and d.max() < 1e-4
    e = estimation_errors(system, run.result.x, run.x_law)
    assert 1e-6 < e["object_position_mm"] < 0.5 and e["object_angle_mrad"] < 5
    assert max(e["contact_points_mm"]) < 0.5
    ref = casroll_loop(tracker, task.x0, task.reference, 0.05, 1000.0)
    c = compare_loops(system, run, ref)
    assert c["ok"], c["checks"]


def test_casroll_mujoco_takes_the_ur5_pair(tmp_path):
    """``casroll mujoco`` with ``model.arms = "ur5"``: runs, and its summary checks the
    doubled targets."""
    import json

    from casroll.cli.driver import main

    out = tmp_path / "run"
    args = ["mujoco", "centering", "--true-state", "--set", "model.arms=ur5"]
    assert main([*args, "--set", "simulate.T=0.02", "--out", str(out), "-q"]) == 0
    s = json.loads((out / "centering_summary.json").read_text())
    checks = s["versus_casroll"]["checks"]
    assert checks["object_position"]["target"] == 1.0 and checks["contact_loci"]["target"] == 2.0
    assert s["versus_casroll"]["ok"] and s["contacts"]["lost"] is None
    assert (out / "centering.npz").is_file() and (out / "centering_casroll.npz").is_file()


def test_rotated_inertials_give_adams_M_and_bias():
    """The shipped arms' inertials carry no rotation; tests/data/seven_dof_offaxis.urdf's
    do (rpy on every link, products of inertia), with rotated joint origins, off-axis hinges
    and a rolled base: the chain MuJoCo builds from it alone (no object, no contact) has
    adam's M and bias C theta' + G at random states, and the effector frame of casroll's FK."""
    from pathlib import Path

    from casroll.arms.urdf import URDFArm
    from casroll.model.rigid import RigidBody
    from casroll.mujoco.scene import _add_chain

    urdf = Path(__file__).resolve().parent / "data" / "seven_dof_offaxis.urdf"
    payload = RigidBody(0.9, ((0.004, 3e-4, -2e-4), (3e-4, 0.005, 1e-4), (-2e-4, 1e-4, 0.006)),
                        (0.01, 0.02, -0.015))  # fmt: skip
    arm = URDFArm(urdf, "flange", root="base", base_position=(0.2, -0.3, 0.4),
                  base_rpy=(0.3, -0.2, 1.1), payload=payload, effector_xyz=(0.01, -0.02, 0.03),
                  effector_rpy=(0.2, 0.1, -0.3), name="offaxis")  # fmt: skip
    spec = mj.MjSpec()
    g = (0.0, 0.0, -9.81)
    spec.option.gravity = np.array(g)
    _add_chain(mj, spec, 1, arm_chain(arm, 1))
    model = spec.compile()
    data = mj.MjData(model)
    assert model.nv == arm.n == 7
    M = np.zeros((model.nv, model.nv))
    rng = np.random.default_rng(5)
    b = model.body("effector1").id
    for _ in range(3):
        th, thd = rng.uniform(-2.5, 2.5, arm.n), rng.normal(size=arm.n)
        data.qpos[:], data.qvel[:] = th, thd
        mj.mj_forward(model, data)
        mj.mj_fullM(model, data, M)
        Mc, V, G = (_num(a) for a in arm.terms(ca.DM(th), ca.DM(thd), g))
        assert np.abs(M - Mc).max() <= 1e-9 * np.abs(Mc).max()
        h = (V + G).ravel()
        assert np.abs(data.qfrc_bias - h).max() <= 1e-9 * np.abs(h).max()
        p, R = (_num(a) for a in arm.effector_pose(ca.DM(th)))
        assert np.abs(data.xpos[b] - p.ravel()).max() <= 1e-12
        assert np.abs(data.xmat[b].reshape(3, 3) - R).max() <= 1e-12
