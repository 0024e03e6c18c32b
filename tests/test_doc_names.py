"""Every casroll name the README, the docs and the examples cite still resolves.

After the package became folders by layer, a name a user copies from the documentation must
import: each ``from casroll... import a, b`` statement and each dotted ``casroll.x.y`` (or
``ocp.x``) reference in backticks or code is resolved, module by module and then attribute
by attribute. A name the docs cite that no longer exists fails here with the file it is in.
"""

from __future__ import annotations

import importlib
import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

DOCS = sorted(
    [ROOT / "README.md", ROOT / "generated" / "README.md", *(ROOT / "docs").glob("*.md")]
    + list((ROOT / "examples").rglob("*.py"))
    + list((ROOT / "examples").rglob("*.ipynb"))
)

FROM_IMPORT = re.compile(
    r"from\s+((?:casroll|ocp)(?:\.\w+)*)\s+import\s+(\([^)]*\)|[\w ,\\]+)", re.MULTILINE
)
FILE_SUFFIXES = {"py", "md", "toml", "npz", "json", "c", "h", "txt", "csv", "html", "png"}
DOTTED = re.compile(r"(?<![\w./\-])((?:casroll|ocp)(?:\.[A-Za-z_]\w*)+)")


def resolve(name: str):
    """The object a dotted name denotes: the longest importable module, then attributes."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ModuleNotFoundError as err:
            missing = err.name or ""
            if missing.startswith("casroll.ocp"):
                missing = missing.removeprefix("casroll.")
            prefixes = {".".join(parts[:j]) for j in range(1, len(parts) + 1)}
            if missing not in prefixes and "casroll." + missing not in prefixes:
                raise  # a dependency is missing, not this name
            continue
        for attr in parts[k:]:
            obj = getattr(obj, attr)
        return obj
    raise ModuleNotFoundError(name)


def cited(text: str) -> set[str]:
    names = set()
    for mod, what in FROM_IMPORT.findall(text):
        for n in re.split(r"[\s,()\\]+", what):
            if n and n != "as" and n.isidentifier():
                names.add(f"{mod}.{n}")
        names.add(mod)
    for n in DOTTED.findall(text):
        if n.rsplit(".", 1)[-1] not in FILE_SUFFIXES:  # ocp.py is a file, not a name
            names.add(n)
    return names


def _aliases(text: str) -> set[str]:
    """Names after ``as`` in imports (``import x as y``): not casroll names."""
    return set(re.findall(r"\bas\s+(\w+)", text))


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_cited_names_resolve(doc):
    text = doc.read_text()
    if doc.suffix == ".ipynb":  # the cells' text, not the JSON strings (with their \\n)
        text = "\n".join("".join(c["source"]) for c in json.loads(text)["cells"])
    bad = []
    for name in sorted(cited(text)):
        if name.split(".")[-1] in _aliases(text) and name.count(".") == 1:
            continue
        try:
            resolve(name)
        except (ImportError, AttributeError) as err:
            bad.append(f"{name}: {type(err).__name__}: {err}")
    assert not bad, f"{doc.relative_to(ROOT)} cites names that do not resolve:\n" + "\n".join(bad)


def test_the_check_sees_a_name_that_moved_away():
    text = "Use `casroll.sim.simulator.Simulatr` or\n\n    from casroll.model import TwoArmSystm\n"
    names = cited(text)
    assert {"casroll.sim.simulator.Simulatr", "casroll.model.TwoArmSystm"} <= names
    for n in ("casroll.sim.simulator.Simulatr", "casroll.model.TwoArmSystm"):
        with pytest.raises(AttributeError):
            resolve(n)
    assert resolve("casroll.simulate.Simulator") is resolve("casroll.sim.Simulator")
