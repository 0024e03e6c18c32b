"""The docs stand on their own: no issue numbers, no files outside the repository, and
every repository path they name in backticks exists.

Scanned: ``README.md``, ``docs/*.md`` (not ``docs/api/``), ``generated/README.md`` and
``examples/**/*.md``. A reader of the repository has neither the tracker the issue numbers
point to nor the files outside it, and a path to a module that moved sends them nowhere.
Paths the docs describe as created at run time (results folders, build folders, the
per-user cache) are allowed by name below.

``python3 tests/test_docs_hygiene.py FILE...`` prints the findings for any Markdown files
(e.g. an old revision's text: ``git show REV:docs/DESIGN.md > /tmp/old.md``).
"""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def doc_files() -> list[Path]:
    files = [ROOT / "README.md", ROOT / "generated" / "README.md"]
    files += sorted((ROOT / "docs").glob("*.md"))  # docs/api/ is generated, not scanned
    files += sorted((ROOT / "examples").rglob("*.md"))
    return [f for f in files if f.is_file()]


#: Issue numbers: "issue 13", "issues #6, #12", "(#13)", "#13".
ISSUE = re.compile(
    r"\bissues?\s*#?\d+(?:\s*(?:,|and|&)\s*#?\d+)*|(?<![\w&/])#\d+\b(?![-\w])",
    re.IGNORECASE,
)

#: Files outside the repository: a sibling "shared" folder, a parent folder, the machine's
#: own folders. ``/tmp`` alone (Python's fallback temp folder, named as such) is no file.
OUTSIDE = re.compile(
    r"(?<![\w.])(?:\.\./|shared/[\w.]|/work/|/tmp/|/home/|/root/|/Users/|~/|[A-Z]:\\)"
)
#: Outside paths that are the program's own documented places, not citations.
OUTSIDE_ALLOWED = ("~/.cache/casroll",)

#: An inline code span (not inside a fenced block; fences are dropped first).
SPAN = re.compile(r"`([^`\n]+)`")
FENCE = re.compile(r"^(```|~~~).*?^\1", re.MULTILINE | re.DOTALL)
#: A span that names a repository path: no spaces, a folder part or a file suffix we know.
PATHLIKE = re.compile(r"^[\w.\-/]+$")
SUFFIXES = (".py", ".md", ".toml", ".c", ".h", ".ipynb", ".urdf", ".cfg", ".txt", ".yml")
#: Created at run time (results, build folders) or outside the checkout by design; the
#: docs say so where they name them.
RUNTIME = (
    "build/",
    "site-packages/",
    "casroll-runs",
    "parts/",
    "worst/",
    "figures/",
    "simulators/",
    ".venv",
    "planner/",
)
#: The folders a path in the docs may be relative to (the docs' own module maps name
#: files inside ``casroll/`` by their layer folder, e.g. ``sim/simulator.py``).
BASES = (ROOT, ROOT / "casroll")


#: A Python name of the library in backticks: ``casroll.sim.checks.Tolerances``, ``ocp.Plan``.
DOTTED = re.compile(r"^(?:casroll|ocp)(?:\.[A-Za-z_]\w*)+")
#: Words that introduce the module names from before the layers as such (they still
#: import): an old name is allowed on their line and the next.
OLD_NAMES_LINE = "before the layers"


def _module_file(parts: list[str]) -> bool:
    """Whether ``parts`` (``["casroll", "sim", "checks"]``) is a module of this checkout."""
    if parts[:2] == ["casroll", "ocp"] and len(parts) > 2:
        parts = parts[1:]  # casroll.ocp.X is the top-level ocp/X
    path = ROOT.joinpath(*parts)
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def _dotted_problem(name: str, context: str) -> str | None:
    """What is wrong with a dotted library name, or None."""
    from casroll._moved import MOVED

    parts = name.split(".")
    if parts[0] == "casroll":
        for k in range(len(parts), 1, -1):
            old = ".".join(parts[1:k])
            if old in MOVED and not _module_file(parts[:k]):
                if OLD_NAMES_LINE in context and k == len(parts):
                    return None
                return f"old module name {name!r} (now casroll.{MOVED[old]})"
    k = max(i for i in range(1, len(parts) + 1) if _module_file(parts[:i]))
    try:
        obj = importlib.import_module(".".join(parts[:k]))
    except ImportError:  # an optional extra that is not installed: not the docs' fault
        return None
    for i, attr in enumerate(parts[k:], k):
        if not hasattr(obj, attr):
            return f"no such name {name!r} ({'.'.join(parts[:i])} has no {attr!r})"
        obj = getattr(obj, attr)
    return None


@cache
def tracked_names() -> frozenset[str]:
    """Base names of the repository's files (git's list, else the tree)."""
    try:
        out = subprocess.run(
            ["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.split()
        files = [ROOT / f for f in out]
    except (OSError, subprocess.CalledProcessError):
        files = [p for p in ROOT.rglob("*") if ".git" not in p.parts]
    return frozenset(Path(f).name for f in files)


def _missing_path(span: str, doc: Path) -> bool:
    """Whether ``span`` looks like a repository path that does not exist."""
    if re.fullmatch(r"[\w.\-/]+\.\w+/\.\w+", span):  # "x.c/.h": both files
        first, other = span.rsplit("/", 1)
        names = (first, first.rsplit(".", 1)[0] + other)
        return not all(any((b / f).exists() for b in (*BASES, doc.parent)) for f in names)
    if OUTSIDE.search(span):
        return False  # reported as an outside path
    if not PATHLIKE.match(span) or span.startswith(("http", ".", "-")) or "//" in span:
        return False
    if any(r in span for r in RUNTIME):
        return False
    name = span.rstrip("/")
    if "/" not in name:
        # a bare file name: a module or doc somewhere in the repository
        return name.endswith((".py", ".md")) and name not in tracked_names()
    if not (span.endswith("/") or name.endswith(SUFFIXES)):
        return False  # "x/y" that is no file: a ratio, a unit, a key path
    bases = (*BASES, doc.parent)
    return not any((base / name).exists() for base in bases)


def findings(text: str, doc: Path = ROOT / "README.md") -> list[str]:
    """What is wrong with one document's text, one line per finding."""
    found = []
    for n, line in enumerate(text.splitlines(), 1):
        for m in ISSUE.finditer(line):
            found.append(f"{doc.name}:{n}: issue number {m.group(0)!r}")
        reported_to = 0
        for m in OUTSIDE.finditer(line):
            rest = line[m.start() :]
            if m.start() < reported_to or rest.startswith(OUTSIDE_ALLOWED):
                continue
            path = re.match(r"[^\s`)'\"]*", rest).group(0)
            reported_to = m.start() + len(path)
            found.append(f"{doc.name}:{n}: outside path {path!r}")
    body = FENCE.sub(lambda m: "\n" * m.group(0).count("\n"), text)
    lines = body.splitlines()
    for n, line in enumerate(lines, 1):
        context = " ".join(lines[max(n - 2, 0) : n])  # a sentence wraps: its line before
        for m in SPAN.finditer(line):
            span = m.group(1).strip()
            if _missing_path(span, doc):
                found.append(f"{doc.name}:{n}: no such path {span!r}")
            dotted = DOTTED.match(span)
            if dotted and not span.endswith(SUFFIXES):
                problem = _dotted_problem(dotted.group(0), context)
                if problem:
                    found.append(f"{doc.name}:{n}: {problem}")
    return found


@pytest.mark.parametrize("doc", doc_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_doc_stands_on_its_own(doc):
    problems = findings(doc.read_text(encoding="utf-8"), doc)
    assert not problems, "\n".join(problems)


def test_the_docs_are_found():
    names = {str(p.relative_to(ROOT)) for p in doc_files()}
    assert {"README.md", "docs/DESIGN.md", "docs/MPC.md", "generated/README.md"} <= names


def test_the_check_finds_each_kind_of_fault():
    """Planted faults, one of each kind; the clean variants pass."""
    bad = {
        "before issue 12 the solve took 3 s": "issue number",
        "planning (issue #6) by collocation": "issue number",
        "see #13 for the numbers": "issue number",
        "the benchmarks (issues #6, #12)": "issue number",
        "measured for `shared/DEPENDENCIES.md`": "outside path",
        "as in ../shared/DESIGN.md": "outside path",
        "the notes in /work/notes.txt": "outside path",
        "run with `--out /tmp/ga`": "outside path",
        "the runner is `casroll/simulate.py`": "no such path",
        "the plant is `casroll/sweep/plant.py`": "no such path",
        "`simulate.py` runs the rollout": "no such path",
        "written by `sim/simulatr.py`": "no such path",
        "the sources `generated/paper_outI/paper_outI_control.c/.hh`": "no such path",
        "built by `casroll.system.paper_system()`": "old module name",
        "`casroll.simulate` runs it": "old module name",
        "the tolerances `casroll.sim.checks.Tolerancs`": "no such name",
        "the window `ocp.reduced.nothing_here`": "no such name",
    }
    for text, kind in bad.items():
        got = findings(text)
        assert len(got) == 1 and kind in got[0], (text, got)
    good = [
        "the planner (`ocp/solve.py`, `casroll/sim/simulator.py`, `sim/simulator.py`)",
        "the cache (`~/.cache/casroll`) and the fallback `/tmp`",
        "results under `<tmp>/casroll-runs`, the build in `build/`",
        "a ratio `1/2`, a key `control.mu`, a colour #fff and a heading",
        "# A heading",
        "`docs/MPC.md` and `generated/README.md`, `examples/c/`",
        "`generated/paper_outI/paper_outI_control.c/.h` and `casroll.model.system`",
        "`casroll.sim.checks.Tolerances`, `ocp.Plan`, `casroll.ocp.solve`, `ocp.py`",
        "the names from before the layers (`casroll.simulate`, `casroll.config`) still work",
    ]
    for text in good:
        assert findings(text) == [], (text, findings(text))


if __name__ == "__main__":
    n = 0
    for arg in sys.argv[1:]:
        path = Path(arg).resolve()
        # a file of the checkout resolves its relative paths from its folder; another
        # (an old revision's text) as if it were in docs/
        doc = path if path.is_relative_to(ROOT) else ROOT / "docs" / path.name
        for f in findings(path.read_text(encoding="utf-8"), doc):
            print(f)
            n += 1
    sys.exit(1 if n else 0)
