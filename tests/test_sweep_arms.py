"""A sweep with joint-space arms is refused before anything runs (the compiled loop's true
plant and force metrics are the free effectors'): it used to fail mid-sweep with an
internal KeyError (puma, ur5) or a slice error (panda)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from casroll.sweep import load_sweep
from casroll.sweep.spec import SweepError

SWEEP = {"sweep": {"task": "centering", "runs": 2, "seed": 1}}


@pytest.mark.parametrize("arms", ["ur5", "puma", "panda"])
def test_joint_arms_refused(arms):
    with pytest.raises(SweepError, match=f"model.arms = '{arms}'.*model.arms=free"):
        load_sweep(SWEEP, overrides=[f"model.arms={arms}"])
    assert load_sweep(SWEEP).config["model"]["arms"] == "free"


def test_cli_exit_status_2(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('[sweep]\ntask = "centering"\nruns = 2\nseed = 1\n')
    out = tmp_path / "out"
    r = subprocess.run(
        [sys.executable, "-m", "casroll", "sweep", str(f), "--out", str(out)]
        + ["--workers", "1", "--set", "model.arms=puma"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and "model.arms=free" in r.stderr
    assert not out.exists()
