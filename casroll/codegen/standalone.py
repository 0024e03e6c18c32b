"""The files that let a folder of a controller's generated C be built and called without
Python: a CMake project, a layout header and an allocation-free call wrapper.

:func:`standalone_files` returns them as text, by file name; the generate step of a model
(:func:`casroll.codegen.model.generate`) writes them beside the CasADi C of
:mod:`casroll.codegen.sources` and the manifest lists them with their SHA-256 like the
other sources. For a model ``<model>`` (e.g. ``paper_outI``; ``<M>`` its upper-case form,
``PAPER_OUTI``):

``CMakeLists.txt``
    A CMake project (3.15+, C99, ``libm``, no Python, no ``find_package``) with the static
    library target ``<model>`` (alias ``casroll::<model>``) of all sources of the folder,
    optionally the shared ``<model>_shared`` (``-D<M>_SHARED=ON``), and ``install()``
    rules (headers, libraries, ``manifest.json`` and a CMake package file, so that an
    installed copy is also found by ``find_package(<model>)``). Used by
    ``add_subdirectory(path/to/<model>)`` or built on its own.
``<model>_layout.h``
    Every size and index the caller of the generated functions needs, named after the
    model's :class:`~casroll.model.layout.Layout` (``Tracker.layout``): ``<M>_NX`` ...,
    ``<M>_X_U1`` (one element), ``<M>_X_OBJECT_OFFSET`` / ``_SIZE`` (a named block),
    the stacked reference of the RK4 step, every generated function's argument
    positions and sizes (``<M>_LAW_IN_PARAMS``), label initialisers for logs. Macros
    only (no code), so it can be included anywhere.
``<model>_rt.h``, ``<model>_rt.c``
    One fixed-size work struct per generated function that a control period calls (all
    but the whole-simulation rollout, :data:`NOT_REALTIME`): ``<model>_rt_law_t`` with an
    ``_init`` (once), the call (``<model>_rt_law(&m, x, yd, ..., tau, lambda, &cone_ok)``,
    no allocation, no system call, no lock) and a ``_free``.

The texts are deterministic (the same layout and Functions give the same bytes), so the
repository's committed ``generated/paper_outI`` is checked against a fresh generation
like the C (``tests/test_codegen.py``); ``tests/test_c_build.py`` builds them with CMake.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence

import casadi as ca

from casroll.base.version import __version__
from casroll.codegen.errors import CodegenError
from casroll.model.layout import Layout, Vector, vector

__all__ = [
    "NOT_REALTIME",
    "cmake_lists",
    "layout_header",
    "macro_prefix",
    "rt_wrapper",
    "short_name",
    "standalone_files",
]

#: Short names of generated functions that get no real-time wrapper: the rollout is a whole
#: simulation (N steps in one call, megabytes of work memory), not one control period's call.
NOT_REALTIME = ("rollout",)

#: C99 keywords and ``m`` (the work struct): names a wrapper's parameter may not take.
_RESERVED = frozenset(
    {
        "auto",
        "break",
        "case",
        "char",
        "const",
        "continue",
        "default",
        "do",
        "double",
        "else",
        "enum",
        "extern",
        "float",
        "for",
        "goto",
        "if",
        "inline",
        "int",
        "long",
        "register",
        "restrict",
        "return",
        "short",
        "signed",
        "sizeof",
        "static",
        "struct",
        "switch",
        "typedef",
        "union",
        "unsigned",
        "void",
        "volatile",
        "while",
        "_Bool",
        "_Complex",
        "_Imaginary",
        "m",
    }
)

#: How to regenerate, for the files' head comments (two lines, indented by the caller).
_REGENERATE = (
    "python3 -m casroll.codegen --no-compile   (the default model)",
    "casroll codegen --out DIR                 (a configured model)",
)


def _regenerate(lead: str) -> str:
    return "\n".join(f"{lead}{line}" for line in _REGENERATE)


def macro_prefix(model: str) -> str:
    """The macro prefix of a model: ``"paper_outI"`` -> ``"PAPER_OUTI"``."""
    return _ident(model).upper()


def short_name(function: str, model: str, system: str) -> str:
    """``"paper_outI_law"`` -> ``"law"``, ``"paper_f"`` -> ``"f"`` (model or system prefix)."""
    for prefix in (f"{model}_", f"{system}_"):
        if function.startswith(prefix) and len(function) > len(prefix):
            return function[len(prefix) :]
    return function


def _ident(name: str) -> str:
    """A C identifier fragment of a layout name: ``x2'`` -> ``x2_dot``, ``Kp[x2]`` -> ``Kp_x2``."""
    s = name.replace("'", "_dot")
    s = re.sub(r"[^0-9A-Za-z_]+", "_", s)
    s = re.sub(r"_+", "_", s).strip("_")
    return s or "_"


def _element(vec: Vector, name: str) -> str:
    """An element's macro suffix: ``tau[x1]`` of ``tau`` -> ``X1`` (the vector's own name
    around an element is dropped), ``x2'`` -> ``X2_DOT``."""
    m = re.fullmatch(rf"{re.escape(vec.name)}\[(.*)\]", name)
    return _ident(m.group(1) if m else name).upper()


def _comment(s: str) -> str:
    """Text safe inside a C comment."""
    return s.replace("*/", "* /").replace("/*", "/ *")


def _c_string(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


class _Macros:
    """``#define`` lines, refusing two meanings of one name (a clear error instead of a
    silently wrong index)."""

    def __init__(self, prefix: str) -> None:
        self.prefix = prefix
        self.values: dict[str, str] = {}
        self.what: dict[str, str] = {}
        self.lines: list[str] = []

    def define(self, name: str, value, comment: str = "", what: str = "") -> None:
        full = f"{self.prefix}_{name}"
        text = str(value)
        if full in self.values:
            if self.values[full] == text:
                return
            raise CodegenError(
                f"the layout header cannot name {self.what[full]} and {what or name} apart "
                f"(both would be {full}): rename one of them in the model"
            )
        self.values[full] = text
        self.what[full] = what or name
        tail = f"  /* {_comment(comment)} */" if comment else ""
        self.lines.append(f"#define {full} {text}{tail}")

    def blank(self, comment: str = "") -> None:
        self.lines.append("")
        if comment:
            self.lines.append(f"/* {_comment(comment)} */")


def _vector_macros(
    mac: _Macros, tag: str, vec: Vector, size_name: str, what: str, elements: bool = True
) -> None:
    mac.blank(f"{what}: {vec.name} ({vec.size})")
    mac.define(size_name, vec.size, f"size of {vec.name}")
    if elements:
        for i, (name, label) in enumerate(zip(vec.names, vec.labels, strict=True)):
            mac.define(f"{tag}_{_element(vec, name)}", i, label, f"{vec.name} element {name!r}")
    for block, i, j in vec.blocks:
        b = _ident(block).upper()
        mac.define(f"{tag}_{b}_OFFSET", i, f"block {block}: {vec.name}[{i}:{j}]", block)
        mac.define(f"{tag}_{b}_SIZE", j - i, "", f"{vec.name} block {block!r} (size)")
    if elements:
        labels = ", ".join(_c_string(lab) for lab in vec.labels)
        mac.define(f"{tag}_LABELS", "{" + labels + "}", "initialiser: char const *l[] = ...")


def _reference_vector(ny: int) -> Vector:
    """The stacked reference ``r = [yd; yd_dot; yd_ddot]`` (3 ny) of the RK4 step."""
    parts = [(b, [f"{b}{i}" for i in range(ny)], [""] * ny) for b in ("yd", "yd_dot", "yd_ddot")]
    return vector("r", parts)


def _check_law(layout: Layout, law: ca.Function) -> None:
    want = [layout.nx, layout.ny, layout.ny, layout.ny, layout.nparams]
    got = [law.numel_in(i) for i in range(law.n_in())]
    out = [law.numel_out(i) for i in range(min(2, law.n_out()))]
    if got != want or out != [layout.ntau, layout.nlam]:
        raise CodegenError(
            f"{law.name()}: inputs {got} and outputs {out} do not match the layout "
            f"(inputs {want}, outputs [{layout.ntau}, {layout.nlam}]): the layout header "
            f"would name the wrong indices"
        )


def layout_header(
    model: str,
    layout: Layout,
    functions: Sequence[ca.Function],
    system: str,
    dt: float,
    n_steps: int,
) -> str:
    """The text of ``<model>_layout.h`` (module docstring): macros only.

    ``layout`` is the tracker's (outputs named); ``functions`` the generated ones (their
    argument positions and sizes are named; the law, ``<model>_law``, is checked against
    ``layout``); ``dt``, ``n_steps`` the RK4 step and the rollout's length.
    """
    M = macro_prefix(model)
    law = [F for F in functions if F.name() == f"{model}_law"]
    if law:
        _check_law(layout, law[0])
    mac = _Macros(M)
    mac.blank("The model")
    mac.define("DT", repr(float(dt)), "step [s] of rk4_step and rollout (the generated dt)")
    mac.define("ROLLOUT_STEPS", int(n_steps), "steps N of one rollout call")
    vectors = (
        ("X", layout.x, "NX", "the state x = [q; U; nu]"),
        ("Y", layout.y, "NY", "the outputs y (also the size of yd, yd_dot, yd_ddot)"),
        ("P", layout.params, "NP", "the law's parameters"),
        ("TAU", layout.tau, "NTAU", "the inputs tau (the arms' generalised forces)"),
        ("LAM", layout.lam, "NLAM", "the contact forces lambda (object's contact frames)"),
    )
    for tag, vec, size_name, what in vectors:
        _vector_macros(mac, tag, vec, size_name, what)
    ref = _reference_vector(layout.ny)
    _vector_macros(mac, "REF", ref, "NREF", "the RK4 step's stacked reference r", elements=False)
    for F in functions:
        f = _ident(short_name(F.name(), model, system)).upper()
        sig = f"{F.name()}: ({', '.join(F.name_in())}) -> ({', '.join(F.name_out())})"
        mac.blank(sig)
        mac.define(f"{f}_N_IN", F.n_in(), "", f"{F.name()} (inputs)")
        mac.define(f"{f}_N_OUT", F.n_out(), "", f"{F.name()} (outputs)")
        for kind, names, numel, shape in (
            ("IN", F.name_in(), F.numel_in, F.size_in),
            ("OUT", F.name_out(), F.numel_out, F.size_out),
        ):
            for i, name in enumerate(names):
                n = _ident(name).upper()
                rows, cols = shape(i)
                dims = f"{rows} x {cols}, column-major" if cols > 1 else f"{rows}"
                mac.define(f"{f}_{kind}_{n}", i, f"{name} ({dims})", f"{F.name()} {name}")
                mac.define(f"{f}_{kind}_{n}_SIZE", numel(i), "", f"{F.name()} {name} size")
    guard = f"{M}_LAYOUT_H"
    head = f"""/* {model}_layout.h: the sizes and indices of {model}'s vectors and functions.
 *
 * Written by casroll {__version__} (casroll.codegen.standalone) from the model's layout
 * (casroll.model.layout, Tracker.layout in Python); do not edit: regenerate with
{_regenerate(" *   ")}
 * Use these names instead of index literals; they change with the model.
 *
 *   {M}_N<V>                 the size of vector V
 *   {M}_<V>_<ELEMENT>        the index of one element (x[{M}_X_Z2]: the object's z)
 *   {M}_<V>_<BLOCK>_OFFSET   the first index of a named block (x + {M}_X_OBJECT_OFFSET)
 *   {M}_<V>_<BLOCK>_SIZE     its size
 *   {M}_<V>_LABELS           "name [unit]" of every element, a brace initialiser
 *   {M}_<F>_IN_<ARG>         argument positions of generated function F (arg[] / res[]
 *   {M}_<F>_OUT_<RES>        of the CasADi C API), and _SIZE their number of entries
 *
 * V: X the state, Y the outputs (and the references yd, yd_dot, yd_ddot), P the law's
 * parameters, TAU the inputs, LAM the contact forces, REF the RK4 step's stacked
 * reference [yd; yd_dot; yd_ddot]. Element names are casroll's (Python's Layout) in upper
 * case: x2' -> X2_DOT, tau[x1] -> TAU_X1, Kp[z2] -> P_KP_Z2. Matrices are column-major.
 */
#ifndef {guard}
#define {guard}"""
    return "\n".join([head, *mac.lines, "", f"#endif /* {guard} */", ""])


def _arg_names(F: ca.Function) -> tuple[list[str], list[str]]:
    """C parameter names of ``F``'s inputs and outputs: identifiers, none a C keyword or
    ``m`` (the work struct), an output named like an input gets ``_out``."""
    used: set[str] = set()

    def name(n: str, suffix: str) -> str:
        c = _ident(n)
        if c in _RESERVED or c[0].isdigit():
            c = f"{c}_"
        while c in used:
            c = f"{c}{suffix}"
        used.add(c)
        return c

    ins = [name(n, "_in") for n in F.name_in()]
    return ins, [name(n, "_out") for n in F.name_out()]


def rt_wrapper(
    model: str, functions: Sequence[ca.Function], system: str, headers: Sequence[str]
) -> tuple[str, str]:
    """``(<model>_rt.h, <model>_rt.c)``: fixed-size work structs and calls (module docstring).

    Every Function whose short name is not in :data:`NOT_REALTIME` gets one; all its
    inputs and outputs must be dense (they are passed as plain arrays). ``headers`` are
    the generated headers that declare ``functions`` (``<model>_<group>.h``).
    """
    M = macro_prefix(model)
    wrapped = [F for F in functions if short_name(F.name(), model, system) not in NOT_REALTIME]
    for F in wrapped:
        sp = [F.sparsity_in(i) for i in range(F.n_in())]
        sp += [F.sparsity_out(i) for i in range(F.n_out())]
        if not all(s.is_dense() for s in sp):
            raise CodegenError(
                f"{F.name()} has sparse inputs or outputs: the real-time wrapper passes "
                f"dense arrays only (densify the Function before generating it)"
            )
    decl, defs = [], []
    for F in wrapped:
        fn, s = F.name(), _ident(short_name(F.name(), model, system))
        t = f"{model}_rt_{s}_t"
        ins, outs = _arg_names(F)
        params = [f"{t} *m", *(f"const casadi_real *{a}" for a in ins)]
        args = ",\n    ".join([*params, *(f"casadi_real *{a}" for a in outs)])
        decl.append(
            f"""/* {fn}: ({", ".join(F.name_in())}) -> ({", ".join(F.name_out())}) */
typedef struct {{
  /* sizes + 1: C99 has no zero-length arrays */
  const casadi_real *arg[{fn}_SZ_ARG + 1];
  casadi_real *res[{fn}_SZ_RES + 1];
  casadi_int iw[{fn}_SZ_IW + 1];
  casadi_real w[{fn}_SZ_W + 1];
  int mem;
}} {t};
int {model}_rt_{s}_init({t} *m);
int {model}_rt_{s}(
    {args});
void {model}_rt_{s}_free({t} *m);
"""
        )
        set_in = "\n".join(f"  m->arg[{i}] = {a};" for i, a in enumerate(ins))
        set_out = "\n".join(f"  m->res[{i}] = {a};" for i, a in enumerate(outs))
        tag = f"{M}_{s.upper()}"
        checks = " ||\n      ".join(
            [
                f"{fn}_n_in() != {tag}_N_IN",
                f"{fn}_n_out() != {tag}_N_OUT",
                *(
                    f"!dense_of({fn}_sparsity_in({tag}_IN_{_ident(n).upper()}), "
                    f"{tag}_IN_{_ident(n).upper()}_SIZE)"
                    for n in F.name_in()
                ),
                *(
                    f"!dense_of({fn}_sparsity_out({tag}_OUT_{_ident(n).upper()}), "
                    f"{tag}_OUT_{_ident(n).upper()}_SIZE)"
                    for n in F.name_out()
                ),
            ]
        )
        defs.append(
            f"""int {model}_rt_{s}_init({t} *m) {{
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  m->mem = -1;
  if ({fn}_work(&sz_arg, &sz_res, &sz_iw, &sz_w) ||
      sz_arg > {fn}_SZ_ARG || sz_res > {fn}_SZ_RES ||
      sz_iw > {fn}_SZ_IW || sz_w > {fn}_SZ_W)
    return {M}_RT_ERR_SIZES;
  if ({checks})
    return {M}_RT_ERR_SIZES;
  {fn}_incref();
  m->mem = {fn}_checkout();
  if (m->mem < 0) {{
    {fn}_decref();
    return {M}_RT_ERR_MEMORY;
  }}
  return {M}_RT_OK;
}}

int {model}_rt_{s}(
    {args}) {{
{set_in}
{set_out}
  return {fn}(m->arg, m->res, m->iw, m->w, m->mem);
}}

void {model}_rt_{s}_free({t} *m) {{
  if (m->mem < 0) return;
  {fn}_release(m->mem);
  {fn}_decref();
  m->mem = -1;
}}
"""
        )
    guard = f"{M}_RT_H"
    first = _ident(short_name(wrapped[0].name(), model, system)) if wrapped else "law"
    header = f"""/* {model}_rt.h: allocation-free calls of {model}'s generated functions.
 *
 * Written by casroll {__version__} (casroll.codegen.standalone); do not edit: regenerate
 * with
{_regenerate(" *   ")}
 *
 * Each function F below has a work struct of fixed size ({model}_rt_F_t: the argument
 * pointers and the work arrays CasADi sized at generation, F_SZ_ARG ... F_SZ_W), so a
 * control loop needs no malloc, ever. The pattern:
 *
 *   static {model}_rt_{first}_t m;                 static storage (or allocated once)
 *   if ({model}_rt_{first}_init(&m)) abort();      once, before the loop
 *   for (;;) {{                                    at the control rate
 *     ... read the inputs ...
 *     if ({model}_rt_{first}(&m, ...inputs..., ...outputs...)) ...;  (0: success)
 *     ... write the outputs ...
 *   }}
 *   {model}_rt_{first}_free(&m);
 *
 * A call is the generated straight-line code: no allocation, no system call, no lock, no
 * I/O; its time is bounded (the law's only branch is the least-bad-squeeze fallback, a
 * fixed 40-step search that runs only when no squeeze fits both friction cones, reported
 * by cone_ok = 0). Arrays are plain dense casadi_real (double) vectors, matrices
 * column-major; sizes and indices: {model}_layout.h. An input pointer may be NULL (read
 * as zeros), an output pointer NULL (not written). A struct serves one caller at a time:
 * use one per thread.
 *
 * _init returns {M}_RT_OK (0), {M}_RT_ERR_SIZES (the headers and the compiled
 * code are of different generations: build everything from one generated folder) or
 * {M}_RT_ERR_MEMORY. A call returns the generated code's status (0: success).
 */
#ifndef {guard}
#define {guard}

{chr(10).join(f'#include "{h}"' for h in headers)}
#include "{model}_layout.h"

#ifdef __cplusplus
extern "C" {{
#endif

#define {M}_RT_OK 0
#define {M}_RT_ERR_SIZES (-1)
#define {M}_RT_ERR_MEMORY (-2)

{chr(10).join(decl)}
#ifdef __cplusplus
}} /* extern "C" */
#endif

#endif /* {guard} */
"""
    source = f"""/* {model}_rt.c: see {model}_rt.h. Written by casroll {__version__}
 * (casroll.codegen.standalone); do not edit. */
#include "{model}_rt.h"

/* Whether a CasADi sparsity pattern has numel entries, all stored (dense). */
static int dense_of(const casadi_int *sp, casadi_int numel) {{
  if (!sp || sp[0] * sp[1] != numel) return 0;
  /* sp[2] == 1: CasADi's compact form of a dense pattern (a column index list starts at
   * 0); else all entries are stored if the last column index is numel */
  return sp[2] == 1 || sp[2 + sp[1]] == numel;
}}

{chr(10).join(defs)}"""
    return header, source


def cmake_lists(model: str, groups: Sequence[str], extra_sources: Sequence[str]) -> str:
    """The text of ``CMakeLists.txt`` (module docstring) for the ``<model>_<group>.c`` of
    ``groups`` and ``extra_sources`` (file names beside them; ``.c`` compiled, ``.h``
    installed)."""
    M = macro_prefix(model)
    c_files = [f"{model}_{g}.c" for g in groups] + [f for f in extra_sources if f.endswith(".c")]
    h_files = [f"{model}_{g}.h" for g in groups] + [f for f in extra_sources if f.endswith(".h")]
    srcs = "\n".join(f"  ${{CMAKE_CURRENT_LIST_DIR}}/{f}" for f in c_files)
    hdrs = "\n".join(f"  ${{CMAKE_CURRENT_LIST_DIR}}/{f}" for f in h_files)
    return f"""# {model}: casroll's generated controller as a C library (no Python needed).
#
# Written by casroll {__version__} (casroll.codegen.standalone) beside the sources it builds;
# do not edit: regenerate with
{_regenerate("#   ")}
# (manifest.json lists every file of this folder with its SHA-256).
#
# In your CMake project (no find_package needed):
#   add_subdirectory(path/to/{model} {model})
#   target_link_libraries(your_target PRIVATE {model})   # or casroll::{model}
#   #include "{model}_rt.h"      /* allocation-free calls, includes the rest */
#   #include "{model}_layout.h"  /* sizes and indices: no index literals */
# On its own:
#   cmake -S path/to/{model} -B build            (Release unless CMAKE_BUILD_TYPE is given)
#   cmake --build build
#   cmake --install build --prefix /opt/casroll
# An installed copy is then also found by find_package({model}) (CMAKE_PREFIX_PATH).
#
# Options (-D<option>=ON/OFF):
#   {M}_SHARED  [OFF]  also build the shared library {model}_shared (lib{model}.so)
#   {M}_NATIVE  [OFF]  -march=native: this CPU's vector instructions (casroll's Python
#       build uses them: a law about 30 % faster); the library then needs a CPU like this
#   {M}_INSTALL [ON]   the install rules
# Always: C99, position-independent code, libm, and on GCC/Clang -ffp-contract=off (no
# FMA contraction: the same numbers as casroll's Python side, to round-off).

cmake_minimum_required(VERSION 3.15)
project({model} LANGUAGES C)

include(GNUInstallDirs)

if(CMAKE_SOURCE_DIR STREQUAL CMAKE_CURRENT_SOURCE_DIR AND NOT CMAKE_BUILD_TYPE
   AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option({M}_SHARED "Also build the shared library {model}_shared" OFF)
option({M}_NATIVE "Compile {model} for this machine's CPU (-march=native)" OFF)
option({M}_INSTALL "Generate the install rules of {model}" ON)

set({M}_SOURCES
{srcs}
)
set({M}_HEADERS
{hdrs}
)

# The sources are compiled once (position-independent), for both libraries.
add_library({model}_objects OBJECT ${{{M}_SOURCES}})
set_target_properties({model}_objects PROPERTIES
  C_STANDARD 99
  C_STANDARD_REQUIRED ON
  C_EXTENSIONS OFF
  POSITION_INDEPENDENT_CODE ON)
target_include_directories({model}_objects PRIVATE ${{CMAKE_CURRENT_LIST_DIR}})
target_compile_options({model}_objects PRIVATE
  $<$<C_COMPILER_ID:GNU,Clang,AppleClang>:-ffp-contract=off>
  $<$<C_COMPILER_ID:GNU>:-fno-semantic-interposition>)
if({M}_NATIVE)
  target_compile_options({model}_objects PRIVATE
    $<$<C_COMPILER_ID:GNU,Clang,AppleClang>:-march=native>)
endif()

function({model}_interface target)
  target_include_directories(${{target}} PUBLIC
    $<BUILD_INTERFACE:${{CMAKE_CURRENT_LIST_DIR}}>
    $<INSTALL_INTERFACE:${{CMAKE_INSTALL_INCLUDEDIR}}/{model}>)
  if(NOT WIN32)
    target_link_libraries(${{target}} PUBLIC m)
  endif()
endfunction()

add_library({model} STATIC $<TARGET_OBJECTS:{model}_objects>)
{model}_interface({model})
add_library(casroll::{model} ALIAS {model})
set({M}_TARGETS {model})

if({M}_SHARED)
  add_library({model}_shared SHARED $<TARGET_OBJECTS:{model}_objects>)
  {model}_interface({model}_shared)
  if(NOT WIN32)
    set_target_properties({model}_shared PROPERTIES OUTPUT_NAME {model})
  endif()
  add_library(casroll::{model}_shared ALIAS {model}_shared)
  list(APPEND {M}_TARGETS {model}_shared)
endif()

if({M}_INSTALL)
  install(TARGETS ${{{M}_TARGETS}} EXPORT {model}Targets
    ARCHIVE DESTINATION ${{CMAKE_INSTALL_LIBDIR}}
    LIBRARY DESTINATION ${{CMAKE_INSTALL_LIBDIR}}
    RUNTIME DESTINATION ${{CMAKE_INSTALL_BINDIR}})
  install(FILES ${{{M}_HEADERS}} DESTINATION ${{CMAKE_INSTALL_INCLUDEDIR}}/{model})
  install(FILES ${{CMAKE_CURRENT_LIST_DIR}}/manifest.json
    DESTINATION ${{CMAKE_INSTALL_DATADIR}}/{model})
  install(EXPORT {model}Targets NAMESPACE casroll:: FILE {model}Config.cmake
    DESTINATION ${{CMAKE_INSTALL_LIBDIR}}/cmake/{model})
endif()
"""


def standalone_files(
    model: str,
    groups: Mapping[str, Sequence[ca.Function]],
    layout: Layout,
    system: str,
    dt: float,
    n_steps: int,
) -> dict[str, str]:
    """``{file name: text}`` of the CMake file, the layout header and the real-time
    wrapper of a controller (module docstring), for the Functions ``groups`` (as given to
    :func:`~casroll.codegen.sources.generate_sources`) of the tracker whose layout is
    ``layout``; ``system`` is the system's name (the prefix of ``f``, ``g``, ...)."""
    functions = [F for fs in groups.values() for F in fs]
    rt_h, rt_c = rt_wrapper(model, functions, system, [f"{model}_{g}.h" for g in groups])
    files = {
        f"{model}_layout.h": layout_header(model, layout, functions, system, dt, n_steps),
        f"{model}_rt.h": rt_h,
        f"{model}_rt.c": rt_c,
    }
    files["CMakeLists.txt"] = cmake_lists(model, list(groups), sorted(files))
    return files
