"""Module names of casroll before its layers became folders, still importable.

casroll's modules moved into subpackages by layer (``casroll.simulate`` is now
:mod:`casroll.sim.simulator`, ``casroll.system`` :mod:`casroll.model.system`, ...). Code
written against the old names keeps working: :func:`install` (run by ``import casroll``)
puts a finder on ``sys.meta_path`` that answers an old name with the *same module object*
as the new one (``casroll.simulate is casroll.sim.simulator``), so classes, module state and
monkeypatching are shared. New code should import the new names; the table below is the
one place that maps them.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys

__all__ = ["MOVED", "install"]

#: old module name -> new one (both under ``casroll.``)
MOVED: dict[str, str] = {
    "animate": "show.animate",
    "arm_report": "show.arm_report",
    "checks": "sim.checks",
    "cli_commands": "cli.commands",
    "config": "scenario.config",
    "contact": "model.contact",
    "defaults": "base.defaults",
    "export": "io.export",
    "extras": "base.extras",
    "files": "base.files",
    "forces": "control.forces",
    "geometry": "model.geometry",
    "identity": "model.identity",
    "jobs": "cli.jobs",
    "jobs_codegen": "cli.codegen",
    "joint_arm": "arms.joint",
    "joint_arm_terms": "arms.joint",
    "layout": "model.layout",
    "panda": "arms.panda",
    "plots": "show.plots",
    "preflight": "control.preflight",
    "progress": "base.progress",
    "recording": "io.recording",
    "references": "control.references",
    "results": "io.folders",
    "rigid": "model.rigid",
    "scenes": "arms.scenes",
    "simresult": "sim.result",
    "simulate": "sim.simulator",
    "solids": "model.solids",
    "squeeze": "control.squeeze",
    "states": "model.states",
    "sweep.plant": "sim.plants",
    "symbolic": "model.symbolic",
    "system": "model.system",
    "system_blocks": "model.system",
    "tasks": "scenario.tasks",
    "urdf_arm": "arms.urdf",
    "urdf_chain": "arms.urdf_chain",
    "viewer": "show.viewer",
}


class _Moved(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def find_spec(self, fullname, path=None, target=None):
        if not fullname.startswith("casroll.") or fullname[8:] not in MOVED:
            return None
        return importlib.util.spec_from_loader(fullname, self)

    def create_module(self, spec):
        real = importlib.import_module("casroll." + MOVED[spec.name[8:]])
        spec.loader_state = real.__spec__
        return real

    def exec_module(self, module):
        # the import system set the module's __spec__ to the old name's: give it its own back
        module.__spec__ = module.__spec__.loader_state


def install() -> None:
    """Make the old module names import the moved modules (idempotent)."""
    if not any(isinstance(f, _Moved) for f in sys.meta_path):
        sys.meta_path.insert(0, _Moved())
