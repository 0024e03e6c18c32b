"""The sines and cosines of generated SX code in one vectorised loop: :func:`hoist_trig`.

A CasADi-generated SX function of the paper's closed loop takes ``sin`` and ``cos`` of 15
state angles, each a call into libm (``sincos`` where gcc pairs them): about a fifth of
the instructions of a closed-loop evaluation (callgrind, AMD EPYC). :func:`hoist_trig`
rewrites the C text so that every such function computes the sines and cosines of the
input elements it takes them of at its start, in one loop the compiler vectorises
(:data:`SINCOS_C`: the law extension's Cody-Waite reduction and Cephes polynomials,
within one unit in the last place of libm's; libm's beyond ``|x| > 1e5`` and for NaN
and inf), and reads them from there.

A function is rewritten only where the text is checked to be what this reads: the body
straight-line SX code (declarations, ``aN=...;`` assignments -- comparisons and ``?:``
included --, output stores), so that a variable holds an input element from its load to
its next assignment. A *law core* (a
function whose output 5 is the law's ``cone_ok`` flag,
:func:`~casroll.codegen.functions.law_functions`) is called again with libm's sine and
cosine wherever it returns ``cone_ok == 0``: the fallback squeeze's comparisons can
turn on the last bit of an input (as the law extension does,
:mod:`casroll.codegen.fastlaw`). The values of the rest differ from libm's by round-off
(one unit in the last place of a sine or cosine).
"""

from __future__ import annotations

import re
from collections.abc import Collection

__all__ = ["SINCOS_C", "hoist_trig"]

#: sin and cos of ``n`` angles (``n`` a multiple of 8) in a loop the compiler vectorises, as
#: a static C function: the one definition that the law extension
#: (:mod:`casroll.codegen.fastlaw`) and the rewritten rollout both compile. The reduction:
#: ``q*P1`` and ``q*P2`` are exact for ``|q| < 2^20``, ``q`` is rounded to the nearest integer
#: by adding and subtracting ``1.5*2^52`` (exact under IEEE arithmetic, which the flags
#: keep), and only the two lowest bits of ``(int)q`` are used (``|x| > 1e5`` is redone with
#: libm).
SINCOS_C = r"""/* casroll: sin and cos of n angles (n a multiple of 8) in one vectorised loop: the
   angle reduced by pi/2 in three parts (Cody-Waite), Cephes' minimax polynomials on
   [-pi/4, pi/4]; within one unit in the last place of libm's for |x| <= 1e5, libm's
   beyond that and for NaN and inf (casroll.codegen.trig). */
static void casroll_sincos(const double* restrict x, double* restrict s, double* restrict c,
                           int n) {
  int k;
  for (k = 0; k < n; k++) {
    double a = x[k];
    double q = (a * 6.36619772367581382433e-01 + 0x1.8p52) - 0x1.8p52;
    double r = ((a - q * 0x1.921fb544p+0) - q * 0x1.0b4611a6p-34) - q * 0x1.3198a2e037073p-69;
    double z = r * r;
    double ps = r + r * z * (((((1.58962301576546568060e-10 * z - 2.50507477628578072866e-8)
        * z + 2.75573136213857245213e-6) * z - 1.98412698295895385996e-4) * z
        + 8.33333333332211858878e-3) * z - 1.66666666666666307295e-1);
    double pc = 1.0 - 0.5 * z + z * z * (((((-1.13585365213876817300e-11 * z
        + 2.08757008419747316778e-9) * z - 2.75573141792967388112e-7) * z
        + 2.48015872888517045348e-5) * z - 1.38888888888730564116e-3) * z
        + 4.16666666666665929218e-2);
    int qi = (int)q;
    int odd = qi & 1, b1 = (qi >> 1) & 1;
    double ss = odd ? pc : ps, cc = odd ? ps : pc;
    s[k] = b1 ? -ss : ss;
    c[k] = (odd ^ b1) ? -cc : cc;
  }
  for (k = 0; k < n; k++)
    if (!(fabs(x[k]) <= 1e5)) { s[k] = sin(x[k]); c[k] = cos(x[k]); }
}

"""

#: The fallback flag the rewritten functions share, placed after :data:`SINCOS_C`.
_FALLBACK_C = (
    "/* Set by each evaluation of a law core: whether its cone check failed (the fallback\n"
    r"""   squeeze ran). The other rewritten functions (the plant's dynamics under that law's
   torques) then take libm's sines and cosines too, so that a step of the fallback
   regime is bitwise the generated code's (its search turns on the last bit of the
   state). One per thread. */
static _Thread_local int casroll_fallback = 0;

"""
)

_HEAD = re.compile(
    r"/\* (\w+):\([^\n]*\*/\nstatic int (casadi_f\d+)\(const casadi_real\*\* arg, "
    r"casadi_real\*\* res, casadi_int\* iw, casadi_real\* w, int mem\) \{\n"
)
_DECL = re.compile(r"  casadi_real a\d+(?:, a\d+)*;")
_LOAD = re.compile(r"  (a\d+)=arg\[(\d+)\]\? arg\[\2\]\[(\d+)\] : 0;")
_TRIG = re.compile(r"  (a\d+)=(sin|cos)\((a\d+)\);")
_ASSIGN = re.compile(r"  (a\d+)=[^;]*;")
_STORE = re.compile(r"  if \(res\[\d+\]!=0\) res\[\d+\]\[\d+\]=a\d+;|  return 0;")
#: Output of a law core holding ``cone_ok`` (``_squeeze_affine``: four lean terms, then
#: ``s_feas``, then ``cone_ok``).
_OK_OUTPUT = 5
#: Fewer angles than this: left as it is (the loop costs more than it saves).
_MIN_ANGLES = 4


def _rewrite_body(body: str) -> tuple[str, list[tuple[int, int]]] | None:
    """The body with its sines and cosines of input elements read from ``sc_s``/``sc_c``
    and the elements ``(input, nz)`` by slot; None if the body is not straight-line SX."""
    held: dict[str, tuple[int, int]] = {}
    slots: dict[tuple[int, int], int] = {}
    lines = []
    for line in body.split("\n"):
        if m := _TRIG.fullmatch(line):
            out, fn, arg = m.groups()
            if arg in held:
                k = slots.setdefault(held[arg], len(slots))
                line = f"  {out}=sc_{fn[0]}[{k}];"
            held.pop(out, None)
        elif m := _LOAD.fullmatch(line):
            held[m.group(1)] = (int(m.group(2)), int(m.group(3)))
        elif m := _ASSIGN.fullmatch(line):
            held.pop(m.group(1), None)
        elif not (_DECL.fullmatch(line) or _STORE.fullmatch(line)):
            return None
        lines.append(line)
    return "\n".join(lines), list(slots)


def _prologue(angles: list[tuple[int, int]], core: bool, plain: bool = False) -> str:
    """The statements that fill ``sc_s``/``sc_c`` with the sines and cosines of
    ``angles``: libm's on a law core's second evaluation (``mem``) or, for the other
    functions, after a law core in its fallback (not for a ``plain`` one, whose values
    feed no law); else :data:`SINCOS_C`'s loop."""
    n = len(angles)
    nt = 8 * -(-n // 8)
    ins = ", ".join(str(i) for i, _ in angles)
    nzs = ", ".join(str(j) for _, j in angles)
    libm = "mem" if core or plain else "mem || casroll_fallback"
    return (
        f"  casadi_real sc_x[{nt}], sc_s[{nt}], sc_c[{nt}];\n"
        f"  static const int sc_in[{n}] = {{{ins}}}, sc_nz[{n}] = {{{nzs}}};\n"
        f"  int sc_k;\n"
        f"  for (sc_k = 0; sc_k < {n}; sc_k++)\n"
        f"    sc_x[sc_k] = arg[sc_in[sc_k]] ? arg[sc_in[sc_k]][sc_nz[sc_k]] : 0;\n"
        f"  for (; sc_k < {nt}; sc_k++) sc_x[sc_k] = 0;\n"
        f"  if ({libm}) {{\n"
        f"    for (sc_k = 0; sc_k < {n}; sc_k++) {{\n"
        f"      sc_s[sc_k] = sin(sc_x[sc_k]);\n"
        f"      sc_c[sc_k] = cos(sc_x[sc_k]);\n"
        f"    }}\n"
        f"  }} else {{\n"
        f"    casroll_sincos(sc_x, sc_s, sc_c, {nt});\n"
        f"  }}\n"
    )


def _retry_calls(text: str, fname: str) -> str | None:
    """``text`` with every call of the law core ``fname`` followed by its evaluation
    with libm's sine and cosine when it returned ``cone_ok == 0``; None if a call is not
    of the form this reads (the flag's variable set as output 5 just before)."""
    call = re.compile(
        r"  res1\[" + str(_OK_OUTPUT) + r"\]=\(&(w\d+)\);\n(?:  res1\[\d+\]=[^\n]*\n)*"
        r"  if \(" + fname + r"\(arg1, res1, iw, w, 0\)\) return 1;\n"
    )
    n_calls = text.count(fname + "(") - 1  # its definition
    found = list(call.finditer(text))
    if not found or len(found) != n_calls:
        return None
    for m in reversed(found):
        ok = m.group(1)
        retry = (
            f"  if ({ok} == 0 && {fname}(arg1, res1, iw, w, 1)) return 1;\n"
            f"  casroll_fallback = ({ok} == 0);\n"
        )
        text = text[: m.end()] + retry + text[m.end() :]
    return text


def hoist_trig(
    text: str, names: Collection[str] | None = None, plain: Collection[str] = ()
) -> tuple[str, dict[str, int]]:
    """``text`` (a CasADi-generated C file) with the sines and cosines of input elements
    of its straight-line SX functions (those named in ``names``; default all) computed
    in one vectorised loop (module docstring), and the rewritten functions' names with
    their number of angles. Functions that do not pass the checks are left as generated;
    a file with none is returned unchanged. The functions named in ``plain`` (read-outs
    whose values feed no law, e.g. a simulator's per-state checks) take the loop's values
    always, also after a law core in its fallback."""
    done: dict[str, int] = {}
    pos, first = 0, None
    while m := _HEAD.search(text, pos):
        label, fname = m.groups()
        start = m.end()
        end = text.index("\n}\n", start)
        pos = end
        if names is not None and label not in names:
            continue
        rewritten = _rewrite_body(text[start:end])
        if rewritten is None or len(rewritten[1]) < _MIN_ANGLES:
            continue
        body, angles = rewritten
        decl = re.match(r"(?:  casadi_real a\d+(?:, a\d+)*;\n)*", text[start:end] + "\n")
        cut = decl.end() if decl else 0
        core = label.endswith("_core")
        prologue = _prologue(angles, core, label in plain)
        new = text[:start] + body[:cut] + prologue + body[cut:] + text[end:]
        if core:
            new = _retry_calls(new, fname)
            if new is None:
                continue
        text = new
        pos = m.start() + 1
        first = m.start() if first is None else min(first, m.start())
        done[label] = len(angles)
    if first is not None:
        text = text[:first] + SINCOS_C + _FALLBACK_C + text[first:]
    return text, done
