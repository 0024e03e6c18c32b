"""Trust, second round, hostile input on this wave's additions (scenes from files, the
MuJoCo loop, the estimator): one test per class that was silent, unclear or crashed before
its fix (``docs/bad_input.md``, "Round two, this wave's additions")."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from casroll.arms.urdf import URDFArm, URDFError, data_file


def _ur5_copy(tmp_path: Path, edit) -> Path:
    path = tmp_path / "ur5_edited.urdf"
    path.write_text(edit(data_file("ur5_robot.urdf").read_text()))
    return path


# ------------------------------------------------------- a URDF that names a link twice
def _second_upper_arm(text: str) -> str:
    """A second <link name="upper_arm_link"> with another mass, after the first: a name
    lookup kept the last one, so the arm silently carried 1 kg instead of the first's."""
    copy = (
        '  <link name="upper_arm_link"><inertial><mass value="1.0"/>'
        '<origin xyz="0 0 0.28" rpy="0 0 0"/>'
        '<inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.01"/>'
        "</inertial></link>\n"
    )
    return text.replace("</robot>", copy + "</robot>")


def _second_elbow_joint(text: str) -> str:
    start = text.index('<joint name="elbow_joint"')
    end = text.index("</joint>", start) + len("</joint>")
    dup = text[start:end].replace('<child link="forearm_link"/>', '<child link="extra"/>')
    return text.replace("</robot>", '<link name="extra"/>\n' + dup + "\n</robot>")


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (_second_upper_arm, r"1 link name\(s\) declared more than once: 'upper_arm_link'"),
        (_second_elbow_joint, r"1 joint name\(s\) declared more than once: 'elbow_joint'"),
    ],
)
def test_urdf_name_declared_twice_is_refused(tmp_path, edit, match):
    path = _ur5_copy(tmp_path, edit)
    with pytest.raises(URDFError, match=match) as err:
        URDFArm(path, "tool0").n  # noqa: B018 (parses the chain)
    assert "\n" not in str(err.value)
    assert re.search(r"must be unique", str(err.value))
