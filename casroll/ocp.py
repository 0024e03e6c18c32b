"""``casroll.ocp``: the planner (optimal contact trajectories) under casroll's own name.

The planner's source is the top-level ``ocp/`` folder, installed next to ``casroll/``
(editable or not). ``import ocp`` works as before, but ``ocp`` is a generic name: a file
``ocp.py`` next to a user's script (or in the folder ``python3 -m casroll`` runs in) comes
first on ``sys.path`` and is imported instead. ``import casroll.ocp`` cannot be shadowed
that way -- this module loads the package from the folder beside casroll's own files --
and casroll's CLI and jobs import only ``casroll.ocp``. Inside the planner every import of
its own modules is relative, and both names share one set of module objects
(``ocp.Plan is casroll.ocp.Plan``; see ``ocp/_alias.py``).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # for type checkers and IDEs: the planner's names (never run)
    from ocp import *  # noqa: F403


def _load() -> None:
    folder = Path(__file__).resolve().parent.parent / "ocp"
    init = folder / "__init__.py"
    if not init.is_file():
        raise ImportError(
            f"casroll.ocp: the planner package is missing (expected {folder}); "
            f"reinstall casroll (python3 -m pip install casroll)"
        )
    spec = importlib.util.spec_from_file_location(
        __name__, init, submodule_search_locations=[str(folder)]
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules[__name__] = module  # the import system returns this one
    try:
        spec.loader.exec_module(module)
    except BaseException:
        sys.modules.pop(__name__, None)
        raise


_load()
