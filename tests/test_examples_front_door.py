"""The examples and the notebook as a new user meets them.

* An example prints its results on stdout (the library's progress goes to stderr), and
  every run writes a new folder, whose path it prints: a second run never overwrites the
  first one's, and ``--out`` with an earlier run's folder is refused (exit 2) untouched.
* Numbers print as numbers (no ``np.float64(...)`` reprs).
* The examples and the notebook index the system's vectors by name through
  ``system.layout`` (``casroll.model.layout``), never by index literals such as
  ``x[:, 18:28]``: a static check over their sources, shown failing on the old lines.
* The shipped sweep files load (``casroll.sweep.load_sweep``) and a 2-run version of the
  one example 08 runs gives the same rows as the same declaration given as a dict.
"""

from __future__ import annotations

import io
import json
import math
import os
import re
import subprocess
import sys
import tokenize
from pathlib import Path

import pytest
from cli_run import run_cli

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
NOTEBOOK = EXAMPLES / "notebooks" / "quickstart.ipynb"
REPR = re.compile(r"np\.(?:float|int|bool)_?\d*\(|array\(")


def _run(script: Path, cwd: Path, tmp: Path, *args: str) -> subprocess.CompletedProcess:
    """Run an example as a user does (``python3 examples/X.py``) from ``cwd``, with the
    system temp folder moved to ``tmp`` (its default results go to ``tmp/casroll-runs``)."""
    env = dict(os.environ, TMPDIR=str(tmp), MPLBACKEND="Agg")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    return subprocess.run(
        [sys.executable, str(script), *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )


def _folder(proc: subprocess.CompletedProcess) -> Path:
    """The results folder an example says it wrote (its last stdout line)."""
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("results in ")]
    assert len(lines) == 1, proc.stdout
    return Path(lines[0].removeprefix("results in ").strip())


def _contents(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def _two_runs(script: Path, tmp_path: Path, *args: str):
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    first = _run(script, cwd, tmp, *args)
    assert first.returncode == 0, first.stderr[-3000:]
    folder1 = _folder(first)
    before = _contents(folder1)
    second = _run(script, cwd, tmp, *args)
    assert second.returncode == 0, second.stderr[-3000:]
    folder2 = _folder(second)
    # two folders, both under the temp folder's casroll-runs, both complete
    assert folder1 != folder2
    for f in (folder1, folder2):
        assert f.parent == tmp / "casroll-runs" and f.name.startswith(script.stem + "-")
        assert (f / "summary.json").is_file() and not (f / "INCOMPLETE").exists()
    assert _contents(folder1) == before  # the second run left the first one's files alone
    assert sorted(_contents(folder2)) == sorted(before)
    assert list(cwd.iterdir()) == []  # nothing written into the working directory
    for proc in (first, second):
        assert not REPR.search(proc.stdout + proc.stderr), REPR.search(proc.stdout + proc.stderr)
    return first, second, folder1


def test_example_01_prints_its_results_and_never_overwrites_a_run(tmp_path):
    first, second, folder1 = _two_runs(EXAMPLES / "01_surfaces_and_contact.py", tmp_path)
    out = first.stdout
    # The results are on stdout: the curvature table, checked against the closed form of a
    # sphere of radius r (paper sign, convex negative): gauss 1/r^2, mean and both
    # principal curvatures -1/r.
    row = next(ln for ln in out.splitlines() if ln.startswith("sphere(radius=0.1)"))
    nums = [float(v) for v in re.findall(r"-?\d+\.\d+", row.split(")", 1)[1])]
    r = 0.1
    assert nums == pytest.approx([1 / r**2, -1 / r, -1 / r, -1 / r], abs=1e-4)
    # ... and the loop: the contact comes back on the plane (it was driven round a closed
    # circle there) but not on the ball.
    m = re.search(r"within (\S+) m, but (\S+) mm away", out)
    assert m is not None, out
    assert float(m.group(1)) < 1e-6 and float(m.group(2)) > 1.0
    assert "t [s]" in out and "u1 [m]" in out  # the table of the loop
    assert "after one loop" not in first.stderr  # results are not only logged
    assert first.stdout == second.stdout.replace(str(_folder(second)), str(folder1))

    # --out with the earlier run's folder is refused: exit 2, one line, nothing touched
    before = _contents(folder1)
    again = _run(EXAMPLES / "01_surfaces_and_contact.py", tmp_path, tmp_path, "--out", str(folder1))
    assert again.returncode == 2
    last = again.stderr.strip().splitlines()[-1]
    assert "in use" in last and str(folder1) in last, again.stderr
    assert _contents(folder1) == before


@pytest.mark.slow
def test_example_02_prints_the_designed_step_response_and_never_overwrites_a_run(tmp_path):
    first, _, folder1 = _two_runs(EXAMPLES / "02_centering.py", tmp_path)
    out = first.stdout
    # the designed overshoot exp(-pi zeta / sqrt(1 - zeta^2)) of zeta = 0.65, and the
    # simulated steps of the four contact outputs reach it
    zeta = 0.65
    designed = 100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2))
    m = re.search(r"designed overshoot (\S+) %", out)
    assert m is not None and float(m.group(1)) == pytest.approx(designed, abs=0.006)
    steps = re.findall(r"step of (\w+) .*overshoot (\S+) %", out)
    assert sorted(n for n, _ in steps) == ["u1", "u3", "v1", "v3"]
    assert [float(v) for _, v in steps] == pytest.approx([designed] * 4, abs=0.02)
    # the contact points on the ball: printed as numbers, the same as the saved run's
    import numpy as np

    run = np.load(folder1 / "centering.npz")
    line = next(ln for ln in out.splitlines() if ln.startswith("contact on the ball"))
    printed = [float(v) for v in re.findall(r"-?\d+\.\d{3}", line)]
    # state layout: q (18), then U = [u1, v1, u2, v2, psi1, u3, v3, u4, v4, psi2]
    from casroll.model.system import paper_system

    X = paper_system().layout.x
    idx = X.indices(["u2", "v2", "u4", "v4"])
    x0, x1 = run["x"][0, idx], run["x"][-1, idx]
    want = [x0[0], x0[1], x1[0], x1[1], x0[2], x0[3], x1[2], x1[3]]  # index-ok: idx order
    assert printed == pytest.approx(want, abs=5e-4)
    assert json.loads((folder1 / "summary.json").read_text())["files"]


# ---------------------------------------------------------------------- index literals
#: Names under which the examples and the notebook hold a system vector or a trajectory
#: of them (``x``, ``result.x``, ``plan.X``, ``task.x0``, ``res.error``, ``ep.lam``, ...),
#: and the plan's states at given times (``plan.state(t)``).
_VECTOR = re.compile(
    r"(?<![\w])(?:[A-Za-z_]\w*\.)?(?P<name>x|x0|xm|X|q|U|nu|tau|lam|y|y_ref|error)\["
    r"|\.state\([^()]*\)\["
)
_SLICE = re.compile(r"-?\d*\s*:\s*-?\d*(?:\s*:\s*-?\d*)?")
_INT = re.compile(r"-?\d+")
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
        cur.append(ch)
    return [p.strip() for p in [*parts, "".join(cur)]]


def index_literals(code: str) -> list[str]:
    """Subscripts of system vectors whose last (the vector's) axis is an index literal:
    a numeric slice (``18:28``, ``6:``), a list of integers (``[20, 25]``), an integer
    after a time index (``x[-1, 8]``, ``lam[:, 2]``) or into an initial state (``x0[8]``)."""
    hits = []
    for m in _VECTOR.finditer(code):
        parts = _subscript(code, m.end() - 1)
        last = parts[-1]
        literal = (
            (_SLICE.fullmatch(last) is not None and any(c.isdigit() for c in last))
            or _INTS.fullmatch(last) is not None
            or (len(parts) > 1 and _INT.fullmatch(last) is not None)
            or (m.group("name") in ("x0", "xm") and _INT.fullmatch(last) is not None)
        )
        if literal:
            line = code.count("\n", 0, m.start()) + 1
            hits.append(f"line {line}: {m.group(0)}{', '.join(parts)}]")
    return hits


def _code_of_py(path: Path) -> str:
    """The source without its comments (strings and docstrings stay: they teach too)."""
    src = path.read_text()
    out = src.splitlines(keepends=True)
    for tok in tokenize.generate_tokens(io.StringIO(src).readline):
        if tok.type == tokenize.COMMENT:
            (row, col), _ = tok.start, tok.end
            out[row - 1] = out[row - 1][:col] + "\n"
    return "".join(out)


def _code_of_notebook_json(nb: dict) -> str:
    return "\n".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code")


def _code_of_notebook(path: Path) -> str:
    return _code_of_notebook_json(json.loads(path.read_text()))


def _sources() -> list[tuple[str, str]]:
    out = [(p.name, _code_of_py(p)) for p in sorted(EXAMPLES.glob("*.py"))]
    out += [(p.name, _code_of_notebook(p)) for p in sorted(EXAMPLES.glob("notebooks/*.ipynb"))]
    return out


#: Lines of the notebook and the examples before they indexed by name: each must be found.
OLD_LINES = (
    'print("contact on effector 1 at the end [m]:", result.x[-1, 18:20].round(6))',
    "assert abs(result.x[-1, 8] - (task.x0[8] + 0.1)) < 1e-3",
    "U_plan = plan.state(tracked.t)[:, 18:28]",
    '    ax.plot(tracked.x[:, 18:28][:, sl][:, 0], tracked.x[:, 18:28][:, sl][:, 1], label="t")',
    "    U0, U1 = result.x[0, 18:28], result.x[-1, 18:28]",
    "    if min(min(u, math.pi - u) for u in result.x[:, [20, 25]].ravel()) < 0.1:",
    "    alpha = plan.X[-1, [20, 25]] - 0.5 * math.pi",
    '        "object_contact_error_rad": float(np.abs(res.error[late, 6:10]).max()),',
    "        xm[6:9] += rng.normal(0, 0.5e-3, 3)",
    "    return ep.y_ref[:, 0:3]",
    "    lo = tau[6:12]; f = lam[2]",
)
#: Lines that index by name or by time: none may be found.
GOOD_LINES = (
    'print("contact on effector 1 at the end [m]:", result.x[-1, X["U1"]].round(6))',
    "assert abs(result.x[-1, z2] - (task.x0[z2] + 0.1)) < 1e-3",
    "    ax.plot(*x_plan[:, X[block]].T, 'k--', label='plan')",
    "    a, b = result.x[0, on_ball], result.x[-1, on_ball]",
    "    theta = task.x0[L.x[f'arm{k}']]",
    '    h = float(1e3 * np.abs(res.error[late, Y.index("z2")]).max())',
    "    e = res.error[-1]; x1 = plan.X[0]; y = ep.x[idx[5]]",
    "    c = float(np.abs(res.error[late][:, on_ball]).max())",
)


def test_index_literal_check_finds_the_old_lines_and_passes_the_new_ones():
    for line in OLD_LINES:
        assert index_literals(line), line
    for line in GOOD_LINES:
        assert index_literals(line) == [], line
    # the notebook's line of the issue, in the notebook's JSON form as it was
    cell = {"cell_type": "code", "source": ["U_plan = plan.state(tracked.t)[:, 18:28]\n"]}
    assert index_literals(_code_of_notebook_json({"cells": [cell]}))


def test_examples_and_notebook_index_system_vectors_by_name():
    found = {name: hits for name, code in _sources() if (hits := index_literals(code))}
    assert found == {}, (
        "index literals into system vectors (use system.layout: L.x['U1'], "
        f"L.x.index('z2'), L.lam.index('F1z'), ...): {found}"
    )
    assert any(name == NOTEBOOK.name for name, _ in _sources())


# ---------------------------------------------------------------------- sweep files
SWEEPS = sorted((EXAMPLES / "sweeps").glob("*.toml"))


def test_the_sweep_files_load_and_example_08_runs_the_shipped_one():
    from casroll.sweep import load_sweep
    from casroll.sweep.family import load_family

    names = [p.name for p in SWEEPS]
    assert names == [
        "centering_quick.toml",
        "grasp_map.toml",
        "mpc_family.toml",
        "mpc_family_est.toml",
        "mpc_family_mujoco.toml",
        "mpc_family_mujoco_ekf.toml",
    ]
    for path in SWEEPS:
        if path.name.startswith("mpc_family"):  # the online loop's family: sweep.family
            assert load_family(path).runs > 0
            continue
        spec = load_sweep(path)
        assert spec.runs > 0 and spec.parameters
    grid = load_sweep(EXAMPLES / "sweeps" / "grasp_map.toml")
    assert grid.task == "grasp_adaptation" and grid.runs == 48
    assert {p.name: p.dist for p in grid.parameters} == {
        "mass_error": "grid",
        "mu_error": "grid",
        "push_fx": "uniform",
    }
    text = (EXAMPLES / "08_sweep.py").read_text()
    assert '"sweeps" / "grasp_map.toml"' in text
    assert "examples/sweeps/grasp_map.toml" in (ROOT / "docs" / "SWEEP.md").read_text()


@pytest.mark.slow
def test_a_two_run_version_of_the_shipped_sweep_runs(tmp_path):
    """``grasp_map.toml`` cut to two grid points (``--set`` overrides) runs, and its rows
    equal those of the same declaration given as tables (the file is read as written)."""
    from casroll.sweep import load_sweep, run_sweep

    cut = [
        "sweep.runs=2",
        "parameters.mass_error.values=[-0.2, 0.0]",
        "parameters.mu_error.values=[0.0]",
    ]
    spec = load_sweep(EXAMPLES / "sweeps" / "grasp_map.toml", overrides=cut)
    res = run_sweep(spec, tmp_path / "file", executor="serial", figures=False)
    tables = {
        "sweep": {"task": "grasp_adaptation", "runs": 2, "seed": 8},
        "parameters": {
            "mass_error": {"dist": "grid", "values": [-0.2, 0.0]},
            "mu_error": {"dist": "grid", "values": [0.0]},
            "push_fx": {"dist": "uniform", "low": -15.0, "high": 15.0},
        },
        "fixed": {"push_start": 1.0, "push_duration": 0.1},
        "success": {"max_final_position_error": 0.02},
        "report": {"map": ["mass_error", "mu_error"], "worst": 5},
    }
    ref = run_sweep(load_sweep(tables), tmp_path / "dict", executor="serial", figures=False)
    assert len(res.rows) == 2
    assert [r["mass_error"] for r in res.rows] == [-0.2, 0.0]
    keys = ("push_fx", "status", "min_cone_margin_1", "min_cone_margin_2", "final_position_error")
    for a, b in zip(res.rows, ref.rows, strict=True):
        assert {k: a[k] for k in keys} == {k: b[k] for k in keys}
    # -20 % mass error slips (example 07's verdict at that point, with the push on top)
    assert res.rows[0]["status"] == "slip"


# ---------------------------------------------------------------------- the notebook extra
def test_the_notebook_extra_installs_what_opens_and_runs_the_notebook():
    """``pip install '.[notebook]'`` brings a Jupyter front end, the kernel and what runs
    the notebook headless (``jupyter execute``, the suite's nbclient), and every module
    the notebook imports is casroll's own or an installed requirement."""
    import ast
    import tomllib

    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]

    def names(reqs):
        return {re.match(r"[A-Za-z0-9_.-]+", r).group(0).lower() for r in reqs}

    extra, base = names(meta["optional-dependencies"]["notebook"]), names(meta["dependencies"])
    assert {"notebook", "ipykernel", "nbclient", "nbformat"} <= extra
    imported = set()
    for node in ast.walk(ast.parse(_code_of_notebook(NOTEBOOK))):
        if isinstance(node, ast.Import):
            imported |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            imported.add(node.module.split(".")[0])
    assert "casroll" in imported and imported - {"casroll", "ocp"} <= base | extra, imported


# ---------------------------------------------------------------------- casroll codegen
def test_codegen_lines_are_readable():
    """The build facts as lines: one per fact, numbers as numbers, no dict reprs."""
    from casroll.cli.codegen import codegen_lines

    info = {
        "model": "paper_outI",
        "library": "/x/libpaper_outI_2596.so",
        "sources": "/x",
        "hash": "3e85b75d99d7" + "0" * 52,
        "cache_hit": False,
        "flags": {"control": "-O2", "dynamics": "-O0"},
        "generate_s": 0.4545962549999558,
        "compile_s": 4.346122932000071,
    }
    lines = codegen_lines(info)
    assert lines == [
        "paper_outI: library /x/libpaper_outI_2596.so (compiled now)",
        "  sources  /x",
        f"  hash     {info['hash']}",
        "  flags    control: -O2, dynamics: -O0",
        "  times    generate 0.45 s, compile 4.35 s",
    ]
    assert codegen_lines({**info, "cache_hit": True, "flags": None})[0].endswith("(cache hit)")


@pytest.mark.slow
def test_casroll_codegen_logs_lines_not_a_dict(tmp_path):
    """``casroll codegen --out DIR`` twice: compiled, then a cache hit; the logged hash is
    the manifest's; nothing of the log is a Python dict repr."""
    out = tmp_path / "gen"
    procs = [run_cli(["codegen", "--out", out], tmp_path) for _ in range(2)]
    manifest = json.loads((out / "manifest.json").read_text())
    for proc, state in zip(procs, ("compiled now", "cache hit"), strict=True):
        assert proc.returncode == 0, proc.stderr[-2000:]
        assert "{'" not in proc.stderr and "': " not in proc.stderr, proc.stderr
        assert f"library {proc.stdout.strip()} ({state})" in proc.stderr
        assert f"hash     {manifest['hash']}" in proc.stderr
