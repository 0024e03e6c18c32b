"""The MuJoCo cross-check with joint-space arms (two UR5s from their URDF chain; the
PUMA-like pair and the Panda + UR5 more briefly).

References: MuJoCo's own forward kinematics of the chain it builds against casroll's
(adam's) at recorded states; the arm's wrench on its effector (Newton-Euler of the
effector for the recorded motion and contact force) against a free effector's recorded
input, a second formulation; the replay's object error within MuJoCo's soft-contact bound
``tc * v_peak`` and halving with ``tc`` (MuJoCo's softness, not a modelling error), as for
free effectors (``tests/test_crosscheck.py``); a copy whose forces were tampered with is
refused before anything runs.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import casroll as cr
from casroll.cli.driver import main
from casroll.control.law import OUTPUT_II, Tracker
from casroll.crosscheck import scene as scene_mod
from casroll.crosscheck.job import crosscheck
from casroll.crosscheck.motion import effector_wrench
from casroll.crosscheck.replay import _W_T_inv_times, build_scene
from casroll.crosscheck.scene import ContactSettings, SceneError
from casroll.io.recording import RecordingError, check_model, load_recording
from casroll.scenario.config import build_system, load_config
from casroll.scenario.tasks import grasp_adaptation_task
from casroll.sim.simulator import Simulator

mujoco = pytest.importorskip("mujoco")
pytest.importorskip("adam")

UR5 = ["model.arms=ur5"]


@pytest.fixture(scope="module")
def ur5():
    return build_system(load_config(overrides=UR5))


@pytest.fixture(scope="module")
def ur5_run(tmp_path_factory):
    """0.2 s of the centering task with two UR5s (casroll simulate, the SX VM)."""
    from casroll.cli.jobs import simulate_task

    cfg = load_config(overrides=[*UR5, "simulate.T=0.2", "simulate.compiled=no"])
    out = tmp_path_factory.mktemp("ur5")
    simulate_task(cfg, "centering", out, figures=False, animation=False)
    return out / "centering.npz"


def test_mujocos_chain_has_casrolls_forward_kinematics(ur5, ur5_run):
    """The arm bodies built from the URDF chain: MuJoCo's kinematics of the recorded joint
    angles put both effector frames where casroll's FK does (every 10th sample)."""
    rec = load_recording(ur5_run)
    xml, _, _ = build_scene(ur5, rec, ContactSettings())
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    Q = ur5.layout.q
    worst = 0.0
    for j in range(0, rec.t.size, 10):
        q = rec.x[j, ur5.layout.x["q"]]
        for k, arm in enumerate(ur5.arms, start=1):
            for name, th in zip(arm.joint_names, q[Q[f"arm{k}"]], strict=True):
                data.qpos[model.joint(f"arm{k}_{name}").qposadr[0]] = th
        mujoco.mj_kinematics(model, data)
        p1, R1, p3, R3 = (np.array(a, float) for a in ur5.effector_poses(q))
        for k, (p, R) in enumerate(((p1, R1), (p3, R3)), start=1):
            b = model.body(f"effector{k}").id
            worst = max(worst, np.abs(data.xpos[b] - p.ravel()).max())
            worst = max(worst, np.abs(data.xmat[b].reshape(3, 3) - R).max())
    assert worst < 1e-10, worst
    assert model.njnt == 1 + 12 + 2  # object, 2 x 6 arm joints, effector 2's free pair
    assert np.isclose(model.body("effector2").mass[0], ur5.arm2.payload.mass)


def test_a_chain_built_wrong_is_refused(ur5, ur5_run, monkeypatch):
    """The replay checks the chain before it runs: with the joint origins' rotations
    dropped it is refused, naming the arm."""
    rec = load_recording(ur5_run).head(0.02)
    monkeypatch.setattr(scene_mod, "_quat", lambda rpy: np.array([1.0, 0.0, 0.0, 0.0]))
    with pytest.raises(SceneError, match=r"MuJoCo chain of arm 1 puts effector 1 .* away"):
        crosscheck(ur5, rec, ContactSettings())


#: An effector body with products of inertia and an off-axis centre of mass: the paper's
#: square plate is symmetric about its normal, so there the inertia's frame cannot matter.
ASYMMETRIC = cr.model.rigid.RigidBody(
    1.0,
    ((0.004, 0.0006, -0.0004), (0.0006, 0.0025, 0.0003), (-0.0004, 0.0003, 0.0062)),
    (0.004, -0.003, -0.005),
)


@pytest.mark.parametrize("bodies", ["paper", "asymmetric"])
def test_the_arms_wrench_on_its_effector_is_a_free_effectors_input(tmp_path, bodies):
    """For free effectors the wrench from the effector's Newton-Euler equations (recorded
    motion and contact force) is the recorded input tau (force; RPY torque as a world
    torque about the centre of mass): to the finite-difference error of the recorded
    accelerations (0.17 % of the peak force; without gravity it would be off by
    m g = 9.81 N; the torque to 0.16-0.20 % of its peak). The paper's plates, and an
    asymmetric effector body (its inertia in body axes instead of world axes moves the
    torque by 13 % of its peak; for the plates, symmetric about their normal, not at all)."""
    kw = {} if bodies == "paper" else {"effector1_body": ASYMMETRIC, "effector2_body": ASYMMETRIC}
    system = cr.paper_system(**kw, name=f"wrench_{bodies}")
    task = grasp_adaptation_task(system)
    res = Simulator(Tracker(system, OUTPUT_II), dt=1e-3).run(task.x0, task.reference, 0.3)
    rec = load_recording(res.save(tmp_path / "ga.npz"))
    L = system.layout
    for k in (1, 2):
        arm = system.arms[k - 1]
        w = effector_wrench(system, rec, k, arm.body)
        F = rec.tau[:, L.tau[f"arm{k}_force"]]
        pose = rec.x[:, L.x[f"arm{k}"]]
        origin = pose[:, cr.model.layout.ARM_POSE.indices(("x", "y", "z"))]
        phi = pose[:, cr.model.layout.ARM_POSE.indices(("roll", "pitch", "yaw"))]
        torque = _W_T_inv_times(phi, rec.tau[:, L.tau[f"arm{k}_torque"]])
        torque_com = torque - np.cross(w["com"] - origin, F)
        assert np.abs(w["force"] - F).max() < 2e-3 * np.abs(F).max()
        assert np.abs(w["force"] - F)[5:-5].max() < 0.02  # away from the ends
        # measured 0.16 % (paper) and 0.20 % (asymmetric) of the peak torque
        assert np.abs(w["torque"] - torque_com).max() < 2.5e-3 * np.abs(torque_com).max()


def test_replay_agrees_within_the_soft_contact_bound_and_converges(ur5, ur5_run):
    rec = load_recording(ur5_run)
    X = ur5.layout.x
    v_peak = np.linalg.norm(rec.x[:, X["X2d"]], axis=1).max()
    v_peak += np.linalg.norm(rec.x[:, X["U1d"]], axis=1).max()
    errs = []
    for dt, tc in ((2e-4, 1e-3), (1e-4, 5e-4)):
        rp, cmp = crosscheck(ur5, rec, ContactSettings(dt=dt, time_constant=tc))
        m = cmp.summary["metrics"]
        assert cmp.summary["status"] == "agrees", cmp.summary["verdict"]
        assert rp.found[1:].all()  # at t = 0 the bodies only touch: a contact may be missing
        bound = tc * v_peak
        pos = m["object_position_error_mm"]["max"] * 1e-3
        assert pos < bound, (pos, bound)
        assert m["object_position_error_between_samples_mm"]["max"] * 1e-3 < bound
        assert m["contact_loci_error_mm"]["all"]["max"] * 1e-3 < bound + 1e-6
        assert m["normal_force_error_rel"]["all"]["max"] < 2 * tc / 0.5
        assert m["effector2_normal_deviation_mm"]["max"] * 1e-3 < bound
        errs.append(pos)
    assert 0.3 < errs[1] / errs[0] < 0.7  # halves with tc: MuJoCo's softness


@pytest.fixture(scope="module")
def tampered(ur5, ur5_run, tmp_path_factory):
    """A copy whose arm 2 pushes 10 % harder along effector 2's normal: joint torques
    ``tau2 + J2^T [0.1 fn n3; 0]``, contact forces recomputed for them (so the file passes
    the model check), the same motion; no model recorded."""
    rec = load_recording(ur5_run)
    L = ur5.layout
    K = rec.t.size
    q = rec.x[:, L.x["q"]]
    th = q[:, L.q["arm2"]]
    J = np.array(ur5.arm2.jacobian.map(K)(th.T)).reshape(6, K, -1).transpose(1, 0, 2)
    R3 = np.array(ur5.effector_poses.map(K)(q.T)[3]).T.reshape(K, 3, 3)
    n3 = R3.transpose(0, 2, 1)[:, :, 2]  # effector 2's plate normal, world
    fn = -rec.lam[:, L.lam.index("F2z")]
    wrench = np.zeros((K, 6))
    wrench[:, cr.model.layout.TWIST["v"]] = 0.1 * fn[:, None] * n3
    tau = rec.tau.copy()
    tau[:, L.tau["arm2"]] += np.einsum("kji,kj->ki", J, wrench)
    lam = np.array(ur5.contact_forces.map(K)(rec.x.T, tau.T)[0]).T
    path = tmp_path_factory.mktemp("tampered") / "fn1.1.npz"
    np.savez(path, t=rec.t, x=rec.x, tau=tau, lam=lam)
    return path


def test_a_tampered_copy_is_refused(ur5, tampered, tmp_path):
    rec = load_recording(tampered)
    check_model(rec, ur5)  # passes the model check: its forces are the model's
    with pytest.raises(RecordingError, match="motion does not follow from its forces"):
        crosscheck(ur5, rec, ContactSettings())
    out = tmp_path / "cc"
    assert main(["crosscheck", str(tampered), "--set", UR5[0], "--out", str(out), "-q"]) == 2
    assert not out.exists()


def test_cli_crosscheck_of_a_ur5_run(ur5_run, tmp_path):
    out = tmp_path / "cc"
    args = ["crosscheck", str(ur5_run), "--set", UR5[0], "--set", "crosscheck.T=0.1"]
    assert main([*args, "--out", str(out), "-q"]) == 0
    s = json.loads((out / "crosscheck_summary.json").read_text())
    assert s["status"] == "agrees" and s["recording"]["T_s"] == pytest.approx(0.1)
    model = mujoco.MjModel.from_xml_path(str(out / "crosscheck_scene.xml"))
    assert model.joint("arm2_wrist_3_joint").type == mujoco.mjtJoint.mjJNT_HINGE


@pytest.mark.parametrize("arms", ["puma", "panda"])
def test_other_joint_arms_replay_within_the_soft_contact_bound(arms, tmp_path):
    """The PUMA-like pair (its chain from JointArm.to_urdf, link 6 the effector body) and
    the Panda + UR5 (a 7-joint arm: its recording is longer than the 6-joint layout):
    0.1 s of centering, MuJoCo's chain checked against casroll's FK, the object within
    ``tc v_peak``. A recording of other arms is refused naming the sizes."""
    from casroll.cli.jobs import simulate_task

    over = [f"model.arms={arms}", "simulate.T=0.1", "simulate.compiled=no"]
    cfg = load_config(overrides=over)
    simulate_task(cfg, "centering", tmp_path, figures=False, animation=False)
    path = tmp_path / "centering.npz"
    rec = load_recording(path)
    system = build_system(cfg)
    settings = ContactSettings()
    _, cmp = crosscheck(system, rec, settings)
    assert cmp.summary["status"] == "agrees", cmp.summary["verdict"]
    X = system.layout.x
    v_peak = np.linalg.norm(rec.x[:, X["X2d"]], axis=1).max()
    v_peak += np.linalg.norm(rec.x[:, X["U1d"]], axis=1).max()
    pos = cmp.summary["metrics"]["object_position_error_mm"]["max"] * 1e-3
    assert pos < settings.time_constant * v_peak
    if arms == "panda":
        out = tmp_path / "cc"
        assert main(["crosscheck", str(path), "--out", str(out), "-q"]) == 2  # free arms
        assert not out.exists()
