"""The MuJoCo cross-check: scene, replay, agreement, divergence and bad input.

The replay test is short (0.3 s of the grasp adaptation at a coarse step) and its
tolerances come from MuJoCo's soft contacts, not from a golden run: a soft constraint with
time constant ``tc`` (critically damped) lags a motion of speed ``v`` by about ``tc v``,
so the object and its contact points may be off by ``tc * v_peak`` (``v_peak`` the
fastest contact-point speed on the object, ~0.2 m/s here: 0.1 mm at tc = 5e-4 s; measured
17 um), and the error must halve with ``tc`` (it is MuJoCo's softness, not a modelling
error). The full 3 s checks are in ``benchmarks/bench_crosscheck.py``.
"""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest
from numpy.testing import assert_allclose

import casroll as cr
from casroll.base.extras import MissingExtraError
from casroll.cli.driver import main
from casroll.control.law import OUTPUT_II, Tracker
from casroll.crosscheck.job import CrosscheckError, crosscheck, crosscheck_job
from casroll.crosscheck.replay import build_scene, hermite5, replay
from casroll.crosscheck.scene import ContactSettings, SceneError, geom_for
from casroll.io.recording import RecordingError, check_model, load_recording
from casroll.model.rigid import rot_rpy
from casroll.scenario.tasks import grasp_adaptation_task
from casroll.sim.simulator import Simulator

mujoco = pytest.importorskip("mujoco")


@pytest.fixture(scope="module")
def run_path(tmp_path_factory):
    """0.4 s of the paper's grasp adaptation, saved as a run file."""
    system = cr.paper_system()
    task = grasp_adaptation_task(system)
    assert task.output is OUTPUT_II
    res = Simulator(Tracker(system, OUTPUT_II), dt=1e-3).run(task.x0, task.reference, 0.4)
    return res.save(tmp_path_factory.mktemp("cc") / "ga.npz")


@pytest.fixture(scope="module")
def system():
    return cr.paper_system()


# ---------------------------------------------------------------------- scene
def test_surfaces_become_verified_primitives_or_meshes_or_are_refused():
    uv = np.array([[1.5, 0.2], [1.7, 0.4]])
    g = geom_for(cr.Sphere(0.1), uv, "the object")
    assert (g.kind, g.size) == ("sphere", (0.1,))
    g = geom_for(cr.Ellipsoid(0.12, 0.1, 0.09), uv, "the object")
    assert g.kind == "ellipsoid" and g.size == (0.12, 0.1, 0.09)
    g = geom_for(cr.Cylinder(0.3), np.array([[0.1, -0.2], [0.2, 0.3]]), "effector 1")
    assert g.kind == "capsule" and g.size[0] == 0.3  # its side is the cylinder
    assert g.pos[2] - g.size[1] < -0.2 and g.pos[2] + g.size[1] > 0.3  # covers the loci
    g = geom_for(cr.Plane(), np.array([[-0.3, 0.0], [0.02, 0.01]]), "effector 1")
    assert g.kind == "box" and g.pos[0] - g.size[0] < -0.3 and abs(g.pos[2] + 0.005) < 1e-15
    # A chart that only carries the name is not trusted: an ellipsoid called "sphere".
    import casadi as ca

    u, v = ca.SX.sym("u"), ca.SX.sym("v")
    fake = cr.Surface(
        ca.vertcat(0.12 * ca.sin(u) * ca.cos(v), 0.1 * ca.sin(u) * ca.sin(v), 0.1 * ca.cos(u)),
        u,
        v,
        "sphere",
        domain=((0.0, np.pi), (-np.inf, np.inf)),
        params={"radius": 0.1},
    )
    g = geom_for(fake, uv, "the object")
    assert g.kind == "mesh"  # convex there: sampled from the chart
    pts = g.vertices
    assert_allclose((pts[:, 0] / 0.12) ** 2 + (pts[:, 1] / 0.1) ** 2 + (pts[:, 2] / 0.1) ** 2, 1)
    # A torus: a mesh on its convex outer side, refused on its saddle-shaped inner side.
    torus = cr.Torus(0.3, 0.1)
    assert geom_for(torus, np.array([[0.0, 0.0], [0.1, 0.1]]), "effector 1").kind == "mesh"
    with pytest.raises(SceneError, match=r"Torus\(R=0\.3, r=0\.1\) \(effector 1\).*not convex"):
        geom_for(torus, np.array([[0.0, np.pi], [0.1, np.pi + 0.1]]), "effector 1")


def test_mjcf_has_casrolls_masses_and_pose_conventions(system, run_path):
    rec = load_recording(run_path)
    xml, geoms, (point, axis) = build_scene(system, rec, ContactSettings())
    assert geoms["object"].kind == "sphere" and np.allclose(
        point, rec.x[0, system.layout.x["U3"]].tolist() + [0]
    )
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    for body, rb in (
        ("object", system.obj_body),
        ("effector1", system.arm1.body),
        ("effector2", system.arm2.body),
    ):
        b = m.body(body)
        assert_allclose(b.mass[0], rb.mass, rtol=1e-12)
        assert_allclose(sorted(b.inertia), sorted(np.linalg.eigvalsh(rb.inertia)), rtol=1e-9)
        assert_allclose(b.ipos, rb.com, atol=1e-15)
    assert_allclose(axis, [0, 0, 1])  # effector 2's free axis: the plate normal
    # Joint coordinates = casroll's [X, yaw, pitch, roll]: poses agree for any q.
    rng = np.random.default_rng(1)
    names = [f"effector1_{a}" for a in ("x", "y", "z", "yaw", "pitch", "roll")]
    adr = [m.joint(n).qposadr[0] for n in names]
    for _ in range(3):
        X, phi = rng.normal(size=3), rng.uniform(-1, 1, 3)
        d.qpos[adr] = np.r_[X, phi[2], phi[1], phi[0]]
        mujoco.mj_kinematics(m, d)
        assert_allclose(d.xpos[m.body("effector1").id], X, atol=1e-14)
        R = np.array(rot_rpy(ca_dm(phi)))
        assert_allclose(d.xmat[m.body("effector1").id].reshape(3, 3), R, atol=1e-14)


def ca_dm(v):
    import casadi as ca

    return ca.DM(v)


def test_quintic_hermite_is_exact_for_quintics():
    t = np.array([0.0, 0.3, 0.7, 1.0])
    c = np.array([0.3, -1.0, 2.0, 0.5, -0.7, 1.1])  # a quintic

    def p(s, k=0):
        return np.polyval(np.polyder(c[::-1], k) if k else c[::-1], s)

    s = np.linspace(0, 1, 23)
    y, yd, ydd = hermite5(t, p(t)[:, None], p(t, 1)[:, None], p(t, 2)[:, None], s)
    assert_allclose(y.ravel(), p(s), atol=1e-12)
    assert_allclose(yd.ravel(), p(s, 1), atol=1e-10)
    assert_allclose(ydd.ravel(), p(s, 2), atol=1e-9)


# ---------------------------------------------------------------------- replay
def test_replay_agrees_within_the_soft_contact_bound_and_converges(system, run_path):
    rec = load_recording(run_path).head(0.3)
    errs = []
    for dt, tc in ((2.5e-4, 5e-4), (1.25e-4, 2.5e-4)):
        rp, cmp = crosscheck(system, rec, ContactSettings(dt=dt, time_constant=tc))
        m = cmp.summary["metrics"]
        assert cmp.summary["status"] == "agrees", cmp.summary["verdict"]
        assert rp.found.all()
        # The object's speed plus the contacts' rolling speed (U1' on a plane, in m/s).
        X = system.layout.x
        v_obj, v_u1 = rec.x[:, X["X2d"]], rec.x[:, X["U1d"]]
        v_peak = np.linalg.norm(v_obj, axis=1).max() + np.linalg.norm(v_u1, axis=1).max()
        bound = tc * v_peak
        pos = m["object_position_error_mm"]["max"] * 1e-3
        assert pos < bound, (pos, bound)
        between = m["object_position_error_between_samples_mm"]["max"] * 1e-3
        assert rp.t_between.size == rec.t.size - 1 and between < bound, (between, bound)
        assert cmp.summary["checks"]["object_position"]["value"] == pytest.approx(
            1e3 * max(pos, between), rel=1e-12
        )
        assert m["contact_loci_error_mm"]["all"]["max"] * 1e-3 < bound + 1e-6
        assert m["normal_force_error_rel"]["all"]["max"] < 2 * tc / 0.5  # tc vs 0.5 s moves
        assert max(m["creep_mm"]) * 1e-3 < bound
        errs.append(pos)
    assert 0.3 < errs[1] / errs[0] < 0.7  # halves with tc: MuJoCo's softness


def test_a_diverging_mujoco_run_is_reported_with_time_and_quantity(system, run_path, tmp_path):
    """With a tenth of the friction the ball slides out of the grasp in MuJoCo."""
    rec = load_recording(run_path)
    rp = replay(system, rec, ContactSettings(dt=2.5e-4, friction=0.05))
    assert rp.diverged is not None
    assert rp.diverged["quantity"] == "object position error"
    assert rp.diverged["value"] > rp.diverged["limit"]
    assert 0 < rp.diverged["t"] < rec.T
    assert rp.diverged["message"].startswith(f"MuJoCo diverged at t = {rp.diverged['t']:.4g} s")
    from casroll.scenario.config import load_config

    cfg = load_config(overrides=["crosscheck.friction=0.05", "crosscheck.dt=2.5e-4"])
    with pytest.raises(CrosscheckError, match=r"MuJoCo diverged at t = .* object position"):
        crosscheck_job(cfg, run_path, tmp_path)
    summary = json.loads((tmp_path / "crosscheck_summary.json").read_text())
    assert summary["status"] == "diverged" and "agrees" not in summary["verdict"]
    assert summary["recording"]["samples_replayed"] < summary["recording"]["samples"]


# ---------------------------------------------------------------------- bad input
def test_a_run_of_another_model_is_refused(run_path, tmp_path):
    rec = load_recording(run_path)
    with pytest.raises(RecordingError, match=r"another model.*0\.01 m contact gap"):
        check_model(rec, cr.paper_system(radius=0.11))
    with pytest.raises(RecordingError, match=r"another model.*masses"):
        check_model(rec, cr.paper_system(object_mass=2.2))
    out = tmp_path / "cc"
    rc = main(["crosscheck", str(run_path), "--set", "model.object_mass=3.0", "--out", str(out)])
    assert rc == 2 and not out.exists()
    bad = tmp_path / "x.npz"
    bad.write_text("not a zip")
    assert main(["crosscheck", str(bad), "--out", str(out), "-q"]) == 2 and not out.exists()


def test_a_missing_extra_names_the_install_command(run_path, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco -> ImportError
    from casroll.crosscheck.replay import require_mujoco

    with pytest.raises(MissingExtraError, match=r"pip install 'casroll\[mujoco\]'"):
        require_mujoco()
    out = tmp_path / "cc"
    assert main(["crosscheck", str(run_path), "--out", str(out)]) == 2
    assert not out.exists()
    assert "install'casroll[mujoco]'" in "".join(capsys.readouterr().err.split())


def test_cli_crosscheck_writes_the_report(run_path, tmp_path):
    out = tmp_path / "cc"
    rc = main(["crosscheck", str(run_path), "--set", "crosscheck.T=0.2", "--out", str(out), "-q"])
    assert rc == 0
    s = json.loads((out / "crosscheck_summary.json").read_text())
    assert s["status"] == "agrees" and s["recording"]["T_s"] == pytest.approx(0.2)
    for f in s["files"]:
        assert (out / f).is_file()
    assert mujoco.MjModel.from_xml_path(str(out / "crosscheck_scene.xml")).nbody == 5


# ---------------------------------------------------------------------- tampered copies
def _copy_with_forces(system, rec, tau, path):
    """``rec`` with arm inputs ``tau`` and the contact forces the model gives for them
    (``TwoArmSystem.contact_forces``), so that the file passes the model check; no model
    recorded (judged by its numbers)."""
    lam = np.array(system.contact_forces.map(rec.t.size)(rec.x.T, tau.T)[0]).T
    np.savez(path, t=rec.t, x=rec.x, tau=tau, lam=lam)
    return path


@pytest.fixture(scope="module")
def tampered(system, run_path, tmp_path_factory):
    """Copies of 0.2 s of the grasp adaptation: the object's mass x0.9 / x1.1 (the run made
    with that mass, forces recomputed under the configured model) and arm 2's normal
    force x0.9 / x1.1 (the same motion, forces recomputed)."""
    d = tmp_path_factory.mktemp("tampered")
    out = {}
    for s in (0.9, 1.1):
        other = cr.paper_system(object_mass=s * system.obj_body.mass)
        task = grasp_adaptation_task(other)
        res = Simulator(Tracker(other, OUTPUT_II), dt=1e-3).run(task.x0, task.reference, 0.2)
        rec = load_recording(res.save(d / f"m{s}.npz"))
        out[f"mass x{s}"] = _copy_with_forces(system, rec, rec.tau, d / f"mass{s}.npz")
    rec = load_recording(run_path).head(0.2)
    L = system.layout
    K = rec.t.size
    R3 = np.array(system.effector_poses.map(K)(rec.x[:, L.x["q"]].T)[3]).T.reshape(K, 3, 3)
    n3 = R3.transpose(0, 2, 1)[:, :, 2]  # effector 2's plate normal, world
    ia = np.arange(L.tau.size)[L.tau["arm2_force"]]
    for s in (0.9, 1.1):
        tau = rec.tau.copy()
        fn = np.einsum("ki,ki->k", tau[:, ia], n3)
        tau[:, ia] += (s - 1) * fn[:, None] * n3
        out[f"arm 2 normal force x{s}"] = _copy_with_forces(system, rec, tau, d / f"fn{s}.npz")
    return out


def test_a_clean_run_follows_from_its_forces(system, run_path):
    """The object's recorded acceleration (finite differences of the recorded rates)
    against F/m of the recorded forces: finite-difference error only, 60x below the
    tolerance; the same for the effectors away from their first sample."""
    from casroll.crosscheck.motion import MOTION_TOL, motion_mismatch, motion_residuals

    rec = load_recording(run_path)
    assert motion_mismatch(system, rec) is None
    res = motion_residuals(system, rec)
    assert np.abs(res["object"]).max() < MOTION_TOL * 9.81 / 20
    # gravity alone would be 9.81 m/s^2 off: the check sees forces, not just their balance
    assert np.abs(res["arm2"][5:-5, :3]).max() < 0.02


@pytest.mark.parametrize(
    "name", ["mass x0.9", "mass x1.1", "arm 2 normal force x0.9", "arm 2 normal force x1.1"]
)
def test_a_copy_whose_motion_does_not_follow_from_its_forces_is_refused(
    system, tampered, name, tmp_path
):
    """Each copy passes the model check (its forces are the model's for its states and arm
    inputs) and was reported as agreeing before; now it is refused (exit 2, no folder)
    saying its motion does not follow from its forces, by far more than the tolerance."""
    from casroll.crosscheck.motion import MOTION_TOL, motion_residuals

    path = tampered[name]
    rec = load_recording(path)
    check_model(rec, system)  # the old check lets it through
    err = np.linalg.norm(motion_residuals(system, rec)["object"][:, :3], axis=1).max()
    assert err > 20 * MOTION_TOL * 9.81, err
    with pytest.raises(RecordingError, match=r"motion does not follow from its forces"):
        crosscheck(system, rec, ContactSettings(dt=2.5e-4))
    out = tmp_path / "cc"
    assert main(["crosscheck", str(path), "--out", str(out), "-q"]) == 2
    assert not out.exists()
