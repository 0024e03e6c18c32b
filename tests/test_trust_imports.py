"""Issue 10, class 16: a user's own ``ocp.py`` must not replace casroll's planner.

The planner is ``casroll.ocp`` (source in the top-level ``ocp/`` folder); casroll's CLI
imports only that name. Before: ``python3 -m casroll ...`` in a folder holding an
``ocp.py`` executed that file (here: exit status 99 from the impostor).
"""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from cli_run import ROOT, assert_clean_error, run_cli, run_python

IMPOSTOR = 'open("IMPOSTOR_RAN", "w").write("yes")\nraise SystemExit(99)\n'


@pytest.fixture
def shadowed(tmp_path):
    """A working folder with a user's ``ocp.py`` in it."""
    (tmp_path / "ocp.py").write_text(IMPOSTOR)
    return tmp_path


def test_the_cli_does_not_import_a_users_ocp_py(shadowed):
    p = run_cli(["compare", "missing.npz", "-q"], shadowed, cwd=shadowed)
    assert p.returncode == 2, p.stderr
    assert_clean_error(p.stderr, "plan file missing.npz does not exist")
    assert not (shadowed / "IMPOSTOR_RAN").exists()


def test_casroll_ocp_is_importable_next_to_a_users_ocp_py(shadowed):
    code = (
        "import casroll.ocp as o, casroll.ocp.solve, casroll.ocp.jobs\n"
        "print(o.__file__); print(o.GraspPlanner.__module__)\n"
    )
    p = run_python(code, shadowed, cwd=shadowed)
    assert p.returncode == 0, p.stderr
    file, module = p.stdout.split()
    assert Path(file) == ROOT / "ocp" / "__init__.py"
    assert module == "casroll.ocp.solve"
    assert not (shadowed / "IMPOSTOR_RAN").exists()


def test_the_legacy_name_shares_the_modules_of_casroll_ocp(tmp_path):
    code = """
import sys
import ocp, ocp.solve, ocp.plan
from ocp.plan import Plan
import casroll.ocp
assert ocp is casroll.ocp
assert Plan is casroll.ocp.Plan is sys.modules["casroll.ocp.plan"].Plan
for name in ("solve", "plan", "collocation", "problem"):
    assert sys.modules["ocp." + name] is sys.modules["casroll.ocp." + name], name
assert sys.modules["casroll.ocp.plan"].__spec__.name == "casroll.ocp.plan"
files = [m.__file__ for k, m in sys.modules.items() if k.startswith(("ocp", "casroll.ocp"))]
print(len(files), len(set(files)))
"""
    p = run_python(code, tmp_path)
    assert p.returncode == 0, p.stderr
    n, unique = map(int, p.stdout.split())
    assert n > unique  # every planner file loaded once, under both names


def test_the_planners_modules_import_each_other_relatively():
    """An absolute ``ocp.<module>`` import inside the planner would go through the
    shadowable top-level name again."""
    bad = []
    for path in sorted((ROOT / "ocp").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            bad += [f"{path.name}: {n}" for n in names if n == "ocp" or n.startswith("ocp.")]
    assert not bad, bad


def _install_and_check(python: str, site: Path | None, work: Path, planner: Path) -> None:
    env_path = {"PYTHONPATH": str(site)} if site is not None else {}
    (work / "ocp.py").write_text(IMPOSTOR)
    run = dict(cwd=work, capture_output=True, text=True, check=False, timeout=300)
    env = {"PATH": "/usr/bin:/bin", "HOME": str(work), **env_path}
    p = subprocess.run([python, "-c", "import casroll.ocp as o; print(o.__file__)"], env=env, **run)
    assert p.returncode == 0, p.stderr
    assert Path(p.stdout.strip()) == planner / "__init__.py"
    p = subprocess.run([python, "-m", "casroll", "compare", "none.npz", "-q"], env=env, **run)
    assert p.returncode == 2, p.stderr
    assert_clean_error(p.stderr, "does not exist")
    assert not (work / "IMPOSTOR_RAN").exists()


def _source_copy(tmp_path: Path) -> Path:
    """The files a build needs, copied (pip would leave build/ in the checkout)."""
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    for pkg in ("casroll", "ocp"):
        shutil.copytree(ROOT / pkg, src / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    return src


@pytest.mark.slow
def test_normal_install_works_next_to_a_users_ocp_py(tmp_path):
    site = tmp_path / "site"
    pip = [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(site)]
    src = _source_copy(tmp_path)
    p = subprocess.run([*pip, str(src)], capture_output=True, text=True, check=False)
    if p.returncode != 0:
        pytest.skip(f"pip could not build casroll here: {p.stderr.strip()[-300:]}")
    assert (site / "casroll" / "ocp.py").is_file() and (site / "ocp" / "solve.py").is_file()
    work = tmp_path / "work"
    work.mkdir()
    _install_and_check(sys.executable, site, work, site / "ocp")


@pytest.mark.slow
def test_editable_install_works_next_to_a_users_ocp_py(tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)], check=True)
    python = str(venv / "bin" / "python")
    src = _source_copy(tmp_path)
    p = subprocess.run(
        [python, "-m", "pip", "install", "-q", "--no-deps", "-e", str(src)],
        capture_output=True,
        text=True,
        check=False,
    )
    if p.returncode != 0:
        pytest.skip(f"pip could not install casroll editable here: {p.stderr.strip()[-300:]}")
    work = tmp_path / "work"
    work.mkdir()
    _install_and_check(python, None, work, src / "ocp")  # the editable source itself
