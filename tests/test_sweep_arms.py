"""A sweep with joint-space arms is accepted (issue 26, item 3): it was refused while the
compiled loop modelled the free effectors only (before that it failed mid-sweep with an
internal KeyError for puma and ur5, a slice error for panda). The loop and its numbers:
``tests/test_sweep_joint_arms.py``."""

from __future__ import annotations

import pytest

from casroll.sweep import load_sweep
from casroll.sweep.runs import Setup

SWEEP = {"sweep": {"task": "centering", "runs": 2, "seed": 1}}


@pytest.mark.parametrize("arms", ["ur5", "puma", "panda"])
def test_joint_arms_accepted_and_sized_by_their_layout(arms):
    spec = load_sweep(SWEEP, overrides=[f"model.arms={arms}"])
    assert spec.config["model"]["arms"] == arms
    setup = Setup(spec)
    L = setup.model.layout
    loop = setup.loop  # built symbolically (not compiled): the system's own sizes
    assert (loop.nx, loop.ntau) == (L.nx, L.ntau)
    assert loop.plant.xdot.size1_in(0) == L.nx and loop.plant.xdot.size1_in(1) == L.ntau
    assert load_sweep(SWEEP).config["model"]["arms"] == "free"
