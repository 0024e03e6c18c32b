"""Trust, second round: the sweep's folders and inputs (``casroll sweep``), and its sampling
and failure flags.

Folders and inputs (through the CLI, ``python -m casroll`` as a subprocess, where the item
is a CLI one): a folder holding another command's run is refused; two sweeps racing for
one folder cannot both write it; a plan for another model, a malformed or wrong ``--dask``
address, an unbounded runs count, a damaged part file, a killed worker, a bad plan file and
a read-only compile cache each get one line and the right exit status, with nothing partial
left behind. Sampling and flags: Latin-hypercube parameters are independent of each other,
every run has its own reproducible noise, and a contact that alone leaves its cone or is in
tension is flagged in the table as an independent recomputation of the forces says.

Every sweep here is the centering task cut to 0.1 s (100 steps: one compiled loop, cached
by content, serves them all).
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from cli_run import ROOT, assert_clean_error, cli_env, run_cli, start_cli

from casroll.sweep import load_sweep, rerun, run_sweep
from casroll.sweep.runs import Setup
from casroll.sweep.sampling import Sampler, measurement_noise, noise_seed
from casroll.sweep.spec import MAX_RUNS, SweepError
from casroll.sweep.store import LOCK, META, Store, read_table

SHORT = {"simulate": {"T": 0.1}}
QUIET = ["--no-figures", "-q"]


def _toml(tmp_path: Path, runs: int = 4, seed: int = 1, extra: str = "", name="s.toml") -> Path:
    p = tmp_path / name
    p.write_text(
        f'[sweep]\ntask = "centering"\nruns = {runs}\nseed = {seed}\n'
        '[parameters.mass_error]\ndist = "uniform"\nlow = -0.1\nhigh = 0.1\n'
        f"[simulate]\nT = 0.1\n{extra}"
    )
    return p


def _sweep(src, out, tmp_path, *extra, workers: int = 1):
    return run_cli(["sweep", src, "--out", out, "--workers", workers, *QUIET, *extra], tmp_path)


def _spec(runs=4, seed=1, **tables):
    d = {
        "sweep": {"task": "centering", "runs": runs, "seed": seed},
        "parameters": {"mass_error": {"dist": "uniform", "low": -0.1, "high": 0.1}},
        **SHORT,
    }
    d.update(tables)
    return load_sweep(d)


# ============================================================ (2) another run's folder
def test_a_folder_holding_another_run_is_refused_and_left_as_it_was(tmp_path):
    """``casroll simulate centering --out R`` then ``casroll sweep s.toml --out R``: before,
    exit 0, R's summary.json overwritten and the two runs' files mixed."""
    R = tmp_path / "R"
    p = run_cli(["simulate", "centering", "--out", R, *QUIET, "--set", "simulate.T=0.05"], tmp_path)
    assert p.returncode == 0, p.stderr
    before = {f.name: f.read_bytes() for f in R.iterdir()}
    src = _toml(tmp_path)
    p = _sweep(src, R, tmp_path)
    assert p.returncode == 2, p.stderr
    assert_clean_error(p.stderr, f"results folder {R} is in use", "summary.json", "never mixes")
    assert {f.name: f.read_bytes() for f in R.iterdir()} == before  # untouched
    p = _sweep(src, R, tmp_path, "--run", "0")  # --run K writes into its --out too
    assert p.returncode == 2, p.stderr
    assert_clean_error(p.stderr, f"results folder {R} is in use", "summary.json")
    assert {f.name: f.read_bytes() for f in R.iterdir()} == before
    # an empty folder is taken, and the sweep's own folder is resumed (exit 0 both times)
    E = tmp_path / "E"
    E.mkdir()
    p = _sweep(src, E, tmp_path)
    assert p.returncode == 0, p.stderr
    table = (E / "runs.csv").read_text()
    p = _sweep(src, E, tmp_path)
    assert p.returncode == 0, p.stderr
    assert (E / "runs.csv").read_text() == table
    assert not (E / LOCK).exists()  # released at the end


# ============================================================ (3) two sweeps, one folder
def test_a_folder_is_claimed_by_one_sweep_at_a_time(tmp_path):
    """Two stores of the same sweep opened on one folder at once: the second is refused
    while the first holds it (before: both opened it and wrote their parts side by side)."""
    spec = _spec()
    out = tmp_path / "R"
    first = Store(out, spec).open()
    with pytest.raises(SweepError, match="another sweep is writing to it now"):
        Store(out, spec).open()
    assert sorted(os.listdir(out)) == sorted([LOCK, META, "parts"])  # the refused one: nothing
    first.close()
    again = Store(out, spec).open()  # released: the same sweep resumes it
    again.close()


def test_a_killed_sweep_does_not_block_its_resume(tmp_path):
    """The lock goes with the process: a sweep killed outright (SIGKILL) leaves its lock
    file, which no longer blocks; a live holder does."""
    out = tmp_path / "R"
    code = (
        "import sys, time\n"
        "from pathlib import Path\n"
        f"sys.path.insert(0, {str(ROOT / 'tests')!r})\n"
        "from test_trust2_sweep import _spec\n"
        "from casroll.sweep.store import Store\n"
        f"Store(Path({str(out)!r}), _spec()).open()\n"
        "print('locked', flush=True)\n"
        "time.sleep(600)\n"
    )
    holder = subprocess.Popen(
        [sys.executable, "-c", code],
        env=cli_env(tmp_path),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "locked", holder.stderr.read()
        with pytest.raises(SweepError, match="another sweep is writing to it now"):
            Store(out, _spec()).open()
    finally:
        holder.kill()
        holder.wait(timeout=60)
    assert (out / LOCK).exists()  # left behind by the killed process
    store = Store(out, _spec()).open()  # a resume of the same sweep
    assert not store._fresh
    store.close()


def test_two_sweeps_started_together_into_one_new_folder(tmp_path):
    """Two sweeps (seeds 1 and 2) into one new ``--out``: before, both could exit 0 with one
    table left. Now exactly one writes the folder, the other exits 2."""
    out = tmp_path / "R"
    srcs = [_toml(tmp_path, runs=200, seed=s, name=f"s{s}.toml") for s in (1, 2)]
    args = ["--workers", "1", *QUIET]
    procs = [start_cli(["sweep", src, "--out", out, *args], tmp_path) for src in srcs]
    done = [p.communicate(timeout=600) for p in procs]
    codes = [p.returncode for p in procs]
    assert sorted(codes) == [0, 2], (codes, [e for _, e in done])
    loser = codes.index(2)
    line = assert_clean_error(done[loser][1], f"results folder {out}")
    assert "another sweep" in line or "results of another sweep" in line
    winner = 1 - loser
    meta = json.loads((out / META).read_text())
    assert meta["seed"] == winner + 1
    rows = read_table(out / "runs.csv")
    assert len(rows) == 200 and {r["seed"] for r in rows} == {winner + 1}
    parts = [json.loads(p.read_text()) for p in (out / "parts").glob("part-*.json")]
    assert {p["hash"] for p in parts} == {meta["hash"]}


# ============================================================ (4), (15) the plan given
@pytest.fixture(scope="module")
def plans(tmp_path_factory):
    """Small converged plans: for the sweep's nominal model (the paper's 2 kg ball), for a
    3 kg ball and for a 0.15 m ball."""
    from casroll import Sphere, paper_system
    from casroll.ocp import GraspPlanner, static_hold_problem

    d = tmp_path_factory.mktemp("plans")
    systems = {
        "nominal": paper_system(),
        "heavy": paper_system(object_mass=3.0),
        "large": paper_system(obj=Sphere(0.15)),
    }
    return {
        name: GraspPlanner(static_hold_problem(s, T=0.3, N=4), quiet=True)
        .solve()
        .save(d / f"{name}.npz")
        for name, s in systems.items()
    }


def _plan_toml(tmp_path: Path, plan: Path) -> Path:
    p = tmp_path / "plan_sweep.toml"
    p.write_text(f'[sweep]\ntask = "plan"\nruns = 2\nseed = 1\nplan = "{plan}"\n')
    return p


@pytest.mark.parametrize(
    ("name", "differs"),
    [
        ("heavy", "object_body.mass: 3.0 (plan) != 2.0 (this model)"),
        ("large", "object: Sphere(radius=0.15) (plan) != Sphere(radius=0.1) (this model)"),
    ],
)
def test_a_plan_for_another_model_is_refused(tmp_path, plans, name, differs):
    """Before: every draw of the 3 kg plan 'ok' with no warning, the 0.15 m ball's 100 %
    'residual' with no reason; ``casroll compare`` refused the same files."""
    out = tmp_path / "R"
    p = _sweep(_plan_toml(tmp_path, plans[name]), out, tmp_path)
    assert p.returncode == 2, p.stderr
    assert_clean_error(p.stderr, "was made for another model", differs, "plan.mass_error=0")
    assert not out.exists()


def test_the_plan_of_the_sweeps_model_passes_the_check(plans):
    spec = load_sweep({"sweep": {"task": "plan", "runs": 2, "plan": str(plans["nominal"])}})
    setup = Setup(spec)
    setup.validate()  # the check casroll compare makes: readable, converged, this model
    assert pytest.approx(0.3) == setup.plan.T and setup.n_steps == 300


def test_a_bad_plan_file_leaves_nothing_behind(tmp_path):
    """Before: exit 2 but sweep.json left in the folder, which then refused the corrected
    sweep as 'another sweep'."""
    bad = tmp_path / "plan.npz"
    bad.write_bytes(b"this is not a plan\n")
    out = tmp_path / "R"
    p = _sweep(_plan_toml(tmp_path, bad), out, tmp_path)
    assert p.returncode == 2, p.stderr
    assert_clean_error(p.stderr, "is not a plan file")
    assert not out.exists()
    out.mkdir()  # also an existing empty folder stays empty
    p = _sweep(_plan_toml(tmp_path, bad), out, tmp_path)
    assert p.returncode == 2 and os.listdir(out) == []
    p = _sweep(_toml(tmp_path), out, tmp_path)  # the corrected sweep
    assert p.returncode == 0, p.stderr
    assert len(read_table(out / "runs.csv")) == 4


# ============================================================ (6), (13) --dask
class _Server:
    """A loopback TCP server that accepts and stays silent, or answers an HTTP request."""

    def __init__(self, http: bool):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.port = self.sock.getsockname()[1]
        self.http, self.conns = http, []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        while True:
            try:
                c, _ = self.sock.accept()
            except OSError:
                return
            self.conns.append(c)
            if self.http:
                threading.Thread(target=self._answer, args=(c,), daemon=True).start()

    @staticmethod
    def _answer(c):
        try:
            if c.recv(65536):
                c.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n")
        except OSError:
            pass

    def close(self):
        self.sock.close()
        for c in self.conns:
            c.close()


@pytest.mark.parametrize(
    ("http", "says"),
    [
        (False, "accepts connections but did not answer as a Dask scheduler within 1 s"),
        (True, "is an HTTP server, not a Dask scheduler (the dashboard?"),
    ],
)
def test_a_dask_address_that_is_not_a_scheduler(tmp_path, http, says, monkeypatch, capsys):
    """Before: a server that accepts and never answers hung the sweep forever; an HTTP
    port (the dashboard's 8787 typed for 8786) gave 'out of memory (try a smaller problem
    ...)'. The command runs in this process with the probe's connection timeout at 1 s
    instead of its 10 s (the silent server is only recognised once it has passed)."""
    pytest.importorskip("distributed")
    import casroll.sweep.runner as runner
    from casroll.cli.driver import main

    monkeypatch.setattr(runner, "CONNECT_TIMEOUT_S", 1.0)
    server = _Server(http)
    try:
        out = tmp_path / "R"
        address = f"tcp://127.0.0.1:{server.port}"
        code = main(["sweep", str(_toml(tmp_path)), "--out", str(out), "--dask", address, "-q"])
        err = capsys.readouterr().err
        assert code == 2, err
        assert_clean_error(err, repr(address), says)
        assert not out.exists()
    finally:
        server.close()


def test_a_real_scheduler_passes_the_probe_and_its_dashboard_does_not():
    distributed = pytest.importorskip("distributed")
    from casroll.sweep.runner import _probe_scheduler, check_executor

    cluster = distributed.LocalCluster(
        n_workers=0,
        processes=False,
        host="127.0.0.1",
        scheduler_kwargs={"protocol": "tcp"},
        dashboard_address=":0",
    )
    try:
        address = cluster.scheduler_address
        _probe_scheduler(address, *check_executor(address)[1:], 10.0)  # no error
        dash = cluster.dashboard_link
        if dash:
            port = int(dash.split(":")[2].split("/")[0])
            with pytest.raises(SweepError, match="is an HTTP server"):
                _probe_scheduler("dashboard", "127.0.0.1", port, 2.0)
    finally:
        cluster.close()


@pytest.mark.parametrize(
    ("address", "says"),
    [
        ("tcp://", "no scheduler host in the address"),
        ("udp://127.0.0.1:8786", "unknown protocol 'udp://'"),
        ("tcp://scheduler:87a6", "port '87a6' is not a number from 1 to 65535"),
        ("tcp://scheduler", "no port"),
    ],
)
def test_a_malformed_dask_address_is_bad_input(tmp_path, address, says):
    """Before: exit 1 (a failed computation) for what is a typing error."""
    out = tmp_path / "R"
    p = run_cli(["sweep", _toml(tmp_path), "--out", out, "--dask", address, "-q"], tmp_path)
    assert p.returncode == 2, p.stderr
    assert_clean_error(p.stderr, f"--dask {address!r}", says, "tcp://scheduler:8786")
    assert not out.exists()


# ============================================================ (7) the runs count
def test_an_unbounded_runs_count_is_refused_up_front(tmp_path):
    """Before: runs = 10**12 accepted; the driver ran out of memory building the run list
    (advice: 'simulate.T, plan.N') and left sweep.json behind."""
    out = tmp_path / "R"
    p = _sweep(_toml(tmp_path), out, tmp_path, "--set", f"sweep.runs={10**12}")
    assert p.returncode == 2, p.stderr
    assert_clean_error(p.stderr, f"runs = {10**12} is more than the {MAX_RUNS} runs")
    assert not out.exists()
    assert _spec(runs=MAX_RUNS).runs == MAX_RUNS  # the maximum itself is fine
    with pytest.raises(SweepError, match="more than the 100000 runs"):
        _spec(runs=MAX_RUNS + 1)
    # a grid is sized without being built: 10**12 points refused at once
    big = {"dist": "grid", "low": 0.0, "high": 0.1, "num": 10**6}
    with pytest.raises(SweepError, match="a grid of more than 100000 points"):
        load_sweep({"sweep": {"task": "centering"}, "parameters": {"mu_error": big}})
    grid = {n: {"dist": "grid", "low": 0.0, "high": 0.1, "num": 1000} for n in ("a", "b")}
    grid = {"mu_error": grid["a"], "mass_error": grid["b"]}
    with pytest.raises(SweepError, match="the grid has 1000000 points"):
        load_sweep({"sweep": {"task": "centering"}, "parameters": grid})


def test_run_inputs_are_drawn_batch_by_batch(tmp_path, monkeypatch):
    """The driver draws the inputs of the runs it sends, not of every run first (before:
    all runs were prepared before the first one ran)."""
    made = []
    inputs = Setup.inputs

    def counting(self, index, values):
        made.append(index)
        return inputs(self, index, values)

    monkeypatch.setattr(Setup, "inputs", counting)
    seen = []
    spec = _spec(runs=6)
    run_sweep(
        spec,
        tmp_path / "R",
        executor="serial",
        batch=2,
        figures=False,
        on_part=lambda n: seen.append((n, len(made))),
    )
    assert seen == [(2, 2), (4, 4), (6, 6)]


# ============================================================ (12) a damaged part file
def test_a_truncated_part_file_is_named_and_its_runs_run_again(tmp_path):
    """Before: resume failed with a bare JSON error ('Expecting ...'), naming no file."""
    src = _toml(tmp_path, extra="[execution]\nbatch = 1\n")
    out = tmp_path / "R"
    assert _sweep(src, out, tmp_path).returncode == 0
    table = (out / "runs.csv").read_text()
    part = sorted((out / "parts").glob("part-*.json"))[1]
    text = part.read_text()
    part.write_text(text[: len(text) // 2])
    p = run_cli(["sweep", src, "--out", out, "--workers", "1", "--no-figures"], tmp_path)
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr
    assert f"part file {part} is damaged" in " ".join(p.stderr.split())
    assert "its runs run again" in p.stderr
    assert (out / "runs.csv").read_text() == table  # re-run: the same rows, bit for bit
    assert (out / "parts" / f"damaged-{part.name}").read_text() == text[: len(text) // 2]
    assert len(list((out / "parts").glob("part-*.json"))) == 4


# ============================================================ (14) a killed worker
def _workers_of(pid: int) -> list[int]:
    """The spawn-started pool workers among ``pid``'s children (not the resource tracker)."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            cmd = (d / "cmdline").read_bytes().decode(errors="replace")
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        if ppid == pid and "spawn_main" in cmd:
            out.append(int(d.name))
    return out


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_a_killed_worker_stops_the_sweep_with_a_resume_hint(tmp_path):
    """Before: the pool's raw 'A process in the process pool was terminated abruptly ...'
    and no word on the finished runs or how to resume."""
    src = _toml(tmp_path, runs=1000, extra="[execution]\nbatch = 1\n")
    out = tmp_path / "R"
    proc = start_cli(["sweep", src, "--out", out, "--workers", "2", *QUIET], tmp_path)
    t0 = time.monotonic()
    while not (out / "parts").is_dir() or not list((out / "parts").glob("part-*.json")):
        assert proc.poll() is None and time.monotonic() - t0 < 600, proc.stderr.read()
        time.sleep(0.02)
    workers = _workers_of(proc.pid)
    assert workers
    os.kill(workers[0], signal.SIGKILL)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 1, err
    line = assert_clean_error(err, "a worker process died (killed, or out of memory) after")
    assert f"the finished runs are kept in {out}" in line and f"--out {out} to resume" in line
    kept = sum(len(json.loads(p.read_text())["rows"]) for p in (out / "parts").glob("part-*"))
    assert 0 < kept < 1000
    p = _sweep(src, out, tmp_path)  # resumed: the missing runs only
    assert p.returncode == 0, p.stderr
    assert [r["index"] for r in read_table(out / "runs.csv")] == list(range(1000))


# ============================================================ (19) a read-only cache
def _can_mount_read_only(tmp_path: Path) -> bool:
    if shutil.which("unshare") is None:
        return False
    d = tmp_path / "probe"
    d.mkdir()
    p = subprocess.run(
        ["unshare", "-rm", "sh", "-c", f"mount -t tmpfs -o ro none {d} && ! touch {d}/x"],
        capture_output=True,
        check=False,
    )
    return p.returncode == 0


def test_a_read_only_compile_cache_is_named_with_its_variable(tmp_path):
    """``CASROLL_CACHE`` on a read-only file system (a private mount namespace): before,
    exit 1 with advice that does not apply ('out_dir=..., or casroll codegen --out DIR')
    and sweep.json left in the folder."""
    if not _can_mount_read_only(tmp_path):
        pytest.skip("cannot mount a read-only tmpfs in a private namespace here")
    cache, out = tmp_path / "cache", tmp_path / "R"
    cache.mkdir()
    cmd = [sys.executable, "-m", "casroll", "sweep", str(_toml(tmp_path)), "--out", str(out)]
    script = f"mount -t tmpfs -o ro none {cache} && exec " + " ".join(
        f"'{c}'" for c in [*cmd, "--workers", "1", *QUIET]
    )
    p = subprocess.run(
        ["unshare", "-rm", "sh", "-c", script],
        env=cli_env(tmp_path, CASROLL_CACHE=str(cache)),
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert p.returncode == 2, p.stderr
    assert_clean_error(
        p.stderr,
        f"per-user cache {cache} (CASROLL_CACHE={cache})",
        "Read-only file system",
        "Set CASROLL_CACHE to a writable folder",
    )
    assert not out.exists()


# ============================================================ sampling
def _ranks(x: np.ndarray) -> np.ndarray:
    return np.argsort(np.argsort(x)).astype(float)


def test_latin_hypercube_parameters_are_independent():
    """Each Latin-hypercube parameter has its own permutation of the strata: the rank
    correlation of any two is that of independent permutations, |rho| ~ 1/sqrt(n - 1)
    (within 4 of those here), where a shared permutation gives rho ~ 1."""
    n = 200
    spec = load_sweep(
        {
            "sweep": {"task": "centering", "runs": n, "seed": 3},
            "parameters": {
                "offset_u1": {"dist": "lhs", "low": -0.01, "high": 0.01},
                "offset_v1": {"dist": "lhs", "low": -0.01, "high": 0.01},
                "mu_error": {"dist": "lhs", "mean": 0.0, "std": 0.05},
            },
        }
    )
    s = Sampler(spec)
    vals = [s.values(i) for i in range(n)]
    cols = {k: np.array([v[k] for v in vals]) for k in ("offset_u1", "offset_v1", "mu_error")}
    bound = 4 / np.sqrt(n - 1)
    names = list(cols)
    for i, a in enumerate(names):
        strata = np.floor(_ranks(cols[a]))  # one run per stratum: the ranks are 0..n-1
        assert sorted(strata) == list(range(n))
        for b in names[i + 1 :]:
            rho = np.corrcoef(_ranks(cols[a]), _ranks(cols[b]))[0, 1]
            assert abs(rho) < bound, (a, b, rho)


def test_every_run_has_its_own_reproducible_noise(tmp_path):
    """Four runs with the same parameters and measurement noise: each run's noise has its
    own seed (recorded, a function of the sweep's seed and the run's index), so the runs
    differ; run k alone reproduces its row, and run 0's inputs with run 1's noise seed give
    run 1's result (the noise is the only thing that differs between them)."""
    from casroll.sweep.runs import evaluate

    spec = load_sweep(
        {
            "sweep": {"task": "centering", "runs": 4, "seed": 7},
            "fixed": {"noise_position": 1e-4, "noise_velocity": 1e-3},
            **SHORT,
        }
    )
    res = run_sweep(spec, tmp_path / "R", executor="serial", figures=False)
    seeds = [r["noise_seed"] for r in res.rows]
    assert seeds == [noise_seed(7, k) for k in range(4)] and len(set(seeds)) == 4
    assert noise_seed(8, 0) != seeds[0]
    margins = [r["min_cone_margin_1"] for r in res.rows]
    assert len(set(margins)) == 4  # the same parameters, different noise
    row2, _ = rerun(spec, 2, trace=False)
    assert row2 == res.rows[2]
    setup = Setup(spec)
    ctx = setup.context(setup.loop.compile())
    ri0 = setup.inputs(0, Sampler(spec).values(0))
    swapped = dataclasses.replace(ri0, noise_seed=seeds[1])
    (m,) = evaluate(ctx, [swapped])
    assert m["min_cone_margin_1"] == res.rows[1]["min_cone_margin_1"]
    assert m["final_position_error"] == res.rows[1]["final_position_error"]
    # the noise asked for: std 1e-4 m on the nine position coordinates, 0 on the angles
    noise = measurement_noise(ri0.noise_std, seeds[0], 20000)
    q_units = np.array(setup.model.layout.q.units)
    pos = setup.model.layout.x["q"].start + np.flatnonzero(q_units == "m")
    ang = setup.model.layout.x["q"].start + np.flatnonzero(q_units == "rad")
    assert np.allclose(noise[pos].std(axis=1), 1e-4, rtol=0.03)
    assert not noise[ang].any()
    assert np.array_equal(noise, measurement_noise(ri0.noise_std, seeds[0], 20000))


# ============================================================ failure flags
PUSHES = [0.0, 20.0, -20.0, 140.0]  # N along world y, from t = 0.02 s for 0.05 s


def _push_spec(**success):
    return load_sweep(
        {
            "sweep": {"task": "centering", "seed": 0},
            "parameters": {"push_fy": {"dist": "grid", "values": PUSHES}},
            "fixed": {"push_start": 0.02, "push_duration": 0.05},
            "success": success,
            **SHORT,
        }
    )


def _recomputed(spec, index: int) -> dict:
    """Run ``index``'s per-contact least cone margins and least normal force, recomputed
    from its trajectory (the loop in the virtual machine) with the true plant's contact
    forces and :func:`casroll.control.forces.force_measures`, step by step in Python."""
    from casroll.control.forces import force_measures

    setup = Setup(spec)
    ri = setup.inputs(index, Sampler(spec).values(index))
    _, tr = rerun(spec, index)
    h = setup.dt
    cone, normal = [], []
    for k in range(setup.n_steps):
        t = k * h
        w = ri.push[:6] * (ri.push[6] - h / 2 <= t < ri.push[7] - h / 2)
        lam = np.array(setup.loop.plant.contact_forces(tr["x"][k], tr["tau"][k], ri.theta, w))
        lam = lam.ravel()
        fm = force_measures(lam, ri.mu_true)
        cone.append(np.ravel(fm["cone_margin"]))
        normal.append(np.ravel(fm["normal"]))
    cone, normal = np.array(cone), np.array(normal)
    return {"cone": cone.min(axis=0), "normal": normal.min(axis=0)}


@pytest.fixture(scope="module")
def pushed(tmp_path_factory):
    spec = _push_spec()
    res = run_sweep(spec, tmp_path_factory.mktemp("push"), executor="serial", figures=False)
    return spec, {r["push_fy"]: r for r in read_table(res.out / "runs.csv")}


def test_one_contact_alone_leaving_its_cone_is_flagged_at_that_contact(pushed):
    """A 20 N push along +y (-y) unloads contact 2 (1): that contact's cone margin goes
    negative while the other's stays at its unpushed value; the table says slip and names
    the contact, as the forces recomputed from the trajectory say."""
    spec, rows = pushed
    assert rows[0.0]["status"] == "ok"
    for fy, bad in ((20.0, 2), (-20.0, 1)):
        r = rows[fy]
        index = PUSHES.index(fy)
        ref = _recomputed(spec, index)
        got = [r["min_cone_margin_1"], r["min_cone_margin_2"]]
        np.testing.assert_allclose(got, ref["cone"], atol=1e-8)
        assert got[bad - 1] < 0 < got[2 - bad]
        assert got[2 - bad] == pytest.approx(rows[0.0][f"min_cone_margin_{3 - bad}"], abs=1e-9)
        assert r["min_normal_force"] > 0 and r["min_normal_force"] == pytest.approx(
            ref["normal"].min(), abs=1e-8
        )
        assert r["status"] == "slip" and not r["success"] and r["no_slip"] is False
        assert f"at contact {bad}," in r["message"] and "tension" not in r["message"]


def test_a_contact_in_tension_is_flagged(pushed, tmp_path):
    """A 140 N push along +y pulls contact 2 into tension (its normal force < 0, as the
    recomputed forces say); the table flags it, and the normal-force bound alone flags it
    when the cone bound is loosened far enough to pass the one-contact slips."""
    spec, rows = pushed
    r = rows[140.0]
    ref = _recomputed(spec, PUSHES.index(140.0))
    assert ref["normal"][1] < 0 < ref["normal"][0]  # contact 2 pulled, contact 1 pressed
    assert r["min_normal_force"] == pytest.approx(ref["normal"].min(), abs=1e-8)
    assert r["status"] == "slip" and "in tension" in r["message"]
    assert "at contact 2," in r["message"]
    loose = _push_spec(min_cone_margin=-100.0)
    res = run_sweep(loose, tmp_path / "loose", executor="serial", figures=False)
    status = {row["push_fy"]: row["status"] for row in res.rows}
    assert status == {0.0: "ok", 20.0: "ok", -20.0: "ok", 140.0: "slip"}
    msg = next(row["message"] for row in res.rows if row["push_fy"] == 140.0)
    assert "in tension" in msg
