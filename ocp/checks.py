"""Input checks of the planner, before IPOPT is called; Ctrl-C during a solve.

* :func:`real` -- a finite real number in a range, or a ``ValueError`` naming it.
* :func:`check_planner` -- the :class:`~ocp.solve.GraspPlanner` settings (``max_iter``,
  ``tol``, ``log_every``, ``warm_mu_init``, ``parallelization``, the known
  ``ipopt_options``); IPOPT itself would print its option documentation to stdout for
  a bad value and then fail with "Invalid options were detected by Ipopt".
* :func:`nlpsol` -- ``casadi.nlpsol`` that turns IPOPT's complaint about an unknown or
  invalid option into a one-line ``ValueError`` (and keeps its printout off stdout).
* :func:`interrupt_guard` -- CasADi catches a ``KeyboardInterrupt`` raised inside IPOPT
  and returns ``NonIpopt_Exception_Thrown``, as if the solve had failed; the guard records
  that SIGINT came so that the planner raises ``KeyboardInterrupt`` instead.
"""

from __future__ import annotations

import contextlib
import io
import math
import numbers
import signal
import threading
from collections.abc import Iterator
from dataclasses import dataclass

import casadi as ca

__all__ = ["Interrupt", "check_ipopt_options", "check_planner", "interrupt_guard", "nlpsol", "real"]

PARALLELIZATIONS = ("serial", "unroll", "inline", "thread", "openmp")


def real(
    what: str, value, lo: float = -math.inf, hi: float = math.inf, open_lo: bool = False
) -> float:
    """``value`` as a float if it is a finite real number in ``[lo, hi]`` (``(lo, hi]`` with
    ``open_lo``); otherwise a ``ValueError`` that names ``what`` and the allowed range."""
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
    v = float(value) if ok else math.nan
    if ok and math.isfinite(v) and (v > lo if open_lo else v >= lo) and v <= hi:
        return v
    if math.isinf(hi):
        rng = f"> {lo:g}" if open_lo else f">= {lo:g}"
        rng = "a finite number" if math.isinf(lo) else f"a finite number {rng}"
    else:
        rng = f"a number in {'(' if open_lo else '['}{lo:g}, {hi:g}]"
    raise ValueError(f"{what} must be {rng}, got {value!r}")


def integer(what: str, value, lo: int) -> int:
    """``value`` if it is an integer ``>= lo``, else a ``ValueError`` naming ``what``."""
    if isinstance(value, numbers.Integral) and not isinstance(value, bool) and value >= lo:
        return int(value)
    raise ValueError(f"{what} must be an integer >= {lo}, got {value!r}")


#: IPOPT options checked here (the ones casroll sets, and common limits): kind and range.
_IPOPT_KNOWN = {
    "max_iter": ("int", 1),
    "tol": ("pos", None),
    "acceptable_tol": ("pos", None),
    "acceptable_iter": ("int", 0),
    "constr_viol_tol": ("pos", None),
    "max_cpu_time": ("pos", None),
    "max_wall_time": ("pos", None),
    "mu_init": ("pos", None),
    "print_level": ("int", 0),
}


def check_ipopt_options(options: dict) -> None:
    """Check the values of the IPOPT options casroll knows (see ``_IPOPT_KNOWN``)."""
    if not isinstance(options, dict):
        raise ValueError(f"ipopt_options must be a dict, got {type(options).__name__}")
    for key, value in options.items():
        if not isinstance(key, str):
            raise ValueError(f"ipopt_options: option names must be strings, got {key!r}")
        kind = _IPOPT_KNOWN.get(key)
        if kind is None:
            continue
        if kind[0] == "int":
            integer(f"IPOPT option {key}", value, kind[1])
        else:
            real(f"IPOPT option {key}", value, 0.0, open_lo=True)


def check_planner(planner) -> None:
    """Check a ``GraspPlanner``'s settings (raises ``ValueError`` naming the bad one)."""
    integer("GraspPlanner: max_iter", planner.max_iter, 1)
    real("GraspPlanner: tol", planner.tol, 0.0, open_lo=True)
    integer("GraspPlanner: log_every", planner.log_every, 1)
    real("GraspPlanner: warm_mu_init", planner.warm_mu_init, 0.0, open_lo=True)
    if planner.parallelization not in PARALLELIZATIONS:
        raise ValueError(
            f"GraspPlanner: parallelization must be one of {', '.join(PARALLELIZATIONS)}, "
            f"got {planner.parallelization!r}"
        )
    check_ipopt_options(planner.ipopt_options)


def nlpsol(name: str, nlp: dict, options: dict) -> ca.Function:
    """``casadi.nlpsol(name, "ipopt", nlp, options)``; a bad IPOPT option is a ValueError.

    IPOPT reports an unknown option or an invalid value by printing to stdout and
    failing in ``finalize``; that printout is captured and its first line becomes the
    message.
    """
    buf = io.StringIO()
    try:
        with contextlib.redirect_stdout(buf):
            solver = ca.nlpsol(name, "ipopt", nlp, options)
    except RuntimeError as err:
        text = str(err)
        said = next((line.strip() for line in buf.getvalue().splitlines() if line.strip()), "")
        if "No such IPOPT option" in text:
            opt = text.rsplit("No such IPOPT option:", 1)[-1].strip().splitlines()[0]
            raise ValueError(f"unknown IPOPT option {opt!r} (see IPOPT's option list)") from None
        if "Invalid options were detected by Ipopt" in text:
            raise ValueError(f"invalid IPOPT option: {said or text}") from None
        raise
    print(buf.getvalue(), end="")  # what IPOPT prints when all is well is not ours to hide
    return solver


@dataclass
class Interrupt:
    """Set by :func:`interrupt_guard` when SIGINT arrives."""

    interrupted: bool = False


@contextlib.contextmanager
def interrupt_guard() -> Iterator[Interrupt]:
    """Record a SIGINT (Ctrl-C) while the block runs; the previous handler still runs.

    Only in the main thread (where Python delivers signals); elsewhere it records nothing.
    """
    state = Interrupt()
    if threading.current_thread() is not threading.main_thread():
        yield state
        return
    prev = signal.getsignal(signal.SIGINT)

    def handler(signum, frame):
        if prev == signal.SIG_IGN:
            return
        state.interrupted = True
        if callable(prev):
            prev(signum, frame)  # the default handler raises KeyboardInterrupt
        else:
            raise KeyboardInterrupt

    signal.signal(signal.SIGINT, handler)
    try:
        yield state
    finally:
        signal.signal(signal.SIGINT, prev if prev is not None else signal.SIG_DFL)
