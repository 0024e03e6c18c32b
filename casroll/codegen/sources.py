"""The *generate* step: C sources and ``manifest.json`` of a set of Functions, in a folder.

:func:`generate_sources` writes one ``<name>_<group>.c/.h`` pair per source group (groups
compile in parallel) and the manifest (:mod:`casroll.codegen.manifest`). Generation is
deterministic (an unchanged Function set regenerates byte-identical files) and lazy: when
the manifest on disk already describes the same Functions and its files are intact,
nothing is generated. Every file is written to a temporary file in its folder and moved
into place (``os.replace``), the manifest last, so an interrupted write never leaves a
half file that is later trusted.
"""

from __future__ import annotations

import logging
import os
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from casroll.base import files
from casroll.base.files import atomic_write
from casroll.codegen.errors import CodegenError, OutputDirError
from casroll.codegen.manifest import (
    CODEGEN_OPTIONS,
    changes,
    file_hash,
    function_hashes,
    json_text,
    make_manifest,
    read_manifest,
    sha256,
)

__all__ = ["Generated", "c_sources", "generate_sources", "writable_dir", "write_text"]

log = logging.getLogger("casroll.codegen")


@dataclass(frozen=True)
class Generated:
    """Result of a generate step: where, the manifest, and what changed.

    ``changed`` lists the changed manifest fields (``["(new)"]`` for a new folder, empty
    when the sources on disk were already up to date); ``seconds`` is the wall time.
    """

    out_dir: Path
    manifest: dict
    changed: list[str]
    seconds: float


def c_sources(groups: Mapping[str, Sequence[ca.Function]], name: str) -> dict[str, str]:
    """The C text of each group: ``{"<name>_<group>.c": text, "<name>_<group>.h": text}``."""
    out = {}
    with tempfile.TemporaryDirectory(prefix="casroll-codegen-") as tmp:
        for group, functions in groups.items():
            stem = f"{name}_{group}"
            cg = ca.CodeGenerator(f"{stem}.c", dict(CODEGEN_OPTIONS))
            for F in functions:
                cg.add(F)
            cg.generate(tmp + os.sep)
            for ext in (".c", ".h"):
                out[stem + ext] = Path(tmp, stem + ext).read_text()
    return out


def writable_dir(path: Path) -> Path:
    """``path``, created if needed; :class:`OutputDirError` if it cannot be written."""
    try:
        return files.writable_dir(
            path,
            "Choose another output directory (out_dir=..., or 'casroll codegen --out DIR').",
        )
    except files.UnwritableFolderError as err:
        raise OutputDirError(f"generated code: {err}") from None


def is_writable(path: Path) -> bool:
    """Whether files can be created in ``path`` (or in its nearest existing parent)."""
    p = Path(path)
    while not p.exists() and p != p.parent:
        p = p.parent
    return os.access(p, os.W_OK | os.X_OK)


def write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically; :class:`OutputDirError` if not permitted."""

    def write(tmp):
        Path(tmp).write_text(text)

    try:
        atomic_write(path, write)
    except PermissionError as err:
        raise OutputDirError(
            f"cannot write {path.name} to {path.parent}: {err.strerror or err}. Choose another "
            f"output directory (out_dir=...)."
        ) from None


def _check_groups(groups: Mapping[str, Sequence[ca.Function]]) -> None:
    if not groups or not all(groups.values()):
        raise ValueError("need at least one Function in every source group")
    for g in groups:
        if not (isinstance(g, str) and g.isidentifier()):
            raise ValueError(f"source group names must be identifiers, got {g!r}")


def _check_extra(extra: Mapping[str, str], c_names: set[str]) -> None:
    for n, text in extra.items():
        if not isinstance(text, str) or Path(n).name != n or n in c_names | {"manifest.json"}:
            raise ValueError(
                f"extra file {n!r}: need a plain file name (not a generated C source or "
                f"manifest.json) and its text"
            )


def generate_sources(
    groups: Mapping[str, Sequence[ca.Function]],
    name: str,
    out_dir: Path,
    definition: dict | None = None,
    extra: Mapping[str, str] | None = None,
    rewrite: Callable[[str, str], str] | None = None,
) -> Generated:
    """Write the C sources of ``groups`` and their manifest to ``out_dir`` (if changed).

    Parameters
    ----------
    groups : mapping of str to Functions
        One C file per group: ``<name>_<group>.c/.h``.
    name : str
        The prefix of the files and the manifest's ``model``.
    out_dir : Path
        Created if needed. Raises :class:`OutputDirError` if it cannot be written (only
        when something must be written: an up-to-date read-only folder is fine).
    definition : dict, optional
        JSON-able facts recorded in the manifest (what the Functions are made of).
    extra : mapping of file name to text, optional
        Further files written beside the C (a model's ``CMakeLists.txt``, layout header
        and real-time wrapper, :mod:`casroll.codegen.standalone`), listed under the
        manifest's ``sources`` like the C. They are not compiled by
        :func:`~casroll.codegen.compiler.compile_sources` (it compiles the groups' ``.c``).
    rewrite : callable, optional
        ``rewrite(file_name, text) -> text``: applied to each generated C file before it
        is written and hashed (the simulator's rollout: :mod:`casroll.codegen.trig`). It
        must be a function of the text alone, and part of the caller's cache key.

    Every changed manifest field is logged (e.g. ``definition.obj_body.mass: 2.0 -> 2.5``
    and the Functions whose hash changed). When only the extra files are missing or
    differ, the C on disk (intact, of the same Functions) is kept and not generated again.
    """
    tic = time.perf_counter()
    _check_groups(groups)
    out = Path(out_dir)
    definition = {} if definition is None else definition
    extra = dict(extra or {})
    c_names = {f"{name}_{g}{e}" for g in groups for e in (".c", ".h")}
    _check_extra(extra, c_names)
    try:
        old = read_manifest(out / "manifest.json")
    except CodegenError as err:
        log.warning("%s; generating it again", err)
        old = None
    fn_hash = function_hashes([F for g in groups.values() for F in g])
    texts: dict[str, str] | None = None
    reuse = False
    if old is not None:
        # The C is a function of the Functions, the options and the versions: when none of
        # these changed and the C files on disk are intact, the C need not be generated.
        partial = make_manifest(name, groups, definition, None, fn_hash)
        same = {k: v for k, v in old.items() if k not in ("sources", "hash")} == partial
        old_src = old["sources"]
        if same and all(n in old_src and file_hash(out / n) == old_src[n] for n in c_names):
            texts, reuse = dict(extra), True
            src_hash = {n: old_src[n] for n in c_names}
    if texts is None:
        texts = c_sources(groups, name)
        if rewrite is not None:
            texts = {n: rewrite(n, text) for n, text in texts.items()}
        texts.update(extra)
        src_hash = {}
    src_hash.update({n: sha256(text) for n, text in texts.items()})
    intact = reuse and all(file_hash(out / n) == src_hash[n] for n in extra)
    if intact and src_hash == old["sources"]:
        log.info("%s: sources in %s are up to date (hash %s)", name, out, old["hash"][:12])
        return Generated(out, old, [], time.perf_counter() - tic)
    manifest = make_manifest(name, groups, definition, src_hash, fn_hash)
    changed = [] if old is None else changes(old, manifest)
    stale = [n for n in texts if file_hash(out / n) != src_hash[n]]
    model_changed = [c for c in changed if not c.startswith(("sources.", "hash:"))]
    if old is None:
        log.info("%s: no manifest in %s: generating %d files", name, out, len(src_hash))
    elif model_changed:
        log.info("%s: model changed (%s): regenerating", name, "; ".join(changed))
    elif changed:
        log.info("%s: files added or changed (%s): rewriting", name, "; ".join(changed))
    elif stale:
        log.info("%s: sources missing or modified on disk (%s): rewriting", name, stale)
    if old is None or changed or stale:
        writable_dir(out)
        for n in stale:
            write_text(out / n, texts[n])
        if old is not None:
            for n in set(old.get("sources", {})) - set(src_hash):
                (out / n).unlink(missing_ok=True)
        write_text(out / "manifest.json", json_text(manifest))
    else:
        log.info("%s: sources in %s are up to date (hash %s)", name, out, manifest["hash"][:12])
    return Generated(
        out, manifest, changed if old is not None else ["(new)"], time.perf_counter() - tic
    )
