"""casroll's layers, in order, and the check that every import looks down.

Each subpackage of ``casroll`` is one layer (``ocp``, the planner's top-level folder, is one
too, under either of its names ``ocp`` and ``casroll.ocp``). A module may import modules of
its own layer and of the layers before it in :data:`LAYERS`, never of a layer after it; and
no import cycle may join modules (not even two modules of one layer importing each other).
Every ``import`` statement counts, at the top of a module or inside a function alike: a lazy
import that runs upward is still an upward dependency.

Exempt, and only these: the front door ``casroll/__init__.py`` (it re-exports from below and
nothing imports it for a name), the ``__main__`` modules (programs: ``python -m
casroll.codegen`` runs the CLI's codegen job) and the alias modules of moved or relocated
names (``casroll/_moved.py``, ``casroll/ocp.py``, ``ocp/_alias.py``).

:func:`violations` reads the source files (it imports nothing), so it also checks a copy of
the tree with a planted fault: ``tests/test_layers.py`` does that.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

__all__ = ["LAYERS", "Import", "import_graph", "layer_of", "violations"]

#: The layers, lowest first. A module imports only from its own layer and those before it.
LAYERS: tuple[str, ...] = (
    "base",  # defaults, errors, files, logging, optional packages
    "model",  # surfaces, contact kinematics, rigid bodies, effector interface, the system
    "arms",  # joint-space arms (closed-form, URDF) and the named scenes
    "control",  # the law, the squeeze, references, force measures, preflight checks
    "codegen",  # generate, build and load C (the law, rollouts, plants)
    "sim",  # the simulator, its checks and results, the parametric true plant
    "estimator",  # state estimation from a robot's sensing (EKF on the rolling model)
    "mpc",  # force-aware MPC realised by the law, the online true plant, episodes
    "scenario",  # a system, a task and law parameters from a validated configuration
    "ocp",  # the planner: problem, collocation, IPOPT, plans, re-planning
    "io",  # saved results: results folders, recordings, export
    "show",  # figures, animations, the 3-D viewer, the arms' report
    "crosscheck",  # MuJoCo replay of saved runs and plans
    "mujoco",  # MuJoCo as the plant: the law (and estimator) in MuJoCo's closed loop
    "sweep",  # Monte Carlo sweeps (serial, processes, Dask)
    "cli",  # the command line and its jobs
)

#: Modules exempt from the check (see the module's docstring), relative to the repository.
EXEMPT: tuple[str, ...] = (
    "casroll/__init__.py",
    "casroll/__main__.py",
    "casroll/_moved.py",
    "casroll/_layers.py",
    "casroll/ocp.py",
    "casroll/codegen/__main__.py",
    "ocp/_alias.py",
)


@dataclass(frozen=True)
class Import:
    """One import edge: ``source`` (a module) imports ``target`` at ``path:line``."""

    source: str
    target: str
    path: str
    line: int


def _modules(root: Path) -> dict[str, Path]:
    mods = {}
    for base in ("casroll", "ocp"):
        for p in sorted((root / base).rglob("*.py")):
            rel = p.relative_to(root).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts.pop()
            mods[".".join(parts)] = p
    return mods


def _canonical(name: str) -> str:
    return "ocp" + name[len("casroll.ocp") :] if name.startswith("casroll.ocp") else name


def import_graph(root: Path | str) -> list[Import]:
    """Every import edge between casroll's (and ocp's) modules under ``root``."""
    root = Path(root)
    mods = _modules(root)

    def known(name: str) -> str | None:
        name = _canonical(name)
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    edges = []
    for mod, path in mods.items():
        is_pkg = path.name == "__init__.py"
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    pkg = mod if is_pkg else mod.rpartition(".")[0]
                    for _ in range(node.level - 1):
                        pkg = pkg.rpartition(".")[0]
                    base = f"{pkg}.{node.module}" if node.module else pkg
                else:
                    base = node.module or ""
                for a in node.names:  # a submodule, or a name of the module ``base``
                    sub = _canonical(f"{base}.{a.name}")
                    targets.append(sub if sub in mods else base)
            for t in targets:
                k = known(t)
                if k is not None and k != mod:
                    edges.append(Import(mod, k, str(path.relative_to(root)), node.lineno))
    return edges


def layer_of(module: str) -> str | None:
    """The layer of a module name (``casroll.sim.checks`` -> ``sim``); None for the top."""
    module = _canonical(module)
    if module == "ocp" or module.startswith("ocp."):
        return "ocp"
    parts = module.split(".")
    if len(parts) >= 2 and parts[1] in LAYERS:
        return parts[1]
    return None


def violations(root: Path | str) -> list[str]:
    """One line per upward import, import of the front door, or import cycle under ``root``."""
    root = Path(root)
    order = {name: i for i, name in enumerate(LAYERS)}
    edges = [e for e in import_graph(root) if e.path not in EXEMPT]
    out = []
    for e in edges:
        src, dst = layer_of(e.source), layer_of(e.target)
        if src is None:
            out.append(f"{e.path}:{e.line}: {e.source} is in no layer (put it in one of LAYERS)")
        elif dst is None:
            out.append(
                f"{e.path}:{e.line}: {e.source} imports {e.target}, the front door or an "
                f"alias; import the module that defines the name"
            )
        elif order[dst] > order[src]:
            out.append(
                f"{e.path}:{e.line}: {e.source} ({src}) imports {e.target} ({dst}), a layer above"
            )
    # cycles: strongly connected components of more than one module (Tarjan, iterative)
    graph: dict[str, set[str]] = {}
    for e in edges:
        graph.setdefault(e.source, set()).add(e.target)
        graph.setdefault(e.target, set())
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    counter = 0
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on.add(start)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        out.append("import cycle: " + " <-> ".join(sorted(comp)))
    return out
