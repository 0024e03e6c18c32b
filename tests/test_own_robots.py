"""Your own robots (issue 26): identity by content, dropped links, scenes from files."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("adam")

from casroll.arms import scenes
from casroll.arms.urdf import URDFArm, data_file
from casroll.model.identity import model_definition, model_hash
from casroll.model.system import paper_system
from ocp.plan import Plan, PlanModelError

UR5 = data_file("ur5_robot.urdf").read_text()


def _ur5_pair_from(urdf: Path):
    """``scenes.ur5_pair()`` with arm 1 read from ``urdf`` (same base, payload, offset)."""
    a1 = URDFArm(
        urdf,
        tip="tool0",
        root="base_link",
        base_position=(0.0, scenes.UR5_BASE_Y, scenes.UR5_BASE_Z),
        base_rpy=(0.0, 0.0, math.pi / 2),
        payload=scenes.plate(1.0),
        effector_xyz=(0.0, 0.0, scenes.PLATE_THICKNESS),
        home=scenes.UR5_HOME,
        name="ur5_1",
    )
    return paper_system(name="ur5", arm1=a1, arm2=scenes.ur5(-1))


def _plan_for(system) -> Plan:
    """A plan that records ``system`` as its model, as ``ocp.problem`` writes it."""
    e = np.zeros(0)
    meta = {"problem": {"model": model_definition(system), "model_hash": model_hash(system)}}
    return Plan(e, e, e, e, e, e, e, e, e, e, meta=meta)


# ---------------------------------------------------------------- 1. identity by content


def test_editing_a_mass_in_place_changes_the_hash_and_the_plan_is_refused(tmp_path):
    f = tmp_path / "ur5.urdf"
    f.write_text(UR5)
    before = _ur5_pair_from(f)
    assert model_hash(before) == model_hash(scenes.ur5_pair())  # the path is not identity
    plan = _plan_for(before)
    plan.check_model(before)  # the same model passes
    assert 'value="8.393"' in UR5
    f.write_text(UR5.replace('value="8.393"', 'value="25"'))  # upper_arm_link's mass
    after = _ur5_pair_from(f)
    assert model_hash(after) != model_hash(before)
    with pytest.raises(PlanModelError) as err:
        plan.check_model(after)
    msg = str(err.value)
    assert "arm1.links.upper_arm_link.mass: 8.393 (plan) != 25.0 (this model)" in msg
    assert "chain_sha256" not in msg  # the changed entry is named, not only the hash


@pytest.mark.parametrize(
    "old, new, named",
    [
        (
            '<origin rpy="0.0 0.0 0.0" xyz="0.0 0.0 0.089159"/>',
            '<origin rpy="0.0 0.0 0.0" xyz="0.0 0.0 0.09"/>',
            "arm1.joints.shoulder_pan_joint.origin",
        ),
        ('<axis xyz="0 0 1"/>', '<axis xyz="0 0 -1"/>', "arm1.joints.shoulder_pan_joint.axis"),
        ('upper="6.28318530718"', 'upper="3.0"', "arm1.joints.shoulder_pan_joint.limit"),
    ],
)
def test_editing_an_origin_axis_or_limit_is_named(tmp_path, old, new, named):
    assert UR5.count(old) >= 1, old
    f = tmp_path / "ur5.urdf"
    f.write_text(UR5.replace(old, new, 1))
    changes = _plan_for(scenes.ur5_pair()).model_changes(_ur5_pair_from(f))
    assert changes and all(c.startswith(named) for c in changes), changes


def test_a_reformatted_equal_file_has_the_same_hash(tmp_path):
    # Comments, indentation, attribute order, number spelling: the same chain.
    text = UR5.replace("<robot", "<!-- my copy -->\n<robot", 1).replace("  ", "\t")
    text = text.replace('value="8.393"', 'value="8.3930e0"')
    text = text.replace('<axis xyz="0 0 1"/>', '<axis xyz="0.0   0.0  1.000"/>')
    f = tmp_path / "elsewhere" / "reformatted.urdf"
    f.parent.mkdir()
    f.write_text(text)
    assert text != UR5
    assert model_hash(_ur5_pair_from(f)) == model_hash(scenes.ur5_pair())
    assert _ur5_pair_from(f).arm1.definition() == scenes.ur5_pair().arm1.definition()


def test_the_repr_carries_the_chain_hash(tmp_path):
    """The compiled-code cache keys on ``repr(arm)``: an edited file is another key."""
    f = tmp_path / "ur5.urdf"
    f.write_text(UR5.replace('value="8.393"', 'value="25"'))
    a, b = _ur5_pair_from(f).arm1, scenes.ur5(+1)
    assert "chain_sha256=" in repr(a)
    assert repr(a).split("chain_sha256=")[1] != repr(b).split("chain_sha256=")[1]


def test_a_zero_axis_is_refused_by_name(tmp_path):
    f = tmp_path / "ur5.urdf"
    f.write_text(UR5.replace('<axis xyz="0 0 1"/>', '<axis xyz="0 0 0"/>', 1))
    with pytest.raises(ValueError, match=r"joint 'shoulder_pan_joint' has the zero <axis"):
        _ur5_pair_from(f)


# ---------------------------------------------------------------- 2. dropped links


def test_links_off_the_chain_with_mass_are_named_once(tmp_path, caplog):
    f = tmp_path / "panda.urdf"  # a fresh copy: reported once for this model
    f.write_text(data_file("panda.urdf").read_text())
    caplog.set_level(logging.WARNING, logger="casroll.arms.urdf_chain")
    for _ in range(2):
        URDFArm(f, tip="panda_link8", root="panda_link0", payload=scenes.plate(1.0), name="p")
    hits = [r for r in caplog.records if "off the chain" in r.getMessage()]
    assert len(hits) == 1
    msg = hits[0].getMessage()
    for part in ("panda_hand (0.73 kg)", "panda_leftfinger (0.015 kg)", "0.76 kg in all"):
        assert part in msg
    assert "panda_link8" in msg and "payload" in msg


def test_no_warning_when_nothing_with_mass_is_dropped(tmp_path, caplog):
    f = tmp_path / "ur5.urdf"  # ur5's off-chain links (ee_link, base, world) are massless
    f.write_text(UR5)
    caplog.set_level(logging.WARNING, logger="casroll.arms.urdf_chain")
    _ur5_pair_from(f)
    assert not [r for r in caplog.records if "off the chain" in r.getMessage()]
