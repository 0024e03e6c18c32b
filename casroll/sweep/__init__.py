"""Robustness sweeps: Monte Carlo / grid runs of the compiled closed loop under model error.

A sweep (:func:`load_sweep`, a TOML file; :mod:`casroll.sweep.spec`) declares the task,
the controller, the parameters to vary (object mass and inertia error, friction error,
initial contact offsets, pushes, measurement noise, control rate) and how they are drawn;
:func:`run_sweep` runs it on the compiled closed loop (:mod:`casroll.sweep.loop`: the
nominal law on the true plant, whose varied quantities are inputs, so one compilation
serves every run) serially, in local processes or on a Dask cluster, resumably, and
writes the table, a summary with Wilson intervals, the worst cases and figures.
"""

from casroll.sweep.runner import COLUMNS, SweepResult, SweepRunError, rerun, run_sweep
from casroll.sweep.spec import MAX_RUNS, PARAMETERS, SweepError, SweepSpec, load_sweep

__all__ = [
    "COLUMNS",
    "MAX_RUNS",
    "PARAMETERS",
    "SweepError",
    "SweepResult",
    "SweepRunError",
    "SweepSpec",
    "load_sweep",
    "rerun",
    "run_sweep",
]
