"""A tracker's law for numeric calls, compiled by default: :func:`compiled_law`.

``tracker.law`` is the law as an SX ``casadi.Function``: the thing to embed in SX/MX
graphs, to differentiate, to ``map`` -- and, called on numbers, CasADi's SX virtual
machine (about 112 us per call of the paper's law through ``Function.__call__``).
:func:`compiled_law` gives the same law for numeric calls as generated C through
``casadi.Function.buffer()`` (about 1 us)::

    law = compiled_law(tracker)          # .path == "compiled" (or "vm", see below)
    tau, lam, ok = law(x, yd, yd_dot, yd_ddot, params)

The compiled law is a library of the law alone in the per-user cache
(``<cache>/laws/law_<model>-<key>``, keyed by the serialized SX law, the recipe and the
casadi/casroll versions, not by any path): loaded at once when cached, else generated
and compiled once (logged, with the measured time: 6-9 s for the paper's model on a
loaded 2-core machine) at the flags of the controller's hot path (:data:`LAW_FLAGS`).

``evaluation="auto"`` (the default) falls back to the virtual machine, with a warning,
when there is no working C compiler; ``"compiled"`` raises
:class:`~casroll.codegen.errors.CompilerError` instead; ``"vm"`` evaluates ``tracker.law``
(through ``buffer()`` as well: about 26 us instead of 112 us). The compiled law is the
lean formulation's (:func:`casroll.codegen.functions.law_functions`): bitwise the SX law
of ``Tracker(..., lean=True)``, equal to the reference formulation to round-off.
"""

from __future__ import annotations

import logging
from pathlib import Path

import casadi as ca
import numpy as np

from casroll.codegen.compiler import DEFAULT_FLAGS
from casroll.codegen.errors import CompilerError
from casroll.codegen.functions import law_functions, lean_tracker, model_name
from casroll.codegen.library import cached_library
from casroll.codegen.loader import DirectFunction
from casroll.codegen.manifest import sha256
from casroll.codegen.paths import cache_root
from casroll.control.law import Tracker

__all__ = ["EVALUATIONS", "LAW_FLAGS", "CompiledLaw", "compiled_law"]

log = logging.getLogger("casroll.codegen")

#: The choices of :func:`compiled_law`'s ``evaluation``.
EVALUATIONS = ("auto", "compiled", "vm")
#: Flags of the law-only library: those of the controller's hot path.
LAW_FLAGS = DEFAULT_FLAGS["control"]
_RECIPE = ("functions.py", "fastlaw.py")


class CompiledLaw:
    """The law ``(x, yd, yd_dot, yd_ddot, params) -> (tau, lambda, cone_ok)`` for numbers.

    Calling it returns numpy arrays ``tau`` (ntau,), ``lambda`` (8,) and ``cone_ok`` (a
    float, 1.0 or 0.0): the outputs of ``tracker.law``, as copies. Inputs are array-likes
    of the layout's sizes (``ValueError`` otherwise). Not thread-safe (one set of
    buffers): make one per thread.

    Attributes
    ----------
    path : str
        ``"compiled"`` or ``"vm"``: how a call is evaluated.
    function : casadi.Function
        What is evaluated: the compiled law as ``casadi.external`` (usable in MX graphs)
        or, on the VM, ``tracker.law`` itself.
    source : str
        Where the Function comes from: the library's path, or why the VM is used.
    direct : DirectFunction
        The buffers (``direct.in_np``, ``direct.out_np``, ``direct.call()``) for a loop
        that wants no copies.
    """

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
            b[0][:], b[1][:], b[2][:], b[3][:], b[4][:] = x, yd, yd_dot, yd_ddot, params
            self._eval()
        else:  # converts and checks sizes (ValueError naming the input)
            self.direct._evaluate((x, yd, yd_dot, yd_ddot, params), squeeze=True)
        tau, lam, ok = self._out
        return tau.copy(), lam.copy(), float(ok[0])

    def __repr__(self) -> str:
        return f"CompiledLaw({self.function.name()!r}, path={self.path!r}, source={self.source!r})"


def _recipe() -> str:
    here = Path(__file__).resolve().parent
    return sha256("".join((here / f).read_text() for f in _RECIPE))


def compiled_law(
    tracker: Tracker,
    evaluation: str = "auto",
    *,
    cache_dir: str | Path | None = None,
    cc: str | None = None,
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
    """
    if not isinstance(tracker, Tracker):
        raise TypeError(f"compiled_law: need a Tracker, got {type(tracker).__name__}")
    if evaluation not in EVALUATIONS:
        raise ValueError(
            f"compiled_law: evaluation must be one of {', '.join(EVALUATIONS)}, got {evaluation!r}"
        )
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
    return CompiledLaw(tracker, lib.external(f"{m}_law"), "compiled", str(lib.library))
