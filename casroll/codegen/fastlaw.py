"""A tracker's law for numeric calls, compiled by default: :func:`compiled_law`.

``tracker.law`` is the law as an SX ``casadi.Function``: the thing to embed in SX/MX
graphs, to differentiate, to ``map`` -- and, called on numbers, CasADi's SX virtual
machine (about 75 us CPU per call of the paper's law through ``Function.__call__``).
:func:`compiled_law` gives the same law for numeric calls as generated C (about 0.43 us
CPU per call of the paper's law, numpy in and out)::

    law = compiled_law(tracker)          # .path == "compiled" (or "vm", see below)
    tau, lam, ok = law(x, yd, yd_dot, yd_ddot, params)

The compiled law is a library of the law alone in the per-user cache
(``<cache>/laws/law_<model>-<key>``, keyed by the serialized SX law, the recipe and the
casadi/casroll versions, not by any path): loaded at once when cached, else generated
and compiled once (logged, with the measured time: 6-9 s for the paper's model on a
loaded 2-core machine) at the flags of the controller's hot path (:data:`LAW_FLAGS`).

**The entry from Python** (``entry``, :data:`ENTRIES`). What a call costs beyond the C
(paper's law, AMD EPYC, CPU time; ``benchmarks/bench_law_paths.py``, the figures of its
docstring): the bare ``casadi.Function.buffer()`` trigger on preallocated arrays about
0.5 us (of which ~0.07 us CasADi's own call: a null function costs that); a
``compiled_law`` call through ``buffer()`` about 2 us, since copying five inputs into the
buffers and two outputs out of them costs about 0.2 us each in numpy; through the
**extension entry** (the default) less than the bare trigger: a small CPython extension
module per compiled law (built once, about 1.6 s of compiler CPU, cached under
``<cache>/laws/entries`` with a size/SHA-256 stamp, keyed by the law's source, the
interpreter's ABI tag and numpy's version) that

* compiles the generated law into itself at ``-O3`` (IEEE arithmetic still), without
  casadi's checks of its arguments for NULL (it passes every one);
* computes the sines and cosines of the law's angles (15 for the paper's model) in one
  loop the compiler vectorises (three-part Cody-Waite reduction, Cephes' polynomials:
  within one unit in the last place of libm's) instead of 15 ``sincos`` calls, a third
  of the law's time;
* reads float64 vectors of the right sizes in place (anything else is converted first),
  evaluates the law straight into two arrays and returns them, with no Python frame of
  its own;
* fills a result again instead of allocating one (two arrays and a tuple cost a third of
  the law) when no caller holds it any more: it keeps its last four results, and one
  whose tuple and arrays nobody else references (no view, no weak reference, size and
  flags unchanged) cannot be told from a new one.

Its numbers equal the SX VM's to round-off (1,000 random states: 5e-14 relative, the
tests hold 1e-12) and, whenever the cone check fails (``cone_ok == 0``), bitwise: the
fallback search's comparisons can turn on the last bit of an input, so that branch is
evaluated again with libm's sine and cosine. The buffer entry is bitwise the VM
everywhere. Without the Python headers (``Python.h``) the buffer entry is used (logged).
``entry="buffer"`` asks for it.

``evaluation="auto"`` (the default) falls back to the virtual machine, with a warning,
when there is no working C compiler; ``"compiled"`` raises
:class:`~casroll.codegen.errors.CompilerError` instead; ``"vm"`` evaluates ``tracker.law``
(through ``buffer()`` as well: about 10 us instead of 75 us). The compiled law is the
lean formulation's (:func:`casroll.codegen.functions.law_functions`): bitwise the SX law
of ``Tracker(..., lean=True)``, equal to the reference formulation to round-off.
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import json
import logging
import os
import re
import subprocess
import sys
import sysconfig
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from casroll.codegen.compiler import FAST_FLAGS, compiler_request, locked, resolve_compiler
from casroll.codegen.errors import CompilerError
from casroll.codegen.functions import law_functions, lean_tracker, model_name
from casroll.codegen.library import cached_library
from casroll.codegen.loader import DirectFunction
from casroll.codegen.manifest import sha256
from casroll.codegen.paths import cache_root
from casroll.codegen.trig import SINCOS_C
from casroll.control.law import Tracker

__all__ = ["ENTRIES", "EVALUATIONS", "LAW_FLAGS", "CompiledLaw", "compiled_law"]

log = logging.getLogger("casroll.codegen")

#: The choices of :func:`compiled_law`'s ``evaluation``.
EVALUATIONS = ("auto", "compiled", "vm")
#: Flags of the law-only library: those of the controller's hot path, and
#: ``-fno-thread-jumps``: gcc's jump threading duplicates the generated code's input
#: null checks and then pairs only some ``sin``/``cos`` of one angle into one ``sincos``
#: call (8 of the paper law's 15); without it all 15 are paired (the same values:
#: glibc's ``sincos`` is its ``sin`` and ``cos``), about 8 % faster.
LAW_FLAGS = FAST_FLAGS + " -fno-thread-jumps"
#: The choices of :func:`compiled_law`'s ``entry``: how Python reaches the compiled law.
ENTRIES = ("auto", "extension", "buffer")
_RECIPE = ("functions.py", "fastlaw.py")
#: Flags of the extension entry, which compiles the generated law into itself: the law
#: library's with ``-O3`` (IEEE arithmetic still: no ``-ffast-math``, no contraction, so
#: the same numbers bitwise).
_ENTRY_FLAGS = LAW_FLAGS.replace("-O2", "-O3") + " -fPIC -shared"
#: What the entry drops from the generated law: the checks of its input and output
#: pointers for NULL (casadi's convention for an absent argument), since the entry passes
#: every one. Only done when no call inside the law passes a NULL one itself.
_NULL_IN = re.compile(r"arg\[(\d+)\]\? arg\[\1\]\[(\d+)\] : 0")
_NULL_OUT = re.compile(r"if \(res\[\d+\]!=0\) ")
_PASSES_NULL = re.compile(r"\b(?:arg|res)\d*\[\d+\]=0;")


class CompiledLaw:
    """The law ``(x, yd, yd_dot, yd_ddot, params) -> (tau, lambda, cone_ok)`` for numbers.

    Calling it returns numpy arrays ``tau`` (ntau,), ``lambda`` (8,) and ``cone_ok`` (a
    float, 1.0 or 0.0): the outputs of ``tracker.law``, arrays no other caller holds (new
    ones, or on the extension entry a result its caller has let go of). Inputs
    are array-likes of the layout's sizes (``ValueError`` otherwise); float64 vectors of
    the right sizes are read in place, anything else is converted first.

    Attributes
    ----------
    path : str
        ``"compiled"`` or ``"vm"``: how a call is evaluated.
    entry : str
        How Python reaches it: ``"extension"`` (a small CPython extension module that
        calls the compiled law directly, module docstring) or ``"buffer"``
        (``casadi.Function.buffer()`` on preallocated numpy arrays; the VM always).
    function : casadi.Function
        What is evaluated: the compiled law as ``casadi.external`` (usable in MX graphs)
        or, on the VM, ``tracker.law`` itself.
    source : str
        Where the Function comes from: the library's path, or why the VM is used.
    direct : DirectFunction
        The buffers (``direct.in_np``, ``direct.out_np``, ``direct.call()``) for a loop
        that wants no copies.

    The extension entry is safe to call from several threads (it holds the GIL for the
    call); the buffer entry is not (one set of buffers: make one per thread).
    """

    entry = "buffer"

    def __init__(self, tracker: Tracker, function: ca.Function, path: str, source: str):
        self.tracker = tracker
        self.function = function
        self.path = path
        self.source = source
        self.direct = DirectFunction(function)
        self._in = self.direct.in_np
        self._sizes = tuple((b.size,) for b in self._in)
        self._out = self.direct.out_np
        self._eval = self.direct.call

    def __call__(self, x, yd, yd_dot, yd_ddot, params) -> tuple[np.ndarray, np.ndarray, float]:
        b, n, nd = self._in, self._sizes, np.ndarray
        if (
            type(x) is nd
            and type(yd) is nd
            and type(yd_dot) is nd
            and type(yd_ddot) is nd
            and type(params) is nd
            and x.shape == n[0]
            and yd.shape == n[1]
            and yd_dot.shape == n[2]
            and yd_ddot.shape == n[3]
            and params.shape == n[4]
        ):  # the common case: vectors of the right sizes
            b[0][...], b[1][...], b[2][...], b[3][...], b[4][...] = x, yd, yd_dot, yd_ddot, params
            self._eval()
        else:  # converts and checks sizes (ValueError naming the input)
            self.direct._evaluate((x, yd, yd_dot, yd_ddot, params), squeeze=True)
        tau, lam, ok = self._out
        return tau.copy(), lam.copy(), float(ok[0])

    def _convert(self, i: int, a) -> np.ndarray:
        """Input ``i`` as a contiguous float64 vector of its size (the extension entry's
        conversion of anything but such a vector); ``ValueError`` naming the input."""
        n = self._sizes[i][0]
        v = np.asarray(a, dtype=float)
        if v.size != n:
            raise ValueError(
                f"{self.function.name()}: input {self.direct.name_in[i]!r} needs {n}x1 "
                f"values, got shape {v.shape}"
            )
        return np.ascontiguousarray(v.reshape(-1, order="F") if v.ndim == 2 else v.ravel())

    def __repr__(self) -> str:
        return (
            f"CompiledLaw({self.function.name()!r}, path={self.path!r}, entry={self.entry!r}, "
            f"source={self.source!r})"
        )


# ---------------------------------------------------------------- the extension entry
#: The CPython extension behind ``entry="extension"``: the generated law compiled into
#: it (``law.c``, see :func:`_law_source`); ``bind(convert)`` allocates its work arrays
#: once; ``call(x, yd, yd_dot, yd_ddot, params)`` reads float64 vectors of the right
#: sizes in place (anything else through ``convert``), computes the sines and cosines of
#: the law's angles in one vectorised loop, evaluates the law into two arrays (new ones,
#: or a result no caller holds any more) and returns ``(tau, lambda, cone_ok)``.
_ENTRY_C = r"""/* casroll: a CPython entry point to one generated law (casroll.codegen.fastlaw). */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>

/* sin and cos of the N_TRIG angles the law takes them of, filled before each call */
#define N_TRIG @N_TRIG@
static double law_ang[N_TRIG], law_sin[N_TRIG], law_cos[N_TRIG];
static const int TRIG_IN[N_TRIG] = {@TRIG_IN@};
static const int TRIG_NZ[N_TRIG] = {@TRIG_NZ@};
static const int N_ANGLES = @N_ANGLES@;

@SINCOS@
/* the generated law: input checks dropped, its angles' sin and cos read from law_sin and
   law_cos (casroll.codegen.fastlaw._law_source) */
#include "law.c"

typedef int (*eval_t)(const casadi_real**, casadi_real**, casadi_int*, casadi_real*, int);

static const npy_intp N_IN[5] = {@N_IN@};
static const npy_intp N_OUT[2] = {@N_OUT@};
static eval_t law_eval = NULL;
static const double** law_arg = NULL;
static double** law_res = NULL;
static casadi_int* law_iw = NULL;
static double* law_w = NULL;
static PyObject* law_convert = NULL;

static PyObject* bind(PyObject* self, PyObject* args) {
  PyObject* conv;
  if (!PyArg_ParseTuple(args, "O", &conv)) return NULL;
  if (law_eval) { Py_INCREF(Py_None); return Py_None; }
  casadi_int na, nr, niw, nw;
  if (@NAME@_work(&na, &nr, &niw, &nw)) {
    PyErr_SetString(PyExc_RuntimeError, "@NAME@_work failed");
    return NULL;
  }
  law_arg = (const double**)PyMem_RawCalloc(na + 5, sizeof(double*));
  law_res = (double**)PyMem_RawCalloc(nr + 3, sizeof(double*));
  law_iw = (casadi_int*)PyMem_RawCalloc(niw + 1, sizeof(casadi_int));
  law_w = (double*)PyMem_RawCalloc(nw + 1, sizeof(double));
  if (!law_arg || !law_res || !law_iw || !law_w) return PyErr_NoMemory();
  Py_INCREF(conv); law_convert = conv; law_eval = @NAME@;
  Py_INCREF(Py_None); return Py_None;
}

/* Results a caller has let go of are filled again instead of allocating new ones: the
   last POOL result tuples are kept, and one whose tuple and arrays nobody else holds
   (reference count 1, no weak reference, unchanged size, flags and ownership) cannot be
   told from a new one by any caller. Allocating the two arrays and the tuple costs
   about as much as a third of the law itself. */
#define POOL 4
static PyObject* pool[POOL];
static int pool_next = 0;

static int intact(PyObject* o, npy_intp n) {
  PyArrayObject* a = (PyArrayObject*)o;
  const int want = NPY_ARRAY_C_CONTIGUOUS | NPY_ARRAY_OWNDATA | NPY_ARRAY_WRITEABLE
                   | NPY_ARRAY_ALIGNED;
  return Py_REFCNT(o) == 1 && PyArray_CheckExact(o)
         && ((PyArrayObject_fields*)a)->weakreflist == NULL && PyArray_BASE(a) == NULL
         && PyArray_NDIM(a) == 1 && PyArray_DIM(a, 0) == n && PyArray_TYPE(a) == NPY_DOUBLE
         && (PyArray_FLAGS(a) & want) == want && PyArray_ISNOTSWAPPED(a);
}

static PyObject* reusable(void) {
  int i;
  for (i = 0; i < POOL; i++) {
    PyObject* t = pool[i];
    if (t && Py_REFCNT(t) == 1 && intact(PyTuple_GET_ITEM(t, 0), N_OUT[0])
        && intact(PyTuple_GET_ITEM(t, 1), N_OUT[1]))
      return t;
  }
  return NULL;
}

static PyObject* call(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {
  PyObject* tmp[5] = {NULL, NULL, NULL, NULL, NULL};
  PyObject *tau = NULL, *lam = NULL, *out = NULL, *f = NULL;
  double ok = 0.0;
  int i;
  if (nargs != 5) {
    PyErr_Format(PyExc_TypeError,
                 "the law takes 5 inputs (x, yd, yd_dot, yd_ddot, params), got %zd", nargs);
    return NULL;
  }
  if (!law_eval) { PyErr_SetString(PyExc_RuntimeError, "law not bound"); return NULL; }
  for (i = 0; i < 5; i++) {
    PyObject* o = args[i];
    if (!(PyArray_CheckExact(o) && PyArray_TYPE((PyArrayObject*)o) == NPY_DOUBLE
          && PyArray_NDIM((PyArrayObject*)o) == 1 && PyArray_DIM((PyArrayObject*)o, 0) == N_IN[i]
          && PyArray_ISCARRAY_RO((PyArrayObject*)o) && PyArray_ISNOTSWAPPED((PyArrayObject*)o))) {
      tmp[i] = PyObject_CallFunction(law_convert, "nO", (Py_ssize_t)i, o);
      if (!tmp[i]) goto fail;
      o = tmp[i];
    }
    law_arg[i] = (const double*)PyArray_DATA((PyArrayObject*)o);
  }
  if (N_ANGLES) {
    for (i = 0; i < N_ANGLES; i++) law_ang[i] = law_arg[TRIG_IN[i]][TRIG_NZ[i]];
    casroll_sincos(law_ang, law_sin, law_cos, N_TRIG);
  }
  out = reusable();
  if (out) {
    law_res[0] = (double*)PyArray_DATA((PyArrayObject*)PyTuple_GET_ITEM(out, 0));
    law_res[1] = (double*)PyArray_DATA((PyArrayObject*)PyTuple_GET_ITEM(out, 1));
  } else {
    tau = PyArray_SimpleNew(1, (npy_intp*)&N_OUT[0], NPY_DOUBLE);
    lam = PyArray_SimpleNew(1, (npy_intp*)&N_OUT[1], NPY_DOUBLE);
    if (!tau || !lam) goto fail;
    law_res[0] = (double*)PyArray_DATA((PyArrayObject*)tau);
    law_res[1] = (double*)PyArray_DATA((PyArrayObject*)lam);
  }
  law_res[2] = &ok;
  if (law_eval(law_arg, law_res, law_iw, law_w, 0)) {
    PyErr_SetString(PyExc_RuntimeError, "@NAME@ returned an error status");
    goto fail;
  }
  if (N_ANGLES && ok == 0.0) {
    /* the fallback search: its comparisons can turn on the last bit of an input, so it
       is evaluated again with libm's sin and cos, the values of the other entries */
    for (i = 0; i < N_ANGLES; i++) { law_sin[i] = sin(law_ang[i]); law_cos[i] = cos(law_ang[i]); }
    if (law_eval(law_arg, law_res, law_iw, law_w, 0)) {
      PyErr_SetString(PyExc_RuntimeError, "@NAME@ returned an error status");
      goto fail;
    }
  }
  f = PyFloat_FromDouble(ok);
  if (!f) goto fail;
  if (out) {  /* a kept result: only its flag is new */
    PyObject* old = PyTuple_GET_ITEM(out, 2);
    PyTuple_SET_ITEM(out, 2, f);
    Py_DECREF(old);
    Py_INCREF(out);
  } else {
    out = PyTuple_New(3);
    if (!out) goto fail;
    PyTuple_SET_ITEM(out, 0, tau);
    PyTuple_SET_ITEM(out, 1, lam);
    PyTuple_SET_ITEM(out, 2, f);
    Py_XDECREF(pool[pool_next]);
    Py_INCREF(out);
    pool[pool_next] = out;
    pool_next = (pool_next + 1) % POOL;
  }
  for (i = 0; i < 5; i++) Py_XDECREF(tmp[i]);
  return out;
fail:
  for (i = 0; i < 5; i++) Py_XDECREF(tmp[i]);
  if (!out) { Py_XDECREF(tau); Py_XDECREF(lam); }
  Py_XDECREF(f);
  return NULL;
}

static PyMethodDef methods[] = {
  {"bind", bind, METH_VARARGS, "bind(convert): allocate the law's work arrays."},
  {"call", (PyCFunction)(void(*)(void))call, METH_FASTCALL,
   "call(x, yd, yd_dot, yd_ddot, params) -> (tau, lambda, cone_ok)"},
  {NULL, NULL, 0, NULL}
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "@MODULE@", NULL, -1, methods};

PyMODINIT_FUNC PyInit_@MODULE@(void) {
  import_array();
  return PyModule_Create(&module);
}
""".replace("@SINCOS@", SINCOS_C)

#: Extension modules loaded in this process, by file.
_loaded: dict[str, object] = {}
#: Per module, the subclass of CompiledLaw whose ``__call__`` is the module's ``call``.
_classes: dict[str, type] = {}


def _entry_source(function: ca.Function, module: str, angles: list[tuple[int, int]]) -> str:
    n_in = ",".join(str(function.nnz_in(i)) for i in range(function.n_in()))
    n_out = ",".join(str(function.nnz_out(i)) for i in range(2))
    n_trig = 8 * max(1, -(-len(angles) // 8))
    pad = [(0, 0)] * (n_trig - len(angles))
    return (
        _ENTRY_C.replace("@N_TRIG@", str(n_trig))
        .replace("@N_ANGLES@", str(len(angles)))
        .replace("@TRIG_IN@", ",".join(str(i) for i, _ in angles + pad))
        .replace("@TRIG_NZ@", ",".join(str(j) for _, j in angles + pad))
        .replace("@N_IN@", n_in)
        .replace("@N_OUT@", n_out)
        .replace("@NAME@", function.name())
        .replace("@MODULE@", module)
    )


def _entry_module(lib, name: str, function: ca.Function, cc: str | None, root: Path):
    """The extension module of the compiled law ``name`` of ``lib``: loaded from the
    cache, else built (a second, once per law and interpreter). ``CompilerError`` when
    it cannot be built (no C compiler, no Python headers)."""
    if function.n_in() != 5 or function.n_out() != 3:
        raise CompilerError(f"{name}: not a law (5 inputs, 3 outputs)")
    if sysconfig.get_config_var("Py_GIL_DISABLED"):
        raise CompilerError("a free-threaded Python: the entry's work arrays rely on the GIL")
    include = sysconfig.get_paths().get("include") or ""
    if not Path(include, "Python.h").is_file():
        raise CompilerError(
            f"no Python.h in {include!r} (install the Python development headers, e.g. "
            f"'apt-get install python3-dev')"
        )
    suffix = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
    law_c, angles = _law_source(lib)
    key = {
        "template": hashlib.sha256(_ENTRY_C.encode()).hexdigest(),
        "function": name,
        "library": lib.library.name,  # it holds the library's content key
        "sizes": [function.nnz_in(i) for i in range(5)] + [function.nnz_out(i) for i in range(2)],
        "python": sys.implementation.cache_tag,
        "suffix": suffix,
        "numpy": np.__version__,
        "cc": compiler_request(cc),
        "flags": _ENTRY_FLAGS,
        "law_source": sha256(law_c),
        "angles": angles,
    }
    module = "_casroll_law_" + sha256(json.dumps(key, sort_keys=True))[:16]
    folder = root / "entries"
    path = folder / (module + suffix)
    stamp = folder / (module + ".json")
    if str(path) not in _loaded:
        folder.mkdir(parents=True, exist_ok=True)
        with locked(folder):
            if not _stamp_ok(path, stamp):
                _build_entry(
                    path, stamp, _entry_source(function, module, angles), law_c, include, cc, name
                )
            loader = importlib.machinery.ExtensionFileLoader(module, str(path))
            spec = importlib.util.spec_from_file_location(module, str(path), loader=loader)
            mod = importlib.util.module_from_spec(spec)
            loader.exec_module(mod)
        _loaded[str(path)] = mod
    return _loaded[str(path)]


def _stamp_ok(path: Path, stamp: Path) -> bool:
    try:
        rec = json.loads(stamp.read_text())
        return path.stat().st_size == rec["size"] and sha256(path.read_bytes()) == rec["sha256"]
    except (OSError, ValueError, KeyError):
        return False


def _law_source(lib) -> tuple[str, list[tuple[int, int]]]:
    """The generated C of the law library ``lib`` as the entry compiles it, and the
    angles ``(input, element)`` whose sine and cosine it reads from ``law_sin`` and
    ``law_cos``.

    Two rewrites of casadi's C, each made only where its conditions are checked in the
    text (else the text is kept): the NULL checks of arguments dropped (``_NULL_IN``)
    when no call inside passes a NULL one; then, in the law's SX core when the law calls
    it with its own five inputs, every ``sin``/``cos`` of an input element replaced by
    the entry's vectorised ones (:func:`_hoist_trig`).
    """
    srcs = [f for f in lib.manifest["sources"] if f.endswith(".c")]
    if len(srcs) != 1:
        raise CompilerError(f"{lib.name}: expected one C source, found {srcs}")
    text = (Path(lib.directory) / srcs[0]).read_text()
    if _PASSES_NULL.search(text):
        return text, []
    text = _NULL_OUT.sub("", _NULL_IN.sub(r"arg[\1][\2]", text))
    return _hoist_trig(text)


_CORE_CALL = re.compile(r"/\* #\d+: \{[^}\n]*\} = (\w+)\(@0, @1, @2, @3, @4\) \*/")
_LOAD = re.compile(r"  (a\d+)=arg\[(\d)\]\[(\d+)\];")
_TRIG = re.compile(r"  (a\d+)=(sin|cos)\((a\d+)\);")
_ASSIGN = re.compile(r"  (a\d+)=[^;]*;")
_OTHER = re.compile(r"  (?:casadi_real a\d+(?:, a\d+)*;|res\[\d+\]\[\d+\]=a\d+;|return 0;)")


def _hoist_trig(text: str) -> tuple[str, list[tuple[int, int]]]:
    """``text`` with the ``sin``/``cos`` of input elements in the law's SX core read
    from ``law_sin[k]``/``law_cos[k]``, and the elements ``(input, nz)`` by ``k``.

    Checked in the text, else returned unchanged: the law calls one SX core once, with
    its own five inputs (``@0..@4 = input[0..4][0]``), and the core's body is
    straight-line casadi SX code (declarations, ``aN=...;`` assignments, output stores),
    so that a variable holds an input element from its load to its next assignment.
    """
    calls = _CORE_CALL.findall(text)
    if len(calls) != 1 or not all(f"/* #{k}: @{k} = input[{k}][0] */" in text for k in range(5)):
        return text, []
    pat = r"/\* " + re.escape(calls[0]) + r":\([^\n]*\*/\nstatic int (casadi_f\d+)\("
    head = re.search(pat, text)
    if head is None or text.count(head.group(1) + "(") != 2:  # its definition, one call
        return text, []
    start = text.index("{\n", head.end()) + 2
    end = text.index("\n}\n", start)
    held: dict[str, tuple[int, int]] = {}
    slots: dict[tuple[int, int], int] = {}
    lines = []
    for line in text[start:end].split("\n"):
        if m := _TRIG.fullmatch(line):
            out, fn, arg = m.groups()
            if arg in held:
                k = slots.setdefault(held[arg], len(slots))
                line = f"  {out}=law_{fn}[{k}];"
            held.pop(out, None)
        elif m := _LOAD.fullmatch(line):
            held[m.group(1)] = (int(m.group(2)), int(m.group(3)))
        elif m := _ASSIGN.fullmatch(line):
            held.pop(m.group(1), None)
        elif not _OTHER.fullmatch(line):
            return text, []  # not the straight-line code this reads
        lines.append(line)
    return text[:start] + "\n".join(lines) + text[end:], list(slots)


def _build_entry(
    path: Path, stamp: Path, source: str, law_c: str, include: str, cc, name: str
) -> None:
    cmd, _, _ = resolve_compiler(cc)
    tic, cpu = time.perf_counter(), _children_cpu()
    with tempfile.TemporaryDirectory(dir=path.parent, prefix=".entry-") as tmp:
        src, out = Path(tmp, "entry.c"), Path(tmp, path.name)
        src.write_text(source)
        Path(tmp, "law.c").write_text(law_c)
        args = [*cmd, *_ENTRY_FLAGS.split(), f"-I{include}", f"-I{np.get_include()}"]
        if sys.platform == "darwin":  # Python's symbols resolve when the module is loaded
            args += ["-undefined", "dynamic_lookup"]
        args += [str(src), "-o", str(out), "-lm"]
        run = subprocess.run(args, capture_output=True, text=True, check=False, timeout=300)
        if run.returncode != 0:
            tail = (run.stderr or run.stdout).strip().splitlines()[-3:]
            raise CompilerError(f"building the Python entry of {name} failed: {' '.join(tail)}")
        os.chmod(out, 0o755)
        os.replace(out, path)
    data = path.read_bytes()
    stamp.write_text(json.dumps({"size": len(data), "sha256": sha256(data)}))
    log.info(
        "%s: Python entry built in %.1f s (%.1f s compiler CPU), cached in %s",
        name,
        time.perf_counter() - tic,
        _children_cpu() - cpu,
        path.parent,
    )


def _children_cpu() -> float:
    t = os.times()
    return t.children_user + t.children_system


def _with_entry(law: CompiledLaw, mod) -> CompiledLaw:
    """``law`` evaluated through the extension module ``mod`` (its class's ``__call__``
    is the module's ``call``: no Python frame per call)."""
    cls = _classes.get(mod.__name__)
    if cls is None:
        cls = type(
            "CompiledLaw",
            (CompiledLaw,),
            {
                "__call__": staticmethod(mod.call),
                "entry": "extension",
                "__doc__": CompiledLaw.__doc__,
            },
        )
        _classes[mod.__name__] = cls
    mod.bind(law._convert)
    law.__class__ = cls
    return law


def _recipe() -> str:
    here = Path(__file__).resolve().parent
    return sha256("".join((here / f).read_text() for f in _RECIPE))


def compiled_law(
    tracker: Tracker,
    evaluation: str = "auto",
    *,
    cache_dir: str | Path | None = None,
    cc: str | None = None,
    entry: str = "auto",
) -> CompiledLaw:
    """``tracker``'s law for numeric calls: compiled C by default (module docstring).

    Parameters
    ----------
    tracker : Tracker
        Its lean formulation is compiled (the same law to round-off if ``tracker.lean``
        is False; bitwise if True).
    evaluation : {"auto", "compiled", "vm"}
        ``"auto"``: compiled, or the SX virtual machine with a warning when no compiled
        law exists and none can be built (no C compiler); ``"compiled"``: compiled or
        :class:`~casroll.codegen.errors.CompilerError`; ``"vm"``: the virtual machine.
    cache_dir : path, optional
        Root of the law-only libraries (default ``<per-user cache>/laws``).
    cc : str, optional
        The C compiler (default ``$CC``, else ``cc``/``gcc``); needed only to build.
    entry : {"auto", "extension", "buffer"}
        How Python calls the compiled law: ``"auto"``, the extension module when it
        can be built (needs the Python headers; else the buffer, logged);
        ``"extension"``: it or :class:`~casroll.codegen.errors.CompilerError`;
        ``"buffer"``: ``casadi.Function.buffer()``. The same numbers bitwise.
    """
    if not isinstance(tracker, Tracker):
        raise TypeError(f"compiled_law: need a Tracker, got {type(tracker).__name__}")
    if evaluation not in EVALUATIONS:
        raise ValueError(
            f"compiled_law: evaluation must be one of {', '.join(EVALUATIONS)}, got {evaluation!r}"
        )
    if entry not in ENTRIES:
        raise ValueError(f"compiled_law: entry must be one of {', '.join(ENTRIES)}, got {entry!r}")
    if evaluation == "vm":
        return CompiledLaw(tracker, tracker.law, "vm", "requested (evaluation='vm')")
    tr = lean_tracker(tracker)
    m = model_name(tr)
    root = Path(cache_dir) if cache_dir is not None else cache_root() / "laws"
    key = {"recipe": _recipe(), "law": sha256(tr.law.serialize())}

    def make() -> dict[str, list[ca.Function]]:
        return {"law": [law_functions(tr)[0]]}

    try:
        lib = cached_library(
            f"law_{m}",
            key,
            make,
            cache_dir=root,
            flags=LAW_FLAGS,
            cc=cc,
            jobs=1,
            cold_message=(
                f"compiling the control law of {m} (first numeric use of this law, once: "
                f"measured 2 s of compiler CPU for the paper's model, 6-9 s wall on a loaded "
                f"2-core machine; cached in {root})"
            ),
        )
    except CompilerError as err:
        if evaluation == "compiled":
            raise
        log.warning("%s: the law of %s runs on the SX virtual machine (slow)", err, m)
        return CompiledLaw(tracker, tracker.law, "vm", f"no compiled law: {err}")
    law = CompiledLaw(tracker, lib.external(f"{m}_law"), "compiled", str(lib.library))
    if entry == "buffer":
        return law
    try:
        mod = _entry_module(lib, f"{m}_law", law.function, cc, root)
    except (CompilerError, OSError, ImportError) as err:
        if entry == "extension":
            if isinstance(err, CompilerError):
                raise
            raise CompilerError(f"the Python entry of {m}_law: {err}") from None
        log.info("%s: the law of %s is called through casadi's buffer() instead", err, m)
        return law
    return _with_entry(law, mod)
