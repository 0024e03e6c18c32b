"""The full MuJoCo cross-check: both paper tasks (3 s) and a plan, under several settings.

For each casroll recording -- the centering task (output I), the grasp adaptation (output
II) and an optimal grasp-adaptation plan -- MuJoCo replays it (effector 1 prescribed in 6
DOF, effector 2 in 4 with its squeeze and twist force-driven) and the table gives the
largest object-position and contact-loci errors, the largest relative normal-force error,
MuJoCo's accumulated creep, the verdict against the targets (1 mm, 2 mm, 5 %), and the
wall time. Settings rows:

* ``default``    docs/crosscheck.md: elliptic cone, condim 4, impratio 100, solimp
                 0.9 0.95, tc 5e-4 s, dt 1e-4 s;
* ``stiff``      tc 1e-4 s, dt 2.5e-5 s (the errors scale with tc);
* ``impratio 1`` / ``impratio 10``;
* ``solimp 0.99`` solimp (0.99, 0.99): a harder contact (less lag on the paper's
                 plates, chatter on curved effectors);
* ``dmax 0.999`` solimp (0.99, 0.999);
* ``mujoco``     MuJoCo's own defaults (pyramidal cone, condim 3, impratio 1, solimp
                 0.9 0.95, solref 0.02 1, dt 2e-3);
* ``mu 0.6``     (the plan) MuJoCo's friction 20 % above the plan's design value.

Run: ``python3 benchmarks/bench_crosscheck.py [--quick] [--json FILE]``. Timings depend on
the machine's load; the errors do not.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

import casroll as cr
from casroll.control.law import Tracker
from casroll.crosscheck.job import crosscheck
from casroll.crosscheck.scene import ContactSettings
from casroll.io.recording import check_model, load_recording
from casroll.scenario.tasks import centering_task, grasp_adaptation_task
from casroll.sim.simulator import Simulator

BASE = ContactSettings()
SETTINGS = {
    "default": BASE,
    "stiff": replace(BASE, dt=2.5e-5, time_constant=1e-4),
    "impratio 1": replace(BASE, impratio=1.0),
    "impratio 10": replace(BASE, impratio=10.0),
    "solimp 0.99": replace(BASE, solimp=(0.99, 0.99, 0.001, 0.5, 2.0)),
    "dmax 0.999": replace(BASE, solimp=(0.99, 0.999, 0.001, 0.5, 2.0)),
    "mujoco": replace(
        BASE,
        dt=2e-3,
        time_constant=0.02,
        impratio=1.0,
        solimp=(0.9, 0.95, 0.001, 0.5, 2.0),
        cone="pyramidal",
        condim=3,
    ),
}


def recordings(folder: Path) -> dict:
    system = cr.paper_system()
    out = {}
    for name, make in (("centering", centering_task), ("grasp adaptation", grasp_adaptation_task)):
        task = make(system)
        res = Simulator(Tracker(system, task.output), dt=1e-3).run(task.x0, task.reference, task.T)
        out[name] = (system, load_recording(res.save(folder / f"{task.name}.npz")))
    from casroll.ocp import Collocation, GraspPlanner, grasp_adaptation_problem

    model = cr.paper_system(object_mass=2.2)  # as 'casroll plan' (mass_error 0.1)
    problem = grasp_adaptation_problem(model, shift=0.2, move_time=2.0, T=3.0, N=40, mu=0.5)
    planner = GraspPlanner(problem, Collocation(3, "radau"), quiet=True)
    planner.setup()
    plan = planner.solve()
    rec = load_recording(plan.save(folder / "plan.npz"))
    check_model(rec, model)
    out["plan"] = (model, rec)
    # Other surfaces (examples/06_other_surfaces.py): default settings only.
    a, b, c, m = 0.12, 0.10, 0.09, 2.0
    body = cr.RigidBody(m, np.diag([b * b + c * c, a * a + c * c, a * a + b * b]) * 0.2 * m)
    others = (
        (
            "ellipsoid (GA)",
            cr.paper_system(obj=cr.Ellipsoid(a, b, c), obj_body=body, name="ellipsoid"),
            grasp_adaptation_task,
            {},
        ),
        (
            "cylinder effectors",
            cr.paper_system(
                effector1=cr.Cylinder(0.3), effector2=cr.Cylinder(0.3), name="cylinders"
            ),
            centering_task,
            {"offset1": (0.1, -0.03), "offset3": (-0.1, 0.04)},
        ),
        (
            "torus effectors",
            cr.paper_system(
                effector1=cr.Torus(0.3, 0.1), effector2=cr.Torus(0.3, 0.1), name="tori"
            ),
            centering_task,
            {"offset1": (0.1, -0.3), "offset3": (-0.1, 0.3)},
        ),
    )
    for label, sys_, make, kw in others:
        task = make(sys_, **kw)
        res = Simulator(Tracker(sys_, task.output), dt=1e-3).run(task.x0, task.reference, task.T)
        out[label] = (sys_, load_recording(res.save(folder / f"{sys_.name}.npz")))
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="default settings only")
    ap.add_argument("--json", type=Path, help="also write the rows as JSON")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        recs = recordings(Path(tmp))
        rows = []
        for case, (system, rec) in recs.items():
            paper = case in ("centering", "grasp adaptation", "plan")
            names = ["default"] if args.quick or not paper else list(SETTINGS)
            if case == "cylinder effectors" and not args.quick:
                names.append("solimp 0.99")
            cases = [(n, SETTINGS[n]) for n in names]
            if case == "plan":
                cases.append(("mu 0.6", replace(BASE, friction=0.6)))
            for label, st in cases:
                tic = time.perf_counter()
                rp, cmp = crosscheck(system, rec, st)
                wall = time.perf_counter() - tic
                s = cmp.summary
                m = s["metrics"]

                def mx(v):
                    return float("nan") if v is None else v

                rows.append(
                    {
                        "recording": case,
                        "settings": label,
                        "position_mm": mx(m["object_position_error_mm"]["max"]),
                        "loci_mm": mx(m["contact_loci_error_mm"]["all"]["max"]),
                        "normal_force_pct": 100 * mx(m["normal_force_error_rel"]["all"]["max"]),
                        "creep_mm": max(mx(v) for v in m["creep_mm"]),
                        "status": s["status"]
                        + (f" at {s['diverged']['t']:.2f} s" if s["diverged"] else ""),
                        "wall_s": wall,
                        "steps": rp.meta["steps"],
                    }
                )
    head = (
        f"{'recording':<20}{'settings':<13}{'position':>10}{'loci':>10}{'fn err':>9}"
        f"{'creep':>9}  {'verdict':<22}{'wall':>7}"
    )
    print(head)
    print(f"{'':<33}{'[mm]':>10}{'[mm]':>10}{'[%]':>9}{'[mm]':>9}  {'':<22}{'[s]':>7}")
    print("-" * len(head))
    for r in rows:
        print(
            f"{r['recording']:<20}{r['settings']:<13}{r['position_mm']:>10.4f}"
            f"{r['loci_mm']:>10.4f}{r['normal_force_pct']:>9.3g}{r['creep_mm']:>9.4f}  "
            f"{r['status']:<22}{r['wall_s']:>7.1f}"
        )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
