"""The planner compiles its per-interval Functions by default only when they are small
enough (a Panda + UR5 pair's would be 5.5M instructions: gcc did not finish in 8 min);
larger ones run in the VM with a logged message, unless compiling is asked for."""

from __future__ import annotations

import logging
import sys

import pytest

from casroll import paper_system
from ocp import compiled
from ocp.problem import grasp_adaptation_problem
from ocp.solve import GraspPlanner


@pytest.fixture(scope="module")
def problem():
    return grasp_adaptation_problem(paper_system(), N=4)


def test_default_compiles_the_paper_model(problem):
    pl = GraspPlanner(problem, quiet=True)
    assert pl.evaluation == "auto"
    size = sum(f.n_instructions() for f in pl.transcription.blocks.values())
    assert size <= compiled.AUTO_COMPILE_MAX_BLOCK_INSTRUCTIONS
    assert pl.evaluation_used == "compiled"


def test_too_large_runs_in_the_vm_unless_asked(problem, monkeypatch, caplog):
    # the policy lives in ocp.compiled (under the name the planner imported it by)
    comp = sys.modules[GraspPlanner.__module__.rsplit(".", 1)[0] + ".compiled"]
    monkeypatch.setattr(comp, "AUTO_COMPILE_MAX_BLOCK_INSTRUCTIONS", 1000)
    monkeypatch.setattr(logging.getLogger("ocp.compiled"), "propagate", True)
    with caplog.at_level(logging.INFO, logger="ocp.compiled"):
        pl = GraspPlanner(problem)
        assert pl.evaluation_used == "vm (too large to compile)"
    assert any("too large to compile" in r.getMessage() for r in caplog.records)
    assert GraspPlanner(problem, quiet=True, evaluation="compiled").evaluation_used == "compiled"
    with pytest.raises(ValueError, match="evaluation must be one of"):
        GraspPlanner(problem, evaluation="fast")
