"""Compile any set of casadi Functions, cached by content: :func:`compile_functions`.

The public entry point for code outside the controller (the planner's per-interval
Functions, a sweep's closed loop)::

    from casroll.codegen import compile_functions
    lib = compile_functions([F, G], "my_problem")        # generate, build, load
    F_c = lib.external("F")          # a casadi.Function (external), same signature as F
    fast = lib.fast("F")             # buffer()-based: fast.in_np[0][:] = x; fast.call()

The sources and the library live in ``<cache>/functions/<name>-<key>/`` (the per-user
cache, :mod:`casroll.codegen.paths`; ``cache_dir=`` moves it) where ``key`` hashes the
serialized Functions, the code-generator options and the casadi/casroll versions; the
library inside is keyed by the flags and the compiler (a flags-only change rebuilds). A
warm cache loads at once: no code generation, no compiler. Concurrent processes are
safe (one builds, the others wait on the folder's lock and load its result).

:func:`cached_library` is the same with a caller-supplied key and a factory that makes
the Functions only on a miss (the simulator uses it so that a warm start does not even
build the Functions it would generate).
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import casadi as ca

from casroll.base.version import __version__
from casroll.codegen.compiler import compile_sources, locked, resolve_flags
from casroll.codegen.errors import CodegenError
from casroll.codegen.loader import CompiledLibrary, load_library
from casroll.codegen.manifest import (
    CODEGEN_OPTIONS,
    MANIFEST_FORMAT,
    canonical,
    function_hashes,
    read_manifest,
    read_stamp,
    sha256,
)
from casroll.codegen.paths import cache_root
from casroll.codegen.sources import generate_sources, writable_dir

__all__ = ["cached_library", "compile_functions"]

log = logging.getLogger("casroll.codegen")

Functions = Sequence[ca.Function] | Mapping[str, Sequence[ca.Function]]


def _groups(functions: Functions) -> dict[str, list[ca.Function]]:
    if isinstance(functions, ca.Function):
        functions = [functions]
    if isinstance(functions, Mapping):
        return {g: list(fs) for g, fs in functions.items()}
    return {"functions": list(functions)}


def compile_functions(
    functions: Functions,
    name: str,
    *,
    cache_dir: str | Path | None = None,
    flags: str | Mapping[str, str] | None = None,
    cc: str | None = None,
    jobs: int | None = None,
) -> CompiledLibrary:
    """Generate, compile (cached by content) and load ``functions``.

    Parameters
    ----------
    functions : sequence of casadi.Function, or mapping of group name to sequence
        The Functions to compile (unique names; SX or MX, anything ``CodeGenerator``
        takes). A mapping gives one C file per group, compiled in parallel (worth it for
        large sets); a sequence is one file (group ``"functions"``).
    name : str
        A C identifier: the prefix of the files (``<name>_<group>.c``) and the cache
        folder. The Functions keep their own names.
    cache_dir : path, optional
        Root of the cache (default ``<per-user cache>/functions``).
    flags : str or mapping, optional
        Compiler flags for every group or per group (default
        :data:`~casroll.codegen.compiler.FAST_FLAGS`; ``-fPIC`` is always added). Part
        of the library's key: other flags, another library.
    cc : str, optional
        The C compiler (default ``$CC``, else ``cc``/``gcc``); resolved only to compile.
    jobs : int, optional
        Parallel compiler processes (default: the number of CPUs).

    Returns
    -------
    CompiledLibrary
        ``.external(name)`` (``casadi.Function``), ``.fast(name)`` (buffer-based), the
        manifest, the build stamp (flags used, library size and SHA-256), ``cache_hit``.

    Raises
    ------
    CompilerError, OutputDirError, CodegenError
        No compiler or a failing one (with its stderr), an unwritable cache, a corrupt
        cache entry that cannot be rebuilt.
    """
    groups = _groups(functions)
    if not groups or not all(groups.values()):
        raise ValueError("compile_functions: need at least one casadi.Function")
    hashes = function_hashes([F for fs in groups.values() for F in fs])
    key = {"functions": hashes, "groups": {g: [F.name() for F in fs] for g, fs in groups.items()}}
    root = Path(cache_dir) if cache_dir is not None else cache_root() / "functions"
    return cached_library(name, key, lambda: groups, cache_dir=root, flags=flags, cc=cc, jobs=jobs)


def cached_library(
    name: str,
    key: dict,
    make: Callable[[], Mapping[str, Sequence[ca.Function]]],
    *,
    cache_dir: str | Path | None = None,
    flags: str | Mapping[str, str] | None = None,
    cc: str | None = None,
    jobs: int | None = None,
    definition: dict | None = None,
    cold_message: str | None = None,
    rewrite: Callable[[str, str], str] | None = None,
) -> CompiledLibrary:
    """The library of the Functions ``make()`` returns, cached under ``key``.

    ``key`` (JSON-able) must determine the Functions completely; together with the
    code-generator options and the casadi and casroll versions it names the folder
    ``<cache_dir>/<name>-<16 hex>``. ``make`` is called only when that folder holds no
    valid build for these flags and compiler. ``cold_message`` is logged (INFO) before a
    cold build, and after it one line with the measured time (wall, and the compiler's
    CPU time: the two differ on a loaded machine). ``rewrite(file_name, text)`` is applied
    to each generated C file (:func:`~casroll.codegen.sources.generate_sources`; ``key``
    must determine it too). See :func:`compile_functions` for the other parameters.
    """
    if not name.isidentifier():
        raise ValueError(f"name must be a C identifier (letters, digits, _), got {name!r}")
    spec = {
        "key": key,
        "format": MANIFEST_FORMAT,
        "codegen_options": CODEGEN_OPTIONS,
        "casadi_version": ca.__version__,
        "casroll_version": __version__,
    }
    root = Path(cache_dir) if cache_dir is not None else cache_root() / "functions"
    folder = root / f"{name}-{sha256(canonical(spec))[:16]}"
    tic = time.perf_counter()
    hit = _load_hit(folder, cc, flags)
    if hit is not None:
        return hit
    writable_dir(folder)
    with locked(folder):
        hit = _load_hit(folder, cc, flags)  # another process may have built it meanwhile
        if hit is not None:
            return hit
        if cold_message:
            log.info("%s", cold_message)
        children = os.times()
        groups = {g: list(fs) for g, fs in make().items()}
        gen = generate_sources(
            groups, name, folder, {"key": spec, **(definition or {})}, rewrite=rewrite
        )
        generate_s = time.perf_counter() - tic
        lib, _ = compile_sources(folder, cc, flags, jobs, expect_hash=gen.manifest["hash"])
        after = os.times()
        cpu = (after.children_user + after.children_system) - (
            children.children_user + children.children_system
        )
        log.info(
            "%s: built in %.1f s (generating %.1f s, compiling %.1f s wall, %.1f s compiler "
            "CPU); cached in %s: later runs load it at once",
            name,
            time.perf_counter() - tic,
            generate_s,
            time.perf_counter() - tic - generate_s,
            cpu,
            folder,
        )
    return CompiledLibrary(
        name,
        folder,
        lib,
        gen.manifest,
        read_stamp(lib.with_suffix(".json")) or {},
        cache_hit=False,
        timings={"generate_s": generate_s, "compile_s": time.perf_counter() - tic - generate_s},
    )


def _load_hit(folder: Path, cc, flags) -> CompiledLibrary | None:
    """The folder's valid build for exactly these flags and compiler, else None."""
    try:
        manifest = read_manifest(folder / "manifest.json")
    except CodegenError as err:
        log.warning("%s; rebuilding", err)
        return None
    if manifest is None:
        return None
    strict = resolve_flags(manifest["groups"], flags)
    try:
        tic = time.perf_counter()
        lib = load_library(folder, cc, strict)
    except CodegenError:
        return None
    return CompiledLibrary(
        lib.name,
        lib.directory,
        lib.library,
        lib.manifest,
        lib.build,
        cache_hit=True,
        timings={"load_s": time.perf_counter() - tic},
    )
