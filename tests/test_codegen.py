"""Code generation of the controller (issue #5).

The committed ``generated/paper_outI`` sources are copied to a temporary directory and
compiled once (module fixture); every compiled path is compared with the SX Functions:
the law on 1000 random consistent states, ``f``, ``g``, ``contact_forces``, the closed
loop, the RK4 step and the 3000-step rollout (against the Python ``Simulator``), the
``ctypes`` direct call against ``casadi.external``, and the plain-C example against
Python. Also: regeneration is byte-identical, the cache, and the error messages.
"""

from __future__ import annotations

import logging
import math
import os
import re
import shutil
import stat
import subprocess
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from casroll import codegen
from casroll.control.law import OUTPUT_I, Tracker
from casroll.model.system import paper_system
from casroll.scenario.tasks import centering_task
from casroll.sim.simulator import Simulator

REPO = Path(__file__).resolve().parent.parent
EXAMPLE = REPO / "examples" / "c"
N_STATES = 1000


# ---------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def tracker() -> Tracker:
    return codegen.default_tracker()


@pytest.fixture(scope="module")
def compiled(tmp_path_factory) -> codegen.CompiledModel:
    """The committed sources, copied and compiled once."""
    out = tmp_path_factory.mktemp("codegen") / "paper_outI"
    shutil.copytree(codegen.default_model_dir(), out, ignore=shutil.ignore_patterns("build"))
    codegen.compile_sources(out)
    return codegen.load(out)


@pytest.fixture
def codegen_log(caplog):
    """``caplog`` of ``casroll.codegen`` at INFO, also when the ``casroll`` logger does not
    propagate (``casroll.base.progress.setup_logging``, e.g. run by the CLI tests)."""
    lg = logging.getLogger("casroll.codegen")
    level = lg.level
    lg.addHandler(caplog.handler)
    lg.setLevel(logging.INFO)
    yield caplog
    lg.removeHandler(caplog.handler)
    lg.setLevel(level)


def random_states(system, n: int, seed: int = 0) -> np.ndarray:
    """``n`` consistent states (n, 38): random object poses, contacts near the ball's
    +-y sides, random ``nu``."""
    rng = np.random.default_rng(seed)
    h = 0.5 * math.pi
    xs = []
    for _ in range(n):
        X2 = rng.normal(0.0, 0.2, 3)
        Phi2 = rng.uniform(-0.6, 0.6, 3)
        u = rng.uniform(-0.3, 0.3, 6)
        Uc1 = [*rng.uniform(-0.08, 0.08, 2), h + u[0], h + u[1], h + u[2]]
        Uc2 = [*rng.uniform(-0.08, 0.08, 2), h + u[3], -h + u[4], -h + u[5]]
        xs.append(system.consistent_state(X2, Phi2, Uc1, Uc2, rng.normal(0.0, 0.3, 10)))
    return np.array(xs)


@pytest.fixture(scope="module")
def law_inputs(tracker):
    """Inputs (x, yd, yd_dot, yd_ddot, params) for N_STATES calls, each (n_i, N_STATES):
    references near the output; a quarter with a small friction coefficient, so that the
    least-bad squeeze (the conditional branch of the generated code) is exercised."""
    rng = np.random.default_rng(1)
    X = random_states(tracker.system, N_STATES)
    Y, Yd = (np.array(a) for a in tracker.output_fn.map(N_STATES)(X.T))
    P = np.tile(tracker.params()[:, None], (1, N_STATES))
    P[21, : N_STATES // 4] = 0.05
    return [
        X.T,
        Y + rng.normal(0, 0.01, Y.shape),
        Yd + rng.normal(0, 0.1, Yd.shape),
        rng.normal(0, 1.0, Y.shape),
        P,
    ]


def assert_close(actual, expected, rtol: float = 1e-12) -> None:
    actual, expected = np.asarray(actual, float), np.asarray(expected, float)
    scale = max(1.0, float(np.max(np.abs(expected))))
    np.testing.assert_allclose(actual, expected, rtol=rtol, atol=rtol * scale)


# ---------------------------------------------------------------------- the sources
def test_regeneration_is_byte_identical_to_the_committed_tree(tmp_path):
    gen = codegen.generate(out_dir=tmp_path / "paper_outI")
    committed = codegen.default_model_dir()
    # (the folder's ".lock" of a build is no generated file)
    names = sorted(p.name for p in committed.iterdir() if p.is_file() and p.name != ".lock")
    assert names == sorted(p.name for p in gen.out_dir.iterdir() if p.is_file())
    assert "manifest.json" in names and len(names) == 11  # 6 CasADi C, 4 standalone
    assert {"CMakeLists.txt", "paper_outI_layout.h", "paper_outI_rt.h", "paper_outI_rt.c"} < set(
        names
    )
    for name in names:
        assert (gen.out_dir / name).read_bytes() == (committed / name).read_bytes(), (
            f"{name} differs from the committed copy: regenerate with "
            f"'python3 -m casroll.codegen --no-compile' and commit generated/paper_outI"
        )


def test_manifest_records_hashes_versions_options_and_flags(compiled):
    m = compiled.manifest
    assert m["model"] == "paper_outI" and len(m["hash"]) == 64
    assert m["casadi_version"] == ca.__version__
    assert set(m["functions"]) == set(compiled.names)
    c_files = {f"paper_outI_{g}{e}" for g in codegen.GROUPS for e in (".c", ".h")}
    standalone = {"CMakeLists.txt", "paper_outI_layout.h", "paper_outI_rt.h", "paper_outI_rt.c"}
    assert set(m["sources"]) == c_files | standalone  # every file of the folder, hashed
    assert m["codegen_options"] == {"with_header": True}
    assert "flags" not in m and "compiler" not in m  # those of a build are in its stamp
    assert compiled.build["flags"] == codegen.DEFAULT_FLAGS and compiled.build["compiler"]
    assert m["definition"]["obj_body"]["mass"] == 2.0
    assert m["definition"]["dt"] == 1e-3 and m["definition"]["n_steps"] == 3000


# ---------------------------------------------------------------------- correctness
def test_compiled_law_equals_the_sx_law_on_random_states(compiled, tracker, law_inputs):
    sx = [np.array(a) for a in tracker.law.map(N_STATES)(*law_inputs)]
    ext = [np.array(a) for a in compiled.external("law").map(N_STATES)(*law_inputs)]
    assert 0 < np.sum(sx[2] == 0) < N_STATES  # both branches of the squeeze
    for a, b in zip(ext, sx, strict=True):
        assert_close(a, b, 1e-12)


def test_direct_call_equals_casadi_external(compiled, law_inputs):
    ext = compiled.external("law")
    d = compiled.direct("law")
    for k in range(0, N_STATES, 10):
        args = [a[:, k] for a in law_inputs]
        for i, a in enumerate(args):  # the hot path: write the buffers, call, read
            d.in_np[i][:] = a
        d.call()
        want = [np.array(v).ravel() for v in ext(*args)]
        for got, w in zip(d.out_np, want, strict=True):
            np.testing.assert_array_equal(got, w)
        for got, w in zip(d(*args), want, strict=True):  # the convenience call
            np.testing.assert_array_equal(got, w)


def test_lean_law_equals_the_reference_law(tracker, law_inputs):
    """The generated (lean) law is the reference formulation's law to round-off; where
    the squeeze falls back to the golden-section search, to its resolution."""
    ref = Tracker(tracker.system, OUTPUT_I, lean=False)
    n = 200
    args = [a[:, -n:] for a in law_inputs]  # friction as designed: cones feasible
    lean = [np.array(a) for a in tracker.law.map(n)(*args)]
    want = [np.array(a) for a in ref.law.map(n)(*args)]
    assert np.all(want[2] == 1)
    for a, b in zip(lean, want, strict=True):
        assert_close(a, b, 1e-9)
    assert_close(tracker.closed_loop.map(n)(*args), ref.closed_loop.map(n)(*args), 1e-9)
    args = [a[:, :50] for a in law_inputs]  # mu = 0.05
    lean = [np.array(a) for a in tracker.law.map(50)(*args)]
    want = [np.array(a) for a in ref.law.map(50)(*args)]
    np.testing.assert_array_equal(lean[2], want[2])
    assert np.any(want[2] == 0)
    for a, b in zip(lean[:2], want[:2], strict=True):
        assert_close(a, b, 1e-5)


def test_lean_law_with_a_joint_space_arm_equals_the_reference_law():
    """The lean formulation's general path (an arm with J != I, through its terms)."""
    from casroll.arms.joint import JointArm
    from casroll.model.geometry import Plane, Sphere
    from casroll.model.rigid import RigidBody
    from casroll.model.system import TwoArmSystem

    arms = [
        JointArm.puma_like((0.0, s * 0.6, 0.3), (0.0, 0.0, -s * math.pi / 2), name=f"j{s + 1}")
        for s in (1, -1)
    ]
    sys_ = TwoArmSystem(
        Plane(), Sphere(0.1), Plane(), RigidBody.solid_sphere(2.0, 0.1), *arms, name="joint"
    )
    ref, lean = Tracker(sys_, OUTPUT_I, lean=False), Tracker(sys_, OUTPUT_I, lean=True)
    rng = np.random.default_rng(4)
    x0 = centering_task(sys_).x0
    for _ in range(3):
        x = x0.copy()
        x[sys_.layout.x["nu"]] = rng.normal(0, 0.2, 10)
        y, yd = (np.array(a).ravel() for a in ref.output_fn(x))
        args = [x, y + 0.01, yd + 0.1, rng.normal(0, 1, 10), ref.params()]
        for a, b in zip(lean.law(*args), ref.law(*args), strict=True):
            assert_close(np.array(a), np.array(b), 1e-9)
        assert_close(np.array(lean.closed_loop(*args)), np.array(ref.closed_loop(*args)), 1e-9)


@pytest.mark.parametrize("name", ["f", "g", "contact_forces"])
def test_compiled_system_functions_equal_the_sx_functions(compiled, tracker, law_inputs, name):
    F = getattr(tracker.system, name)
    X = law_inputs[0]
    args = (
        [X]
        if name != "contact_forces"
        else [X, np.random.default_rng(2).normal(size=(12, N_STATES))]
    )
    sx = F.map(N_STATES)(*args)
    ext = compiled.external(name).map(N_STATES)(*args)
    sx, ext = (o if isinstance(o, (list, tuple)) else [o] for o in (sx, ext))
    for a, b in zip(ext, sx, strict=True):
        assert_close(np.array(a), np.array(b), 1e-12)
    d = compiled.direct(name)  # sparse output of g: densified
    for k in (0, 1, 2):
        got = d(*[a[:, k] for a in args])
        want = F(*[a[:, k] for a in args])
        want = want if isinstance(want, (list, tuple)) else [want]
        for g, w in zip(got, want, strict=True):
            np.testing.assert_array_equal(g.reshape(np.array(w).shape), np.array(w))


def test_compiled_closed_loop_and_rk4_step_equal_the_sx_functions(compiled, tracker, law_inputs):
    n = 100
    args = [a[:, :n] for a in law_inputs]
    assert_close(compiled.external("closed_loop").map(n)(*args), tracker.closed_loop.map(n)(*args))
    sim = Simulator(tracker, dt=1e-3)
    R = np.random.default_rng(3).normal(0, 0.1, (3, 30, n))
    R[:, :10] += args[1]
    step_args = [args[0], *R, args[4]]
    assert_close(compiled.external("rk4_step").map(n)(*step_args), sim.rk4_step.map(n)(*step_args))


@pytest.fixture(scope="module")
def centering_run(tracker):
    """The centering task (3 s, RK4 at 1 kHz) by the Python Simulator (SX VM)."""
    task = centering_task(tracker.system)
    res = Simulator(tracker, dt=1e-3).run(task.x0, task.reference, task.T, every=1, check=False)
    return task, res


@pytest.mark.slow
def test_compiled_rollout_equals_the_python_simulator(compiled, tracker, centering_run):
    task, res = centering_run
    N, dt = 3000, 1e-3
    t = np.arange(N) * dt
    R = [task.reference.sample(t), task.reference.sample(t + dt / 2), task.reference.sample(t + dt)]
    X = compiled.direct("rollout")(task.x0, *R, tracker.params())[0]
    assert X.shape == (38, N) and res.x.shape == (N + 1, 38)
    assert_close(X.T, res.x[1:], 1e-10)
    z2 = tracker.system.layout.x.index("z2")
    assert abs(res.x[-1, z2] - 0.6) < 1e-3  # the object was lifted by 0.1 m


# ---------------------------------------------------------------------- the C example
def _parse(out: str) -> dict[str, np.ndarray]:
    vals = {}
    for line in out.splitlines():
        key, _, rest = line.partition(":")
        nums = re.findall(r"[-+]?\d[\d.]*(?:e[-+]?\d+)?|nan|inf", rest.split("(")[0])
        vals[key.strip()] = np.array([float(v) for v in nums])
    return vals


@pytest.mark.slow
@pytest.mark.skipif(
    shutil.which("make") is None and not os.environ.get("CI"),
    reason="needs make (in CI, where CI is set, a missing make fails the test instead)",
)
def test_c_example_builds_runs_and_matches_python(tmp_path, tracker, centering_run):
    assert shutil.which("make"), "make is not installed: CI must build the C example"
    task, res = centering_run
    inp = tmp_path / "centering.txt"
    inp.write_text(codegen.example_input(task.x0, tracker.params(), task.reference, 1e-3))
    run = subprocess.run(
        ["make", "-s", "-C", str(EXAMPLE), f"BUILD={tmp_path}", f"{tmp_path}/controller_demo"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert run.returncode == 0, run.stderr
    out = subprocess.run(
        [str(tmp_path / "controller_demo"), str(inp)], capture_output=True, text=True, check=True
    ).stdout
    v = _parse(out)
    r = task.reference.sample([0.0])[:, 0]
    tau, lam, ok = (
        np.array(a).ravel()
        for a in tracker.law(task.x0, r[:10], r[10:20], r[20:], tracker.params())
    )
    assert_close(v["law_tau"], tau, 1e-10)
    assert_close(v["law_lambda"], lam, 1e-10)
    assert v["law_cone_ok"][0] == ok[0] == 1
    assert v["steps"][0] == 3000
    assert_close(v["final_state"], res.x[-1], 1e-10)
    assert v["max_abs_diff_step_vs_rollout"][0] == 0


def test_committed_example_input_matches_the_default_model(tracker):
    task = centering_task(tracker.system)
    text = codegen.example_input(task.x0, tracker.params(), task.reference, 1e-3, "centering task")
    assert (EXAMPLE / "centering.txt").read_text() == text


# ---------------------------------------------------------------------- cache
def test_second_build_is_a_cache_hit(compiled, codegen_log):
    caplog = codegen_log
    lib, hit = codegen.compile_sources(compiled.out_dir)
    assert hit and lib == compiled.library
    assert "cache hit" in caplog.text
    caplog.clear()
    cm = codegen.build(out_dir=compiled.out_dir)
    assert cm.cache_hit and cm.library == compiled.library
    assert "up to date" in caplog.text and "cache hit" in caplog.text


@pytest.mark.slow
def test_changed_model_changes_the_hash_logs_the_field_and_rebuilds(
    compiled, tmp_path, codegen_log
):
    caplog = codegen_log
    out = tmp_path / "paper_outI"
    shutil.copytree(compiled.out_dir, out)
    heavier = Tracker(paper_system(object_mass=2.5), OUTPUT_I, lean=True)
    gen = codegen.generate(heavier, out)
    assert gen.manifest["hash"] != compiled.manifest["hash"]
    assert "definition.obj_body.mass: 2.0 -> 2.5" in caplog.text
    assert "functions.paper_outI_law" in caplog.text and "hash:" in caplog.text
    caplog.clear()
    lib, hit = codegen.compile_sources(out, flags="-O0")  # fast: only the cache is tested
    assert not hit and lib != compiled.library and lib.is_file()
    assert "model_hash" in caplog.text and "flags.control" in caplog.text
    # Libraries are keyed by content: the other model's stays (a process may be loading it)
    assert {p.name for p in (out / "build").glob("*.so")} == {lib.name, compiled.library.name}
    assert codegen.load(out).library == lib  # the latest build of these sources
    sx = heavier.law(*[a[:, 0] for a in _inputs_at(heavier)])
    got = codegen.load(out).external("law")(*[a[:, 0] for a in _inputs_at(heavier)])
    for a, b in zip(got, sx, strict=True):
        assert_close(np.array(a), np.array(b))


def _inputs_at(tracker):
    x = random_states(tracker.system, 1, seed=5)[0]
    y, yd = (np.array(a).ravel() for a in tracker.output_fn(x))
    return [a[:, None] for a in (x, y, yd, np.zeros(10), tracker.params())]


def test_modified_or_truncated_sources_are_detected_and_rewritten(compiled, tmp_path, codegen_log):
    out = tmp_path / "paper_outI"
    shutil.copytree(compiled.out_dir, out, ignore=shutil.ignore_patterns("build"))
    src = out / "paper_outI_control.c"
    src.write_text(src.read_text()[:1000])  # as if a write had been interrupted
    with pytest.raises(codegen.CodegenError, match=r"do not match manifest\.json"):
        codegen.compile_sources(out)
    codegen.generate(out_dir=out)
    assert "modified on disk" in codegen_log.text
    assert src.read_bytes() == (compiled.out_dir / src.name).read_bytes()
    assert not list(out.glob(".*.c"))  # no temporary files left behind


def test_load_without_a_build_is_a_clear_error(tmp_path):
    with pytest.raises(codegen.CodegenError, match="no compiled model"):
        codegen.load(tmp_path)


def test_non_default_model_without_out_dir_goes_to_the_user_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("CASROLL_CACHE", str(tmp_path / "cache"))
    heavier = Tracker(paper_system(object_mass=2.5), OUTPUT_I, lean=True)
    gen = codegen.generate(heavier)
    assert gen.out_dir.parent == tmp_path / "cache" / "models"
    assert gen.out_dir.name.startswith("paper_outI-")
    assert (gen.out_dir / "manifest.json").is_file()


# ---------------------------------------------------------------------- errors
def test_unwritable_output_dir_is_a_clear_error(tmp_path, monkeypatch):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(stat.S_IRUSR | stat.S_IXUSR)
    try:
        with tempfile.TemporaryFile(dir=locked):
            writable = True  # root ignores the mode: make the write fail instead
    except PermissionError:
        writable = False
    if writable:
        real = tempfile.NamedTemporaryFile

        def deny(*args, dir=None, **kw):
            if dir is not None and Path(dir).is_relative_to(locked):
                raise PermissionError(13, "Permission denied", str(dir))
            return real(*args, dir=dir, **kw)

        monkeypatch.setattr(tempfile, "NamedTemporaryFile", deny)
    try:
        with pytest.raises(codegen.OutputDirError) as err:
            codegen.generate(out_dir=locked / "paper_outI")
    finally:
        locked.chmod(stat.S_IRWXU)
    assert isinstance(err.value, PermissionError)
    msg = str(err.value)
    assert str(locked / "paper_outI") in msg and "another output directory" in msg


def test_missing_compiler_is_a_clear_error(compiled, monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    with pytest.raises(codegen.CompilerError) as err:
        codegen.compile_sources(compiled.out_dir)
    msg = str(err.value)
    assert "/nonexistent/cc" in msg and "CC environment variable" in msg
    assert "install gcc" in msg.lower() and "set CC" in msg


def test_failing_compiler_shows_its_stderr(compiled, tmp_path, monkeypatch):
    fake = tmp_path / "brokencc"
    fake.write_text("#!/bin/sh\necho 'brokencc: internal error, sorry' >&2\nexit 1\n")
    fake.chmod(0o755)
    monkeypatch.setenv("CC", str(fake))
    with pytest.raises(codegen.CompilerError) as err:
        codegen.compile_sources(compiled.out_dir)
    msg = str(err.value)
    assert str(fake) in msg and "brokencc: internal error, sorry" in msg
    assert compiled.library.is_file()  # the good library is untouched
    monkeypatch.delenv("CC")
    assert codegen.compile_sources(compiled.out_dir)[1]  # and still a cache hit


def test_names(compiled):
    assert compiled.full_name("law") == "paper_outI_law"
    assert compiled.full_name("f") == "paper_f"
    with pytest.raises(KeyError, match="available"):
        compiled.full_name("nope")
    assert os.path.basename(compiled.library).startswith("libpaper_outI_")


# ---------------------------------------------------------------------- compile_functions
def _small_functions():
    x = ca.SX.sym("x", 3)
    y = ca.SX.sym("y", 2, 2)
    s0, x2 = x[0], x[:2]  # index-ok: a toy symbol, not a state
    F = ca.Function("cf_F", [x], [ca.sin(x) * s0, ca.sumsqr(x)], ["x"], ["s", "n"])
    G = ca.Function("cf_G", [x, y], [ca.mtimes(y, x2), ca.sparsify(ca.diag(x))])
    return F, G


def test_compile_functions_equals_the_sx_functions_and_hits_the_cache(tmp_path, codegen_log):
    F, G = _small_functions()
    lib = codegen.compile_functions([F, G], "cf_small", cache_dir=tmp_path, flags="-O0")
    assert (
        not lib.cache_hit and lib.library.is_file() and lib.build["flags"] == {"functions": "-O0"}
    )
    assert stat.S_IMODE(lib.library.stat().st_mode) == 0o755
    rng = np.random.default_rng(1)
    for _ in range(3):
        x, y = rng.normal(size=3), rng.normal(size=(2, 2))
        for got, want in zip(lib.external("cf_F")(x), F(x), strict=True):
            np.testing.assert_array_equal(np.array(got), np.array(want))
        fast = lib.fast("cf_G")
        for got, want in zip(fast(x, y), G(x, y), strict=True):
            np.testing.assert_array_equal(got.reshape(np.array(want).shape), np.array(want))
    again = codegen.compile_functions([F, G], "cf_small", cache_dir=tmp_path, flags="-O0")
    assert again.cache_hit and again.library == lib.library
    # A flags-only change must rebuild, not hit the cache (issue 16, item 3).
    other = codegen.compile_functions([F, G], "cf_small", cache_dir=tmp_path, flags="-O1")
    assert not other.cache_hit and other.library != lib.library
    assert other.build["flags"] == {"functions": "-O1"}
    # Another Function (same name, other expression): another cache entry.
    x = ca.SX.sym("x", 3)
    F2 = ca.Function("cf_F", [x], [ca.cos(x), ca.sumsqr(x)], ["x"], ["s", "n"])
    third = codegen.compile_functions([F2, G], "cf_small", cache_dir=tmp_path, flags="-O0")
    assert not third.cache_hit and third.directory != lib.directory
    np.testing.assert_array_equal(
        np.array(third.external("cf_F")(np.ones(3))[0]).ravel(), np.cos(np.ones(3))
    )
