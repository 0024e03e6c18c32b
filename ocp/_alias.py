"""The legacy import name ``ocp``: the same module objects as ``casroll.ocp``.

``import ocp`` runs ``ocp/__init__.py`` under the name ``ocp``; it calls
:func:`alias_legacy_name`, which loads ``casroll.ocp`` and installs a finder that answers
every ``ocp.<module>`` import with the already loaded ``casroll.ocp.<module>``. Without it
each file would be loaded twice, under two names, with two sets of classes (and
``isinstance(plan, Plan)`` failing across them).
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys

__all__ = ["alias_legacy_name"]

LEGACY, CANONICAL = "ocp", "casroll.ocp"


class _Alias(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def find_spec(self, fullname, path=None, target=None):
        if not fullname.startswith(LEGACY + "."):
            return None
        return importlib.util.spec_from_loader(fullname, self)

    def create_module(self, spec):
        real = importlib.import_module(CANONICAL + spec.name[len(LEGACY) :])
        spec.loader_state = real.__spec__
        return real

    def exec_module(self, module):
        # The import system set module.__spec__ to the alias's spec: give it back its own.
        module.__spec__ = module.__spec__.loader_state


def alias_legacy_name() -> None:
    """Make ``ocp`` and ``ocp.*`` the modules of ``casroll.ocp`` (idempotent)."""
    importlib.import_module(CANONICAL)
    if not any(isinstance(f, _Alias) for f in sys.meta_path):
        sys.meta_path.insert(0, _Alias())
