"""The ``casroll sweep`` job: read the sweep, run (or resume, or re-run one run), report."""

from __future__ import annotations

import json
import logging
from pathlib import Path

from casroll.sweep.runner import SweepRunError, check_executor, rerun, run_sweep
from casroll.sweep.spec import SweepError, load_sweep
from casroll.sweep.store import check_folder

__all__ = ["sweep_job"]

log = logging.getLogger("casroll.sweep")


def sweep_job(
    path: str | Path,
    out: Path,
    config: str | None = None,
    overrides: list[str] | None = None,
    dask: str | None = None,
    workers: int | None = None,
    run: int | None = None,
    figures: bool = True,
    console=None,
) -> dict:
    """Validate everything, then run the sweep into ``out`` (or only run ``run``).

    Raises :class:`SweepError` (exit 2) on bad input before any run starts.
    """
    spec = load_sweep(path, config, overrides)
    if workers is not None and workers < 1:
        raise SweepError(f"--workers must be at least 1, got {workers}")
    if run is not None:
        if dask is not None:
            raise SweepError("--run re-runs one run here; drop --dask")
        check_folder(out, spec)
        row, trace = rerun(spec, run, out)
        from casroll.base.files import write_json
        from casroll.sim.simulator import save_npz

        out.mkdir(parents=True, exist_ok=True)
        write_json(out / f"run-{run}.json", row)
        files = [out / f"run-{run}.json"]
        if trace is not None:
            files.append(save_npz(out / f"run-{run}.npz", trace))
        log.info("run %d: %s %s", run, row["status"], row["message"])
        return {"row": row, "files": [str(f) for f in files]}
    if dask is not None:
        check_executor(dask)  # a malformed address is bad input, before anything runs
    executor = dask if dask is not None else ("serial" if workers == 1 else "processes")
    try:
        res = run_sweep(
            spec, out, executor=executor, workers=workers, progress=console, figures=figures
        )
    except MemoryError:
        raise SweepRunError(
            f"out of memory while running the sweep into {out} (finished runs, if any, are "
            f"kept there): fewer workers (--workers), smaller batches ([execution] batch) or "
            f"a shorter task (simulate.T); then run it again with the same --out to resume"
        ) from None
    s = res.summary
    lo, hi = s["success_ci95_wilson"]
    log.info(
        "%d runs: %d succeed (%.1f %%, 95 %% Wilson %.1f-%.1f %%); %s",
        s["runs"],
        s["successes"],
        100 * s["success_rate"],
        100 * lo,
        100 * hi,
        json.dumps(s["status_counts"]),
    )
    for c in s["worst"][:3]:
        log.info(
            "worst #%d (%s, margin %.4g N): %s",
            c["index"],
            c["status"],
            c["min_cone_margin"],
            c["rerun"],
        )
    return s
