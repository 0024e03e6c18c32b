"""A tracker's controller as generated C: :func:`generate`, :func:`build`, :func:`load`.

The three steps, each callable on its own (acados' split):

* :func:`generate` writes the controller's sources and ``manifest.json`` to a folder
  (:func:`~casroll.codegen.functions.controller_functions`; lazy and deterministic);
* :func:`~casroll.codegen.compiler.compile_sources` compiles a folder (cached by content);
* :func:`load` loads a folder's valid build (no compiler needed, nothing written).

:func:`build` does all three under the folder's lock. Folders: the default model's
committed sources are the repository's ``generated/paper_outI`` in a source checkout;
without an ``out_dir`` any other model, and the default model of an installed casroll,
go to the per-user cache (``<cache>/models/<model>-<hash>``, see
:mod:`casroll.codegen.paths`), never into the installed package.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from casroll.codegen.compiler import compile_sources, locked
from casroll.codegen.functions import (
    DEFAULT_DT,
    DEFAULT_STEPS,
    controller_functions,
    default_tracker,
    model_definition,
    model_name,
)
from casroll.codegen.loader import CompiledLibrary, load_library
from casroll.codegen.manifest import canonical, read_stamp, sha256
from casroll.codegen.paths import REPO_GENERATED, cache_root, source_checkout
from casroll.codegen.sources import Generated, generate_sources
from casroll.codegen.standalone import standalone_files
from casroll.control.law import OUTPUT_I, Tracker
from casroll.model.system import paper_system

__all__ = [
    "CompiledModel",
    "build",
    "default_model_dir",
    "example_input",
    "generate",
    "load",
    "model_dir",
]


@dataclass(frozen=True, eq=False)
class CompiledModel(CompiledLibrary):
    """A compiled controller (:func:`build`, :func:`load`): a :class:`CompiledLibrary`
    whose Functions are also found by short name (``"law"``, ``"f"``).

    ``model`` and ``out_dir`` are the library's ``name`` and ``directory``.
    """

    @property
    def model(self) -> str:
        return self.name

    @property
    def out_dir(self) -> Path:
        return self.directory

    def full_name(self, name: str) -> str:
        """``"law"`` -> ``"<model>_law"``; ``"f"`` -> ``"<system>_f"``; full names pass."""
        if name in self.names:
            return name
        for cand in (f"{self.model}_{name}", f"{self.manifest['definition']['system']}_{name}"):
            if cand in self.names:
                return cand
        raise KeyError(f"{name!r} is not generated; available: {', '.join(self.names)}")


def default_model_dir() -> Path:
    """The default model's sources: the repository's ``generated/paper_outI`` in a source
    checkout, else ``<cache>/models/paper_outI`` (an installed casroll)."""
    if source_checkout():
        return REPO_GENERATED / "paper_outI"
    return cache_root() / "models" / "paper_outI"


def _is_default(tracker: Tracker, dt: float, n_steps: int) -> bool:
    return model_definition(tracker, dt, n_steps) == model_definition(
        default_tracker(), DEFAULT_DT, DEFAULT_STEPS
    )


def model_dir(tracker: Tracker, dt: float = DEFAULT_DT, n_steps: int = DEFAULT_STEPS) -> Path:
    """Where :func:`generate` puts ``tracker``'s sources without an ``out_dir``.

    The default model: :func:`default_model_dir`; any other:
    ``<cache>/models/<model>-<12 hex of its definition>``.
    """
    if _is_default(tracker, dt, n_steps):
        return default_model_dir()
    key = sha256(canonical(model_definition(tracker, dt, n_steps)))[:12]
    return cache_root() / "models" / f"{model_name(tracker)}-{key}"


def generate(
    tracker: Tracker | None = None,
    out_dir: str | Path | None = None,
    dt: float = DEFAULT_DT,
    n_steps: int = DEFAULT_STEPS,
) -> Generated:
    """Write the C sources and ``manifest.json`` of ``tracker``'s controller to ``out_dir``.

    Beside the CasADi C: ``CMakeLists.txt``, ``<model>_layout.h`` and the real-time
    wrapper ``<model>_rt.h/.c`` (:mod:`casroll.codegen.standalone`), so that the folder
    builds without Python (``examples/c``).

    Parameters
    ----------
    tracker : Tracker, optional
        Default :func:`default_tracker` (its lean formulation is generated).
    out_dir : path, optional
        Default :func:`model_dir` (the repository's ``generated/paper_outI`` for the
        default model in a source checkout, else the per-user cache).
    dt, n_steps : float, int
        RK4 step [s] and rollout length.

    Files are rewritten only if their content changes; every changed manifest field is
    logged. Raises :class:`OutputDirError` if ``out_dir`` must be written and cannot.
    """
    tracker = default_tracker() if tracker is None else tracker
    out = _out(out_dir, tracker, dt, n_steps)
    tic = time.perf_counter()
    functions = controller_functions(tracker, dt, n_steps)
    definition = model_definition(tracker, dt, n_steps)
    name = model_name(tracker)
    extra = standalone_files(name, functions, tracker.layout, tracker.system.name, dt, n_steps)
    gen = generate_sources(functions, name, out, definition, extra)
    return Generated(gen.out_dir, gen.manifest, gen.changed, time.perf_counter() - tic)


def _out(out_dir, tracker, dt, n_steps) -> Path:
    if out_dir is None:
        return model_dir(tracker, dt, n_steps)
    return Path(out_dir).expanduser().resolve()


def load(out_dir: str | Path | None = None, cc: str | None = None, flags=None) -> CompiledModel:
    """The compiled model of ``out_dir`` (default :func:`default_model_dir`), loaded.

    Needs no compiler and writes nothing. Without ``flags``: the build with the default
    flags, else the folder's latest build. Raises
    :class:`~casroll.codegen.errors.CodegenError` if there is no valid build (missing,
    stale or corrupt library).
    """
    out = default_model_dir() if out_dir is None else out_dir
    return load_library(out, cc, flags, cls=CompiledModel)


def build(
    tracker: Tracker | None = None,
    out_dir: str | Path | None = None,
    dt: float = DEFAULT_DT,
    n_steps: int = DEFAULT_STEPS,
    cc: str | None = None,
    flags: str | Mapping[str, str] | None = None,
    jobs: int | None = None,
) -> CompiledModel:
    """Generate (if changed), compile (if needed) and load ``tracker``'s controller.

    Generating and compiling run under the folder's lock, so concurrent builds of
    different models into one folder each get their own library. See :func:`generate`
    and :func:`~casroll.codegen.compiler.compile_sources` for the parameters and errors.
    """
    tracker = default_tracker() if tracker is None else tracker
    out = _out(out_dir, tracker, dt, n_steps)
    with contextlib.suppress(OSError):  # generate raises a clear error if it must write
        out.mkdir(parents=True, exist_ok=True)
    with locked(out):
        gen = generate(tracker, out, dt, n_steps)
        tic = time.perf_counter()
        lib, hit = compile_sources(out, cc, flags, jobs, expect_hash=gen.manifest["hash"])
        compile_s = time.perf_counter() - tic
    return CompiledModel(
        gen.manifest["model"],
        out,
        lib,
        gen.manifest,
        read_stamp(lib.with_suffix(".json")) or {},
        cache_hit=hit and not gen.changed,
        timings={"generate_s": gen.seconds, "compile_s": compile_s},
    )


def example_input(
    x0: Sequence[float],
    params: Sequence[float],
    reference,
    dt: float = DEFAULT_DT,
    title: str = "",
    layout=None,
) -> str:
    """The input file of ``examples/c`` (``main.c``, ``bench_law.c``): plain numbers.

    ``x0`` (nx), ``params`` (nparams), ``dt`` and one line ``start goal t0 t1`` per output
    of a :class:`~casroll.control.references.Quintic` reference (ny lines); ``#`` starts a comment.
    ``layout`` (default: the paper model's, 38 / 23 / 10) gives the sizes and names.
    """
    lay = Tracker(paper_system(), OUTPUT_I).layout if layout is None else layout
    x0, params = np.asarray(x0, float).ravel(), np.asarray(params, float).ravel()
    if x0.size != lay.nx or params.size != lay.nparams or reference.n != lay.ny:
        raise ValueError(
            f"example_input: need x0 ({lay.nx}), params ({lay.nparams}) and a "
            f"{lay.ny}-output reference"
        )
    lines = [f"# casroll C example input{': ' + title if title else ''}", f"# x0 ({lay.nx})"]
    lines += [f"{v:.17g}" for v in x0]
    lines += [
        f"# params ({lay.nparams}): {', '.join(lay.params.block_names)}",
        *[f"{v:.17g}" for v in params],
    ]
    lines += ["# dt [s]", f"{dt:.17g}", "# reference (quintic), per output: start goal t0 t1"]
    for row in zip(reference.start, reference.goal, reference.t0, reference.t1, strict=True):
        lines.append(" ".join(f"{v:.17g}" for v in row))
    return "\n".join(lines) + "\n"
