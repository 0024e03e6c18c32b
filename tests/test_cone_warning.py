"""A simulation whose contact forces leave the friction cone says so (WARNING, with the
first time and the least margin): the model keeps the contacts rolling by assumption,
so a run that needs more friction than mu gives is not a real grasp's motion. The margin
is checked against the saved forces (mu fn - |Ft| from the npz, by hand); the paper's
task at the paper's mu does not warn."""

from __future__ import annotations

import logging
import re

import numpy as np

from casroll.cli.driver import main
from casroll.control.forces import force_measures


def _run(tmp_path, caplog, monkeypatch, mu, sets=()):
    """The CLI run's saved forces, then the job's check on them (the CLI's own handlers
    do not propagate to pytest's capture)."""
    from casroll.cli.jobs import _warn_outside_cone

    out = tmp_path / "run"
    args = ["simulate", "centering", "-q", "--out", str(out), "--set", f"control.mu={mu}"]
    for s in sets:
        args += ["--set", s]
    assert main(args) == 0
    d = np.load(out / "centering.npz")
    monkeypatch.setattr(logging.getLogger("casroll"), "propagate", True)
    with caplog.at_level(logging.WARNING, logger="casroll.cli.jobs"):
        _warn_outside_cone("centering", d["t"], force_measures(d["lam"], mu), mu)
    return d, [r.getMessage() for r in caplog.records if "friction cone" in r.getMessage()]


def test_too_little_friction_warns_with_the_least_margin(tmp_path, caplog, monkeypatch):
    mu = 0.01
    d, msgs = _run(tmp_path, caplog, monkeypatch, mu, ["simulate.T=0.1"])
    assert len(msgs) == 2, msgs
    lam = d["lam"]
    for k, msg in enumerate(msgs):
        o = 4 * k  # [Fx, Fy, Fz, Mz] of contact k, the object's frame (fn = -Fz)
        margin = mu * -lam[:, o + 2] - np.hypot(lam[:, o], lam[:, o + 1])
        got = float(re.search(r"least margin (\S+) N", msg).group(1))
        assert got == float(f"{margin.min():.3g}")
        assert f"contact {k + 1}" in msg


def test_paper_task_does_not_warn(tmp_path, caplog, monkeypatch):
    _, msgs = _run(tmp_path, caplog, monkeypatch, 0.5, ["simulate.T=0.5"])
    assert msgs == []
