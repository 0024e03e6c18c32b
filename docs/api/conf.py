"""Sphinx configuration of casroll's API reference (autodoc + napoleon, numpy docstrings).

Build: ``python3 -m sphinx -b html docs/api docs/api/_build`` (``tests/test_api_docs.py``
builds it with ``-W --keep-going -n``: any warning, a broken cross-reference included, fails).
No intersphinx: the build needs no network, so references to other projects' objects
(numpy, casadi, the standard library, ...) cannot resolve and are listed below as ignored;
every reference to casroll's own objects must resolve.
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
if (ROOT / "casroll" / "__init__.py").is_file():
    sys.path.insert(0, str(ROOT))  # the checkout's casroll, installed or not
sys.path.insert(0, str(HERE / "_ext"))

import casroll  # noqa: E402

project = "casroll"
author = "casroll's authors"
release = version = casroll.__version__
copyright = "casroll's authors, MIT licence"

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "casroll_api",
]

exclude_patterns = ["_build"]
html_theme = "alabaster"  # ships with Sphinx
html_static_path: list[str] = []
html_copy_source = False
html_show_sourcelink = False
root_doc = "index"

# numpy-style docstrings. The types in a Parameters or Attributes section are prose
# ("(K, ny) reference", "float, optional"): rendered as written, not parsed as references
# (an Attributes section is laid out like a Parameters section for that reason).
napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_param = False
napoleon_use_rtype = False
napoleon_preprocess_types = False
napoleon_custom_sections = [("Attributes", "params_style")]

autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_class_signature = "mixed"

nitpicky = True
# Objects of other projects and of the standard library (no intersphinx, no network).
_EXTERNAL = sorted(sys.stdlib_module_names) + [
    "numpy", "np", "casadi", "ca", "matplotlib", "mpl", "scipy", "rich", "mujoco", "meshcat",
    "adam", "dask", "distributed", "pandas",
]  # fmt: skip
nitpick_ignore_regex = [(r"py:.*", rf"({'|'.join(_EXTERNAL)})\..*")]
# types.ModuleType, whose __name__ and __module__ are "module" and "builtins"
nitpick_ignore = [("py:class", "module")]
