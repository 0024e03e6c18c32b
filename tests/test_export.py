"""CSV/JSON export: read back without casroll, checked against the run and against physics.

The CSV is read with the ``csv`` module only and the JSON with ``json``: what a hardware
pipeline or a ROS node would do. Checks: the round trip is exact (``%.17g``); the CSV and
the JSON agree; every column has a unit; and the exported quantities are consistent with
one another independently of casroll (quaternion = RPY matrix, the contact point reached
from the effector's pose equals the one reached from the object's, velocities are the
time derivatives of the positions).
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

import casroll as cr
from casroll.cli.driver import main
from casroll.control.law import OUTPUT_I, Tracker
from casroll.io.export import export, read_csv
from casroll.io.recording import load_recording
from casroll.scenario.tasks import centering_task
from casroll.sim.simulator import Simulator


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    system = cr.paper_system()
    task = centering_task(system)
    res = Simulator(Tracker(system, OUTPUT_I), dt=1e-3).run(task.x0, task.reference, 0.5, every=2)
    folder = tmp_path_factory.mktemp("export")
    run = res.save(folder / "centering.npz")
    csv_path, json_path = export(system, load_recording(run), folder)
    return res, csv_path, json_path


def _plain_csv(path):
    """Read the CSV like a user without casroll: names, units, float columns."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    names = [h[: h.rindex(" [")] for h in header]
    units = {n: h[h.rindex(" [") + 2 : -1] for n, h in zip(names, header, strict=True)}
    data = np.array([[float(v) for v in r] for r in rows[1:]])
    return {n: data[:, j] for j, n in enumerate(names)}, units


def _quat_to_R(q):
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _rpy_to_R(r, p, y):
    cr_, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rx = np.array([[1, 0, 0], [0, cr_, -sr], [0, sr, cr_]])
    return Rz @ Ry @ Rx


def test_round_trip_is_exact_and_csv_equals_json(exported):
    res, csv_path, json_path = exported
    d, units = _plain_csv(csv_path)
    doc = json.loads(json_path.read_text())
    assert doc["format"] == "casroll-export" and doc["version"] == 1
    assert [c["name"] for c in doc["columns"]] == list(d)
    for c in doc["columns"]:
        assert c["unit"] == units[c["name"]] and c["unit"]
        assert np.array_equal(np.array(doc["data"][c["name"]]), d[c["name"]])
    # Bit for bit what the run holds.
    assert np.array_equal(d["t"], res.t)
    for b, o in (("effector1", 0), ("object", 6), ("effector2", 12)):
        P = np.stack([d[f"{b}.position.{c}"] for c in "xyz"], 1)
        assert np.array_equal(P, res.x[:, o : o + 3])
        rpy = np.stack([d[f"{b}.rpy.{c}"] for c in ("roll", "pitch", "yaw")], 1)
        assert np.array_equal(rpy, res.x[:, o + 3 : o + 6])
    for k in (1, 2):
        lam = np.stack([d[f"contact{k}.force.{c}"] for c in ("Fx", "Fy", "Fz", "Mz")], 1)
        assert np.array_equal(lam, res.lam[:, 4 * k - 4 : 4 * k])
        assert np.array_equal(d[f"contact{k}.normal_force"], -res.lam[:, 4 * k - 2])
        o = 18 + 5 * (k - 1)
        U = [d[f"contact{k}.effector.u"], d[f"contact{k}.effector.v"]]
        U += [d[f"contact{k}.object.u"], d[f"contact{k}.object.v"], d[f"contact{k}.psi"]]
        assert np.array_equal(np.stack(U, 1), res.x[:, o : o + 5])
        tau = np.stack([d[f"arm{k}.tau.{i}"] for i in range(6)], 1)
        assert np.array_equal(tau, res.tau[:, 6 * k - 6 : 6 * k])
    back = read_csv(csv_path)  # casroll's own reader gives the same
    assert back["_units"] == units
    assert all(np.array_equal(back[n], d[n]) for n in d)


def test_exported_quantities_are_consistent_with_each_other(exported):
    _res, csv_path, _ = exported
    _check_consistent(csv_path, object_mass=2.0)


@pytest.fixture(scope="module")
def exported_puma(tmp_path_factory):
    """A run of two PUMA-like joint-space arms: their coordinates are joint angles, so the
    effector frames must come from the arms' kinematics (they were read as poses)."""
    import math

    from casroll.arms.joint import JointArm

    arm1 = JointArm.puma_like((0.0, 0.6, 0.3), (0.0, 0.0, -math.pi / 2), wrist_flip=True, name="a1")
    arm2 = JointArm.puma_like((0.0, -0.6, 0.3), (0.0, 0.0, math.pi / 2), wrist_flip=True, name="a2")
    system = cr.TwoArmSystem(
        cr.Plane(), cr.Sphere(0.1), cr.Plane(), cr.RigidBody.solid_sphere(2.0, 0.1), arm1, arm2
    )
    task = centering_task(system)
    res = Simulator(Tracker(system, OUTPUT_I), dt=1e-3).run(task.x0, task.reference, 0.3, every=2)
    folder = tmp_path_factory.mktemp("export_puma")
    csv_path, _ = export(system, load_recording(res.save(folder / "puma.npz")), folder)
    return system, res, csv_path


def test_joint_arm_runs_export_their_effector_frames_and_joint_angles(exported_puma):
    system, res, csv_path = exported_puma
    d, units = _plain_csv(csv_path)
    L = system.layout
    for k in (1, 2):
        theta = res.x[:, L.x[f"arm{k}"]]
        for i in range(theta.shape[1]):
            assert np.array_equal(d[f"arm{k}.joint.{i + 1}"], theta[:, i])
            assert units[f"arm{k}.joint.{i + 1}"] == "rad"
    _check_consistent(csv_path, object_mass=2.0)


def _check_consistent(csv_path, object_mass):
    d, _ = _plain_csv(csv_path)
    K = d["t"].size
    for b in ("effector1", "object", "effector2"):
        for k in range(0, K, 17):
            q = [d[f"{b}.orientation.{c}"][k] for c in ("qx", "qy", "qz", "qw")]
            rpy = [d[f"{b}.rpy.{c}"][k] for c in ("roll", "pitch", "yaw")]
            assert_allclose(np.linalg.norm(q), 1, atol=1e-15)
            assert_allclose(_quat_to_R(q), _rpy_to_R(*rpy), atol=1e-14)
        # Linear velocity = d(position)/dt (central differences, O(h^2) ~ 1e-6 here).
        P = np.stack([d[f"{b}.position.{c}"] for c in "xyz"], 1)
        V = np.stack([d[f"{b}.linear_velocity.{c}"] for c in "xyz"], 1)
        dP = np.gradient(P, d["t"], axis=0)
        assert_allclose(dP[2:-2], V[2:-2], atol=2e-4 * max(1.0, np.abs(V).max()))
    # The contact point from each side: effector pose x point_effector = object's.
    for k, eff in ((1, "effector1"), (2, "effector2")):
        for i in range(0, K, 23):
            Re = _quat_to_R([d[f"{eff}.orientation.{c}"][i] for c in ("qx", "qy", "qz", "qw")])
            Ro = _quat_to_R([d[f"object.orientation.{c}"][i] for c in ("qx", "qy", "qz", "qw")])
            pe = np.array([d[f"contact{k}.point_effector.{c}"][i] for c in "xyz"])
            po = np.array([d[f"contact{k}.point_object.{c}"][i] for c in "xyz"])
            Xe = np.array([d[f"{eff}.position.{c}"][i] for c in "xyz"])
            Xo = np.array([d[f"object.position.{c}"][i] for c in "xyz"])
            pw = np.array([d[f"contact{k}.point_world.{c}"][i] for c in "xyz"])
            assert_allclose(Xe + Re @ pe, pw, atol=1e-9)
            assert_allclose(Xo + Ro @ po, pw, atol=1e-12)
            n = np.array([d[f"contact{k}.normal_world.{c}"][i] for c in "xyz"])
            fw = np.array([d[f"contact{k}.force_world.{c}"][i] for c in "xyz"])
            assert_allclose(-fw @ n, d[f"contact{k}.normal_force"][i], rtol=1e-12)
    # The world forces of both arms and gravity accelerate the object (F = m a, a from
    # finite differences of the exported velocity); the effectors' masses do not enter.
    F = sum(np.stack([d[f"contact{k}.force_world.{c}"] for c in "xyz"], 1) for k in (1, 2))
    V = np.stack([d[f"object.linear_velocity.{c}"] for c in "xyz"], 1)
    A = np.gradient(V, d["t"], axis=0)
    assert_allclose((F / object_mass + [0, 0, -9.81])[3:-3], A[3:-3], atol=0.02)


def test_cli_export_and_bad_input(exported, tmp_path):
    _res, csv_path, _ = exported
    run = csv_path.with_suffix(".npz")
    out = tmp_path / "ex"
    assert main(["export", str(run), "--out", str(out), "-q"]) == 0
    assert (out / "centering.csv").read_text() == csv_path.read_text()
    bad = tmp_path / "ex2"
    assert main(["export", str(run), "--set", "model.object_size=[0.12]", "--out", str(bad)]) == 2
    assert not bad.exists()
    assert main(["export", str(tmp_path / "nope.npz"), "--out", str(bad), "-q"]) == 2
