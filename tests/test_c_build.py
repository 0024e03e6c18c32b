"""The generated C builds without Python (CMake) and agrees with the Python law.

The committed ``generated/paper_outI`` ships a ``CMakeLists.txt``, a layout header and an
allocation-free wrapper (``casroll.codegen.standalone``). Checked here:

* the layout header names every index of ``system.layout`` / ``Tracker.layout`` and every
  generated function's argument (parsed, against the layout; a few against the paper's
  documented indices), and compiles as strict C99 and as C++;
* the folder configures, builds (static + shared) and installs with CMake on its own,
  and the installed package is found by ``find_package`` and linked by a consumer;
* ``examples/c`` (``add_subdirectory`` of the folder) builds; its programs, run on the
  centering input, agree with Python: the law at ``x0`` and at every logged tick of the
  real-time loop with ``Tracker.law`` (SX VM) to 1e-12; each logged plant period with an
  RK4 step of ``system.f + system.g tau`` in Python to 1e-12; the whole continuous
  rollout with the compiled ``Simulator``; the 1 kHz loop's final state with the Python
  sampled-data ``Simulator`` (another formulation of the plant);
* the wrapper's ``_init`` refuses code and headers of different generations;
* the generate step keeps the C when only these files are missing or stale.

Without cmake the CMake tests are skipped, except in CI (``CI`` set), where they fail.
"""

from __future__ import annotations

import json
import logging
import os
import re
import shutil
import subprocess
from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from casroll import codegen
from casroll.arms.scenes import puma_pair
from casroll.codegen import sources as sources_mod
from casroll.codegen import standalone
from casroll.codegen.manifest import canonical, file_hash, json_text, sha256
from casroll.control.law import OUTPUT_I, Tracker
from casroll.model.layout import vector
from casroll.scenario.tasks import centering_task
from casroll.sim.simulator import Simulator

REPO = Path(__file__).resolve().parent.parent
GENERATED = codegen.default_model_dir()
EXAMPLE = REPO / "examples" / "c"
MODEL = "paper_outI"
M = "PAPER_OUTI"
CMAKE = shutil.which("cmake")
CC = shutil.which("cc") or shutil.which("gcc")
CXX = shutil.which("c++") or shutil.which("g++")

needs_cmake = pytest.mark.skipif(
    CMAKE is None and not os.environ.get("CI"),
    reason="needs cmake (in CI, where CI is set, a missing cmake fails these tests instead)",
)


def _run(cmd, cwd=None, **kw) -> str:
    out = subprocess.run(
        [str(c) for c in cmd], cwd=cwd, capture_output=True, text=True, check=False, **kw
    )
    assert out.returncode == 0, f"{' '.join(map(str, cmd))} failed:\n{out.stdout}\n{out.stderr}"
    return out.stdout


def _parse(out: str) -> dict[str, np.ndarray]:
    """``key: numbers`` lines of the C programs (``%.17g``; text after ``(`` ignored)."""
    vals = {}
    for line in out.splitlines():
        key, _, rest = line.partition(":")
        nums = re.findall(r"[-+]?(?:\d[\d.]*(?:e[-+]?\d+)?|nan|inf)", rest.split("(")[0])
        vals[key.strip()] = np.array([float(v) for v in nums])
    return vals


def assert_close(actual, expected, rtol: float = 1e-12) -> None:
    actual, expected = np.asarray(actual, float), np.asarray(expected, float)
    scale = max(1.0, float(np.max(np.abs(expected))))
    np.testing.assert_allclose(actual, expected, rtol=rtol, atol=rtol * scale)


# ---------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def tracker():
    return codegen.default_tracker()


@pytest.fixture(scope="module")
def task(tracker):
    return centering_task(tracker.system)


@pytest.fixture(scope="module")
def centering_input(tmp_path_factory, tracker, task) -> Path:
    inp = tmp_path_factory.mktemp("input") / "centering.txt"
    inp.write_text(codegen.example_input(task.x0, tracker.params(), task.reference, 1e-3))
    return inp


@pytest.fixture(scope="module")
def macros() -> dict[str, str]:
    """``{name: value}`` of every ``#define`` of the committed layout header."""
    return _header_macros(GENERATED / f"{MODEL}_layout.h")


@pytest.fixture(scope="module")
def examples(tmp_path_factory) -> Path:
    """``examples/c`` configured and built with CMake (Release, the default)."""
    assert CMAKE, "cmake is not installed: CI must build the generated C with CMake"
    build = tmp_path_factory.mktemp("cmake-examples")
    _run([CMAKE, "-S", EXAMPLE, "-B", build])
    _run([CMAKE, "--build", build, "-j", "2"])
    return build


# ---------------------------------------------------------------------- the layout header
def _c_name(vector_name: str, element: str) -> str:
    """The macro suffix of a layout element, written out independently of the generator:
    ``x2'`` -> ``X2_DOT``, ``tau[x1]`` -> ``X1`` (in tau), ``Kp[z2]`` -> ``KP_Z2``,
    ``arm1.theta1`` -> ``ARM1_THETA1``."""
    inner = re.fullmatch(re.escape(vector_name) + r"\[(.*)\]", element)
    s = (inner.group(1) if inner else element).replace("'", "_dot")
    return "_".join(w for w in re.split(r"[^0-9A-Za-z]+", s) if w).upper()


def _header_macros(path: Path) -> dict[str, str]:
    out = {}
    for m in re.finditer(r"^#define (\w+) (.+?)(?:  /\*.*\*/)?$", path.read_text(), re.M):
        assert m.group(1) not in out, f"{m.group(1)} defined twice"
        out[m.group(1)] = m.group(2)
    return out


def _check_layout_macros(macros: dict[str, str], prefix: str, layout) -> int:
    """Every size, element, block and label of ``layout``'s law vectors is in ``macros``
    with its index; returns the number of elements checked."""
    L = layout
    vectors = {"X": L.x, "Y": L.y, "P": L.params, "TAU": L.tau, "LAM": L.lam}
    sizes = {"NX": L.nx, "NY": L.ny, "NP": L.nparams, "NTAU": L.ntau, "NLAM": L.nlam}
    for name, n in sizes.items():
        assert int(macros[f"{prefix}_{name}"]) == n
    assert int(macros[f"{prefix}_NREF"]) == 3 * L.ny
    count = 0
    for tag, vec in vectors.items():
        for i, element in enumerate(vec.names):
            assert int(macros[f"{prefix}_{tag}_{_c_name(vec.name, element)}"]) == i, element
            count += 1
        for block, i, j in vec.blocks:
            b = _c_name("", block)
            assert int(macros[f"{prefix}_{tag}_{b}_OFFSET"]) == i, block
            assert int(macros[f"{prefix}_{tag}_{b}_SIZE"]) == j - i, block
        labels = re.findall(r'"([^"]*)"', macros[f"{prefix}_{tag}_LABELS"])
        assert tuple(labels) == vec.labels
    return count


def test_layout_header_names_every_index_of_the_layout(macros, tracker):
    L = tracker.layout
    assert tracker.system.layout.with_outputs(L.y.names, L.y.units) == L
    assert _check_layout_macros(macros, M, L) == 38 + 10 + 23 + 12 + 8
    # The paper model's indices as documented (casroll/model/layout.py), by hand
    want = {
        "X_Z2": 8,
        "X_U1": 18,
        "X_PSI2": 27,
        "X_X2_DOT": 28,
        "X_V3_DOT": 37,
        "X_OBJECT_OFFSET": 6,
        "X_OBJECT_SIZE": 6,
        "X_CONTACT2_OFFSET": 23,
        "X_NU_OFFSET": 28,
        "X_SELF1_SIZE": 0,
        "TAU_ARM2_OFFSET": 6,
        "TAU_ARM1_TORQUE_OFFSET": 3,
        "LAM_F1Z": 2,
        "LAM_M2Z": 7,
        "P_KD_OFFSET": 10,
        "P_MU": 21,
        "P_CONE_MARGIN": 22,
        "REF_YD_DOT_OFFSET": 10,
        "REF_YD_DDOT_OFFSET": 20,
    }
    assert {k: int(macros[f"{M}_{k}"]) for k in want} == want


def test_layout_header_names_every_generated_functions_arguments(macros, tracker):
    manifest = json.loads((GENERATED / "manifest.json").read_text())
    assert float(macros[f"{M}_DT"]) == manifest["definition"]["dt"] == 1e-3
    assert int(macros[f"{M}_ROLLOUT_STEPS"]) == manifest["definition"]["n_steps"] == 3000
    groups = codegen.controller_functions(tracker)
    functions = [F for fs in groups.values() for F in fs]
    assert sorted(F.name() for F in functions) == sorted(manifest["functions"])
    for F in functions:
        short = F.name().removeprefix(f"{MODEL}_").removeprefix("paper_").upper()
        assert int(macros[f"{M}_{short}_N_IN"]) == F.n_in()
        assert int(macros[f"{M}_{short}_N_OUT"]) == F.n_out()
        for kind, names, numel in (
            ("IN", F.name_in(), F.numel_in),
            ("OUT", F.name_out(), F.numel_out),
        ):
            for i, name in enumerate(names):
                assert int(macros[f"{M}_{short}_{kind}_{name.upper()}"]) == i
                assert int(macros[f"{M}_{short}_{kind}_{name.upper()}_SIZE"]) == numel(i)
    assert int(macros[f"{M}_ROLLOUT_IN_R0_SIZE"]) == 30 * 3000


def test_layout_header_refuses_two_elements_of_one_c_name(tracker):
    """Two layout names that would make one macro are an error, not a silently wrong index."""
    params = vector("params", [("gains", ("z2'", "z2_dot"), ("", ""))])
    layout = replace(tracker.layout, params=params)
    with pytest.raises(codegen.CodegenError, match=r"both would be PAPER_OUTI_P_Z2_DOT.*rename"):
        standalone.layout_header(MODEL, layout, [], "paper", 1e-3, 10)


def test_wrapper_refuses_sparse_arguments():
    """The wrapper passes plain dense arrays: a Function with a sparse output is refused
    with the fix named, not wrapped with a silently wrong memory layout."""
    x = ca.SX.sym("x", 3)
    F = ca.Function("k_sparse", [x], [ca.diag(x)], ["x"], ["d"])  # 3 x 3, 3 entries stored
    with pytest.raises(codegen.CodegenError, match=r"k_sparse has sparse .*densify"):
        standalone.rt_wrapper("k", [F], "k", ["k_main.h"])
    dense = ca.Function("k_dense", [x], [ca.densify(ca.diag(x))], ["x"], ["d"])
    header, source = standalone.rt_wrapper("k", [dense], "k", ["k_main.h"])
    assert "int k_rt_dense(\n    k_rt_dense_t *m,\n    const casadi_real *x," in header
    assert "m->res[0] = d;" in source


@pytest.mark.skipif(CC is None, reason="needs a C compiler")
def test_headers_compile_as_strict_c99_and_as_cpp(tmp_path):
    src = tmp_path / "use.c"
    src.write_text(
        f'#include "{MODEL}_rt.h"\n'
        f'#include "{MODEL}_layout.h"\n'
        f"static const char *x_labels[] = {M}_X_LABELS;\n"
        f"int main(void) {{ return x_labels[{M}_X_Z2][0] == 'z' ? 0 : 1; }}\n"
    )
    flags = ["-fsyntax-only", "-Wall", "-Wextra", "-pedantic", "-Werror", f"-I{GENERATED}"]
    _run([CC, "-std=c99", *flags, src])
    if CXX:
        _run([CXX, "-x", "c++", "-std=c++11", *flags, src])


@pytest.mark.slow
def test_another_model_gets_its_own_layout_header_and_wrapper(tmp_path):
    """A configured model (two Puma arms: joint coordinates, other names) generated into a
    folder (what ``casroll codegen --out DIR`` does): its files are named after it, its
    header after its layout, and the wrapper compiles against its generated headers."""
    tracker = Tracker(puma_pair(), OUTPUT_I, lean=True)
    gen = codegen.generate(tracker, tmp_path / "puma", n_steps=10)
    names = {p.name for p in gen.out_dir.iterdir()}
    assert {"CMakeLists.txt", "puma_outI_layout.h", "puma_outI_rt.h", "puma_outI_rt.c"} <= names
    assert set(gen.manifest["sources"]) == names - {"manifest.json"}
    macros = _header_macros(gen.out_dir / "puma_outI_layout.h")
    L = tracker.layout
    assert "arm1.theta1" in L.x.names and int(macros["PUMA_OUTI_X_ARM1_THETA1"]) == 0
    assert _check_layout_macros(macros, "PUMA_OUTI", L) == L.nx + L.ny + L.nparams + 20
    assert int(macros["PUMA_OUTI_ROLLOUT_STEPS"]) == 10
    cmake = (gen.out_dir / "CMakeLists.txt").read_text()
    assert "add_library(puma_outI STATIC" in cmake and "PUMA_OUTI_SHARED" in cmake
    if CC is not None:
        flags = ["-std=c99", "-fsyntax-only", "-Wall", "-pedantic", "-Werror"]
        _run([CC, *flags, f"-I{gen.out_dir}", gen.out_dir / "puma_outI_rt.c"])


# ---------------------------------------------------------------------- CMake
@pytest.mark.slow
@needs_cmake
def test_generated_folder_builds_and_installs_with_cmake_alone(tmp_path, tracker, task):
    assert CMAKE, "cmake is not installed: CI must build the generated C with CMake"
    build, prefix = tmp_path / "build", tmp_path / "prefix"
    # -O0 (Debug without -g): this test is about the build and install rules, not speed
    _run(
        [
            CMAKE,
            "-S",
            GENERATED,
            "-B",
            build,
            "-DCMAKE_BUILD_TYPE=Debug",
            "-DCMAKE_C_FLAGS_DEBUG=-O0",
            "-DPAPER_OUTI_SHARED=ON",
        ]
    )
    _run([CMAKE, "--build", build, "-j", "2"])
    _run([CMAKE, "--install", build, "--prefix", prefix])
    inc = prefix / "include" / MODEL
    libdir = next(d for d in (prefix / "lib", prefix / "lib64") if d.is_dir())
    heads = {p.name for p in inc.iterdir()}
    assert heads == {f"{MODEL}_{g}.h" for g in (*codegen.GROUPS, "layout", "rt")}
    assert (libdir / f"lib{MODEL}.a").is_file() and (libdir / f"lib{MODEL}.so").is_file()
    assert (libdir / "cmake" / MODEL / f"{MODEL}Config.cmake").is_file()
    assert (prefix / "share" / MODEL / "manifest.json").read_bytes() == (
        GENERATED / "manifest.json"
    ).read_bytes()
    # A consumer of the installed package: find_package, link, call the law once
    consumer = tmp_path / "consumer"
    consumer.mkdir()
    (consumer / "CMakeLists.txt").write_text(
        "cmake_minimum_required(VERSION 3.15)\nproject(consumer C)\n"
        f"find_package({MODEL} REQUIRED)\nadd_executable(consumer bench_law.c)\n"
        f"target_link_libraries(consumer PRIVATE casroll::{MODEL})\n"
    )
    for f in ("bench_law.c", "example_io.h"):
        shutil.copy(EXAMPLE / f, consumer / f)
    cbuild = tmp_path / "consumer-build"
    _run([CMAKE, "-S", consumer, "-B", cbuild, f"-DCMAKE_PREFIX_PATH={prefix}"])
    _run([CMAKE, "--build", cbuild])
    inp = tmp_path / "centering.txt"
    inp.write_text(codegen.example_input(task.x0, tracker.params(), task.reference, 1e-3))
    v = _parse(_run([cbuild / "consumer", inp, "10"]))
    r = task.reference.sample([0.0])[:, 0]
    tau, _, ok = (
        np.array(a).ravel()
        for a in tracker.law(task.x0, r[:10], r[10:20], r[20:], tracker.params())
    )
    assert_close(v["law_tau"], tau)
    assert v["law_cone_ok"][0] == ok[0] == 1


@pytest.mark.slow
@needs_cmake
def test_controller_demo_matches_the_python_law_and_simulator(
    examples, centering_input, tracker, task
):
    v = _parse(_run([examples / "controller_demo", centering_input]))
    r = task.reference.sample([0.0])[:, 0]
    tau, lam, ok = (
        np.array(a).ravel()
        for a in tracker.law(task.x0, r[:10], r[10:20], r[20:], tracker.params())
    )
    assert_close(v["law_tau"], tau)
    assert_close(v["law_lambda"], lam)
    assert v["law_cone_ok"][0] == ok[0] == 1
    assert v["steps"][0] == 3000
    assert v["max_abs_diff_step_vs_rollout"][0] == 0  # the wrapper calls the same code
    res = Simulator(tracker, dt=1e-3).run(task.x0, task.reference, 3.0)
    assert_close(v["final_state"], res.x[-1], 1e-10)
    assert abs(v["final_object_height_m"][0] - 0.6) < 1e-3  # the object was lifted 0.1 m


def _rk4_held(f, g, x, tau, h):
    def rate(xx):
        return np.array(f(xx)).ravel() + np.array(g(xx)) @ tau

    k1 = rate(x)
    k2 = rate(x + h / 2 * k1)
    k3 = rate(x + h / 2 * k2)
    k4 = rate(x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


@pytest.mark.slow
@needs_cmake
def test_real_time_loop_matches_the_python_law_plant_and_sampled_simulator(
    examples, centering_input, tracker, task
):
    v = _parse(_run([examples / "rt_loop", centering_input, "--free-run"]))
    dt, params, system = 1e-3, tracker.params(), tracker.system
    assert v["rt_ticks"][0] == 3000 and v["rt_period_s"][0] == dt
    ticks = sorted(int(k[5:-1]) for k in v if k.startswith("rt_x["))
    assert ticks == list(range(0, 3000, 250))
    law = tracker.law  # the SX virtual machine, not the compiled code
    for k in ticks:
        x = v[f"rt_x[{k}]"]
        r = task.reference.sample([k * dt])[:, 0]
        tau, lam, ok = (np.array(a).ravel() for a in law(x, r[:10], r[10:20], r[20:], params))
        assert_close(v[f"rt_tau[{k}]"], tau)
        assert_close(v[f"rt_lambda[{k}]"], lam)
        assert v[f"rt_cone_ok[{k}]"][0] == ok[0] == 1
        # one period of the robot, tau held: RK4 of f + g tau with casroll's SX Functions
        x_next = _rk4_held(system.f, system.g, x, v[f"rt_tau[{k}]"], dt)
        assert_close(v[f"rt_x_next[{k}]"], x_next)
    # the whole 3 s run against Python's sampled-data simulator (law once per period,
    # tau held, RK4 of the plant in twist coordinates, casroll.codegen.plant: another
    # formulation of the same dynamics)
    res = Simulator(tracker, dt=dt, control_rate=1.0 / dt).run(task.x0, task.reference, 3.0)
    assert abs(res.t[-1] - 3.0) < 1e-12 and res.x.shape[1] == 38
    assert_close(v["rt_final_state"], res.x[-1], 1e-11)  # 3e-15 measured; continuous: 2e-4
    assert abs(v["rt_final_object_height_m"][0] - 0.6) < 1e-3
    assert v["rt_cone_misses"][0] == 0


@pytest.mark.slow
@needs_cmake
@pytest.mark.skipif(CC is None, reason="needs a C compiler")
def test_wrapper_init_refuses_headers_of_another_generation(examples, tmp_path):
    """``_init`` checks the compiled code against the layout header it was built with:
    the wrapper compiled with a header whose state has 37 entries is refused."""
    hdr = (GENERATED / f"{MODEL}_layout.h").read_text()
    stale = hdr.replace(f"#define {M}_LAW_IN_X_SIZE 38", f"#define {M}_LAW_IN_X_SIZE 37")
    assert stale != hdr
    (tmp_path / f"{MODEL}_layout.h").write_text(stale)
    for f in (f"{MODEL}_rt.h", f"{MODEL}_rt.c"):  # beside it: "" includes look there first
        shutil.copy(GENERATED / f, tmp_path / f)
    main = tmp_path / "main.c"
    main.write_text(
        f'#include <stdio.h>\n#include "{MODEL}_rt.h"\n'
        f"static {MODEL}_rt_law_t law;\n static {MODEL}_rt_g_t g;\n"
        f'int main(void) {{ printf("law: %d\\ng: %d\\n", {MODEL}_rt_law_init(&law), '
        f"{MODEL}_rt_g_init(&g)); return 0; }}\n"
    )
    lib = next(examples.rglob(f"lib{MODEL}.a"))
    exe = tmp_path / "stale"
    _run(
        [
            CC,
            "-std=c99",
            f"-I{tmp_path}",
            f"-I{GENERATED}",
            main,
            tmp_path / f"{MODEL}_rt.c",
            lib,
            "-lm",
            "-o",
            exe,
        ]
    )
    v = _parse(_run([exe]))
    assert v["law"][0] == -1  # PAPER_OUTI_RT_ERR_SIZES
    assert v["g"][0] == 0  # the others still match


# ---------------------------------------------------------------------- the generate step
def test_missing_or_stale_standalone_files_are_rewritten_without_generating_c(
    tmp_path, monkeypatch, caplog
):
    out = tmp_path / MODEL
    shutil.copytree(GENERATED, out, ignore=shutil.ignore_patterns("build"))
    (out / "CMakeLists.txt").unlink()
    (out / f"{MODEL}_layout.h").write_text("/* edited */\n")

    def no_c(*_a, **_k):
        raise AssertionError("the C was generated again although it was intact")

    monkeypatch.setattr(sources_mod, "c_sources", no_c)
    lg = logging.getLogger("casroll.codegen")
    lg.addHandler(caplog.handler)
    lg.setLevel(logging.INFO)
    try:
        gen = codegen.generate(out_dir=out)
    finally:
        lg.removeHandler(caplog.handler)
    assert "modified on disk" in caplog.text
    for p in GENERATED.iterdir():
        if p.is_file():
            assert (out / p.name).read_bytes() == p.read_bytes(), p.name
    assert gen.manifest == json.loads((GENERATED / "manifest.json").read_text())


def test_a_folder_of_the_previous_casroll_gets_the_new_files_and_keeps_its_c(
    tmp_path, monkeypatch, caplog
):
    """A folder written before these files existed (the manifest lists the C only) is
    upgraded in place: the files are added, the manifest lists them, the C is kept."""
    out = tmp_path / MODEL
    shutil.copytree(GENERATED, out, ignore=shutil.ignore_patterns("build"))
    manifest = json.loads((out / "manifest.json").read_text())
    extra = [
        n
        for n in manifest["sources"]
        if not n.startswith(tuple(f"{MODEL}_{g}." for g in codegen.GROUPS))
    ]
    assert sorted(extra) == sorted(
        ["CMakeLists.txt", f"{MODEL}_layout.h", f"{MODEL}_rt.c", f"{MODEL}_rt.h"]
    )
    old = {k: v for k, v in manifest.items() if k != "hash"}
    old["sources"] = {n: h for n, h in manifest["sources"].items() if n not in extra}
    old["hash"] = sha256(canonical(old))
    (out / "manifest.json").write_text(json_text(old))
    for n in extra:
        (out / n).unlink()
    monkeypatch.setattr(sources_mod, "c_sources", lambda *a, **k: pytest.fail("C generated"))
    lg = logging.getLogger("casroll.codegen")
    lg.addHandler(caplog.handler)
    lg.setLevel(logging.INFO)
    try:
        gen = codegen.generate(out_dir=out)
    finally:
        lg.removeHandler(caplog.handler)
    assert "files added or changed" in caplog.text and "sources.CMakeLists.txt" in caplog.text
    assert gen.manifest["hash"] == manifest["hash"]
    for n in extra:
        assert file_hash(out / n) == manifest["sources"][n]


def test_extra_files_may_not_replace_generated_sources(tmp_path):
    x = ca.SX.sym("x")
    F = ca.Function("k_f", [x], [2 * x])
    with pytest.raises(ValueError, match=r"extra file 'k_main\.c'"):
        codegen.generate_sources({"main": [F]}, "k", tmp_path, extra={"k_main.c": ""})
    with pytest.raises(ValueError, match=r"extra file 'manifest\.json'"):
        codegen.generate_sources({"main": [F]}, "k", tmp_path, extra={"manifest.json": "{}"})
    assert not any(tmp_path.iterdir())
