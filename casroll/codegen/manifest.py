"""Hashes and manifests: what a folder of generated code holds, and whether it changed.

A *manifest* (``manifest.json`` next to the sources) describes generated sources: the
name, the Functions by source group with the SHA-256 of each serialized Function, the
SHA-256 of every source file (``sources``: the CasADi C of each group and, for a
controller, the files that build it without Python, :mod:`casroll.codegen.standalone`),
the code-generator options, the casadi and casroll versions, a free-form ``definition``
(e.g. the model's masses) and ``hash``, the SHA-256 of all of these. It says nothing
about compiling: the flags and the compiler actually used are in the *build stamp* next
to each library (see :mod:`casroll.codegen.compiler`).

Every read of a manifest or stamp is checked for its JSON shape
(:func:`read_manifest`, :func:`read_stamp`): a hand-edited or foreign file gives a
:class:`~casroll.codegen.errors.CodegenError` that names the file and the fix.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import casadi as ca

from casroll.base.version import __version__
from casroll.codegen.errors import CodegenError
from casroll.model.identity import flatten

__all__ = [
    "CODEGEN_OPTIONS",
    "MANIFEST_FORMAT",
    "canonical",
    "changes",
    "file_hash",
    "function_hashes",
    "json_text",
    "make_manifest",
    "read_json",
    "read_manifest",
    "read_stamp",
    "sha256",
]

#: Options passed to ``casadi.CodeGenerator`` (recorded in the manifest).
CODEGEN_OPTIONS: dict = {"with_header": True}
#: Version of the manifest layout (2: no compiler/flags in the manifest, see the stamp).
MANIFEST_FORMAT = 2


def sha256(data: str | bytes) -> str:
    """Hex SHA-256 of ``data`` (``str`` as UTF-8)."""
    if isinstance(data, str):
        data = data.encode()
    return hashlib.sha256(data).hexdigest()


def canonical(obj) -> str:
    """Compact JSON with sorted keys: equal data, equal text (the input of every key)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"))


def file_hash(path: Path) -> str | None:
    """SHA-256 of the file's bytes, None if it does not exist."""
    try:
        return sha256(Path(path).read_bytes())
    except (FileNotFoundError, NotADirectoryError):
        return None


def function_hashes(functions: Sequence[ca.Function]) -> dict[str, str]:
    """``{name: SHA-256 of F.serialize()}``; raises on two Functions of one name."""
    out: dict[str, str] = {}
    for F in functions:
        if not isinstance(F, ca.Function):
            raise TypeError(f"expected casadi.Function objects, got {type(F).__name__}")
        if F.name() in out:
            raise ValueError(f"two Functions are named {F.name()!r}: names must be unique")
        out[F.name()] = sha256(F.serialize())
    return out


def make_manifest(
    name: str,
    groups: Mapping[str, Sequence[ca.Function]],
    definition: dict,
    src_hash: dict[str, str] | None,
    fn_hash: dict[str, str] | None = None,
) -> dict:
    """The manifest; ``src_hash`` None leaves out the sources and the hash (to compare)."""
    if fn_hash is None:
        fn_hash = function_hashes([F for g in groups.values() for F in g])
    body = {
        "format": MANIFEST_FORMAT,
        "model": name,
        "definition": definition,
        "functions": fn_hash,
        "groups": {g: [F.name() for F in fs] for g, fs in groups.items()},
        "codegen_options": CODEGEN_OPTIONS,
        "casadi_version": ca.__version__,
        "casroll_version": __version__,
    }
    if src_hash is None:
        return body
    body["sources"] = dict(sorted(src_hash.items()))
    return {**body, "hash": sha256(canonical(body))}


def json_text(obj) -> str:
    """Indented JSON with sorted keys and a final newline (manifests and stamps)."""
    return json.dumps(obj, indent=2, sort_keys=True) + "\n"


def read_json(path: Path):
    """The JSON value in ``path``, or None if the file is missing or not JSON."""
    try:
        return json.loads(Path(path).read_text())
    except (FileNotFoundError, NotADirectoryError, json.JSONDecodeError, UnicodeDecodeError):
        return None


def _shape_errors(obj, spec: dict[str, type]) -> list[str]:
    if not isinstance(obj, dict):
        return [f"a JSON object expected, found {type(obj).__name__}"]
    bad = []
    for key, typ in spec.items():
        if key not in obj:
            bad.append(f"no {key!r}")
        elif not isinstance(obj[key], typ) or (isinstance(obj[key], bool) and typ is int):
            bad.append(f"{key!r} is {type(obj[key]).__name__}, not {typ.__name__}")
    return bad


_MANIFEST = {
    "format": int,
    "model": str,
    "definition": dict,
    "functions": dict,
    "groups": dict,
    "sources": dict,
    "hash": str,
}


def read_manifest(path: Path, *, missing_ok: bool = True) -> dict | None:
    """The manifest in ``path`` checked for its shape; None if missing (``missing_ok``).

    Raises :class:`CodegenError` for a file that is not a manifest of this version (bad
    JSON, another shape, another format), naming the file and how to fix it.
    """
    path = Path(path)
    if not path.exists():
        if missing_ok:
            return None
        raise CodegenError(f"no {path.name} in {path.parent}: generate the sources first")
    obj = read_json(path)
    bad = ["not valid JSON"] if obj is None else _shape_errors(obj, _MANIFEST)
    if not bad:
        if obj["format"] != MANIFEST_FORMAT:
            bad.append(f"format {obj['format']} (this casroll writes {MANIFEST_FORMAT})")
        groups_ok = all(
            isinstance(v, list) and all(isinstance(n, str) for n in v)
            for v in obj["groups"].values()
        )
        srcs_ok = all(isinstance(k, str) and isinstance(v, str) for k, v in obj["sources"].items())
        if not (groups_ok and srcs_ok):
            bad.append("'groups' or 'sources' of the wrong shape")
    if bad:
        raise CodegenError(
            f"{path} is not a casroll manifest ({'; '.join(bad)}): delete the folder's "
            f"manifest.json and generate the sources again"
        )
    return obj


_STAMP = {
    "model_hash": str,
    "library": str,
    "size": int,
    "sha256": str,
    "flags": dict,
    "compiler": str,
}


def read_stamp(path: Path) -> dict | None:
    """A build stamp (``lib<name>_<key>.json``), None if missing or not of its shape.

    A stamp that is not readable is treated as no build (the library is rebuilt), so
    this never raises.
    """
    obj = read_json(path)
    if obj is None or _shape_errors(obj, _STAMP):
        return None
    return obj


def changes(old: dict, new: dict) -> list[str]:
    """Human-readable ``field: old -> new`` lines (long values shortened)."""
    a, b = flatten(old), flatten(new)

    def short(v):
        s = json.dumps(v) if not isinstance(v, str) else v
        return s if len(s) <= 40 else s[:12] + "..."

    return [
        f"{k}: {short(a.get(k, '(none)'))} -> {short(b.get(k, '(none)'))}"
        for k in sorted(set(a) | set(b))
        if a.get(k) != b.get(k)
    ]
