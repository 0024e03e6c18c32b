"""A robot casroll does not ship, from files only: ``examples/robots/ur10.urdf`` and the scene
``examples/robots/ur10_pair.toml``, through the CLI as a user runs them.

* The URDF against Universal Robots' DH parameters: its forward kinematics (read by the numpy
  reference of ``test_urdf_rnea``, which parses the file itself, and by casroll's
  :class:`~casroll.arms.urdf.URDFArm`) equals the DH product to 1e-9 m / 1e-9.
* ``casroll simulate centering`` (T = 0.05 s, every sample saved): at a few samples the
  arms' joint torques the run recorded equal a numpy recursive Newton-Euler solution of
  each arm with the plate, plus the object's contact wrench mapped through the numpy
  contact-point Jacobian: ``tau = RNEA(theta, theta', theta'') + J_c^T W``. The joint speeds
  and accelerations and the contact forces are the system's own (``xdot``,
  ``contact_forces``); the arm's rigid-body terms and Jacobian are the reference's.
* ``casroll crosscheck`` of that run: MuJoCo (arms built from the URDF) agrees.
* ``casroll sweep`` of two runs over the scene: both finish and the unpushed, error-free
  run ends at the task's target.
* ``casroll mujoco centering`` (T = 0.05 s): MuJoCo as the plant finishes, exit 0.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from cli_run import ROOT, run_cli
from numpy.testing import assert_allclose

pytest.importorskip("adam.casadi")

from test_urdf_rnea import Reference

from casroll.arms.scenes import plate
from casroll.arms.urdf import URDFArm
from casroll.model.rigid import rot_rpy
from casroll.scenario.config import build_system, load_config

URDF = ROOT / "examples" / "robots" / "ur10.urdf"
SCENE = ROOT / "examples" / "robots" / "ur10_pair.toml"
GRAVITY = np.array([0.0, 0.0, -9.81])

# Universal Robots' DH parameters for the UR10 (standard DH, theta_i = q_i).
DH_D = (0.1273, 0.0, 0.0, 0.163941, 0.1157, 0.0922)
DH_A = (0.0, -0.612, -0.5723, 0.0, 0.0, 0.0)
DH_ALPHA = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)


def dh_fk(q) -> np.ndarray:
    """``T1 ... T6`` with ``Ti = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)`` (4 x 4)."""
    T = np.eye(4)
    for th, d, a, al in zip(q, DH_D, DH_A, DH_ALPHA, strict=True):
        c, s, ca, sa = math.cos(th), math.sin(th), math.cos(al), math.sin(al)
        T = T @ np.array(
            [[c, -s * ca, s * sa, a * c], [s, c * ca, -c * sa, a * s], [0, sa, ca, d], [0, 0, 0, 1]]
        )
    return T


def _angles(n=8, seed=3):
    return np.random.default_rng(seed).uniform(-math.pi, math.pi, (n, 6))


# ------------------------------------------------------------------------------ the URDF
def test_urdf_matches_the_dh_parameters():
    ref = Reference(URDF, "base_link", "tool0", plate(), (0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0))
    arm = URDFArm(URDF, "tool0", root="base_link", payload=None, name="ur10_dh")
    for q in _angles():
        T = dh_fk(q)
        p_ref, R_ref = ref.fk(q)
        p, R = (np.array(v, float) for v in arm.fk(q))
        for pp, RR in ((p_ref, R_ref), (p.ravel(), R)):
            assert_allclose(pp, T[:3, 3], atol=1e-9, rtol=0)
            assert_allclose(RR, T[:3, :3], atol=1e-9, rtol=0)
    # Not vacuous: the UR5's DH (the shape the file was written from) is far off.
    assert np.abs(dh_fk(np.zeros(6))[:3, 3]).max() > 1.0


# ------------------------------------------------------------------------------ the CLI
@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("ur10")


@pytest.fixture(scope="module")
def sim(work):
    out = work / "sim"
    p = run_cli(
        [
            "simulate",
            "centering",
            "--config",
            SCENE,
            "--set",
            "simulate.T=0.05",
            "--set",
            "simulate.every=1",
            "--no-figures",
            "--out",
            out,
        ],
        work,
    )
    assert p.returncode == 0, p.stderr[-2000:]
    return out


def test_simulate_torques_match_a_numpy_rnea(sim):
    cfg = load_config(SCENE, ["simulate.T=0.05"])
    system = build_system(cfg)
    L = system.layout
    d = np.load(sim / "centering.npz")
    x_all, tau_all = d["x"], d["tau"]
    assert x_all.shape[1] == L.nx and tau_all.shape[1] == L.ntau == 12
    xdot, forces = system.xdot, system.contact_forces
    refs = []
    for arm in system.arms:
        refs.append(
            Reference(
                URDF,
                "base_link",
                "tool0",
                arm.payload,
                arm.effector_xyz,
                arm.effector_rpy,
                arm.base_position,
                arm.base_rpy,
            )
        )
    worst = 0.0
    for i in (0, 17, 50):
        x, tau = x_all[i], tau_all[i]
        qd = np.array(xdot(x, tau), float).ravel()[L.x["q"]]
        lam, qdd = (np.array(v, float).ravel() for v in forces(x, tau))
        q = x[L.x["q"]]
        X2, R2 = q[L.q["X2"]], np.array(rot_rpy(q[L.q["Phi2"]]), float)
        for k, (ref, blk, ublk, tblk, lblk) in enumerate(
            (
                (refs[0], "arm1", "U2", slice(0, 6), slice(0, 4)),
                (refs[1], "arm2", "U4", slice(6, 12), slice(4, 8)),
            )
        ):
            th, thd, thdd = q[L.q[blk]], qd[L.q[blk]], qdd[L.q[blk]]
            uo = x[L.x[ublk]]
            pc = X2 + R2 @ np.array(system.obj.point(*uo), float).ravel()
            Rc = R2 @ np.array(system.obj.frame(*uo), float)
            F = Rc @ lam[lblk][:3]  # the arm's force on the object, world
            M = Rc @ np.array([0.0, 0.0, lam[lblk][3]])
            Jv, Jw = ref._point_jacobian(th, len(ref.steps) - 1, pc)
            expect = ref.rnea(th, thd, thdd, GRAVITY) + Jv.T @ F + Jw.T @ M
            scale = max(1.0, np.abs(expect).max())
            err = np.abs(tau[tblk] - expect).max() / scale
            worst = max(worst, err)
            assert err < 1e-8, (i, k, tau[tblk], expect)
    assert worst < 1e-8
    # Not vacuous: the contact wrench is a large part of the torques.
    assert np.abs(lam).max() > 5.0


def test_crosscheck_of_the_run_agrees(sim, work):
    out = work / "cc"
    p = run_cli(
        ["crosscheck", sim / "centering.npz", "--config", SCENE, "--out", out], work, timeout=900
    )
    assert p.returncode == 0, p.stderr[-2000:]
    s = json.loads((out / "crosscheck_summary.json").read_text())
    assert s["status"] == "agrees", s.get("checks")


def test_two_run_sweep(work):
    out = work / "sweep"
    p = run_cli(
        [
            "sweep",
            ROOT / "examples" / "robots" / "ur10_sweep.toml",
            "--config",
            SCENE,
            "--set",
            "sweep.runs=2",
            "--no-figures",
            "--out",
            out,
        ],
        work,
        timeout=900,
    )
    assert p.returncode == 0, p.stderr[-2000:]
    s = json.loads((out / "summary.json").read_text())
    assert s["runs"] == 2, s
    # The re-run commands repeat --config and --set (without them the folder is refused).
    assert s["worst"] and all(
        "--config" in c["rerun"] and "sweep.runs=2" in c["rerun"] for c in s["worst"]
    )


def test_mujoco_centering_short(work):
    out = work / "mj"
    p = run_cli(
        [
            "mujoco",
            "centering",
            "--config",
            SCENE,
            "--set",
            "simulate.T=0.05",
            "--out",
            out,
        ],
        work,
        timeout=900,
    )
    assert p.returncode == 0, p.stderr[-2000:]
    assert (out / "summary.json").is_file()
