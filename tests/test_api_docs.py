"""The rendered API reference (docs/api): it builds with every warning an error.

``sphinx-build -W --keep-going -n`` (nitpicky): a broken cross-reference in a docstring or
a page, a module autodoc cannot import, malformed reST, or a name in a module's
``__all__`` that the reference leaves out all fail the build. The second test plants one
fault of each kind in a temporary copy of the docs' configuration and checks that each is
reported, and that references through re-exported names still resolve while references
through the old module names of ``casroll._moved`` do not.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from casroll._layers import LAYERS

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs" / "api"

try:
    import sphinx  # noqa: F401
except ImportError:  # in CI (CI is set) the test extra installs it: a missing one fails
    if os.environ.get("CI"):
        raise
    pytest.skip("sphinx is not installed (pip install -e '.[docs]')", allow_module_level=True)


def _build(src: Path, out: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    cmd = [sys.executable, "-m", "sphinx", "-b", "html", "-W", "--keep-going", "-n", "-q"]
    return subprocess.run(
        [*cmd, "-d", str(out / ".doctrees"), str(src), str(out)],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )


def _problems(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if "WARNING" in ln or "ERROR" in ln]


def test_every_layer_has_a_page():
    index = (DOCS / "index.rst").read_text()
    for layer in LAYERS:
        page = DOCS / f"{layer}.rst"
        assert page.is_file(), f"docs/api/{layer}.rst is missing (one page per layer)"
        assert f".. casroll-layer:: casroll.{layer}\n" in page.read_text()
        assert re.search(rf"^   {layer}$", index, re.M), f"index.rst's toctree lacks {layer}"


def test_api_reference_builds_without_warnings(tmp_path):
    out = tmp_path / "html"
    res = _build(DOCS, out)
    problems = _problems(res.stderr)
    assert res.returncode == 0 and not problems, (
        f"sphinx-build failed (exit {res.returncode}):\n" + "\n".join(problems or [res.stderr])
    )
    # every public module of every layer got its own documented section
    import importlib

    import casroll
    from casroll.ocp import Plan  # noqa: F401  (loads casroll.ocp)

    sys.path.insert(0, str(DOCS / "_ext"))
    try:
        from casroll_api import public_modules
    finally:
        sys.path.remove(str(DOCS / "_ext"))
    assert casroll.__version__ in (out / "index.html").read_text()
    for layer in LAYERS:
        html = (out / f"{layer}.html").read_text()
        package = importlib.import_module(f"casroll.{layer}")
        for module in [package.__name__, *public_modules(package)]:
            assert f'id="module-{module}"' in html, f"{module} is not documented"
        for name in getattr(package, "__all__", ()):
            assert f'<span class="pre">{name}</span>' in html, f"{layer}: {name} not listed"
    sim = (out / "sim.html").read_text()
    assert 'id="casroll.sim.simulator.Simulator.run"' in sim
    assert 'id="casroll.ocp.plan.Plan"' in (out / "ocp.html").read_text()


PLANTED_CONF = """
# ---- planted faults (tests/test_api_docs.py) ----
import casroll.base.errors as _errors

_errors.ConfigError.__doc__ += "\\n\\nSee :class:`ConfigErrorThatDoesNotExist`."
_errors.PLANTED_CONSTANT = 1  # in __all__ without a '#:' comment: autodoc drops it
_errors.__all__ = [*_errors.__all__, "PLANTED_CONSTANT"]
"""

PLANTED_INDEX = """Planted
=======

.. automodule:: casroll.base.errors
   :members:
   :undoc-members:

Resolve (re-exports, the front door): :class:`casroll.base.ConfigError`,
:class:`casroll.scenario.ConfigError`, :exc:`~casroll.base.errors.ConfigError`,
:mod:`casroll.base.errors`.

Broken: :class:`casroll.base.errors.NoSuchError`; the old module name
:class:`casroll.config.ConfigError`; a misspelled module :mod:`casroll.base.erors`.

.. automodule:: casroll.no_such_module
"""

EXPECTED = {
    "docstring": r"casroll\.base\.errors\.ConfigError.*reference target not found: "
    r"ConfigErrorThatDoesNotExist",
    "page": r"reference target not found: casroll\.base\.errors\.NoSuchError",
    "old name": r"reference target not found: casroll\.config\.ConfigError",
    "module": r"py:mod reference target not found: casroll\.base\.erors",
    "import": r"failed to import .*no_such_module",
    "__all__": r"PLANTED_CONSTANT is in casroll\.base\.errors\.__all__ but not in the reference",
}


def test_planted_faults_fail_the_build(tmp_path):
    """One fault of each kind, in a copy of the configuration: each one is reported."""
    src = tmp_path / "src"
    src.mkdir()
    shutil.copy(DOCS / "conf.py", src / "conf.py")
    shutil.copytree(DOCS / "_ext", src / "_ext", ignore=shutil.ignore_patterns("__pycache__"))
    with open(src / "conf.py", "a") as fh:
        fh.write(PLANTED_CONF)
    (src / "index.rst").write_text(PLANTED_INDEX)
    res = _build(src, tmp_path / "html")
    assert res.returncode != 0, "the planted faults did not fail the build"
    problems = _problems(res.stderr)
    for what, pattern in EXPECTED.items():
        assert any(re.search(pattern, p) for p in problems), f"{what} fault not reported:\n" + (
            res.stderr
        )
    # nothing else: the references through re-exported names resolved
    unexpected = [p for p in problems if not any(re.search(x, p) for x in EXPECTED.values())]
    assert not unexpected, "\n".join(unexpected)
