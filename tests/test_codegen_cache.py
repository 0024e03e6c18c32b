"""The codegen cache under hostile conditions (issue 10, classes 7, 8, 10, 14, 15).

Concurrent builds of different models into one folder, a truncated library, a missing
compiler on a warm cache, permissions, read-only sources, an installed (non-editable)
casroll, manifests of the wrong shape, Ctrl-C during a compile, the flags actually used.
Most use a small Function set compiled at -O0 (fast); the concurrent-build and the
installed-package tests build the controller (slow).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from casroll import codegen
from casroll.codegen.sources import generate_sources

REPO = Path(__file__).resolve().parent.parent


def small_groups(scale: float = 1.0) -> dict[str, list[ca.Function]]:
    x = ca.SX.sym("x", 4)
    F = ca.Function("ch_F", [x], [scale * ca.sin(x), ca.sumsqr(x)], ["x"], ["s", "n"])
    G = ca.Function("ch_G", [x], [ca.cumsum(x) * scale])
    return {"a": [F], "b": [G]}


@pytest.fixture
def small(tmp_path, monkeypatch) -> Path:
    """Sources of a small Function set in ``tmp/src``, compiled at -O0; cache in tmp."""
    monkeypatch.setenv("CASROLL_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "src"
    generate_sources(small_groups(), "ch", out)
    codegen.compile_sources(out, flags="-O0")
    return out


def _env(**extra) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env.update(extra)
    return env


# ---------------------------------------------------------------------- class 8
def test_truncated_library_is_rebuilt_never_loaded(small, caplog):
    lib = codegen.load_library(small).library
    data = lib.read_bytes()
    lib.write_bytes(data[: len(data) // 2])  # as if a copy or a write had been cut short
    with pytest.raises(codegen.CodegenError, match="stale or corrupt"):
        codegen.load_library(small)  # an error, not a SIGBUS
    lib2, hit = codegen.compile_sources(small, flags="-O0")
    assert not hit and lib2 == lib and lib.read_bytes() != data[: len(data) // 2]
    assert "does not match its build stamp" in caplog.text
    F = codegen.load_library(small).external("ch_F")
    np.testing.assert_array_equal(np.array(F(np.arange(4.0))[0]).ravel(), np.sin(np.arange(4.0)))


def test_a_same_size_corrupted_library_is_detected(small):
    lib = codegen.load_library(small).library
    data = bytearray(lib.read_bytes())
    data[len(data) // 2] ^= 0xFF
    lib.write_bytes(bytes(data))
    with pytest.raises(codegen.CodegenError, match="stale or corrupt"):
        codegen.load_library(small)
    assert not codegen.compile_sources(small, flags="-O0")[1]


def test_truncated_library_in_a_subprocess_is_a_clean_error(small):
    """Loading what a previous process left truncated: exit 1 with a message (no SIGBUS)."""
    lib = codegen.load_library(small).library
    lib.write_bytes(lib.read_bytes()[:4096])
    code = f"from casroll import codegen; codegen.load_library({str(small)!r})"
    run = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=_env(), check=False
    )
    assert run.returncode == 1 and "CodegenError" in run.stderr and "corrupt" in run.stderr


# ---------------------------------------------------------------------- class 14
def test_a_valid_cache_needs_no_compiler(small, tmp_path, monkeypatch):
    empty = tmp_path / "empty-bin"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))  # no cc, no gcc
    _, hit = codegen.compile_sources(small, flags="-O0")
    assert hit
    with pytest.raises(codegen.CompilerError, match=r"no C compiler found|not found"):
        codegen.compile_sources(small, flags="-O1")  # a miss does need one: a clear error


def test_libraries_are_loadable_by_other_users_whatever_the_umask(tmp_path, monkeypatch):
    monkeypatch.setenv("CASROLL_CACHE", str(tmp_path / "cache"))
    old = os.umask(0o077)
    try:
        lib = codegen.compile_functions(small_groups(3.0), "umask", flags="-O0")
    finally:
        os.umask(old)
    assert stat.S_IMODE(lib.library.stat().st_mode) == 0o755


def _listing(path: Path) -> dict[str, float]:
    return {str(p.relative_to(path)): p.stat().st_mtime_ns for p in sorted(path.rglob("*"))}


def test_read_only_sources_with_a_valid_build_load_and_write_nothing(small):
    before = _listing(small)
    modes = {p: p.stat().st_mode for p in [small, *small.rglob("*")]}
    for p in modes:
        p.chmod(modes[p] & ~0o222)
    try:
        lib = codegen.load_library(small)
        assert lib.external("ch_G")(np.ones(4)).full().ravel().tolist() == [1, 2, 3, 4]
        assert codegen.compile_sources(small, flags="-O0")[1]  # a hit, nothing written
    finally:
        for p, m in modes.items():
            p.chmod(m)
    assert _listing(small) == before


def test_read_only_sources_without_a_build_compile_into_the_user_cache(
    small, tmp_path, monkeypatch
):
    from casroll.codegen import compiler

    real = compiler.is_writable
    monkeypatch.setattr(
        compiler, "is_writable", lambda p: not Path(p).is_relative_to(small) and real(p)
    )
    lib, hit = codegen.compile_sources(small, flags="-O1")
    assert not hit and lib.is_relative_to(tmp_path / "cache" / "builds")
    assert codegen.load_library(small, flags="-O1").library == lib  # found there later
    assert not list((small / "build").glob("*O1*"))


@pytest.mark.slow
def test_an_installed_casroll_never_writes_into_its_package(tmp_path):
    """A copy of the package without the repository around it (as pip installs it)."""
    site = tmp_path / "site"
    shutil.copytree(
        REPO / "casroll", site / "casroll", ignore=shutil.ignore_patterns("__pycache__")
    )
    before = _listing(site)
    cache = tmp_path / "cache"
    code = textwrap.dedent(
        """
        from casroll import codegen
        assert not codegen.source_checkout()
        cm = codegen.build(flags="-O0")
        print(cm.library)
        print(cm.out_dir)
        """
    )
    env = _env(PYTHONPATH=str(site), CASROLL_CACHE=str(cache), PYTHONDONTWRITEBYTECODE="1")
    run = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        check=False,
    )
    assert run.returncode == 0, run.stderr
    lib, out = (Path(s) for s in run.stdout.split())
    assert lib.is_relative_to(cache) and out == cache / "models" / "paper_outI"
    assert _listing(site) == before  # nothing written into the package


# ---------------------------------------------------------------------- class 7
@pytest.mark.slow
def test_concurrent_builds_of_different_models_into_one_folder_get_their_own_law(tmp_path):
    """Three processes build a 3.0 kg, a 2.0 kg and again the 3.0 kg model into one folder
    at the same time; each must get its own controller (checked against its SX law)."""
    out = tmp_path / "shared"
    code = textwrap.dedent(
        """
        import sys, numpy as np
        from casroll import codegen
        from casroll.control.law import OUTPUT_I, Tracker
        from casroll.model.system import paper_system
        from casroll.scenario.tasks import centering_task
        mass = float(sys.argv[1])
        tr = Tracker(paper_system(object_mass=mass), OUTPUT_I)
        cm = codegen.build(tr, sys.argv[2], flags="-O0")
        task = centering_task(tr.system)
        r = task.reference.sample([0.0])[:, 0]
        args = [task.x0, r[:10], r[10:20], r[20:], tr.params()]
        got = np.array(cm.external("law")(*args)[0]).ravel()
        want = np.array(tr.law(*args)[0]).ravel()
        print(float(np.max(np.abs(got - want))), cm.library.name)
        """
    )
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", code, m, str(out)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=_env(),
        )
        for m in ("3.0", "2.0", "3.0")
    ]
    results = [p.communicate(timeout=600) for p in procs]
    for p, (_, stderr) in zip(procs, results, strict=True):
        assert p.returncode == 0, stderr
    diffs = [float(r[0].split()[0]) for r in results]
    names = [r[0].split()[1] for r in results]
    assert max(diffs) < 1e-9, diffs  # a 2.0 kg law against the 3.0 kg model differs by ~N
    assert names[0] == names[2] != names[1]  # keyed by content


# ---------------------------------------------------------------------- class 10
@pytest.mark.parametrize(
    "text, why",
    [
        ("[1, 2]", "a JSON object expected"),
        ('{"sources": 5}', "no 'format'"),
        ("not json {", "not valid JSON"),
    ],
)
def test_a_manifest_of_the_wrong_shape_is_a_clear_error(small, text, why, caplog):
    (small / "manifest.json").write_text(text)
    for call in (lambda: codegen.compile_sources(small), lambda: codegen.load_library(small)):
        with pytest.raises(codegen.CodegenError, match="is not a casroll manifest") as err:
            call()
        assert why in str(err.value) and "generate the sources again" in str(err.value)
    gen = generate_sources(small_groups(), "ch", small)  # generating again repairs it
    assert gen.changed == ["(new)"] and "is not a casroll manifest" in caplog.text
    assert json.loads((small / "manifest.json").read_text())["model"] == "ch"


def test_a_manifest_of_another_format_is_a_clear_error(small):
    m = json.loads((small / "manifest.json").read_text())
    m["format"] = 1
    (small / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(codegen.CodegenError, match="format 1"):
        codegen.compile_sources(small)


def _fake_cc(path: Path, marker: Path, sleep: float) -> Path:
    path.write_text(
        textwrap.dedent(
            f"""\
            #!/bin/sh
            # writes its output (-o FILE), then takes long: the moment to press Ctrl-C
            [ "$1" = "--version" ] && {{ echo "slowcc 1.0"; exit 0; }}
            while [ $# -gt 0 ]; do [ "$1" = "-o" ] && out="$2"; shift; done
            echo partial > "$out"
            echo $$ >> {marker}
            sleep {sleep}
            """
        )
    )
    path.chmod(0o755)
    return path


def test_ctrl_c_during_a_compile_removes_the_temporary_files_and_reraises(small, tmp_path):
    marker = tmp_path / "cc-started"
    cc = _fake_cc(tmp_path / "slowcc", marker, 30)
    # A shell starts background jobs with SIGINT ignored, and Python then keeps it ignored:
    # install Python's own handler, as in an interactive session where Ctrl-C is pressed.
    code = (
        "import signal; signal.signal(signal.SIGINT, signal.default_int_handler); "
        f"from casroll import codegen; codegen.compile_sources({str(small)!r}, flags='-O2')"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(CC=str(cc)),
    )
    deadline = time.monotonic() + 60
    while not (marker.exists() and len(marker.read_text().split()) >= 2):
        assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=30)
    assert proc.returncode != 0 and "KeyboardInterrupt" in stderr
    build = small / "build"
    assert not [p for p in build.iterdir() if p.name.startswith(".compile-")]
    assert not list(build.rglob("*.o")) and len(list(build.glob("*.so"))) == 1  # the -O0 one
    pids = [int(p) for p in marker.read_text().split()]
    deadline = time.monotonic() + 20  # the compilers were stopped (allow a loaded machine)
    while any(_running(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [p for p in pids if _running(p)], [
        Path(f"/proc/{p}/status").read_text()[:200] for p in pids if _running(p)
    ]


def _running(pid: int) -> bool:
    """Whether ``pid`` is a live process (a zombie awaiting its parent counts as dead)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    state = next((ln.split()[1] for ln in status.splitlines() if ln.startswith("State:")), "")
    return state not in ("Z", "X")


def test_python_m_casroll_codegen_maps_ctrl_c_to_130(monkeypatch):
    from casroll.cli import codegen as jobs_codegen

    def interrupted(**kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(codegen, "generate", interrupted)
    assert jobs_codegen.main(["--no-compile"]) == 130


# ---------------------------------------------------------------------- class 15
def test_the_stamp_records_the_flags_the_compiler_was_given(tmp_path, monkeypatch):
    """A compiler wrapper logs its command lines: the stamp's flags are those used."""
    real = shutil.which("cc") or shutil.which("gcc")
    log = tmp_path / "argv.log"
    wrapper = tmp_path / "logcc"
    wrapper.write_text(f'#!/bin/sh\necho "$@" >> {log}\nexec {real} "$@"\n')
    wrapper.chmod(0o755)
    monkeypatch.setenv("CASROLL_CACHE", str(tmp_path / "cache"))
    lib = codegen.compile_functions(
        small_groups(2.0), "flags", cc=str(wrapper), flags={"a": "-O0", "b": "-O1 -g0"}
    )
    assert lib.build["flags"] == {"a": "-O0", "b": "-O1 -g0"}
    lines = [ln.split() for ln in log.read_text().splitlines() if "-c" in ln.split()]
    used = {Path(ln[ln.index("-c") + 1]).stem.removeprefix("flags_"): ln for ln in lines}
    assert used["a"][: used["a"].index("-fPIC")] == ["-O0"]
    assert used["b"][: used["b"].index("-fPIC")] == ["-O1", "-g0"]


def test_config_codegen_flags_default_to_the_documented_flags():
    from casroll.cli.codegen import codegen_flags
    from casroll.scenario.config import DEFAULTS, load_config

    assert DEFAULTS["codegen"]["flags"] == ""  # no second copy of the defaults
    assert codegen_flags(load_config(None, [])) is None  # -> codegen.DEFAULT_FLAGS
    assert codegen_flags(load_config(None, ["codegen.flags=-O1"])) == "-O1"
    assert codegen.compiler.resolve_flags(codegen.GROUPS, None) == codegen.DEFAULT_FLAGS
