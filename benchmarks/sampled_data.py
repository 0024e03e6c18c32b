"""Sampled-data control against the continuous law on the paper's tasks: one table.

    python3 benchmarks/sampled_data.py

For each task and control rate (the law once per period, torques held, the plant by RK4
substeps of 1 ms or of the period if shorter) the largest gap to the continuous law (RK4
at 0.25 ms) over the 3 s run: contact loci (outputs 7-10, in 1e-3 of their chart's
units: mm on the flat effectors of centering, mrad on the ball of grasp adaptation),
object position [mm] and orientation [mrad], contact forces [N], and the same relative
to the size of the plotted signal (range of the contact loci, peak |force|). Accuracy,
not speed: the SX virtual machine is used (the compiled path equals it to round-off).
"""

from __future__ import annotations

import numpy as np

from casroll.control.law import Tracker
from casroll.model.system import paper_system
from casroll.scenario.tasks import centering_task, grasp_adaptation_task
from casroll.sim.simulator import Simulator

RATES = (500.0, 1000.0, 2000.0)


def gaps(task, tr, rate, cont) -> dict[str, float]:
    dt = min(1e-3, 1 / rate)
    run = Simulator(tr, dt=dt, control_rate=rate, compiled=False).run(
        task.x0, task.reference, task.T, every=max(1, round(rate / 1000))
    )
    k = np.round(run.t / cont.t[1]).astype(int)
    dy = np.abs(run.y - cont.y[k])
    dl = np.abs(run.lam - cont.lam[k])
    Y = tr.layout.y  # the outputs: object pose (x2 .. yaw2), then four contact coordinates
    pos, rot = Y.indices(("x2", "y2", "z2")), Y.indices(("roll2", "pitch2", "yaw2"))
    loci = [i for i in range(Y.size) if i not in pos + rot]
    loci_range = np.max(np.ptp(cont.y[:, loci], axis=0))
    return {
        "loci_milli": 1e3 * dy[:, loci].max(),
        "loci_rel": dy[:, loci].max() / loci_range,
        "pos_mm": 1e3 * dy[:, pos].max(),
        "rot_mrad": 1e3 * dy[:, rot].max(),
        "force_N": dl.max(),
        "force_rel": dl.max() / np.abs(cont.lam).max(),
        "force_rms_N": float(np.sqrt(np.mean(dl**2))),
    }


def main() -> None:
    system = paper_system()
    rows = []
    for make in (centering_task, grasp_adaptation_task):
        task = make(system)
        tr = Tracker(system, task.output)
        cont = Simulator(tr, dt=2.5e-4, compiled=False).run(
            task.x0, task.reference, task.T, every=4
        )
        for rate in RATES:
            rows.append((make.__name__.removesuffix("_task"), rate, gaps(task, tr, rate, cont)))
    head = (
        f"{'task':17s} {'rate':>7s} {'loci':>9s} {'(rel)':>7s} {'X2':>8s} {'Phi2':>8s}"
        f" {'forces':>8s} {'(rel)':>7s} {'rms':>7s}"
    )
    print(head)
    print(f"{'':17s} {'[Hz]':>7s} {'[1e-3]':>9s} {'':>7s} {'[mm]':>8s} {'[mrad]':>8s} {'[N]':>8s}")
    print("-" * len(head))
    for name, rate, g in rows:
        print(
            f"{name:17s} {rate:7.0f} {g['loci_milli']:9.3f} {100 * g['loci_rel']:6.2f}%"
            f" {g['pos_mm']:8.4f} {g['rot_mrad']:8.3f} {g['force_N']:8.3f}"
            f" {100 * g['force_rel']:6.2f}% {g['force_rms_N']:7.3f}"
        )


if __name__ == "__main__":
    main()
