"""Tutorial 8: where does the grasp fail? A robustness map (beyond the paper).

Example 07 varied one model error at a time in a serial loop. A sweep declares what to
vary and how to draw it, runs every case on the compiled closed loop (the nominal law on
the true plant, whose mass, friction, push and noise are inputs of one compiled C
function), and reports success rates with confidence intervals, the worst cases and
figures. Here: the grasp-adaptation task over a grid of object-mass error x friction
error (example 07's convention: the model is the truth times 1 + error), each point with
a random sideways push of up to 15 N for 0.1 s at t = 1 s.

The declaration is the file ``examples/sweeps/grasp_map.toml`` (every key: docs/SWEEP.md);
the same sweep from the shell::

    casroll sweep examples/sweeps/grasp_map.toml                 # a new results folder
    casroll sweep examples/sweeps/grasp_map.toml --out DIR --dask local
    casroll sweep examples/sweeps/grasp_map.toml --out DIR --run K   # run K alone

Run: ``python3 examples/08_sweep.py [--sweep FILE] [--out DIR] [--workers N]``; prints the
summary and writes the table, summary and figures into a new folder under
``<tmp>/casroll-runs`` (its path is printed at the end). ``--out DIR`` resumes the sweep
in ``DIR`` (or finds it finished), as ``casroll sweep --out DIR`` does; a folder of
another sweep is refused.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from casroll.io.folders import ResultsFolder, default_base
from casroll.sweep import SweepError, load_sweep, run_sweep
from casroll.sweep.report import summary_text

NAME = "08_sweep"
#: Without ``--out`` every run makes a new folder ``<DEFAULT_OUT>/08_sweep-<date>-<time>-<id>``.
DEFAULT_OUT = default_base()
#: The sweep this tutorial runs (a TOML file, also for ``casroll sweep``).
SWEEP = Path(__file__).resolve().parent / "sweeps" / "grasp_map.toml"


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sweep", type=Path, default=SWEEP, help=f"sweep file (default {SWEEP})")
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help=f"results folder, resumable (default: a new folder under {DEFAULT_OUT})",
    )
    parser.add_argument("--workers", type=int, default=None)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")  # progress: stderr
    # Step 3 (steps 1-2 are the file's): validate -- every bad key or distribution is
    # named here, before any run, folder or compilation.
    try:
        spec = load_sweep(args.sweep)
    except SweepError as err:
        parser.error(str(err))
    out = args.out if args.out else ResultsFolder.fresh_path(NAME)
    # Step 4: run it (a second call with the same --out resumes, or finds it finished).
    try:
        res = run_sweep(spec, out, workers=args.workers)
    except SweepError as err:  # e.g. --out holds another sweep's results
        parser.error(str(err))
    print(summary_text(res.summary))
    print(f"files: {', '.join(p.name for p in res.files)}")
    print(f"results in {out}")
    return res.summary


if __name__ == "__main__":
    main()
