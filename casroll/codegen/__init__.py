"""Generated C code: compile casadi Functions, cache them by content, load them fast.

Rooms (one module per job)
--------------------------
=============================  ==============================================================
:mod:`~.functions`             the controller's Function set (law, closed loop, RK4 step,
                               rollout, f, g, contact forces) of a ``Tracker``
:mod:`~.rollouts`              the RK4 step and rollout builders (SX or MX)
:mod:`~.manifest`              hashes, ``manifest.json`` and build stamps, change logs
:mod:`~.sources`               the *generate* step: C sources + manifest in a folder
:mod:`~.standalone`            a controller's CMake project, layout header and
                               allocation-free C wrapper (built without Python)
:mod:`~.compiler`              the *build* step: compiler driver, folder lock, cache
:mod:`~.loader`                the *load* step: ``casadi.external`` and buffer()-based calls
:mod:`~.library`               :func:`compile_functions`: any Functions, cached by content
:mod:`~.fastlaw`               :func:`compiled_law`: a tracker's law for numeric calls,
                               compiled (``tracker.law`` is the SX Function: the VM)
:mod:`~.model`                 a tracker's controller: :func:`generate`, :func:`build`,
                               :func:`load` (the committed ``generated/paper_outI``)
:mod:`~.paths`                 the per-user cache and the repository's ``generated/``
=============================  ==============================================================

Stable public API
-----------------
``compile_functions(functions, name, *, cache_dir, flags, cc, jobs) -> CompiledLibrary``
    Generate, compile and load any set of casadi Functions (a sequence: one C file; a
    mapping of group name to sequence: one file per group, compiled in parallel; the
    keywords default to None). Cached in ``<cache>/functions/<name>-<key>`` by the
    serialized Functions, the options and versions; the library inside by flags and
    compiler. A warm cache loads without code generation and without a compiler.
``CompiledLibrary``
    ``.external(name) -> casadi.Function`` (same inputs and outputs as the original),
    ``.fast(name) -> DirectFunction`` (``casadi.Function.buffer()`` on preallocated numpy
    arrays: ``in_np``, ``out_np``, ``call()``; ``fn(*args)`` for convenience),
    ``.names``, ``.library``, ``.directory``, ``.manifest``, ``.build`` (flags and compiler
    actually used, the library's size and SHA-256), ``.cache_hit``, ``.timings``.
``generate``, ``compile_sources``, ``load``, ``build``
    The controller of a tracker as separate steps (``build`` = all three under one
    lock): ``generate(tracker=None, out_dir=None, dt, n_steps) -> Generated``,
    ``compile_sources(out_dir, cc=None, flags=None, jobs=None) -> (library, cache_hit)``,
    ``load(out_dir=None) -> CompiledModel``, ``build(tracker=None, out_dir=None, ...) ->
    CompiledModel``. ``CompiledModel`` is a ``CompiledLibrary`` that also takes short names
    (``"law"``, ``"rollout"``, ``"f"``) and keeps ``.direct`` and ``.model``/``.out_dir``.
``compiled_law(tracker, evaluation="auto", entry="auto") -> CompiledLaw``
    The tracker's law for numeric calls as compiled C (about 0.43 us CPU per call for
    the paper's model through a small compiled Python entry, instead of the SX VM's
    75 us; :mod:`~.fastlaw`); ``.path`` says
    ``"compiled"`` or ``"vm"`` (no compiler, or asked), ``.entry`` ``"extension"`` or
    ``"buffer"``.
``CodegenError`` (``CompilerError``, ``OutputDirError``)
    Every failure: one message that says what is wrong and what to do.

Where files go: :mod:`casroll.codegen.paths` (``$CASROLL_CACHE``, else
``$XDG_CACHE_HOME/casroll``, else ``~/.cache/casroll``; an installed casroll never writes
into its own package). How the cache stays right (content keys, checks under the lock,
verified libraries, no compiler on a hit): :mod:`casroll.codegen.compiler`.
Measurements (flags, per-call times): ``generated/README.md``; the benchmark is
``benchmarks/bench_codegen.py``. The CLI jobs (``casroll codegen``, ``casroll bench``,
``python -m casroll.codegen``) are in :mod:`casroll.cli.codegen`.
"""

from casroll.codegen.compiler import (
    DEFAULT_FLAGS,
    FAST_FLAGS,
    compile_sources,
    find_library,
    resolve_compiler,
)
from casroll.codegen.errors import CodegenError, CompilerError, OutputDirError
from casroll.codegen.fastlaw import CompiledLaw, compiled_law
from casroll.codegen.functions import (
    DEFAULT_DT,
    DEFAULT_STEPS,
    GROUPS,
    controller_functions,
    default_tracker,
    law_functions,
    model_definition,
    model_name,
)
from casroll.codegen.library import cached_library, compile_functions
from casroll.codegen.loader import CompiledLibrary, DirectFunction, load_library
from casroll.codegen.manifest import CODEGEN_OPTIONS, MANIFEST_FORMAT
from casroll.codegen.model import (
    CompiledModel,
    build,
    default_model_dir,
    example_input,
    generate,
    load,
    model_dir,
)
from casroll.codegen.paths import CACHE_ENV, REPO_GENERATED, cache_root, source_checkout
from casroll.codegen.sources import Generated, generate_sources

__all__ = [
    "CACHE_ENV",
    "CODEGEN_OPTIONS",
    "DEFAULT_DT",
    "DEFAULT_FLAGS",
    "DEFAULT_STEPS",
    "FAST_FLAGS",
    "GROUPS",
    "MANIFEST_FORMAT",
    "REPO_GENERATED",
    "CodegenError",
    "CompiledLaw",
    "CompiledLibrary",
    "CompiledModel",
    "CompilerError",
    "DirectFunction",
    "Generated",
    "OutputDirError",
    "build",
    "cache_root",
    "cached_library",
    "compile_functions",
    "compile_sources",
    "compiled_law",
    "controller_functions",
    "default_model_dir",
    "default_tracker",
    "example_input",
    "find_library",
    "generate",
    "generate_sources",
    "law_functions",
    "load",
    "load_library",
    "model_definition",
    "model_dir",
    "model_name",
    "resolve_compiler",
    "source_checkout",
]
