"""The viewer draws URDF arms (casroll.show.arm_geometry): the drawn link poses equal the
arms' forward kinematics, computed independently by adam (every link on the chain) and by
the arm's own chain recursion (the effector frame), at every drawn frame; primitive
visuals and a readable STL mesh become shapes of the right size, other meshes are skipped
with a note."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

pytest.importorskip("adam")
pytest.importorskip("meshcat")

from casroll.arms import scenes
from casroll.arms.urdf import URDFArm
from casroll.arms.urdf_chain import data_file
from casroll.io.recording import Recording
from casroll.scenario.tasks import centering_task
from casroll.show.arm_geometry import _origin, arm_drawing, mesh_bounds
from casroll.show.viewer import scene_commands

FRAMES = 4


def _quat_to_R(q) -> np.ndarray:
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


@pytest.fixture(scope="module")
def ur5():
    system = scenes.ur5_pair()
    x0 = centering_task(system).x0
    L = system.layout
    rng = np.random.default_rng(26)
    x = np.tile(x0, (FRAMES, 1))
    for k in (1, 2):  # joint angles moved per frame (the drawing need not be consistent)
        x[:, L.x[f"arm{k}"]] += 0.3 * rng.standard_normal((FRAMES, L.x.size_of(f"arm{k}")))
    t = np.linspace(0.0, 0.3, FRAMES)
    rec = Recording("run", t, x, np.zeros((FRAMES, L.ntau)), np.zeros((FRAMES, 8)))
    return system, rec, scene_commands(system, rec, frames=FRAMES)


def _tracks(cmds) -> dict[str, dict]:
    anim = next(c for c in cmds if c["type"] == "set_animation")
    out = {}
    for a in anim["animations"]:
        tr = {
            t["name"]: np.array([key["value"] for key in t["keys"]], float)
            for t in a["clip"]["tracks"]
        }
        out[a["path"].split("/casroll/", 1)[1]] = tr
    return out


def test_drawn_link_poses_equal_the_arms_forward_kinematics(ur5):
    system, rec, cmds = ur5
    tracks = _tracks(cmds)
    L = system.layout.x
    for k, arm in enumerate(system.arms, start=1):
        drawing = arm_drawing(arm)
        model = arm._model((0.0, 0.0, 0.0))  # adam, on the arm's reduced URDF
        H = np.eye(4)
        H[:3, :3] = np.array(arm._kindyn[1])
        H[:3, 3] = arm.base_position
        for link in drawing.links:
            tr = tracks[f"arm{k}/{link}"]
            pos, quat = tr[".position"].reshape(-1, 3), tr[".quaternion"].reshape(-1, 4)
            assert pos.shape[0] == FRAMES
            fk = model.forward_kinematics_fun(link)
            for f in range(FRAMES):
                want = np.array(fk(H, rec.x[f, L[f"arm{k}"]]))
                assert_allclose(pos[f], want[:3, 3], atol=1e-6)  # float32 in the file
                assert_allclose(_quat_to_R(quat[f]), want[:3, :3], atol=1e-6)
        # the effector frame (the arm's own recursion) is the tip link times the offset
        tip = drawing.link_poses(rec.x[0, L[f"arm{k}"]])[arm.tip]
        p, R = (np.array(v) for v in arm.fk(rec.x[0, L[f"arm{k}"]]))
        E = tip @ _origin([*arm.effector_xyz, *arm.effector_rpy])
        assert_allclose(E[:3, 3], p.ravel(), atol=1e-12)
        assert_allclose(E[:3, :3], R, atol=1e-12)


def test_the_shipped_ur5_meshes_are_skipped_with_a_note_and_frames_drawn(ur5):
    system, _, cmds = ur5
    d = arm_drawing(system.arm1)
    assert d.shapes == ()  # package:// meshes, not shipped
    assert any("package://" in n for n in d.notes)
    assert any("drawn as its link frames" in n for n in d.notes)
    paths = [c["path"] for c in cmds if c["type"] == "set_object"]
    assert sum(p.endswith("/frame") and "/arm1/" in p for p in paths) == len(d.links)


def _stl(path: Path, tris: np.ndarray) -> None:
    data = bytearray(80) + struct.pack("<I", len(tris))
    for tri in tris:
        data += struct.pack("<12fH", 0, 0, 0, *tri.ravel(), 0)
    path.write_bytes(bytes(data))


def test_primitives_and_a_readable_mesh_become_shapes(tmp_path):
    text = data_file("ur5_robot.urdf").read_text()
    # shoulder: a box, upper arm: a cylinder, forearm: a sphere, wrist 1: a local STL
    repl = {
        "shoulder.dae": '<box size="0.1 0.2 0.3"/>',
        "upperarm.dae": '<cylinder radius="0.05" length="0.4"/>',
        "forearm.dae": '<sphere radius="0.06"/>',
        "wrist1.dae": '<mesh filename="w1.stl" scale="2 2 2"/>',
    }
    out = []
    for line in text.splitlines():
        hit = [v for k, v in repl.items() if k in line and "/visual/" in line]
        out.append(hit[0] if hit else line)
    f = tmp_path / "ur5.urdf"
    f.write_text("\n".join(out))
    tris = np.array(
        [[[0, 0, 0], [0.01, 0, 0], [0, 0.02, 0]], [[0, 0, -0.03], [0, 0, 0], [0, 0, 0]]]
    )
    _stl(tmp_path / "w1.stl", tris)
    lo, hi = mesh_bounds(tmp_path / "w1.stl")
    assert_allclose(lo, [0, 0, -0.03], atol=1e-8) and assert_allclose(
        hi, [0.01, 0.02, 0], atol=1e-8
    )
    arm = URDFArm(f, tip="tool0", name="ur5_test")
    d = arm_drawing(arm)
    kinds = {(s.link, s.kind): s for s in d.shapes}
    assert kinds["shoulder_link", "box"].size == (0.1, 0.2, 0.3)
    assert kinds["upper_arm_link", "cylinder"].size == (0.05, 0.4)
    assert kinds["forearm_link", "sphere"].size == (0.06,)
    w1 = kinds["wrist_1_link", "box"]
    assert_allclose(w1.size, [0.02, 0.04, 0.06], atol=1e-7)  # the STL's bounds, scaled 2x
    assert_allclose(w1.origin[:3, 3], [0.01, 0.02, -0.03], atol=1e-7)  # their centre
    assert any("wrist_2_link" in n and "package://" in n for n in d.notes)
