"""The planner's per-interval Functions as compiled C, cached by content hash.

IPOPT spends its function-evaluation time in four small SX Functions of one collocation
interval (:attr:`ocp.collocation.Transcription.blocks`: the interval's constraints and
cost, their Jacobian, the cost gradient, the Hessian of the Lagrangian), each mapped over
the ``N`` intervals. :func:`compile_blocks` generates their C (one file per Function, so
that the compiler runs them in parallel), compiles it into one shared library in the
per-user cache and returns ``casadi.external`` Functions of the same signatures;
:meth:`~ocp.collocation.Transcription.derivatives` takes them in place of the SX ones.
Only these per-interval Functions are compiled, never the expanded NLP (at N = 20 that was
174 MB of C that gcc did not finish in 25 min): the C does not grow with ``N``.

Cache
-----
``$CASROLL_CACHE``, else ``$XDG_CACHE_HOME/casroll``, else ``~/.cache/casroll``; the
planner's libraries are under ``ocp/<key>/`` where ``key`` hashes the generated C of every
Function, the compiler (path and ``--version``), the flags and the CasADi version. A
changed model, problem structure or collocation scheme changes the C and so the key; an
unchanged one finds its library and loads it (no compiler run). A library is built in a
temporary folder and moved into place when complete, under a lock, so an interrupted or
concurrent build never leaves a half library that is later trusted.

The compiled code is the SX Functions' own operations in the same order (``-ffp-contract
=off``: no fused multiply-adds), so it agrees with the SX virtual machine to round-off
(``tests/test_ocp_compiled.py`` holds them to 1e-12 on random inputs).
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import logging
import os
import shlex
import shutil
import subprocess
import tempfile
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca

__all__ = [
    "DEFAULT_FLAGS",
    "BlocksCompileError",
    "CompiledBlocks",
    "cache_root",
    "compile_blocks",
]

log = logging.getLogger(__name__)

#: C compiler flags (``-fPIC`` is always added). ``-O1``: the Jacobian and Hessian files
#: (2-3 MB of straight-line C each) compile in 6-10 s instead of 35-45 s at ``-O2``, and
#: run within a factor 2 of it (measured on the paper-sized plan).
DEFAULT_FLAGS = "-O1 -ffp-contract=off"
#: Layout version of the cache entries (part of the key).
CACHE_FORMAT = 1


class BlocksCompileError(RuntimeError):
    """No compiler, a compiler failure or an unusable cache; the message says what to do."""


def cache_root() -> Path:
    """The per-user cache: ``$CASROLL_CACHE``, ``$XDG_CACHE_HOME/casroll``, ``~/.cache/casroll``."""
    if os.environ.get("CASROLL_CACHE"):
        return Path(os.environ["CASROLL_CACHE"]).expanduser()
    if os.environ.get("XDG_CACHE_HOME"):
        return Path(os.environ["XDG_CACHE_HOME"]).expanduser() / "casroll"
    return Path.home() / ".cache" / "casroll"


@dataclass(frozen=True)
class CompiledBlocks:
    """Result of :func:`compile_blocks`.

    Attributes
    ----------
    functions : role -> ``casadi.external`` of the compiled library.
    library : the shared library.
    key : the cache key (hash of the sources, compiler, flags and CasADi version).
    cache_hit : whether the library was already in the cache.
    seconds : time spent generating, hashing, compiling (on a miss) and loading [s].
    """

    functions: dict[str, ca.Function]
    library: Path
    key: str
    cache_hit: bool
    seconds: float
    info: dict = field(default_factory=dict)


def _sha256(data: str | bytes) -> str:
    return hashlib.sha256(data.encode() if isinstance(data, str) else data).hexdigest()


def _compiler(cc: str | None) -> tuple[list[str], str]:
    """``(command, 'path version')`` of the C compiler (``cc``, ``$CC``, ``cc`` or ``gcc``)."""
    cc = cc or os.environ.get("CC") or next((c for c in ("cc", "gcc") if shutil.which(c)), None)
    if cc is None:
        raise BlocksCompileError(
            "no C compiler found (tried $CC, cc and gcc on PATH): install gcc "
            "(e.g. 'apt-get install gcc') or set CC"
        )
    cmd = shlex.split(cc)
    path = shutil.which(cmd[0]) if cmd else None
    if path is None:
        raise BlocksCompileError(f"C compiler {cc!r} not found: install gcc or set CC")
    try:
        v = subprocess.run([*cmd, "--version"], capture_output=True, text=True, timeout=30)
        version = (v.stdout or v.stderr).strip().splitlines()[0] if v.returncode == 0 else "?"
    except (OSError, subprocess.TimeoutExpired, IndexError):
        version = "?"
    return cmd, f"{path} {version}"


@contextlib.contextmanager
def _locked(directory: Path) -> Iterator[None]:
    with open(directory / ".lock", "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _source(F: ca.Function) -> str:
    cg = ca.CodeGenerator(f"{F.name()}.c", {"with_header": False})
    cg.add(F)
    return cg.dump()


def _run(jobs: list[list[str]], n_jobs: int) -> None:
    """Run compiler commands, ``n_jobs`` at a time; raise with the stderr tail on failure."""
    pending, running, failed = list(jobs), [], None
    try:
        while pending or running:
            while pending and len(running) < n_jobs and failed is None:
                cmd = pending.pop(0)
                try:
                    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
                except OSError as err:
                    raise BlocksCompileError(f"cannot run the C compiler: {err}") from None
                running.append((proc, cmd))
            if not running:
                break
            proc, cmd = running.pop(0)
            _, err = proc.communicate()
            if proc.returncode != 0 and failed is None:
                failed = (cmd, err.decode(errors="replace"))
    finally:
        for proc, _ in running:
            proc.kill()
            proc.wait()
    if failed is not None:
        cmd, err = failed
        tail = "\n".join(err.strip().splitlines()[-20:])
        raise BlocksCompileError(
            f"the C compiler failed on:\n  {shlex.join(cmd)}\n{tail}\n"
            "Check the compiler installation (or set CC) and the flags."
        )


def compile_blocks(
    functions: Mapping[str, ca.Function],
    flags: str = DEFAULT_FLAGS,
    cc: str | None = None,
    cache: str | Path | None = None,
    quiet: bool = False,
) -> CompiledBlocks:
    """Compile ``functions`` (role -> SX Function) into the cache, or load them from it.

    Parameters
    ----------
    functions : the Functions by role (e.g. :attr:`Transcription.blocks`); names must be
        distinct C identifiers.
    flags : C compiler flags (``-fPIC`` is always added).
    cc : C compiler command (default ``$CC``, else ``cc`` or ``gcc``).
    cache : cache root (default :func:`cache_root`).
    quiet : log the one-time compile at DEBUG instead of INFO.

    Raises
    ------
    BlocksCompileError
        No compiler, a failed compile or a cache folder that cannot be written.
    """
    tic = time.perf_counter()
    names = [F.name() for F in functions.values()]
    if len(set(names)) != len(names):
        raise ValueError(f"function names must be distinct, got {names}")
    sources = {F.name(): _source(F) for F in functions.values()}
    cmd, compiler = _compiler(cc)
    stamp = {
        "format": CACHE_FORMAT,
        "casadi": ca.__version__,
        "compiler": compiler,
        "flags": flags,
        "sources": {n: _sha256(s) for n, s in sorted(sources.items())},
    }
    key = _sha256(json.dumps(stamp, sort_keys=True))[:16]
    root = Path(cache).expanduser() if cache is not None else cache_root()
    base = root / "ocp"
    final = base / key
    lib = final / "libblocks.so"
    hit = lib.is_file() and (final / "build.json").is_file()
    if not hit:
        try:
            base.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise BlocksCompileError(
                f"cannot create the cache folder {base}: {err.strerror or err}; set "
                "CASROLL_CACHE to a writable folder"
            ) from None
        with _locked(base):
            hit = lib.is_file() and (final / "build.json").is_file()  # built meanwhile?
            if not hit:
                _build(sources, cmd, flags, stamp, base, final, quiet)
    out = {role: ca.external(F.name(), str(lib)) for role, F in functions.items()}
    seconds = time.perf_counter() - tic
    if hit:
        log.debug("planner functions: cache hit %s (%.2f s)", lib, seconds)
    return CompiledBlocks(out, lib, key, hit, seconds, stamp)


def _build(sources, cmd, flags, stamp, base: Path, final: Path, quiet: bool) -> None:
    level = logging.DEBUG if quiet else logging.INFO
    total = sum(len(s) for s in sources.values())
    log.log(
        level,
        "compiling the planner's per-interval functions (%.1f MB of C, one-time; cached in %s)",
        total / 1e6,
        base,
    )
    tic = time.perf_counter()
    tmp = Path(tempfile.mkdtemp(dir=base, prefix=".build-"))
    try:
        objects, jobs = [], []
        # Largest first: with two compiler processes the long files start at once.
        for name, src in sorted(sources.items(), key=lambda kv: -len(kv[1])):
            c = tmp / f"{name}.c"
            c.write_text(src)
            o = tmp / f"{name}.o"
            jobs.append([*cmd, *shlex.split(flags), "-fPIC", "-c", str(c), "-o", str(o)])
            objects.append(str(o))
        _run(jobs, max(1, os.cpu_count() or 1))
        _run([[*cmd, "-shared", "-o", str(tmp / "libblocks.so"), *objects, "-lm"]], 1)
        for o in objects:
            Path(o).unlink()
        seconds = time.perf_counter() - tic
        (tmp / "build.json").write_text(
            json.dumps({**stamp, "compile_seconds": round(seconds, 2)}, indent=2, sort_keys=True)
        )
        if final.exists():  # an incomplete entry (library or stamp missing)
            shutil.rmtree(final)
        os.replace(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    log.log(level, "compiled the planner's functions in %.1f s: %s", seconds, final)
