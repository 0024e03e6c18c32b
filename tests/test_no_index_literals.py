"""No index literal into a system vector outside the layout.

Every block of the state ``x = [q, U, nu]``, of ``tau``, ``lambda`` and the outputs ``y`` is
named by ``casroll.model.layout`` (``system.layout``: ``L.x["U"]``, ``L.q["object"]``,
``L.x.index("z2")``, ``L.lam.index("F1z")``). A static check over the sources of
``casroll/``, ``ocp/``, ``examples/``, ``benchmarks/`` and ``tests/`` (code, comments and
docstrings) finds subscripts of a system vector whose vector axis is an index literal --
``x[18:28]``, ``res.x[:, 18:28]``, ``plan.X[-1, [20, 25]]``, ``lam[2]``, ``x0[8]``,
``y[..., 6:]`` -- and fails naming ``file:line``. It is shown failing on old lines of the
tests (planted strings).

Not checked, on purpose:

* ``casroll/model/layout.py``: the layout itself (it builds the blocks);
* the mutation catalogue's fault texts (string constants of ``benchmarks/mutation.py``):
  they must match the code text they break, old or new;
* the oracle's own statement of the paper's layout (``PAPER_LAYOUT`` in
  ``tests/oracles.py``): an independent restatement, checked against ``paper_system()``'s
  layout by a test below, so a wrong layout on either side is caught;
* the string constants of the checks themselves (the planted old lines ``OLD_LINES`` of
  ``tests/test_examples_front_door.py``, ``PLANTED`` here): their code is checked.

A subscript that is not into a system vector (a contact's own 5-vector ``U`` in a chart
helper, a 3-vector, a time axis) can carry ``# index-ok: <reason>`` on its line.
"""

from __future__ import annotations

import ast
import io
import json
import re
import tokenize
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ("casroll", "ocp", "examples", "benchmarks", "tests")
#: Files not checked at all (the layout builds the blocks from its own numbers).
SKIP_FILES = {"casroll/model/layout.py"}
#: Module-level constants whose lines are not checked: ``file -> names`` (``"*"``: every
#: string constant of the file).
SKIP_CONSTANTS = {
    "benchmarks/mutation.py": ("*",),
    "tests/oracles.py": ("PAPER_LAYOUT",),
    "tests/test_examples_front_door.py": ("*",),
    "tests/test_no_index_literals.py": ("*",),
}
#: Names that are not system vectors in a file of the library (which carries no pragma):
#: ``(file, name) -> what the name holds there``.
NOT_SYSTEM_VECTORS = {
    ("casroll/model/effector.py", "tau"): "one free effector's 6 inputs [force, torque]",
    ("casroll/model/contact.py", "U"): "one contact's own 5-vector [u1, v1, u2, v2, psi]",
    ("casroll/crosscheck/scene.py", "x"): "points (n, 3) of a locus",
    ("casroll/io/export.py", "q"): "unit quaternions (n, 4)",
    ("casroll/sim/checks.py", "lam"): "eigenvalues (K, n) of a Jacobian product",
    ("casroll/sim/checks.py", "X"): "the states (nx, K) by columns: the last axis is time",
    ("ocp/bounds.py", "X"): "the collocation's states (nx, N): columns are times",
    ("ocp/collocation.py", "X"): "the collocation's states (nx, N): columns are times",
    ("ocp/collocation.py", "x0"): "a matrix (nx, d) of variable indices",
    ("ocp/guess.py", "X"): "the collocation's states (nx, N): columns are times",
    ("ocp/replan.py", "X"): "the collocation's states (nx, N): columns are times",
    ("ocp/solve.py", "X"): "the collocation's states (nx, N): columns are times",
}
PRAGMA = re.compile(r"#\s*index-ok:\s*\S")

#: Names that hold a system vector (``x``, ``q``, ``tau``, ...) or a trajectory of them
#: (``res.x``, ``plan.X``, ``rec.lam``, ``xs``), optionally after an attribute.
_NAMES = "x|x0|xm|xs|xk|X|Xc|X_sim|X_plan|q|qd|U|nu|tau|taus|lam|y|y_ref|error|Udot|xdot"
_VECTOR = re.compile(rf"(?<![\w.])(?P<attr>(?:[A-Za-z_]\w*\.)+)?(?P<name>{_NAMES})\[")
#: Names holding trajectories (time first): a single index or slice is the time axis.
_TRAJECTORIES = {"xs", "X", "Xc", "X_sim", "X_plan", "taus"}
_SLICE = re.compile(r"-?\d*\s*:\s*-?\d*(?:\s*:\s*-?\d*)?")
_INT = re.compile(r"\d+")
_INTS = re.compile(r"\[\s*-?\d+(?:\s*,\s*-?\d+)*\s*,?\s*\]")


def _subscript(text: str, start: int) -> list[str]:
    """The top-level comma-separated parts of the subscript opened at ``text[start]``."""
    depth, parts, cur = 0, [], []
    for ch in text[start:]:
        if ch in "([{":
            depth += 1
            if depth == 1:
                continue
        elif ch in ")]}":
            depth -= 1
            if depth == 0:
                parts.append("".join(cur))
                return [p.strip() for p in parts]
        elif ch == "," and depth == 1:
            parts.append("".join(cur))
            cur = []
            continue
        elif ch == "\n" and depth == 0:
            break
        cur.append(ch)
    return [p.strip() for p in [*parts, "".join(cur)]]


def _literal(part: str) -> bool:
    """A numeric slice (``18:28``, ``6:``, ``:18``) or a list of integers (``[20, 25]``)."""
    return (
        _SLICE.fullmatch(part) is not None and any(c.isdigit() for c in part)
    ) or _INTS.fullmatch(part) is not None


def index_literals(line: str, elements: bool = True) -> list[str]:
    """The subscripts of system vectors in ``line`` whose vector axis is an index literal.

    The vector axis is the last part of the subscript. With one part, it is the vector's
    axis for a vector (``x[18:28]``, ``lam[2]``) and the time axis for a trajectory
    (``res.x[1:]``, ``xs[2]``, ``U[-1]``): an attribute's (``res.x``) or a trajectory name's
    single part is not checked, nor a negative single element. ``elements=False`` finds
    slices and lists only (in strings and comments, where ``x[38]`` is a size).
    """
    hits = []
    for m in _VECTOR.finditer(line):
        parts = _subscript(line, m.end() - 1)
        last = parts[-1]
        several = len(parts) > 1
        vector = not m.group("attr") and m.group("name") not in _TRAJECTORIES
        element = elements and _INT.fullmatch(last) is not None
        if (several or vector) and (_literal(last) or element):
            hits.append(f"{m.group(0)}{', '.join(parts)}]")
    return hits


def _code_lines(src: str) -> dict[int, str]:
    """Each line's code alone (strings blanked to ``""``, comments dropped), by line."""
    lines = src.splitlines()
    out = dict(enumerate(lines, start=1))
    try:
        tokens = list(tokenize.generate_tokens(io.StringIO(src).readline))
    except (tokenize.TokenError, SyntaxError, IndentationError):
        return out
    for tok in reversed(tokens):
        if tok.type not in (tokenize.STRING, tokenize.COMMENT) and tok.type != getattr(
            tokenize, "FSTRING_MIDDLE", -1
        ):
            continue
        (r0, c0), (r1, c1) = tok.start, tok.end
        fill = "" if tok.type == tokenize.COMMENT else '""'
        if r0 == r1:
            out[r0] = out[r0][:c0] + fill + out[r0][c1:]
        else:
            out[r0] = out[r0][:c0] + fill
            for r in range(r0 + 1, r1):
                out[r] = ""
            out[r1] = out[r1][c1:]
    return out


def _skipped_lines(rel: str, src: str) -> set[int]:
    names = SKIP_CONSTANTS.get(rel, ())
    if not names:
        return set()
    out: set[int] = set()
    tree = ast.parse(src)
    if "*" in names:
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                out.update(range(node.lineno, node.end_lineno + 1))
    for node in tree.body:
        targets = []
        if isinstance(node, ast.Assign):
            targets = node.targets
        elif isinstance(node, ast.AnnAssign):
            targets = [node.target]
        if any(isinstance(t, ast.Name) and t.id in names for t in targets):
            out.update(range(node.lineno, node.end_lineno + 1))
    return out


def scan_source(rel: str, src: str) -> list[str]:
    """``file:line: subscript`` for every index literal in a Python source."""
    skip = _skipped_lines(rel, src)
    others = {n for (f, n) in NOT_SYSTEM_VECTORS if f == rel}
    code = _code_lines(src)
    out = []
    for k, line in enumerate(src.splitlines(), start=1):
        if k in skip or PRAGMA.search(line):
            continue
        hits = index_literals(line, elements=False)
        hits += [h for h in index_literals(code[k]) if h not in hits]
        hits = [h for h in hits if _VECTOR.match(h) and _VECTOR.match(h)["name"] not in others]
        out += [f"{rel}:{k}: {hit}" for hit in hits]
    return out


def _source_of(path: Path) -> str:
    if path.suffix == ".ipynb":
        nb = json.loads(path.read_text())
        return "\n".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code")
    return path.read_text()


def _files() -> list[Path]:
    out = []
    for folder in FOLDERS:
        for pattern in ("*.py", "*.ipynb"):
            out += (ROOT / folder).rglob(pattern)
    return sorted(p for p in out if ".ipynb_checkpoints" not in p.parts)


def scan_tree() -> list[str]:
    hits = []
    for path in _files():
        rel = path.relative_to(ROOT).as_posix()
        if rel in SKIP_FILES:
            continue
        hits += scan_source(rel, _source_of(path))
    return hits


#: Old lines of the tests, before they read the layout: each must be found.
PLANTED = (
    "    q, U = x[:18], x[18:28]",
    "    U = res.x[:, 18:28]",
    "    assert np.abs(x0[6:12] - x2[6:12]).max() < 1e-12  # measured pose kept",
    "    x0[30] = 0.1  # nu holds the independent velocities: any nu is consistent",
    "    fn1, twist = -lam[2], lam[3]",
    "    alpha_end = plan.X[-1, [20, 25]] - HALF_PI  # u2, u4 below the equator",
    "    assert_allclose(legendre.X[:, 6:12], pose, atol=1e-9)",
    "    loci = np.max(np.abs(zoh.y[:, 6:] - cont.y[:, 6:]))",
    "    assert_allclose(lam[[2, 6]], -20.0, rtol=0, atol=1e-9)",
    "        # The object's rates are nu[0:6] themselves.",
    "    fmax = np.hypot(np.hypot(*rec.lam[:, 4:6].T), rec.lam[:, 6]).max()",
    "    c, a, R, w, wd = body_motion_fd(xs[:, 6:9], xs[:, 9:12], h, body.com)",
    "    e = res.y[..., 6:10]",
)
#: Lines that index by name, by time, or not into a system vector: none may be found.
GOOD_LINES = (
    "    q, U = x[L.x['q']], x[L.x['U']]",
    "    assert_close(X.T, res.x[1:], 1e-10)",
    "    xs, taus = run.x[5:16], run.tau[5:16]",
    "    x = xs[2]",
    "    rate = np.abs(U[-1] - U[-11]) / (res.t[-1] - res.t[-11])",
    "    fn = -L[..., 2]",
    "    w = np.array([[0, -w[2], w[1]]])",
    "    u = U[:, 0]  # index-ok: U is one contact's 5-vector of charts",
    '    z = x0[L.x.index("z2")]',
)


def test_the_check_finds_the_old_lines_and_passes_the_new_ones():
    for line in PLANTED:
        assert index_literals(line) and not PRAGMA.search(line), line
    for line in GOOD_LINES:
        assert scan_source("tests/example.py", line) == [], line


def test_a_planted_old_line_fails_the_tree_check_with_file_and_line():
    src = "import numpy as np\n\n\ndef f(x):\n    q, U = x[:18], x[18:28]\n    return q, U\n"
    hits = scan_source("tests/test_planted.py", src)
    assert hits == ["tests/test_planted.py:5: x[:18]", "tests/test_planted.py:5: x[18:28]"]
    # the skipped constants are skipped by name only: the same line elsewhere is found
    in_oracles = [h.replace("test_planted", "oracles") for h in hits]
    assert scan_source("tests/oracles.py", src) == in_oracles
    table = "PAPER_LAYOUT = {\n    'U': slice(18, 28),\n    'x': 'x[18:28]',\n}\n"
    assert scan_source("tests/oracles.py", table) == []
    assert scan_source("tests/other.py", table) == ["tests/other.py:3: x[18:28]"]


#: Hits not yet replaced, per file (a ratchet: a file may only go down; a new hit or a new
#: file fails, and a count above the real one must be lowered). Empty: every hit of the
#: change that added this check has been replaced by a layout look-up or carries an
#: ``# index-ok`` pragma; keep it empty (a new literal reads the layout instead).
REMAINING: dict[str, int] = {}


def test_no_index_literal_into_a_system_vector_outside_the_layout():
    hits = scan_tree()
    per_file: dict[str, list[str]] = {}
    for h in hits:
        per_file.setdefault(h.split(":")[0], []).append(h)
    new = [h for f, hs in per_file.items() if len(hs) > REMAINING.get(f, 0) for h in hs]
    assert new == [], (
        "index literals into system vectors (read the blocks from system.layout: "
        "L.x['U'], L.q['object'], L.x.index('z2'), L.lam.index('F1z'), ...):\n" + "\n".join(new)
    )
    stale = {
        f: (n, len(per_file.get(f, [])))
        for f, n in REMAINING.items()
        if len(per_file.get(f, [])) < n
    }
    assert stale == {}, f"fewer hits than REMAINING says (lower the counts): {stale}"


def test_the_oracle_table_agrees_with_the_paper_systems_layout():
    """``tests/oracles.py`` states the paper's layout on its own; it must be casroll's."""
    from oracles import PAPER_LAYOUT

    from casroll.model.system import paper_system

    L = paper_system().layout
    vectors = {"x": L.x, "q": L.q, "U": L.U, "nu": L.nu, "tau": L.tau, "lam": L.lam}
    assert set(PAPER_LAYOUT) == set(vectors)
    for vec, blocks in PAPER_LAYOUT.items():
        layout = vectors[vec]
        for block, want in blocks.items():
            got = layout[block] if isinstance(want, slice) else layout.index(block)
            assert got == want, (vec, block, got, want)
        # the table's blocks tile the vector (nothing left out)
        covered = sorted(
            i for b in blocks.values() if isinstance(b, slice) for i in range(b.start, b.stop)
        )
        assert set(covered) == set(range(layout.size)), (vec, covered)
