"""The *build* step: compile a folder of generated sources into a shared library, cached.

:func:`compile_sources` compiles ``<name>_<group>.c`` of a folder written by
:func:`~casroll.codegen.sources.generate_sources` (one compiler process per group, in
parallel) and links ``lib<name>_<key>.so``. The cache:

* **Key by content.** ``key`` is the SHA-256 of the manifest's hash (the Functions, the
  sources, the options and versions), the flags of every group, the compiler as
  requested (``cc``, ``$CC`` or ``cc``) and, for ``-march=native``, the host's CPU
  (:func:`host_id`). A library's file name holds its key, so two models, two flag sets
  or two compilers never share a file, and a process never mistakes a rebuilt library
  for one it already loaded.
* **Check under the lock.** The folder is locked (``fcntl.flock`` on ``.lock``, reentrant
  within a process) while the manifest and the sources are checked against each other
  and the library is looked up or built, so concurrent builds of different models into
  one folder cannot hand one process another's library.
* **Verify before trusting.** The build stamp ``lib<name>_<key>.json`` records the
  library's size and SHA-256; a library that does not match (truncated, overwritten) is
  rebuilt, never loaded (loading a truncated ``.so`` kills the process with SIGBUS).
* **A valid cache needs no compiler.** The compiler is resolved (``which``, ``--version``)
  only when something must be compiled.
* **Read-only sources.** A folder that cannot be written (e.g. a read-only checkout) is
  used as is when it holds a valid library; otherwise the library is built in the per-user
  cache (:func:`~casroll.codegen.paths.cache_root`) from the sources where they are.
* Libraries get mode 0755 (loadable by other users); the compiler writes into a private
  temporary folder that is removed on any exit, Ctrl-C included (KeyboardInterrupt is
  re-raised after the compiler processes are stopped).
* **Stale leftovers are cleaned.** A process killed outright (``kill -9``, power loss)
  cannot remove its temporary folder ``build/.compile-<host>-<pid>-XXXX`` nor the
  half-written stamp files (``.<name>.json.XXXX.json``) of :func:`write_text`. The next
  build of the folder removes them, under the folder's lock (:func:`clean_stale`): a
  leftover is stale when its owner process is gone (same host, pid not running) or when
  it is older than :data:`STALE_AFTER_S`. A live compile's folder is never touched: its
  owner holds the lock (so no other build cleans meanwhile) and its pid runs. The
  ``.lock`` files stay: an ``flock`` dies with its process, so a lock file left by a
  killed process never blocks anyone, and deleting lock files would race.
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
import platform
import shlex
import shutil
import signal
import subprocess
import tempfile
import threading
import time
from collections.abc import Iterator, Mapping
from pathlib import Path

from casroll.codegen.errors import CodegenError, CompilerError
from casroll.codegen.manifest import (
    canonical,
    changes,
    file_hash,
    json_text,
    read_manifest,
    read_stamp,
    sha256,
)
from casroll.codegen.paths import cache_root
from casroll.codegen.sources import is_writable, writable_dir, write_text

__all__ = [
    "DEFAULT_FLAGS",
    "FAST_FLAGS",
    "STALE_AFTER_S",
    "clean_stale",
    "compile_sources",
    "compiler_request",
    "find_library",
    "host_id",
    "library_ok",
    "locked",
    "resolve_compiler",
    "resolve_flags",
]

log = logging.getLogger("casroll.codegen")

#: Flags of code on the hot path: host vector instructions (``-march=native``) without
#: contracting ``a*b + c`` into FMAs (``-ffp-contract=off``), so the compiled code equals
#: the SX virtual machine to round-off; ``-fno-semantic-interposition`` lets gcc inline
#: CasADi's small helpers despite ``-fPIC``. Measurements: ``generated/README.md``.
FAST_FLAGS = "-O2 -fno-semantic-interposition -march=native -ffp-contract=off"
#: Compile flags of the controller's source groups (``-fPIC`` is always added); any other
#: group gets ``DEFAULT_FLAGS["control"]``. The one source of the default flags: the
#: config's ``codegen.flags = ""`` means these. ``f``, ``g`` and ``contact_forces`` are off
#: the control path: ``-O0`` (two UR5s: 1.0 s CPU per file instead of 6.4 / 4.9 s at
#: ``-O1``, calls 77 / 123 us instead of 58 / 95 us; ``benchmarks/bench_ur5.py``).
DEFAULT_FLAGS: dict[str, str] = {
    "control": FAST_FLAGS,
    "dynamics": "-O0",
    "forces": "-O0",
}


def resolve_flags(groups, flags: str | Mapping[str, str] | None) -> dict[str, str]:
    """The flags of each group: ``flags`` for all (str), per group (dict), or defaults."""
    out = {g: DEFAULT_FLAGS.get(g, DEFAULT_FLAGS["control"]) for g in groups}
    if isinstance(flags, str):
        out = dict.fromkeys(groups, flags)
    elif flags is not None:
        unknown = set(flags) - set(groups)
        if unknown:
            raise ValueError(
                f"flags for unknown source groups {sorted(unknown)}; groups: {list(groups)}"
            )
        out.update(flags)
    return out


def compiler_request(cc: str | None) -> str:
    """The compiler as asked for (not resolved): ``cc``, else ``$CC``, else ``"cc"``."""
    if cc:
        return cc
    return os.environ.get("CC") or "cc"


def host_id(flags: Mapping[str, str]) -> str:
    """The machine, and for ``-march=native`` its CPU (model and feature flags)."""
    ident = platform.machine()
    if any("-march=native" in f or "-mtune=native" in f for f in flags.values()):
        cpu = ""
        with contextlib.suppress(OSError):
            lines = Path("/proc/cpuinfo").read_text().splitlines()
            keep = [ln for ln in lines if ln.startswith(("model name", "flags", "Features"))]
            cpu = "\n".join(dict.fromkeys(keep))
        ident += " native:" + sha256(cpu or platform.processor() or "?")[:16]
    return ident


def resolve_compiler(cc: str | None) -> tuple[list[str], str, str]:
    """``(command, resolved path, version line)`` of the C compiler.

    Raises :class:`CompilerError` (what was tried, how to fix) if there is none.
    """
    origin = "argument cc"
    if cc is None and os.environ.get("CC"):
        cc, origin = os.environ["CC"], "the CC environment variable"
    if cc is None:
        for cand in ("cc", "gcc"):
            if shutil.which(cand):
                cc, origin = cand, "PATH"
                break
        else:
            raise CompilerError(
                "no C compiler found (tried cc and gcc on PATH). Install gcc (e.g. "
                "'apt-get install gcc') or set CC to a C compiler."
            )
    cmd = shlex.split(cc)
    path = shutil.which(cmd[0]) if cmd else None
    if path is None:
        raise CompilerError(
            f"C compiler {cc!r} (from {origin}) not found. Install gcc (e.g. "
            f"'apt-get install gcc') or set CC to a working C compiler."
        )
    try:
        v = subprocess.run(
            [*cmd, "--version"], capture_output=True, text=True, timeout=30, check=False
        )
        version = (v.stdout or v.stderr).strip().splitlines()[0] if v.returncode == 0 else "?"
    except (OSError, subprocess.TimeoutExpired, IndexError):
        version = "?"
    return cmd, path, version


_held: dict[str, int] = {}
_held_guard = threading.Lock()
_path_locks: dict[str, threading.RLock] = {}


@contextlib.contextmanager
def locked(directory: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``directory`` (``.lock``): across processes (flock) and
    threads; reentrant within a thread. A folder that cannot be written is not locked
    (nothing can be built there)."""
    key = str(Path(directory).resolve())
    with _held_guard:
        rlock = _path_locks.setdefault(key, threading.RLock())
    with rlock:
        if _held.get(key):
            _held[key] += 1
            try:
                yield
            finally:
                _held[key] -= 1
            return
        try:
            fh = open(Path(key) / ".lock", "a")  # noqa: SIM115 - held for the block
        except OSError:
            yield
            return
        with fh:
            fcntl.flock(fh, fcntl.LOCK_EX)
            _held[key] = 1
            try:
                yield
            finally:
                _held[key] = 0
                fcntl.flock(fh, fcntl.LOCK_UN)


#: Age [s] after which a leftover temporary of a build folder is stale whoever made it (a
#: folder of another host sharing the file system, a pid reused since, a stamp's
#: temporary, a leftover of a casroll that did not name the owner). An hour: far above any
#: compile (the largest, two UR5s' controller, takes about a minute of CPU per file).
STALE_AFTER_S = 3600.0
_TMP_PREFIX = ".compile-"


def _host_tag() -> str:
    """A short file-name-safe tag of this host (in temporary folders' names)."""
    return sha256(platform.node() or "?")[:8]


def _pid_running(pid: int) -> bool:
    """Whether process ``pid`` exists on this host (a zombie awaiting its parent counts as
    gone: it will never clean up)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    with contextlib.suppress(OSError):
        status = Path(f"/proc/{pid}/status").read_text()
        state = next((ln.split()[1] for ln in status.splitlines() if ln.startswith("State:")), "")
        return state not in ("Z", "X")
    return True


def _owner(name: str) -> tuple[str, int] | None:
    """``(host tag, pid)`` of a temporary folder's name ``.compile-<host>-<pid>-XXXX``;
    None for a name without an owner (made by an older casroll)."""
    parts = name[len(_TMP_PREFIX) :].split("-")
    if len(parts) >= 3 and parts[1].isdigit():
        return parts[0], int(parts[1])
    return None


def _is_stale(path: Path, now: float) -> bool:
    try:
        age = now - path.lstat().st_mtime
    except OSError:
        return False  # gone meanwhile
    if age > STALE_AFTER_S:
        return True
    if path.name.startswith(_TMP_PREFIX):
        owner = _owner(path.name)
        if owner is not None and owner[0] == _host_tag():
            return not _pid_running(owner[1])
    return False


def clean_stale(build_dir: Path) -> list[Path]:
    """Remove the stale leftovers of killed builds from ``build_dir``; returns them.

    Call with the folder's lock held (:func:`compile_sources` does). Leftovers are the
    temporary compile folders ``.compile-*`` and :func:`write_text`'s temporaries of the
    stamps (``.<name>.json.*.json``); stale: the owner process is gone (same host), or the
    leftover is older than :data:`STALE_AFTER_S` (module docstring). Nothing else is
    touched; a leftover that cannot be removed is logged and left.
    """
    build_dir = Path(build_dir)
    now = time.time()
    removed = []
    try:
        entries = list(build_dir.iterdir())
    except OSError:
        return removed
    for p in entries:
        n = p.name
        tmp_dir = n.startswith(_TMP_PREFIX)
        tmp_stamp = n.startswith(".") and n.endswith(".json") and ".json." in n[1:]
        if not (tmp_dir or tmp_stamp) or not _is_stale(p, now):
            continue
        try:
            if tmp_dir and p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()
        except OSError as err:
            log.warning("cannot remove the stale build leftover %s: %s", p, err)
            continue
        removed.append(p)
    if removed:
        log.info(
            "removed %d stale leftover(s) of killed builds in %s: %s",
            len(removed),
            build_dir,
            ", ".join(p.name for p in removed),
        )
    return removed


def _run_parallel(jobs: list[tuple[list[str], Path]], n_jobs: int, cc: str) -> None:
    """Run compiler commands (``cmd, output``), ``n_jobs`` at a time; stop all on error.

    On any exception (KeyboardInterrupt too) the running compilers are killed and the
    exception propagates; the caller removes their outputs.
    """
    pending, running = list(jobs), []
    failed = None
    try:
        while pending or running:
            while pending and len(running) < n_jobs and failed is None:
                cmd, out = pending.pop(0)
                log.debug("compiling: %s", shlex.join(cmd))
                try:  # own process group: stopping it stops cc1, as, ld too
                    proc = subprocess.Popen(
                        cmd,
                        stdout=subprocess.PIPE,
                        stderr=subprocess.PIPE,
                        text=True,
                        process_group=0,
                    )
                except OSError as err:
                    raise CompilerError(
                        f"cannot run the C compiler {cc!r}: {err}. Install gcc or set CC."
                    ) from None
                running.append((proc, cmd, out))
            if failed is not None and not running:
                break
            proc, cmd, out = running[0]
            _, err = proc.communicate()
            running.pop(0)
            if proc.returncode != 0:
                failed = failed or (cmd, err)
    finally:
        for proc, _, _ in running:
            with contextlib.suppress(OSError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.kill()
            proc.wait()
    if failed is not None:
        cmd, err = failed
        tail = "\n".join(err.strip().splitlines()[-30:])
        raise CompilerError(
            f"the C compiler {cc!r} failed (exit status != 0) on:\n  {shlex.join(cmd)}\n"
            f"{tail}\nCheck the compiler installation (install gcc, or set CC) and the flags."
        )


def library_ok(library: Path, stamp: dict | None) -> bool:
    """Whether ``library`` is the file its build stamp describes (size and SHA-256)."""
    if stamp is None or stamp.get("library") != library.name:
        return False
    try:
        if library.stat().st_size != stamp["size"]:
            return False
    except OSError:
        return False
    return file_hash(library) == stamp["sha256"]


def _stamp_path(library: Path) -> Path:
    return library.with_suffix(".json")


def _build_key(manifest: dict, flags: dict[str, str], cc: str) -> dict:
    return {
        "model_hash": manifest["hash"],
        "flags": flags,
        "compiler": cc,
        "host": host_id(flags),
    }


def _check_sources(out: Path, manifest: dict) -> None:
    bad = [n for n, h in manifest["sources"].items() if file_hash(out / n) != h]
    if bad:
        raise CodegenError(
            f"sources in {out} do not match manifest.json (missing or modified: "
            f"{', '.join(bad)}); regenerate them with casroll.codegen.generate"
        )


def find_library(
    out_dir: str | Path,
    cc: str | None = None,
    flags: str | Mapping[str, str] | None = None,
) -> tuple[Path, dict] | None:
    """The valid library of ``out_dir`` for these flags and compiler, or None.

    Without ``flags``: the build with the default flags, else the latest valid build.

    Looks in ``out_dir/build`` and in the per-user cache (where the libraries of
    read-only source folders go); checks the sources against the manifest and the
    library against its stamp. Compiles nothing and needs no compiler.
    """
    out = Path(out_dir).expanduser().resolve()
    manifest = read_manifest(out / "manifest.json", missing_ok=False)
    _check_sources(out, manifest)
    per_group = resolve_flags(manifest["groups"], flags)
    spec = _build_key(manifest, per_group, compiler_request(cc))
    name = f"lib{manifest['model']}_{sha256(canonical(spec))[:16]}.so"
    dirs = (out / "build", _fallback_build_dir(manifest))
    for d in dirs:
        lib = d / name
        stamp = read_stamp(_stamp_path(lib))
        if library_ok(lib, stamp):
            return lib, stamp
    if flags is None:  # the latest build, whatever its flags
        for d in dirs:
            stamp = read_stamp(d / "build.json")
            if stamp is not None and stamp["model_hash"] == manifest["hash"]:
                lib = d / stamp["library"]
                if library_ok(lib, read_stamp(_stamp_path(lib))):
                    return lib, stamp
    return None


def _fallback_build_dir(manifest: dict) -> Path:
    return cache_root() / "builds" / f"{manifest['model']}-{manifest['hash'][:16]}"


def compile_sources(
    out_dir: str | Path,
    cc: str | None = None,
    flags: str | Mapping[str, str] | None = None,
    jobs: int | None = None,
    *,
    expect_hash: str | None = None,
) -> tuple[Path, bool]:
    """Compile the sources of ``out_dir`` into ``lib<model>_<key>.so`` (or reuse it).

    Parameters
    ----------
    out_dir : path
        A folder written by a generate step (holds ``manifest.json``).
    cc : str, optional
        C compiler command; default ``$CC``, else ``cc`` or ``gcc`` on PATH.
    flags : str or dict, optional
        Flags for every group, or per group (default :data:`DEFAULT_FLAGS`).
    jobs : int, optional
        Parallel compiler processes (default: the number of CPUs).
    expect_hash : str, optional
        The manifest hash the caller generated; a different manifest on disk (another
        process wrote another model meanwhile) raises :class:`CodegenError`.

    Returns
    -------
    (library, cache_hit) : (Path, bool)
        The library is in ``out_dir/build``, or in the per-user cache when ``out_dir``
        cannot be written. Its build stamp (``.json`` next to it) records the manifest
        hash, the flags and compiler actually used, its size and SHA-256.

    Raises
    ------
    CompilerError
        The compiler is missing or fails (its stderr is in the message).
    OutputDirError
        No folder for the library can be written.
    CodegenError
        No manifest, a manifest of the wrong shape, or sources that do not match it.
    """
    out = Path(out_dir).expanduser().resolve()
    with locked(out):
        manifest = read_manifest(out / "manifest.json", missing_ok=False)
        if expect_hash is not None and manifest["hash"] != expect_hash:
            raise CodegenError(
                f"manifest.json in {out} changed while building (hash "
                f"{manifest['hash'][:12]}, expected {expect_hash[:12]}: another process "
                f"wrote other sources there); build again"
            )
        _check_sources(out, manifest)
        model = manifest["model"]
        per_group = resolve_flags(manifest["groups"], flags)
        request = compiler_request(cc)
        spec = _build_key(manifest, per_group, request)
        key = sha256(canonical(spec))[:16]
        build_dir = out / "build"
        lib = build_dir / f"lib{model}_{key}.so"
        if library_ok(lib, read_stamp(_stamp_path(lib))):
            log.info("%s: cache hit, %s", model, lib)
            return lib, True
        if not is_writable(build_dir):
            build_dir = _fallback_build_dir(manifest)
            lib = build_dir / lib.name
            if library_ok(lib, read_stamp(_stamp_path(lib))):
                log.info("%s: cache hit, %s", model, lib)
                return lib, True
            log.info("%s: %s is read-only: building in %s", model, out, build_dir)
        writable_dir(build_dir)
        ctx = locked(build_dir) if build_dir.parent != out else contextlib.nullcontext()
        with ctx:
            return _compile(out, manifest, build_dir, lib, spec, cc, per_group, jobs), False


def _compile(out, manifest, build_dir, lib, spec, cc, per_group, jobs) -> Path:
    model = manifest["model"]
    old = read_stamp(build_dir / "build.json")
    if lib.exists():
        log.warning(
            "%s: %s does not match its build stamp (truncated or modified): rebuilding",
            model,
            lib,
        )
    elif old is None:
        log.info("%s: no previous build in %s: compiling", model, build_dir)
    else:
        what = changes({k: old.get(k) for k in spec}, spec) or ["no library for this key"]
        log.info("%s: library out of date (%s): rebuilding", model, "; ".join(what))
    cmd, cc_path, cc_version = resolve_compiler(cc)  # only now: a cache hit needs none
    tic = time.perf_counter()
    clean_stale(build_dir)  # under the lock: no live build of this folder but ours
    owner = f"{_TMP_PREFIX}{_host_tag()}-{os.getpid()}-"
    tmp = Path(tempfile.mkdtemp(dir=build_dir, prefix=owner))
    try:
        compile_jobs, objects = [], []
        for g in manifest["groups"]:
            src = out / f"{model}_{g}.c"
            obj = tmp / f"{model}_{g}.o"
            cflags = shlex.split(per_group[g])
            compile_jobs.append(([*cmd, *cflags, "-fPIC", "-c", str(src), "-o", str(obj)], obj))
            objects.append(obj)
        n_jobs = max(1, jobs or os.cpu_count() or 1)
        _run_parallel(compile_jobs, n_jobs, shlex.join(cmd))
        linked = tmp / lib.name
        extra = shlex.split(manifest.get("definition", {}).get("link", ""))  # e.g. a solver's .a
        link = [*cmd, "-shared", "-o", str(linked), *map(str, objects), *extra, "-lm"]
        _run_parallel([(link, linked)], 1, shlex.join(cmd))
        os.chmod(linked, 0o755)  # loadable by other users, whatever the umask
        with open(linked, "rb+") as fh:
            os.fsync(fh.fileno())
        stamp = {
            **spec,
            "sources": manifest["sources"],
            "compiler_path": cc_path,
            "compiler_version": cc_version,
            "library": lib.name,
            "size": linked.stat().st_size,
            "sha256": file_hash(linked),
        }
        os.replace(linked, lib)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    text = json_text(stamp)
    write_text(_stamp_path(lib), text)
    write_text(build_dir / "build.json", text)
    _prune(build_dir, model, keep=lib)
    log.info("%s: compiled %s in %.1f s", model, lib.name, time.perf_counter() - tic)
    return lib


#: Libraries of one name kept per build folder (other keys: other flags, compilers or
#: models built concurrently into one folder); older ones are removed.
KEEP_LIBRARIES = 4


def _prune(build_dir: Path, model: str, keep: Path) -> None:
    libs = sorted(
        (p for p in build_dir.glob(f"lib{model}_*.so") if p != keep),
        key=lambda p: p.stat().st_mtime,
        reverse=True,
    )
    for old in libs[KEEP_LIBRARIES - 1 :]:
        old.unlink(missing_ok=True)
        _stamp_path(old).unlink(missing_ok=True)
