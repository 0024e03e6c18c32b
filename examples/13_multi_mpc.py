"""Tutorial 13: the force-aware MPC for K contacts -- three fingertips on a wrong model.

The three-finger task (``casroll.scenario.multi_tasks.three_finger_task``: the fingertips
roll a 0.3 kg ball to a new orientation) on the true plant with the model's mass 20 % low,
the true friction 10 % low, a 2 N sideways push for 50 ms and noisy measurements
(``casroll.scenario.multi_robust.MultiScenario``), controlled by the plain K-contact law,
the law with integral action, the ablation (that with the MPC's design cone) and the
K-contact MPC (``casroll.mpc.multi``). ``--family N`` runs N Latin-hypercube draws (fixed
seed) over the mass error [0, 30 %], the friction error [0, 20 %] and the sideways push
[0, 3] N instead, and counts successes (no slip at any RK4 node, final object position
within 1 mm) per controller with 95 % Wilson intervals.

With ``--replan`` the scenario adds the MPC tracking a plan re-solved every 0.1 s from the
measured state (``ocp.multi_replan.MultiReplanner``).

Run: ``python3 examples/13_multi_mpc.py [--family N] [--seed S] [--T SECONDS] [--json FILE]
[--replan]``.
Exit status: 0 done, 2 bad input (one line on stderr), 1 a failed computation, 130
interrupted.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from casroll.scenario.multi_robust import MultiScenario, run_multi_scenario, with_draw
from casroll.sim.checks import SimulationError
from casroll.sweep.report import wilson

#: The family's ranges: mass error, friction error, sideways push [N].
RANGES = ((0.0, 0.3), (0.0, 0.2), (0.0, 3.0))
#: Success: no slip and the object's final position within this of the goal [mm].
POSITION_TOL_MM = 1.0

COLUMNS = (
    ("controller", "{}"),
    ("slip", "{}"),
    ("slip_time_s", "{:.3f}"),
    ("min_cone_margin_N", "{:+.3f}"),
    ("final_object_error_mm", "{:.3f}"),
    ("final_angle_error_mrad", "{:.2f}"),
    ("peak_normal_force_N", "{:.2f}"),
    ("qp_binding_periods", "{}"),
    ("qp_infeasible_periods", "{}"),
    ("replans", "{}"),
    ("controller_cpu_ms_median", "{:.3f}"),
)


def table(rows: list[dict]) -> str:
    head = "| " + " | ".join(c for c, _ in COLUMNS) + " |"
    lines = [head, "|" + "---|" * len(COLUMNS)]
    for r in rows:
        lines.append("| " + " | ".join(f.format(r[c]) for c, f in COLUMNS) + " |")
    return "\n".join(lines)


def draws(n: int, seed: int) -> np.ndarray:
    """``n`` Latin-hypercube draws (n, 3) over :data:`RANGES`."""
    from scipy.stats import qmc

    u = qmc.LatinHypercube(d=3, seed=seed).random(n)
    lo, hi = np.array(RANGES).T
    return lo + u * (hi - lo)


def family(scn: MultiScenario, n: int, seed: int) -> dict:
    out = {"draws": [], "controllers": list(scn.controllers), "seed": seed}
    for i, (me, fe, push) in enumerate(draws(n, seed)):
        c0, w0 = time.process_time(), time.perf_counter()
        rows = run_multi_scenario(replace(with_draw(scn, me, fe, push), seed=scn.seed + i))
        for r in rows:
            r["success"] = (not r["slip"]) and r["final_object_error_mm"] <= POSITION_TOL_MM
        out["draws"].append({"mass_error": me, "friction_error": fe, "push_N": push, "rows": rows})
        print(
            f"draw {i}: mass {me:.3f} friction {fe:.3f} push {push:.2f} N: "
            + ", ".join(
                f"{r['controller']} {'ok' if r['success'] else 'FAIL'} "
                f"({r['min_cone_margin_N']:+.3f} N, {r['final_object_error_mm']:.3f} mm)"
                for r in rows
            )
            + f" [{time.process_time() - c0:.1f} s CPU, {time.perf_counter() - w0:.1f} s wall]",
            flush=True,
        )
    summary = []
    for j, name in enumerate(scn.controllers):
        ok = sum(d["rows"][j]["success"] for d in out["draws"])
        lo, hi = wilson(ok, n)
        margins = [d["rows"][j]["min_cone_margin_N"] for d in out["draws"]]
        summary.append(
            {
                "controller": name,
                "success": ok,
                "n": n,
                "wilson95": [lo, hi],
                "least_margin_N": min(margins),
                "median_margin_N": float(np.median(margins)),
            }
        )
    out["summary"] = summary
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--family", type=int, default=0, help="Latin-hypercube draws (0: none)")
    parser.add_argument("--seed", type=int, default=0, help="the family's seed")
    parser.add_argument("--T", type=float, default=1.5, help="episode length [s]")
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    parser.add_argument(
        "--replan",
        action="store_true",
        help="add a row: the MPC tracking a plan re-solved every 0.1 s (ocp.multi_replan)",
    )
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    try:
        if args.family < 0:
            raise ValueError(f"--family must be >= 0 draws, got {args.family}")
        if args.json is not None and not args.json.parent.is_dir():
            raise ValueError(f"--json: folder {args.json.parent} does not exist")
        if args.family:
            scn = MultiScenario(T=args.T, controllers=("law", "law+integral", "mpc"))
        else:
            scn = MultiScenario(
                T=args.T, controllers=("law", "law+integral", "law+integral, design cone", "mpc")
            )
    except ValueError as err:
        print(f"13_multi_mpc: error: {err}", file=sys.stderr)
        return 2
    c0, w0 = time.process_time(), time.perf_counter()
    try:
        if args.family:
            result = family(scn, args.family, args.seed)
            for s in result["summary"]:
                lo, hi = s["wilson95"]
                print(
                    f"{s['controller']}: {s['success']}/{s['n']} [{lo:.3f}, {hi:.3f}], least "
                    f"margin {s['least_margin_N']:+.3f} N, median {s['median_margin_N']:+.3f} N"
                )
        else:
            extra = None
            if args.replan:
                from ocp.multi_replan import replanning_mpc

                extra = {"mpc+replan": replanning_mpc}
            result = {"rows": run_multi_scenario(scn, extra=extra)}
            print(table(result["rows"]))
    except SimulationError as err:
        print(f"13_multi_mpc: failed: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("13_multi_mpc: interrupted", file=sys.stderr)
        return 130
    result["cpu_s"], result["wall_s"] = time.process_time() - c0, time.perf_counter() - w0
    print(f"CPU {result['cpu_s']:.1f} s, wall {result['wall_s']:.1f} s")
    if args.json is not None:
        tmp = args.json.with_name(args.json.name + ".tmp")
        tmp.write_text(json.dumps(result, indent=1, default=float))
        tmp.replace(args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
