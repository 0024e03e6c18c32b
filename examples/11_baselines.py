"""Tutorial 11: your baseline controller on casroll's scene (two UR5s, the paper's ball).

What this shows
---------------
1. The paper's tracker runs the centering task on the UR5 pair
   (:func:`casroll.arms.scenes.ur5_pair`); its joint path (angles, rates ``S1 nu``, and
   accelerations from ``system.contact_forces``) becomes a joint-space reference.
2. Two standard arm controllers of :mod:`casroll.control.baselines` run on the *same*
   scene from the same start, in a closed loop written in a few lines of CasADi
   (``system.xdot(x, tau(x, ...))``, fixed-step RK4, the reference held over each step):
   the computed-torque joint-space PD tracking that joint path, and gravity compensation
   alone. Neither knows the contact forces.
3. One table: the object's distance from the tracker's object path, the least normal force,
   when a normal force first stops pushing (the grasp would open: the model's bilateral
   rolling constraints hold the ball anyway, so read everything after it as "this
   controller drops the ball"), the largest friction use ``|Ft| / (mu fn)`` before that
   (above 1 the contact would slip) and the drift of the rolling constraints.

Run::

    python3 examples/11_baselines.py [--out DIR] [--T 1.0] [--omega 20]

Needs ``pip install 'casroll[urdf]'``. The numbers go to stdout, a JSON summary to a new
folder under ``<tmp>/casroll-runs`` (``--out DIR``: a new or empty folder instead).
Units: metres, radians, seconds, newtons.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import casadi as ca
import numpy as np

from casroll import scenes
from casroll.base.files import InputError
from casroll.control.baselines import (
    pd_gains,
    system_computed_torque,
    system_gravity_compensation,
)
from casroll.control.law import Tracker
from casroll.io.folders import ResultsFolder, default_base
from casroll.scenario.tasks import centering_task
from casroll.sim.simulator import Simulator

NAME = "11_baselines"
#: Every run makes a new folder ``<DEFAULT_OUT>/11_baselines-<date>-<time>-<id>``.
DEFAULT_OUT = default_base()
MU = 0.5
DT = 1e-3


def joint_reference(system, res):
    """``(theta, theta', theta'')`` (K, ntau) of both arms along a run, laid out like tau."""
    L = system.layout
    K = res.x.shape[0]
    th, thd, thdd = (np.zeros((K, L.ntau)) for _ in range(3))
    for k in range(K):
        x = res.x[k]
        qd = np.array(system.S1(x[L.x["q"]], x[L.x["U"]])) @ x[L.x["nu"]]
        qdd = np.array(system.contact_forces(x, res.tau[k])[1]).ravel()
        for b in ("arm1", "arm2"):
            th[k, L.tau[b]] = x[L.x[b]]
            thd[k, L.tau[b]] = qd[L.q[b]]
            thdd[k, L.tau[b]] = qdd[L.q[b]]
    return th, thd, thdd


def closed_loop(system, law, n_ref: int):
    """One RK4 step ``(x, ref (n_ref)) -> x+`` of ``x' = xdot(x, law(x, ref))`` (MX over
    the system's SX Functions)."""
    x, r = ca.MX.sym("x", system.layout.nx), ca.MX.sym("ref", n_ref)

    def f(v):
        return system.xdot(v, law(v, r))

    k1 = f(x)
    k2 = f(x + 0.5 * DT * k1)
    k3 = f(x + 0.5 * DT * k2)
    k4 = f(x + DT * k3)
    return ca.Function("step", [x, r], [x + DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])


def measures(system, t, xs, taus, ref_x, mu):
    """Object distance from the reference path [m], least fn [N], the first time a normal
    force is not compressive (the grasp would open), the largest |Ft|/(mu fn) before it,
    and the largest consistency residual at the end."""
    L = system.layout
    lam_n, lam_t = L.lam.indices(("F1z", "F2z")), (L.lam["Ft1"], L.lam["Ft2"])
    fn_min, use, lost = np.inf, 0.0, None
    for tk, x, tau in zip(t, xs, taus, strict=True):
        lam = np.array(system.contact_forces(x, tau)[0]).ravel()
        fn = -lam[lam_n]
        fn_min = min(fn_min, float(fn.min()))
        if lost is None and fn.min() <= 0.0:
            lost = float(tk)
        if lost is None:
            ft = np.array([np.linalg.norm(lam[s]) for s in lam_t])
            use = max(use, float(np.max(ft / (mu * fn))))
    err = np.linalg.norm(xs[:, L.x["X2"]] - ref_x[:, L.x["X2"]], axis=1)
    return {
        "max_object_error_mm": 1e3 * float(err.max()),
        "min_normal_force_N": fn_min,
        "grasp_opens_at_s": lost,
        "max_friction_use_before": use,
        "final_constraint_drift": float(max(system.consistency(xs[-1]).values())),
    }


def main(argv=None) -> dict:
    logging.basicConfig(level=logging.INFO, format="%(message)s")  # progress: stderr
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--out",
        type=Path,
        default=None,
        help=f"a new or empty output folder (default: a new folder under {DEFAULT_OUT})",
    )
    ap.add_argument("--T", type=float, default=1.0, help="duration [s]")
    ap.add_argument("--omega", type=float, default=20.0, help="PD bandwidth [rad/s]")
    args = ap.parse_args(argv)
    try:
        folder = ResultsFolder.open(args.out, NAME)
    except InputError as err:
        ap.error(str(err))
    system = scenes.ur5_pair()
    L = system.layout
    task = centering_task(system, T=args.T)
    tracker = Tracker(system, task.output)
    res = Simulator(tracker, dt=DT).run(
        task.x0, task.reference, task.T, params=tracker.params(mu=MU), every=1
    )
    th, thd, thdd = joint_reference(system, res)
    kp, kd = pd_gains(L.ntau, args.omega, 1.0)
    ct, gc = system_computed_torque(system), system_gravity_compensation(system)
    n = L.ntau
    laws = {
        "computed-torque PD": (
            lambda x, r: ct(x, r[:n], r[n : 2 * n], r[2 * n :], kp, kd),  # index-ok: ref stack
            np.hstack([th, thd, thdd]),
        ),
        "gravity compensation": (lambda x, r: gc(x), np.zeros((th.shape[0], 1))),
    }
    rows = {"paper tracker": measures(system, res.t, res.x, res.tau, res.x, MU)}
    for name, (law, R) in laws.items():
        step = closed_loop(system, law, R.shape[1])
        xsym, rsym = ca.MX.sym("x", L.nx), ca.MX.sym("r", R.shape[1])
        tau_of = ca.Function("tau_of", [xsym, rsym], [law(xsym, rsym)])
        xs, taus = [task.x0], []
        for k in range(th.shape[0] - 1):
            taus.append(np.array(tau_of(xs[-1], R[k])).ravel())
            xs.append(np.array(step(xs[-1], R[k])).ravel())
        taus.append(np.array(tau_of(xs[-1], R[-1])).ravel())
        rows[name] = measures(system, res.t, np.array(xs), np.array(taus), res.x, MU)
    print(f"centering task, UR5 pair, {args.T:g} s, mu = {MU}, PD omega = {args.omega:g} rad/s")
    print(
        f"{'controller':22s} {'max err':>9s} {'min fn':>8s} {'opens at':>9s} "
        f"{'|Ft|/mu fn':>10s} {'drift':>8s}"
    )
    for name, m in rows.items():
        opens = "-" if m["grasp_opens_at_s"] is None else f"{m['grasp_opens_at_s']:.3f}s"
        print(
            f"{name:22s} {m['max_object_error_mm']:7.2f}mm {m['min_normal_force_N']:7.2f}N "
            f"{opens:>9s} {m['max_friction_use_before']:10.3f} "
            f"{m['final_constraint_drift']:8.1e}"
        )
    folder.finish({"T": args.T, "mu": MU, "omega": args.omega, "rows": rows})
    print(f"results in {folder.path}")
    return rows


if __name__ == "__main__":
    main()
