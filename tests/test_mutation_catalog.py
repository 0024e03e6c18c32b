"""The planted-fault catalogue of ``benchmarks/mutation.py`` still applies to the code.

Each fault replaces one exact code text; when the code is rewritten the text stops
matching and the fault silently stops testing anything (five had, unnoticed, across one
refactor). This keeps the catalogue honest: every fault's text is found exactly once,
in one of its files, and its replacement differs from it. (Whether the suite *catches*
each fault is the mutation runner's job: ``python3 benchmarks/mutation.py``.)
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _mutation():
    spec = importlib.util.spec_from_file_location(
        "casroll_mutation_catalog", REPO / "benchmarks/mutation.py"
    )
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("casroll_mutation_catalog", mod)  # dataclasses look it up
    spec.loader.exec_module(mod)
    return mod


MUT = _mutation()


@pytest.mark.parametrize("fault", MUT.FAULTS, ids=lambda f: f.id)
def test_fault_applies_exactly_once(fault):
    path, why = MUT.locate(REPO, fault)
    assert path is not None, f"fault {fault.id} no longer applies: {why}; re-anchor it"
    assert fault.find != fault.replace
    for test in fault.tests:
        if test.startswith("tests/"):
            assert (REPO / test.split("::")[0]).is_file(), f"{fault.id}: {test} missing"
