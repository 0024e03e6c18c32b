"""Reading runs and plans back (casroll.io.recording), against ocp's own Plan and bad files."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from casroll.base.files import save_npz
from casroll.io.recording import RecordingError, load_recording, plan_state
from casroll.ocp.collocation import Collocation
from casroll.ocp.plan import Plan


@pytest.mark.parametrize("scheme", ["radau", "legendre"])
def test_plan_points_and_polynomials_match_ocp(tmp_path, scheme):
    """An independent implementation of the plan's interpolation against ocp.plan.Plan."""
    rng = np.random.default_rng(3)
    N, d, T = 5, 3, 1.5
    c = Collocation(d, scheme)
    t = np.linspace(0, T, N + 1)
    t_col = np.concatenate([t[k] + c.tau_root[1:] * (T / N) for k in range(N)])
    plan = Plan(
        t=t,
        t_colloc=t_col,
        X=rng.normal(size=(N + 1, 38)),
        Xc=rng.normal(size=(N * d, 38)),
        a=rng.normal(size=(N * d, 10)),
        lam=rng.normal(size=(N * d, 8)),
        tau=rng.normal(size=(N * d, 12)),
        V=np.zeros(1),
        lam_x=np.zeros(1),
        lam_g=np.zeros(1),
        meta={"scheme": scheme, "degree": d, "N": N, "problem": {"object_mass": 2.2}},
    )
    path = plan.save(tmp_path / "plan.npz")
    rec = load_recording(path)
    assert rec.kind == "plan" and rec.object_mass == 2.2 and rec.exact == 1
    assert_allclose(rec.t, np.r_[0.0, t_col])
    assert_allclose(rec.x[1:], plan.Xc)
    assert_allclose(rec.x[0], plan.X[0])
    assert_allclose(rec.lam, plan.forces(rec.t), atol=1e-12)  # incl. the start, extrapolated
    s = np.linspace(0, T, 37)
    assert_allclose(plan_state(path, s), plan.state(s), atol=1e-11)


def test_bad_files_are_refused_with_a_reason(tmp_path):
    good = {
        "t": np.linspace(0, 1, 4),
        "x": np.zeros((4, 38)),
        "tau": np.zeros((4, 12)),
        "lam": np.zeros((4, 8)),
    }
    cases = {
        "missing": ({k: v for k, v in good.items() if k != "lam"}, r"not a casroll run or plan"),
        "shape": (good | {"x": np.zeros((4, 37))}, r"x has shape \(4, 37\), expected \(4, 38\)"),
        "nan": (good | {"tau": np.where(np.eye(4, 12) > 0, np.nan, 0.0)}, r"tau is not finite"),
        "time": (good | {"t": np.array([0.0, 1.0, 0.5, 2.0])}, r"times do not increase"),
    }
    for name, (arrays, msg) in cases.items():
        path = save_npz(tmp_path / f"{name}.npz", arrays)
        with pytest.raises(RecordingError, match=msg):
            load_recording(path)
    with pytest.raises(RecordingError, match="no such file"):
        load_recording(tmp_path / "none.npz")
