"""The export's conversions and units, on a run where every body turns.

``tests/test_export.py`` checks the round trip and the columns against each other on the
centering task, whose object never turns (at zero roll-pitch-yaw the RPY rate and the
angular velocity coincide, and the torques are not compared with anything). Here the
object is driven through a turn of (0.15, -0.1, 0.25) rad in roll, pitch and yaw while it
rises and its contacts roll, and:

* each column's unit is the one ``docs/export.md``'s table gives it (the table is parsed);
* the converted columns equal the run's arrays converted here with our own closed forms:
  ``omega = W(Phi) Phi'`` with ``W = [Rz Ry e_x, Rz e_y, e_z]`` (the object's ``Phi'`` is
  in the state; the effectors' from central differences of their angles), the world
  torque ``M`` from ``tau_rpy = W^T M``;
* the power balance of the whole system: the arms' power from the exported wrench and
  twist, ``sum_k F_k . v_k + M_k . omega_k``, equals the rate of the three bodies'
  energy (kinetic + potential) built from the exported poses and twists and the JSON's
  masses -- the rolling contacts do no work. Integrated (trapezoid) it matches the energy
  change to 1e-4 of the work done (measured 1.3e-5), pointwise to 1e-3 of the peak
  power (central differences at 1 ms, measured 5e-5); the power from the run's
  generalised forces times its coordinates' rates agrees too.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

import casroll as cr
from casroll.control.law import OUTPUT_I, Tracker
from casroll.control.references import Quintic
from casroll.io.export import export, read_csv
from casroll.io.recording import load_recording
from casroll.scenario.tasks import centering_task
from casroll.sim.simulator import Simulator

DOC = Path(__file__).resolve().parent.parent / "docs" / "export.md"
#: The exported body of each block of ``q`` (the object is checked on its own).
BODIES = {"effector1": "arm1", "object": "object", "effector2": "arm2"}
TURN = np.array([0.15, -0.1, 0.25])


@pytest.fixture(scope="module")
def turning(tmp_path_factory):
    """(system, result, columns, json document) of 0.4 s, sampled every 1 ms."""
    system = cr.paper_system()
    L = system.layout
    x0 = centering_task(system).x0
    y0 = np.concatenate([x0[L.x["X2"]], np.zeros(3), [0.04, -0.03], [-0.03, 0.04]])
    y1 = np.concatenate([x0[L.x["X2"]] + [0.01, 0.0, 0.02], TURN, np.zeros(4)])
    ref = Quintic.make(y0, y1, 0.0, np.array([0.3] * 6 + [0.0] * 4))
    res = Simulator(Tracker(system, OUTPUT_I), dt=1e-3).run(x0, ref, 0.4, every=1)
    assert np.allclose(res.x[-1, L.x["Phi2"]], TURN, atol=1e-3)  # the object did turn
    folder = tmp_path_factory.mktemp("export2")
    csv_path, json_path = export(system, load_recording(res.save(folder / "turn.npz")), folder)
    return system, res, read_csv(csv_path), json.loads(json_path.read_text())


# ---------------------------------------------------------------- closed forms
def _rz(a):
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], 1)


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], 1)


def _W(phi):
    """(K, 3, 3): omega = W Phi' for R = Rz(yaw) Ry(pitch) Rx(roll)."""
    Rz, Ry = _rz(phi[:, 2]), _ry(phi[:, 1])
    ex, ey, ez = np.eye(3)
    return np.stack(
        [np.einsum("kij,kjl,l->ki", Rz, Ry, ex), Rz @ ey, np.broadcast_to(ez, (len(phi), 3))], 2
    )


def _vec(c, name, axes="xyz"):
    return np.stack([c[f"{name}.{a}"] for a in axes], 1)


def _quat_R(c, body):
    x, y, z, w = _vec(c, f"{body}.orientation", ("qx", "qy", "qz", "qw")).T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        1,
    )


def _doc_units() -> list[tuple[re.Pattern, str]]:
    """``(column pattern, unit)`` of each row of docs/export.md's column table."""
    out = []
    for line in DOC.read_text().splitlines():
        m = re.match(r"\| `([^`]+)` \| ([^|]+) \|", line)
        if not m:
            continue
        pat = re.escape(m[1])
        pat = pat.replace(r"\{0\.\.5\}", r"(?P<i>[0-5])").replace(r"\{1\.\.6\}", "[1-6]")
        pat = re.sub(r"\\\{([^}]*)\\\}", lambda g: "(" + g[1].replace(",", "|") + ")", pat)
        pat = re.sub(r"^B\\.", r"(effector1|object|effector2)\\.", pat)
        pat = re.sub(r"^(arm|contact)k", r"\1[12]", pat)
        out.append((re.compile(pat + "$"), m[2].strip()))
    return out


def test_every_column_has_the_unit_the_docs_give(turning):
    _, _, c, doc = turning
    table = _doc_units()
    assert len(table) >= 20
    units = c["_units"]
    assert [col["unit"] for col in doc["columns"]] == [units[col["name"]] for col in doc["columns"]]
    for name, unit in units.items():
        hits = [(p.match(name), u) for p, u in table if p.match(name)]
        assert len(hits) == 1, (name, [u for _, u in hits])
        m, want = hits[0]
        if want == "N, N m":  # the rigid effector's tau: force, then the RPY torque
            want = "N" if int(m["i"]) < 3 else "N m"
        assert unit == want, (name, unit, want)


def test_converted_columns_equal_the_runs_arrays_converted_independently(turning):
    system, res, c, _ = turning
    L = system.layout
    x, tau, t = res.x, res.tau, res.t
    K = t.size
    assert np.array_equal(c["t"], t)
    # The object's twist: X2' and Phi2' are in the state.
    assert np.abs(_vec(c, "object.linear_velocity") - x[:, L.x["X2d"]]).max() < 1e-13
    w_obj = np.einsum("kij,kj->ki", _W(x[:, L.x["Phi2"]]), x[:, L.x["Phi2d"]])
    assert np.abs(_vec(c, "object.angular_velocity") - w_obj).max() < 1e-12
    assert np.abs(w_obj).max() > 0.5  # a real turn, not W(0) = I
    for k, body in ((1, "effector1"), (2, "effector2")):
        pose = x[:, L.x[BODIES[body]]]  # [origin (3), roll-pitch-yaw (3)]
        # Effector twist from central differences of the state's pose (O(h^2)).
        pose_d = np.gradient(pose, t, axis=0)
        w = np.einsum("kij,kj->ki", _W(pose[:, 3:]), pose_d[:, 3:])
        scale = np.abs(w).max()
        assert np.abs(_vec(c, f"{body}.angular_velocity") - w)[2:-2].max() < 1e-3 * scale
        v = _vec(c, f"{body}.linear_velocity")
        assert np.abs(v - pose_d[:, :3])[2:-2].max() < 1e-3 * np.abs(v).max()
        # The wrench: force as it is, torque from tau_rpy = W^T M.
        t6 = tau[:, L.tau[f"arm{k}"]]
        assert np.array_equal(_vec(c, f"arm{k}.force"), t6[:, :3])
        M = _vec(c, f"arm{k}.torque")
        back = np.einsum("kji,kj->ki", _W(pose[:, 3:]), M)
        assert np.abs(back - t6[:, 3:]).max() < 1e-12 * (1 + np.abs(t6[:, 3:]).max())
        assert np.abs(M - t6[:, 3:]).max() > 1e-2 * np.abs(M).max()  # W != I here
        rpy = _vec(c, f"{body}.rpy", ("roll", "pitch", "yaw"))
        assert np.array_equal(rpy, pose[:, 3:])
    assert K == 401


def _energy(c, doc, system):
    """Kinetic + potential energy of the three bodies from the exported columns."""
    g = np.array(doc["conventions"]["gravity_m_s2"])
    obj = system.obj_body
    assert doc["model"]["object_mass_kg"] == obj.mass
    assert np.array_equal(doc["model"]["object_inertia_kg_m2"], obj.inertia)
    bodies = (
        ("effector1", system.arm1.body),
        ("object", obj),
        ("effector2", system.arm2.body),
    )
    E = 0.0
    for b, rb in bodies:
        R = _quat_R(c, b)
        com = np.einsum("kij,j->ki", R, np.array(rb.com))
        w = _vec(c, f"{b}.angular_velocity")
        vc = _vec(c, f"{b}.linear_velocity") + np.cross(w, com)
        I = np.einsum("kij,jl,kml->kim", R, np.array(rb.inertia), R)
        E = E + 0.5 * rb.mass * np.sum(vc**2, 1) + 0.5 * np.einsum("ki,kij,kj->k", w, I, w)
        E = E - rb.mass * (_vec(c, f"{b}.position") + com) @ g
    return E


def test_power_of_the_arms_is_the_rate_of_the_systems_energy(turning):
    system, res, c, doc = turning
    t = c["t"]
    P = sum(
        np.sum(_vec(c, f"arm{k}.force") * _vec(c, f"{b}.linear_velocity"), 1)
        + np.sum(_vec(c, f"arm{k}.torque") * _vec(c, f"{b}.angular_velocity"), 1)
        for k, b in ((1, "effector1"), (2, "effector2"))
    )
    E = _energy(c, doc, system)
    work = np.concatenate([[0.0], np.cumsum(0.5 * (P[1:] + P[:-1]) * np.diff(t))])
    assert abs(work[-1]) > 0.5  # J: the arms do work (lifting and turning)
    assert np.abs(work - (E - E[0])).max() < 1e-4 * np.abs(work).max()
    dE = np.gradient(E, t)
    assert np.abs(dE - P)[2:-2].max() < 1e-3 * np.abs(P).max()
    # The same power from the run's generalised forces and its coordinates' rates.
    L = system.layout
    qd = np.gradient(res.x[:, L.x["q"]], res.t, axis=0)
    Pg = sum(np.sum(res.tau[:, L.tau[arm]] * qd[:, L.q[arm]], 1) for arm in ("arm1", "arm2"))
    assert np.abs(Pg - P)[2:-2].max() < 1e-3 * np.abs(P).max()
    assert math.isfinite(float(P.sum()))
