"""Tutorial 8: where does the grasp fail? A robustness map (beyond the paper).

Example 07 varied one model error at a time in a serial loop. A sweep declares what to
vary and how to draw it, runs every case on the compiled closed loop (the nominal law on
the true plant, whose mass, friction, push and noise are inputs of one compiled C
function), and reports success rates with confidence intervals, the worst cases and
figures. Here: the grasp-adaptation task over a grid of object-mass error x friction
error (example 07's convention: the model is the truth times 1 + error), each point with
a random sideways push of up to 15 N for 0.1 s at t = 1 s.

The same sweep from the shell (a TOML file with these tables)::

    casroll sweep sweep.toml --out DIR            # local processes
    casroll sweep sweep.toml --out DIR --dask local
    casroll sweep sweep.toml --out DIR --run K    # run K alone, with its trajectory

Run: ``python3 examples/08_sweep.py [--out DIR]``; writes the table, summary and figures.
"""

from __future__ import annotations

import argparse
import logging
import tempfile
from pathlib import Path

from casroll.sweep import load_sweep, run_sweep
from casroll.sweep.report import summary_text

log = logging.getLogger("examples.08")

SWEEP = {
    "sweep": {"task": "grasp_adaptation", "runs": 48, "seed": 8},
    "parameters": {
        # Step 1: what varies and how it is drawn.
        "mass_error": {"dist": "grid", "values": [-0.2, -0.1, 0.0, 0.1, 0.2, 0.3]},
        "mu_error": {"dist": "grid", "values": [0.0, 0.05, 0.1, 0.15]},
        "push_fx": {"dist": "uniform", "low": -15.0, "high": 15.0},
    },
    "fixed": {"push_start": 1.0, "push_duration": 0.1},
    # Step 2: what counts as success (besides no slip on the true plant, finite, regular).
    "success": {"max_final_position_error": 0.02},
    "report": {"map": ["mass_error", "mu_error"], "worst": 5},
}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out", type=Path, default=Path(tempfile.gettempdir()) / "casroll-runs" / "08_sweep"
    )
    parser.add_argument("--workers", type=int, default=None)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    # Step 3: validate (every bad key or distribution is named here, before any run).
    spec = load_sweep(SWEEP)
    # Step 4: run it (a second call with the same --out resumes, or finds it finished).
    res = run_sweep(spec, args.out, workers=args.workers)
    log.info("%s", summary_text(res.summary))
    log.info("files: %s", ", ".join(p.name for p in res.files))
    return res.summary


if __name__ == "__main__":
    main()
