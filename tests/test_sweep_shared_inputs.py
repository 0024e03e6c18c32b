"""Two sweeps of one compiled loop in one process keep their own reference.

The loaded run Functions hold the reference and the law parameters in their buffers, set
once and shared by every run of a sweep. A second sweep on the same library with another
reference (another plan, other task offsets) must not reuse the first one's buffers: its rows
must equal the rows it gives alone. (In a full test run the plan -> track sweep tracked an
earlier sweep's reference and reported a cone margin of 0.99 N instead of 0.81 N.)
"""

from __future__ import annotations

import numpy as np

from casroll.sweep import load_sweep, run_sweep
from casroll.sweep import runs as sweep_runs


def _spec(shift):
    return load_sweep(
        {
            "sweep": {"task": "grasp_adaptation", "runs": 1, "seed": 1},
            "fixed": {"mass_error": 0.1},
            "simulate": {"T": 0.3},
            "grasp_adaptation": {"shift": shift, "move_time": 0.25},
        }
    )


def _row(spec, out):
    (row,) = run_sweep(spec, out, executor="serial", figures=False).rows
    return row


def test_a_second_sweep_on_the_same_library_tracks_its_own_reference(tmp_path):
    a, b = _spec(0.3), _spec(0.1)
    _row(a, tmp_path / "a")  # loads the library, its buffers hold a's reference
    after_a = _row(b, tmp_path / "b1")
    sweep_runs._LOADED.clear()
    alone = _row(b, tmp_path / "b2")
    keys = ("min_cone_margin_1", "max_normal_force", "final_position_error")
    for k in keys:
        assert np.isclose(after_a[k], alone[k], rtol=1e-12, atol=1e-12), (k, after_a[k], alone[k])
    # and the two references really differ (else the test could not fail)
    sweep_runs._LOADED.clear()
    only_a = _row(a, tmp_path / "a2")
    assert not np.isclose(only_a["final_position_error"], alone["final_position_error"])
