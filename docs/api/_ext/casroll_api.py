"""Sphinx glue for casroll's API reference: one directive per layer, one reference resolver.

``.. casroll-layer:: casroll.sim`` renders a layer: the package's docstring, a table of its
``__all__`` and every public module of the package (those its docstring lists first, in
that order, then the others), each with ``automodule :members:`` (a module's ``__all__``).
A module added to a layer is documented without editing a page.

Each object is documented once, under the module that defines it
(``casroll.sim.simulator.Simulator``). A reference through a name that re-exports it
(``casroll.sim.Simulator``, ``Simulator`` inside ``casroll.sim``'s docstring,
``ocp.plan.Plan`` for the planner's second import name) is resolved by importing that name
and following the object to where it is defined (:func:`canonical_name`). The old module
names of ``casroll._moved`` are not followed: a reference through ``casroll.config`` stays
broken, and so does one to a name that does not exist.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re
import sys
from types import ModuleType
from typing import Any

from docutils import nodes
from docutils.parsers.rst import directives
from docutils.statemachine import StringList
from sphinx.application import Sphinx
from sphinx.errors import PycodeError
from sphinx.pycode import ModuleAnalyzer
from sphinx.util import logging
from sphinx.util.docutils import SphinxDirective
from sphinx.util.nodes import nested_parse_with_titles

logger = logging.getLogger(__name__)

#: the planner's second import name (``ocp``) shares ``casroll.ocp``'s modules
_LEGACY_OCP = "ocp"


def public_modules(package: ModuleType) -> list[str]:
    """The public submodules of ``package``: those its docstring names first, then the rest."""
    found = sorted(
        f"{package.__name__}.{info.name}"
        for info in pkgutil.iter_modules(package.__path__)
        if not info.name.startswith("_")
    )
    named: list[str] = []
    for ref in re.findall(r":mod:`~?([\w.]+)`", package.__doc__ or ""):
        for full in found:  # ``~.functions``, ``casroll.sim.checks``, ``ocp.plan``
            if (full == ref or full.endswith("." + ref.lstrip("."))) and full not in named:
                named.append(full)
    return named + [m for m in found if m not in named]


def _public_home(modname: str) -> bool:
    """Whether a module is documented on some layer's page (a public casroll module)."""
    parts = modname.split(".")
    return len(parts) >= 3 and parts[0] == "casroll" and not any(p.startswith("_") for p in parts)


def own_members(modname: str) -> list[str] | None:
    """A module's ``__all__`` less the classes and functions it re-exports from another
    documented module (each object is documented once, where it is defined); None for a
    module without ``__all__`` (autodoc then takes what the module defines)."""
    module = importlib.import_module(modname)
    if not hasattr(module, "__all__"):
        return None
    out = []
    for name in module.__all__:
        obj = getattr(module, name, None)
        home = getattr(obj, "__module__", None)
        reexport = (inspect.isclass(obj) or inspect.isroutine(obj)) and home != modname
        if not (reexport and isinstance(home, str) and _public_home(home)):
            out.append(name)
    return out


class LayerDirective(SphinxDirective):
    """``.. casroll-layer:: PACKAGE``: a layer's docstring, ``__all__`` and modules.

    ``:no-modules:`` leaves the modules out (the front door ``casroll``, whose modules are
    the layers, each on its own page).
    """

    required_arguments = 1
    option_spec = {"no-modules": directives.flag}  # noqa: RUF012

    def run(self) -> list[nodes.Node]:
        name = self.arguments[0]
        package = importlib.import_module(name)
        lines = [f".. automodule:: {name}", ""]
        public = [n for n in getattr(package, "__all__", ()) if not n.startswith("_")]
        if public:
            title = f"Public names of ``{name}``"
            lines += [title, "-" * len(title), "", ".. list-table::", "   :widths: 30 70", ""]
            for n in public:
                where, summary = _public_name(package, n)
                context = _module_of(where)
                lines += [f"   * - :py:obj:`{n} <{where}>`", f"     - .. currentmodule:: {context}"]
                lines += ["", f"       {summary}", ""]
            lines += [f".. currentmodule:: {name}", ""]
        if hasattr(package, "__path__") and "no-modules" not in self.options:
            for module in public_modules(package):
                title = f"``{module}``"
                lines += [title, "-" * len(title), "", f".. automodule:: {module}"]
                members = own_members(module)
                if members is None:
                    lines.append("   :members:")
                elif members:
                    lines.append(f"   :members: {', '.join(members)}")
                lines += ["   :undoc-members:", "   :show-inheritance:", ""]
        content = StringList(lines, source=f"<casroll-layer {name}>")
        holder = nodes.section()
        holder.document = self.state.document
        nested_parse_with_titles(self.state, content, holder)
        return holder.children


def _module_of(full: str) -> str:
    """The module of a documented object's full name (its longest imported prefix)."""
    head = full.rpartition(".")[0]
    while head and head not in sys.modules:
        head = head.rpartition(".")[0]
    return head or full


def _summary(lines: list[str]) -> str:
    """The first sentence of a docstring's first paragraph (a period outside backquotes)."""
    para: list[str] = []
    for line in lines:
        if line.strip():
            para.append(line.strip())
        elif para:
            break
    text = " ".join(para)
    for m in re.finditer(r"\.(\s|$)", text):
        if text[: m.start()].count("`") % 2 == 0:
            return text[: m.start() + 1]
    return text


def _public_name(package: ModuleType, name: str) -> tuple[str, str]:
    """Where ``package.name`` is documented, and the first sentence of its documentation.

    A class or function is documented under its ``__module__``; a constant under the
    casroll module that lists it in ``__all__`` and documents it with a ``#:`` comment.
    The summary is then read in that module's context (its own references resolve there).
    Unknown: the name itself (the reference then fails, as it should) and no summary.
    """
    obj = getattr(package, name)
    if inspect.isclass(obj) or inspect.isroutine(obj):
        return f"{obj.__module__}.{obj.__qualname__}", _summary(
            (inspect.getdoc(obj) or "").splitlines()
        )
    for modname, module in sorted(sys.modules.items()):
        if not modname.startswith("casroll.") or getattr(module, "__name__", None) != modname:
            continue
        if name not in getattr(module, "__all__", ()) or getattr(module, name, None) is not obj:
            continue
        try:
            docs = ModuleAnalyzer.for_module(modname).find_attr_docs()
        except PycodeError:
            continue
        if ("", name) in docs:
            return f"{modname}.{name}", _summary(list(docs["", name]))
    return f"{package.__name__}.{name}", ""


def canonical_name(name: str) -> str | None:
    """Where the object importable as ``name`` is defined, or None if ``name`` is not one.

    Modules are taken only under their own names (``casroll._moved``'s old names map to a
    module with another ``__name__`` and are refused); ``ocp.X`` is read as
    ``casroll.ocp.X``. A class, function or method gives its ``__module__.__qualname__``;
    a module-level constant re-exported elsewhere gives None here and is matched by
    identity against the documented constants (:func:`_resolve`).
    """
    if name == _LEGACY_OCP or name.startswith(_LEGACY_OCP + "."):
        name = "casroll." + name
    parts = name.split(".")
    module = None
    for i in range(len(parts), 0, -1):
        modname = ".".join(parts[:i])
        try:
            module = importlib.import_module(modname)
        except (ImportError, ValueError):
            continue
        break
    if module is None or module.__name__ != modname:
        return None
    canon, obj = modname, module
    for attr in parts[i:]:
        parent = obj
        try:
            obj = getattr(parent, attr)
        except AttributeError:
            return None
        if inspect.ismodule(obj):
            canon = obj.__name__
        elif (inspect.isclass(obj) or inspect.isroutine(obj)) and hasattr(obj, "__qualname__"):
            canon = f"{obj.__module__}.{obj.__qualname__}"
        elif inspect.ismodule(parent):
            return None  # a module's constant: where it is documented is found by identity
        else:
            canon = f"{canon}.{attr}"  # an attribute or property of a class
    return canon


def _constant(name: str, documented: dict[str, Any]) -> str | None:
    """The documented module constant that ``name`` is (same final name, same object)."""
    head, _, attr = name.rpartition(".")
    if name.startswith(_LEGACY_OCP + "."):
        head = "casroll." + head
    try:
        module = importlib.import_module(head)
        value = getattr(module, attr)
    except (ImportError, AttributeError, ValueError):
        return None
    if module.__name__ != head:
        return None
    for full, entry in documented.items():
        if entry.objtype != "data" or not full.endswith("." + attr) or full == name:
            continue
        try:
            owner = importlib.import_module(full.rpartition(".")[0])
        except ImportError:
            continue
        if getattr(owner, attr, object()) is value:
            return full
    return None


def _resolve(app: Sphinx, env: Any, node: nodes.Element, contnode: nodes.Node) -> nodes.Node | None:
    if node.get("refdomain") != "py":
        return None
    domain = env.get_domain("py")
    target = node["reftarget"].lstrip(".")  # ``.name``: searched from the current module
    modname, classname = node.get("py:module"), node.get("py:class")
    candidates = [target]
    if modname:
        candidates.insert(0, f"{modname}.{target}")
        if classname:
            candidates.insert(0, f"{modname}.{classname}.{target}")
    for candidate in candidates:
        canon = canonical_name(candidate) or _constant(candidate, domain.objects)
        if canon and canon != target:
            found = domain.resolve_xref(
                env, node["refdoc"], app.builder, node["reftype"], canon, node, contnode
            )
            if found is not None:
                return found
    return None


def _napoleon_without_inline_types(
    app: Sphinx, what: str, name: str, obj: Any, options: Any, lines: list[str]
) -> None:
    """napoleon's docstring processing, minus its inline type of an attribute's docstring.

    napoleon reads an attribute's or constant's first line ``A: B`` as "of type A"
    (Google's convention); casroll's attributes take their types from annotations and their
    one-line docs are prose ("The plate's thickness [m]: the effector frame sits ..."), so
    they are parsed as a function's docstring would be (sections still work).
    """
    from sphinx.ext import napoleon

    inline = what in ("attribute", "data", "property")
    napoleon._process_docstring(app, "function" if inline else what, name, obj, options, lines)


def _factory_defaults(
    app: Sphinx, what: str, name: str, obj: Any, options: Any, signature: str | None, ret: Any
) -> tuple[str, Any] | None:
    """A dataclass field's ``default_factory`` shows as ``...``, not ``<factory>``.

    ``<factory>`` is not Python, and Sphinx 9 then parses the whole signature as plain
    text and makes references of its pieces (``dict[str``).
    """
    if signature and "<factory>" in signature:
        return signature.replace("<factory>", "..."), ret
    return None


def _check_all_documented(app: Sphinx, env: Any) -> None:
    """Warn for each name in a documented module's ``__all__`` that the reference lacks.

    autodoc leaves out, without a word, a module constant that has no ``#:`` comment; this
    makes that a warning (an error under ``-W``), so every public name is in the reference.
    """
    domain = env.get_domain("py")
    for modname, entry in sorted(domain.modules.items()):
        module = importlib.import_module(modname)
        for name in getattr(module, "__all__", ()):
            if name.startswith("_"):
                continue
            full = f"{modname}.{name}"
            canon = canonical_name(full) or _constant(full, domain.objects)
            if full not in domain.objects and canon not in domain.objects:
                logger.warning(
                    "%s is in %s.__all__ but not in the reference: document it where it is "
                    "defined (a constant needs a '#:' comment above it; a function or class "
                    "belongs in its own module's __all__)",
                    name,
                    modname,
                    location=entry.docname,
                )


def setup(app: Sphinx) -> dict[str, Any]:
    from sphinx.ext import napoleon

    app.setup_extension("sphinx.ext.autodoc")
    app.setup_extension("sphinx.ext.napoleon")
    for listener in list(app.events.listeners["autodoc-process-docstring"]):
        if listener.handler is napoleon._process_docstring:
            app.disconnect(listener.id)
    app.connect("autodoc-process-docstring", _napoleon_without_inline_types)
    app.add_directive("casroll-layer", LayerDirective)
    app.connect("autodoc-process-signature", _factory_defaults)
    app.connect("missing-reference", _resolve)
    app.connect("env-check-consistency", _check_all_documented)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
