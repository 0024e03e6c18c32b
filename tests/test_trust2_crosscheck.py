"""The cross-check's comparison reports a planted error at its size, and says so.

One short MuJoCo replay of the grasp adaptation agrees with casroll (errors of ~10 um and
~1e-4 in the normal forces). Copies of that replay then carry a known error -- MuJoCo's
contact forces scaled by 1.2, effector 2 reported 3 mm off, the object reported turned
by 0.05 rad about the vertical or 4 mm off -- and :func:`casroll.crosscheck.report.compare`
must report each at its planted size (the figure within the agreeing replay's own error
of it) and give the verdict "outside targets" naming the quantity. The expected figures
are computed here from the planted change alone (a scaled force is off by the scale, a
shifted frame moves every point in it by the shift, a turned frame moves a point ``p``
by ``|R p - p|``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import casroll as cr
from casroll.control.law import OUTPUT_II, Tracker
from casroll.crosscheck.report import Targets, compare
from casroll.crosscheck.scene import ContactSettings
from casroll.io.recording import load_recording
from casroll.scenario.tasks import grasp_adaptation_task
from casroll.sim.simulator import Simulator

mujoco = pytest.importorskip("mujoco")

SETTINGS = ContactSettings(dt=2.5e-4, time_constant=5e-4)


@pytest.fixture(scope="module")
def agreeing(tmp_path_factory):
    """(system, recording, replay, comparison) of 0.15 s of the grasp adaptation."""
    from casroll.crosscheck.replay import replay

    system = cr.paper_system()
    task = grasp_adaptation_task(system)
    res = Simulator(Tracker(system, OUTPUT_II), dt=1e-3).run(task.x0, task.reference, 0.15)
    rec = load_recording(res.save(tmp_path_factory.mktemp("cc2") / "ga.npz"))
    rp = replay(system, rec, SETTINGS)
    cmp = compare(system, rec, rp, SETTINGS)
    assert cmp.summary["status"] == "agrees", cmp.summary["verdict"]
    assert rp.found.all()
    return system, rec, rp, cmp


def _metric(cmp, *path):
    m = cmp.summary["metrics"]
    for p in path:
        m = m[p]
    return m["max"]


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_scaled_forces_are_reported_at_their_scale(agreeing):
    """MuJoCo's forces and moments x 1.2: the normal-force error is 0.2 (within the
    agreeing replay's 1.2 x its own error), "outside targets: normal_force"; position and
    loci unchanged."""
    system, rec, rp, base = agreeing
    s = 0.2
    bad = dataclasses.replace(rp, force=(1 + s) * rp.force, moment=(1 + s) * rp.moment)
    cmp = compare(system, rec, bad, SETTINGS)
    e0 = _metric(base, "normal_force_error_rel", "all")
    assert e0 < 1e-2
    got = _metric(cmp, "normal_force_error_rel", "all")
    assert abs(got - s) <= (1 + s) * e0 + 1e-12, (got, e0)
    for k in (1, 2):  # each contact separately
        gk = _metric(cmp, "normal_force_error_rel", f"contact{k}")
        assert abs(gk - s) <= (1 + s) * e0 + 1e-12
    assert cmp.summary["status"] == "outside targets"
    assert cmp.summary["verdict"].endswith("beyond the targets: normal_force")
    assert not cmp.summary["checks"]["normal_force"]["ok"]
    assert cmp.summary["checks"]["normal_force"]["value"] == got
    assert _metric(cmp, "object_position_error_mm") == _metric(base, "object_position_error_mm")
    # The tangential forces scale too: their error grows by 0.2 |Ft_mujoco|.
    lam_mj = base.series["lambda_mujoco"]
    ft = np.hypot(lam_mj[:, [0, 4]], lam_mj[:, [1, 5]])
    loaded = np.isfinite(base.series["normal_force_error_rel"])
    want = np.max(np.where(loaded, s * ft, 0.0))
    e_ft = _metric(base, "tangential_force_error_N")
    assert abs(_metric(cmp, "tangential_force_error_N") - want) <= e_ft + 1e-9


def test_an_effector_offset_is_reported_at_its_size(agreeing):
    """Effector 2 reported 3 mm off (along a direction in its plate, world): its loci
    error is 3 mm (within the agreeing replay's loci error), so is the overall loci
    figure; "outside targets: contact_loci"; the object's figures unchanged."""
    system, rec, rp, base = agreeing
    d = 3e-3 * np.array([0.6, 0.0, 0.8])
    eff_pos = rp.eff_pos.copy()
    eff_pos[:, 1] += d
    cmp = compare(system, rec, dataclasses.replace(rp, eff_pos=eff_pos), SETTINGS)
    e0 = _metric(base, "contact_loci_error_mm", "all")
    assert e0 < 0.05
    for key in ("effector2", "all"):
        got = _metric(cmp, "contact_loci_error_mm", key)
        assert abs(got - 3.0) <= e0 + 1e-9, (key, got, e0)
    for key in ("effector1", "object_contact1", "object_contact2"):
        assert _metric(cmp, "contact_loci_error_mm", key) == _metric(
            base, "contact_loci_error_mm", key
        )
    assert cmp.summary["status"] == "outside targets"
    assert cmp.summary["verdict"].endswith("beyond the targets: contact_loci")


def test_a_turned_object_is_reported_at_its_angle(agreeing):
    """The object reported turned by 0.05 rad about the vertical through its centre: the
    orientation error is 50 mrad, the object's loci errors are ``|Rz(-0.05) p - p|`` of
    MuJoCo's contact points ``p`` about the centre (about 5 mm), "outside targets:
    contact_loci"; the position error unchanged."""
    system, rec, rp, base = agreeing
    a = 0.05
    obj_R = np.einsum("ij,kjl->kil", _rz(a), rp.obj_R)
    cmp = compare(system, rec, dataclasses.replace(rp, obj_R=obj_R), SETTINGS)
    ang0 = _metric(base, "object_orientation_error_mrad")
    assert ang0 < 0.5
    assert abs(_metric(cmp, "object_orientation_error_mrad") - 1e3 * a) <= ang0 + 1e-9
    e0 = _metric(base, "contact_loci_error_mm", "all")
    for k in (1, 2):
        p = rp.point[:, k - 1] - rp.obj_pos  # world, about the centre
        moved = np.linalg.norm(np.einsum("ij,kj->ki", _rz(-a), p) - p, axis=1)
        got = _metric(cmp, "contact_loci_error_mm", f"object_contact{k}")
        assert 4.0 < 1e3 * moved.max() < 6.0
        assert abs(got - 1e3 * moved.max()) <= e0 + 1e-9, (k, got, 1e3 * moved.max())
    assert _metric(cmp, "object_position_error_mm") == _metric(base, "object_position_error_mm")
    assert cmp.summary["status"] == "outside targets"
    assert cmp.summary["verdict"].endswith("beyond the targets: contact_loci")


def test_an_object_offset_is_reported_at_its_size(agreeing):
    """The object reported 4 mm off: position error 4 mm, its loci 4 mm off too (the
    contact points stay), effector loci unchanged; outside the position and loci targets
    (a looser loci target, 10 mm, leaves only the position named)."""
    system, rec, rp, base = agreeing
    d = 4e-3 * np.array([0.0, 0.6, -0.8])
    bad = dataclasses.replace(rp, obj_pos=rp.obj_pos + d)
    cmp = compare(system, rec, bad, SETTINGS)
    p0 = _metric(base, "object_position_error_mm")
    e0 = _metric(base, "contact_loci_error_mm", "all")
    assert abs(_metric(cmp, "object_position_error_mm") - 4.0) <= p0 + 1e-9
    for k in (1, 2):
        assert abs(_metric(cmp, "contact_loci_error_mm", f"object_contact{k}") - 4.0) <= e0 + 1e-9
        assert _metric(cmp, "contact_loci_error_mm", f"effector{k}") == _metric(
            base, "contact_loci_error_mm", f"effector{k}"
        )
    assert cmp.summary["status"] == "outside targets"
    assert cmp.summary["verdict"].endswith("beyond the targets: object_position, contact_loci")
    loose = compare(system, rec, bad, SETTINGS, Targets(loci=1e-2))
    assert loose.summary["verdict"].endswith("beyond the targets: object_position")
    # and the agreeing replay passes a target just above its own figure, fails just below
    tight = Targets(position=1e-3 * p0 * 0.999)
    assert compare(system, rec, rp, SETTINGS, tight).summary["status"] == "outside targets"
    ok = Targets(position=1e-3 * p0 * 1.001)
    assert compare(system, rec, rp, SETTINGS, ok).summary["status"] == "agrees"


def test_a_recording_with_effector_1_moved_in_its_plate_is_replayed_3mm_off(agreeing):
    """End to end through MuJoCo: the recording's effector 1 moved 3 mm along its own
    plate (its frame's x axis, world) at every sample. MuJoCo drives it there; the ball
    still touches the plate at the same world point, so the plate point touched is 3 mm
    from the recorded U1: effector 1's loci error is 3 mm (to the agreeing replay's loci
    error plus 1 %: the recorded rates are left as they were), the object's figures stay
    at the agreeing replay's; "outside targets: contact_loci"."""
    from casroll.crosscheck.replay import replay

    system, rec, _, base = agreeing
    x = rec.x.copy()
    Lx = system.layout.x
    R1 = np.stack([_rpy_R(phi) for phi in x[:, Lx.indices(["roll1", "pitch1", "yaw1"])]])
    x[:, Lx.indices(["x1", "y1", "z1"])] += 3e-3 * R1[:, :, 0]
    moved = dataclasses.replace(rec, x=x)
    rp2 = replay(system, moved, SETTINGS)
    cmp = compare(system, moved, rp2, SETTINGS)
    e0 = _metric(base, "contact_loci_error_mm", "all")
    got = _metric(cmp, "contact_loci_error_mm", "effector1")
    assert abs(got - 3.0) <= e0 + 0.03, (got, e0)
    for key in ("object_contact1", "object_contact2", "effector2"):
        assert _metric(cmp, "contact_loci_error_mm", key) <= 2 * e0 + 1e-3, key
    assert (
        _metric(cmp, "object_position_error_mm")
        <= 2 * _metric(base, "object_position_error_mm") + 1e-3
    )
    assert cmp.summary["status"] == "outside targets"
    assert cmp.summary["verdict"].endswith("beyond the targets: contact_loci")


def _rpy_R(phi):
    r, p, y = phi
    cr_, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rx = np.array([[1, 0, 0], [0, cr_, -sr], [0, sr, cr_]])
    return Rz @ Ry @ Rx
