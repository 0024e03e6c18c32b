"""The package's layers: every import looks down, no cycles, old module names still work.

The order of the layers is written once, in :data:`casroll._layers.LAYERS`; the check reads
the source files, so it is also run on copies of the tree with a planted fault, which it
must report.
"""

from __future__ import annotations

import importlib
import shutil
from pathlib import Path

import pytest

from casroll import _moved
from casroll._layers import EXEMPT, LAYERS, import_graph, layer_of, violations

ROOT = Path(__file__).resolve().parent.parent


def test_every_import_looks_down_and_no_module_cycle():
    assert violations(ROOT) == []


def test_the_graph_sees_lazy_and_relative_imports():
    edges = {(e.source, e.target) for e in import_graph(ROOT)}
    # a lazy import inside a method (sweep runs -> the planner's Plan)
    assert ("casroll.sweep.runs", "ocp.plan") in edges
    # a relative import inside the planner ("from . import checks")
    assert ("ocp.solve", "ocp.checks") in edges


def test_every_module_is_in_a_layer():
    flat = sorted(p.name for p in (ROOT / "casroll").glob("*.py"))
    assert flat == sorted(Path(e).name for e in EXEMPT if e.count("/") == 1 and "casroll/" in e)
    for name in LAYERS:
        if name != "ocp":
            assert (ROOT / "casroll" / name / "__init__.py").is_file(), name
    assert layer_of("casroll.sim.checks") == "sim"
    assert layer_of("casroll.ocp.solve") == layer_of("ocp.solve") == "ocp"
    assert layer_of("casroll") is None


def _tree(tmp_path: Path) -> Path:
    for d in ("casroll", "ocp"):
        shutil.copytree(ROOT / d, tmp_path / d, ignore=shutil.ignore_patterns("__pycache__"))
    assert violations(tmp_path) == []
    return tmp_path


def _append(path: Path, text: str) -> None:
    path.write_text(path.read_text() + "\n\n" + text + "\n")


def test_a_planted_upward_import_is_reported(tmp_path):
    root = _tree(tmp_path)
    _append(
        root / "casroll/model/geometry.py", "def _f():\n    from casroll.cli.driver import main\n"
    )
    found = violations(root)
    (v,) = [line for line in found if not line.startswith("import cycle")]
    assert "casroll/model/geometry.py" in v and "casroll.cli.driver (cli), a layer above" in v
    # the CLI imports the model, so the planted import closes a cycle too
    assert any("casroll.model.geometry" in line for line in found if "cycle" in line)


def test_a_planted_upward_import_into_the_planner_is_reported(tmp_path):
    root = _tree(tmp_path)
    _append(root / "casroll/sim/result.py", "import casroll.ocp.plan")
    (v,) = violations(root)
    assert "casroll.sim.result (sim) imports ocp.plan (ocp)" in v


def test_a_planted_cycle_is_reported(tmp_path):
    root = _tree(tmp_path)
    _append(root / "casroll/sweep/sampling.py", "def _f():\n    from casroll.sweep import runs\n")
    (v,) = violations(root)
    assert v.startswith("import cycle:") and "casroll.sweep.runs" in v
    assert "casroll.sweep.sampling" in v


def test_a_planted_import_of_the_front_door_is_reported(tmp_path):
    root = _tree(tmp_path)
    _append(root / "casroll/sim/checks.py", "from casroll import paper_system")
    (v,) = violations(root)
    assert "the front door" in v


@pytest.mark.parametrize("old", sorted(_moved.MOVED))
def test_old_module_names_are_the_moved_modules(old):
    new = _moved.MOVED[old]
    assert importlib.import_module(f"casroll.{old}") is importlib.import_module(f"casroll.{new}")


def test_names_of_the_modules_that_became_packages():
    from casroll.arms import JointArm, RigidEffector
    from casroll.cli import exit_status, main
    from casroll.control import OUTPUT_I, Tracker
    from casroll.control.law import Tracker as LawTracker

    assert Tracker is LawTracker and callable(main) and callable(exit_status)
    assert RigidEffector.__module__ == "casroll.model.effector"
    assert JointArm.__module__ == "casroll.arms.joint" and OUTPUT_I is not None
