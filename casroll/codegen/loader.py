"""The *load* step: a compiled library's Functions as ``casadi.Function`` and fast callables.

:class:`CompiledLibrary` (what :func:`~casroll.codegen.compile_functions` returns) gives
each generated Function

* as ``casadi.external(name, library)`` (:meth:`~CompiledLibrary.external`): a regular
  ``casadi.Function`` (call it, ``map`` it, embed it in MX graphs);
* as a :class:`DirectFunction` (:meth:`~CompiledLibrary.fast`): the external evaluated
  through ``casadi.Function.buffer()`` on preallocated numpy arrays, the least overhead
  from Python (about 1 us per call of the controller law against 2-3 us with the former
  ``ctypes`` plumbing, with bit-identical outputs).

Libraries are verified against their build stamp (size and SHA-256) before they are
loaded (:func:`load_library`); a mismatch is an error, never a crash.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from casroll.codegen.compiler import find_library
from casroll.codegen.errors import CodegenError
from casroll.codegen.manifest import read_manifest

__all__ = ["CompiledLibrary", "DirectFunction", "load_library"]


def _pattern(sp: ca.Sparsity) -> tuple[int, int, np.ndarray | None, np.ndarray | None]:
    """``(nrow, ncol, colind, row)`` of a pattern (``None, None`` when dense)."""
    if sp.is_dense():
        return sp.size1(), sp.size2(), None, None
    return (
        sp.size1(),
        sp.size2(),
        np.array(sp.colind(), dtype=np.int64),
        np.array(sp.row(), dtype=np.int64),
    )


class DirectFunction:
    """A Function evaluated on preallocated numpy buffers (``casadi.Function.buffer()``).

    ``in_np[i]`` / ``out_np[j]`` are float64 arrays of the nonzeros of input ``i`` /
    output ``j`` (column-major for matrices), bound once to the Function's buffer. The hot
    path is :meth:`call`: write the inputs in place (``fn.in_np[0][:] = x``), call, read
    the outputs (``fn.out_np[0]``); nothing is allocated or converted. ``fn(*args)`` copies
    array-like arguments in and returns dense numpy copies of the outputs. Not
    thread-safe (one set of buffers): make one instance per thread.

    Parameters
    ----------
    function : casadi.Function or path
        Any Function (typically ``casadi.external`` of a compiled library); for
        compatibility also ``DirectFunction(library, name)``.
    name : str, optional
        With a library path: the generated Function's full name.
    """

    def __init__(self, function: ca.Function | str | Path, name: str | None = None) -> None:
        if not isinstance(function, ca.Function):
            if name is None:
                raise TypeError("DirectFunction(library, name) needs the Function's name")
            try:
                function = ca.external(name, str(function))
            except RuntimeError as err:
                raise CodegenError(f"{function} has no function {name!r}: {err}") from None
        self.function = function
        self.name = function.name()
        self.n_in, self.n_out = function.n_in(), function.n_out()
        self.name_in, self.name_out = function.name_in(), function.name_out()
        self.sparsity_in = [_pattern(function.sparsity_in(i)) for i in range(self.n_in)]
        self.sparsity_out = [_pattern(function.sparsity_out(i)) for i in range(self.n_out)]
        self.in_np = [np.zeros(function.nnz_in(i)) for i in range(self.n_in)]
        self.out_np = [np.zeros(function.nnz_out(i)) for i in range(self.n_out)]
        self._buf, self._eval = function.buffer()
        for i, a in enumerate(self.in_np):
            self._buf.set_arg(i, memoryview(a))
        for j, a in enumerate(self.out_np):
            self._buf.set_res(j, memoryview(a))
        self._ret = self._buf.ret
        #: Evaluate on the current input buffers: the hot path, the bare buffer trigger
        #: (no Python frame of its own). Generated SX code cannot fail; :meth:`ret` gives
        #: the status of the last call, and ``fn(*args)`` checks it.
        self.call = self._eval

    def ret(self) -> int:
        """Status of the last evaluation (0: success)."""
        return int(self._ret())

    def __call__(self, *args) -> tuple[np.ndarray, ...]:
        """Copy ``args`` (array-likes; ``None`` keeps a buffer) in, call, return outputs.

        Returns dense numpy arrays (copies) of shape ``(nrow, ncol)``, or ``(n,)`` for
        column vectors.
        """
        return self._evaluate(args, squeeze=True)

    def matrices(self, *args) -> tuple[np.ndarray, ...]:
        """As calling, but every output is 2-D ``(nrow, ncol)`` (as ``np.array(DM)``)."""
        return self._evaluate(args, squeeze=False)

    def _evaluate(self, args, squeeze: bool) -> tuple[np.ndarray, ...]:
        if len(args) > self.n_in:
            raise ValueError(f"{self.name} takes {self.n_in} inputs, got {len(args)}")
        for i, a in enumerate(args):
            if a is None:
                continue
            buf = self.in_np[i]
            if type(a) is np.ndarray and a.ndim == 1 and a.size == buf.size:
                buf[:] = a  # the common case: a dense vector
                continue
            nrow, ncol, colind, _ = self.sparsity_in[i]
            if colind is not None:
                raise ValueError(f"{self.name}: sparse input {self.name_in[i]!r} not supported")
            v = np.asarray(a, dtype=float)
            if v.size == nrow and ncol > 1:  # one column for all, as casadi's map takes it
                buf.reshape(ncol, nrow)[:] = v.ravel()
                continue
            if v.size != nrow * ncol:
                raise ValueError(
                    f"{self.name}: input {self.name_in[i]!r} needs {nrow}x{ncol} values, "
                    f"got shape {v.shape}"
                )
            buf[:] = v.reshape(-1, order="F") if v.ndim == 2 else v.ravel()
        self._eval()
        if self._ret():
            raise CodegenError(f"{self.name} returned an error status")
        outs = []
        for buf, (nrow, ncol, colind, row) in zip(self.out_np, self.sparsity_out, strict=True):
            if colind is None:
                if ncol == 1 and squeeze:
                    outs.append(buf.copy())
                else:
                    outs.append(buf.reshape(ncol, nrow).T.copy())
                continue
            dense = np.zeros((nrow, ncol))
            for j in range(ncol):
                dense[row[colind[j] : colind[j + 1]], j] = buf[colind[j] : colind[j + 1]]
            outs.append(dense.ravel() if ncol == 1 and squeeze else dense)
        return tuple(outs)

    def close(self) -> None:
        """Kept for compatibility: the buffer is released with the object."""


@dataclass(frozen=True, eq=False)
class CompiledLibrary:
    """A compiled, verified library of generated Functions.

    Attributes
    ----------
    name : str
        The prefix of the Functions' files (``compile_functions(..., name)``).
    directory : Path
        The sources and ``manifest.json``.
    library : Path
        The shared library (checked against its build stamp when loaded).
    manifest : dict
        The sources' manifest (Functions and their hashes, sources, versions).
    build : dict
        The build stamp: flags and compiler actually used, library size and SHA-256.
    cache_hit : bool
        Whether an existing library was reused (nothing compiled).
    timings : dict
        Seconds spent (``generate_s``, ``compile_s``, ...).
    """

    name: str
    directory: Path
    library: Path
    manifest: dict
    build: dict = field(default_factory=dict)
    cache_hit: bool = False
    timings: dict = field(default_factory=dict)
    _externals: dict = field(default_factory=dict, repr=False)

    @property
    def names(self) -> list[str]:
        """Full names of the generated Functions, by source group, in order."""
        return [n for g in self.manifest["groups"].values() for n in g]

    def full_name(self, name: str) -> str:
        """``name`` if generated, else ``"<self.name>_<name>"``; KeyError lists the names."""
        if name in self.names:
            return name
        cand = f"{self.name}_{name}"
        if cand in self.names:
            return cand
        raise KeyError(f"{name!r} is not generated; available: {', '.join(self.names)}")

    def external(self, name: str) -> ca.Function:
        """The Function from the library as ``casadi.external`` (loaded once, then shared)."""
        full = self.full_name(name)
        if full not in self._externals:
            self._externals[full] = ca.external(full, str(self.library))
        return self._externals[full]

    def fast(self, name: str) -> DirectFunction:
        """The Function as a :class:`DirectFunction` (buffer(), preallocated numpy arrays).

        A new instance (own buffers) per call: one per thread.
        """
        return DirectFunction(self.external(name))

    def direct(self, name: str) -> DirectFunction:
        """Same as :meth:`fast` (the former ctypes call, kept for its users)."""
        return self.fast(name)

    def functions(self) -> dict[str, ca.Function]:
        """Every generated Function, as ``casadi.external``, by full name."""
        return {n: self.external(n) for n in self.names}


def load_library(
    directory: str | Path,
    cc: str | None = None,
    flags=None,
    cls: type[CompiledLibrary] = CompiledLibrary,
) -> CompiledLibrary:
    """The compiled library of ``directory`` (sources, manifest, a valid build), loaded.

    Needs no compiler and writes nothing (a read-only folder is fine). ``cc`` and
    ``flags`` select the build (as given to the build step); without ``flags`` the build
    with the default flags, else the folder's latest build (``build/build.json``).
    Raises :class:`CodegenError` when there is no valid build: missing, stale (sources
    changed) or corrupt (size or SHA-256 differ from its stamp).
    """
    d = Path(directory).expanduser().resolve()
    if not (d / "manifest.json").exists():
        raise CodegenError(f"no compiled model in {d} (no manifest.json): build it first")
    found = find_library(d, cc, flags)
    if found is None:
        raise CodegenError(
            f"no compiled model in {d} for these flags and compiler (or its library is stale "
            f"or corrupt): run casroll.codegen.build (or compile_sources) first"
        )
    lib, stamp = found
    manifest = read_manifest(d / "manifest.json", missing_ok=False)
    return cls(manifest["model"], d, lib, manifest, stamp, cache_hit=True)
