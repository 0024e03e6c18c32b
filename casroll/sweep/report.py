"""A sweep's results: each run classified, success rates with Wilson intervals, the worst
cases (with the command that re-runs each alone) and figures.

Classification of a run (first that applies): ``error`` (the run raised: its message is
kept), ``diverged`` (non-finite state), ``singular`` (a contact reached a chart
singularity, an Euler angle gimbal lock, or the normals stopped being opposed: the model
is invalid past that point; an arm's own singularity measure below its path threshold;
the decoupling matrix ``Lg Lf h`` rank-deficient -- ``cond >= cond_max`` -- at one of the
states a single run checks it at, each chunk's last),
``domain`` (a contact left its surface's domain, not a plane's plate), ``slip`` (the true
plant's least friction-cone margin
``mu_true fn - |Ft|`` or normal force fell below ``[success]`` ``min_cone_margin`` /
``min_normal_force``), ``residual`` (a constraint residual -- the largest per-contact
norm of the gap, normal, psi, slip or spin residual at any state -- above its tolerance in
:class:`casroll.sim.checks.Tolerances`, ``[checks]`` of the configuration: where the single-run
:class:`~casroll.sim.simulator.Simulator` raises ``SimulationError``; ranked above ``slip``
because the forces of such a run are not trustworthy), ``squeeze`` (the squeeze stopped
compressing a contact: ``casroll.sim.checks.SQUEEZE_MIN``), ``off_target`` (a final error
above its bound), else ``ok``. ``success`` is ``ok``.
"""

from __future__ import annotations

import math
import shlex
from pathlib import Path

import numpy as np

from casroll.sim.checks import _UNITS, _WHAT, SQUEEZE_MIN, Tolerances
from casroll.sim.checks import RESIDUALS as _NAMES
from casroll.sweep.spec import PARAMETERS, SweepSpec

__all__ = ["classify", "summarize", "wilson", "write_figures"]

Z95 = 1.959963984540054
RESIDUALS = tuple(f"max_res_{n}" for n in _NAMES)


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``k / n`` (95 % by default)."""
    if n <= 0:
        return (math.nan, math.nan)
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z / d * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    lo = 0.0 if k == 0 else max(0.0, c - h)  # exact ends (no round-off past the rate)
    hi = 1.0 if k == n else min(1.0, c + h)
    return (min(lo, p), max(hi, p))


def classify(row: dict, success: dict, tolerances: Tolerances | None = None) -> tuple[str, str]:
    """``(status, message)`` of a finished run (module docstring); ``tolerances``: the run
    checks' (default ``Tolerances()``, i.e. ``DEFAULTS['checks']``)."""
    tol = Tolerances() if tolerances is None else tolerances
    if row.get("error"):
        return "error", row["error"]
    if row["t_first_nonfinite"] >= 0 or not row["final_state_finite"]:
        return "diverged", f"non-finite state by t = {row['t_first_nonfinite']:.4g} s"
    limit = row.get("min_joint_limit_margin", math.inf)
    if row["t_first_singular"] >= 0 or limit < 0:
        t = row["t_first_singular"]
        if limit < 0:  # an arm's joint crossed its limit (URDFArm.check_path's failure)
            return "singular", (
                f"an arm's joint crossed its limit by t = {t:.4g} s (least distance to a "
                f"joint limit {limit:.3g} rad; least arm measure over its path threshold "
                f"{row.get('min_arm_margin', math.nan):.3g})"
            )
        if row.get("min_arm_margin", math.inf) < 1:
            return "singular", (
                f"an arm reached a singularity at t = {t:.4g} s (least arm measure over its "
                f"path threshold {row['min_arm_margin']:.3g}, below 1; or it stepped across "
                f"one: its branch changed)"
            )
        return "singular", (
            f"singular contact chart, orientation or arm at t = {t:.4g} "
            f"s (least chart regularity {row['min_chart_regularity']:.3g}, normal residual "
            f"{row['max_res_normal']:.3g}, least arm measure over its path threshold "
            f"{row.get('min_arm_margin', math.nan):.3g})"
        )
    if row.get("t_first_decoupling_singular", -1.0) >= 0:
        return "singular", (
            f"decoupling matrix Lg Lf h rank-deficient at t = "
            f"{row['t_first_decoupling_singular']:.4g} s (largest cond "
            f"{row['max_cond_decoupling']:.3g}): the outputs cannot be controlled there"
        )
    if row.get("t_first_off_domain", -1.0) >= 0:
        return "domain", (
            f"a contact left its surface's domain at t = {row['t_first_off_domain']:.4g} s: "
            f"keep the contacts on the surfaces (or give the surface a larger domain)"
        )
    over = {n: row[f"max_res_{n}"] / getattr(tol, n) for n in _NAMES}
    if max(over.values()) > 1:
        n = max(_NAMES, key=over.__getitem__)
        unit = f" {_UNITS[n]}" if _UNITS[n] else ""
        also = [m for m in _NAMES if m != n and over[m] > 1]
        more = f"; also over tolerance: {', '.join(also)}" if also else ""
        return "residual", (
            f"contact constraints violated: {n} ({_WHAT[n]}) reached "
            f"{row[f'max_res_{n}']:.3g}{unit} > {getattr(tol, n):g}{unit} (checks.{n}){more}"
        )
    if row.get("t_first_squeeze_lost", -1.0) >= 0:
        return "squeeze", (
            f"at t = {row['t_first_squeeze_lost']:.4g} s pushing the effectors towards each "
            f"other stopped pressing on a contact (least compression "
            f"{row['min_squeeze_compression']:.3g} per N of squeeze <= {SQUEEZE_MIN:g}): the "
            f"contacts rolled to where the law's squeeze cannot hold the object"
        )
    margin = min(row["min_cone_margin_1"], row["min_cone_margin_2"])
    if (
        margin < success["min_cone_margin"]
        or row["min_normal_force"] <= success["min_normal_force"]
    ):
        which = 1 if row["min_cone_margin_1"] <= row["min_cone_margin_2"] else 2
        when = (
            f", first negative at t = {row['t_first_slip']:.4g} s"
            if row["t_first_slip"] >= 0
            else ""
        )
        fn = row["min_normal_force"]
        tension = (
            " (a contact in tension: the effector pulls on the object, which a contact cannot do)"
            if fn < 0
            else (
                f" <= [success] min_normal_force {success['min_normal_force']:g} N"
                if fn <= success["min_normal_force"]
                else ""
            )
        )
        return "slip", (
            f"friction cone margin {margin:.4g} N at contact {which}{when}; least normal "
            f"force {fn:.4g} N{tension}"
        )
    for k, label in (
        ("final_position_error", "m"),
        ("final_angle_error", "rad"),
        ("final_contact_error", ""),
    ):
        if row[k] > success[f"max_{k}"]:
            return "off_target", f"{k} {row[k]:.4g} {label} > {success[f'max_{k}']:g}"
    return "ok", ""


def _bins(values: np.ndarray, grid: bool, n: int = 5) -> list[tuple[float, float, np.ndarray]]:
    if grid or np.unique(values).size <= n:
        return [(v, v, values == v) for v in np.unique(values)]
    edges = np.quantile(values, np.linspace(0, 1, n + 1))
    out = []
    for i in range(n):
        lo, hi = edges[i], edges[i + 1]
        sel = (values >= lo) & ((values < hi) if i < n - 1 else (values <= hi))
        out.append((float(lo), float(hi), sel))
    return out


def rerun_command(spec: SweepSpec, out: Path, index: int) -> str:
    src = spec.source if spec.source not in ("", "<dict>") else "SWEEP.toml"
    return shlex.join(
        ["casroll", "sweep", src, *spec.rerun_args, "--out", str(out), "--run", str(index)]
    )


def summarize(spec: SweepSpec, rows: list[dict], out: Path) -> dict:
    """Success rate (Wilson 95 %), counts by status, rates per parameter bin, margin
    quantiles and the worst runs with their parameters and re-run commands."""
    n = len(rows)
    ok = sum(bool(r["success"]) for r in rows)
    status: dict[str, int] = {}
    for r in rows:
        status[r["status"]] = status.get(r["status"], 0) + 1
    by_param = {}
    for d in spec.parameters:
        vals = np.array([r[d.name] for r in rows], float)
        succ = np.array([bool(r["success"]) for r in rows])
        bins = []
        for lo, hi, sel in _bins(vals, d.dist in ("grid", "choice")):
            k, m = int(succ[sel].sum()), int(sel.sum())
            lo_ci, hi_ci = wilson(k, m)
            bins.append(
                {
                    "low": lo,
                    "high": hi,
                    "runs": m,
                    "successes": k,
                    "rate": k / m if m else math.nan,
                    "ci95": [lo_ci, hi_ci],
                }
            )
        by_param[d.name] = bins
    margins = np.array([min(r["min_cone_margin_1"], r["min_cone_margin_2"]) for r in rows], float)
    fin = margins[np.isfinite(margins)]
    q = (
        dict(zip(("p5", "p50", "p95"), np.quantile(fin, [0.05, 0.5, 0.95]).tolist(), strict=True))
        if fin.size
        else {}
    )
    order = sorted(
        (r for r in rows if r["status"] != "error"),
        key=lambda r: min(r["min_cone_margin_1"], r["min_cone_margin_2"]),
    )
    errors = [r for r in rows if r["status"] == "error"]
    k = spec.report["worst"]
    varied = list(spec.varied)

    def case(r):
        return {
            "index": r["index"],
            "status": r["status"],
            "min_cone_margin": min(r["min_cone_margin_1"], r["min_cone_margin_2"]),
            "message": r["message"],
            "parameters": {p: r[p] for p in varied},
            "rerun": rerun_command(spec, out, r["index"]),
        }

    return {
        "runs": n,
        "successes": ok,
        "success_rate": ok / n if n else math.nan,
        "success_ci95_wilson": list(wilson(ok, n)),
        "status_counts": status,
        "by_parameter": by_param,
        "min_cone_margin_quantiles_N": q,
        "worst": [case(r) for r in order[:k]],
        "errors": [case(r) for r in errors[:k]],
        "task": spec.task,
        "controller": spec.controller,
        "seed": spec.seed,
        "hash": spec.hash(),
    }


def summary_text(summary: dict) -> str:
    lo, hi = summary["success_ci95_wilson"]
    lines = [
        f"sweep {summary['hash']}: {summary['task']}, {summary['runs']} runs, seed "
        f"{summary['seed']}",
        f"success {summary['successes']}/{summary['runs']} = {100 * summary['success_rate']:.1f} %"
        f"  (95 % Wilson interval {100 * lo:.1f} - {100 * hi:.1f} %)",
        "status: " + ", ".join(f"{k} {v}" for k, v in sorted(summary["status_counts"].items())),
    ]
    for name, bins in summary["by_parameter"].items():
        lines.append(f"{name} [{PARAMETERS[name].unit}]:")
        for b in bins:
            rng = f"{b['low']:.4g}" if b["low"] == b["high"] else f"{b['low']:.4g}..{b['high']:.4g}"
            lines.append(
                f"  {rng:>20s}: {b['successes']:4d}/{b['runs']:<4d} "
                f"{100 * b['rate']:5.1f} % [{100 * b['ci95'][0]:.1f}, {100 * b['ci95'][1]:.1f}]"
            )
    for title, cases in (
        ("worst cases (least cone margin)", summary["worst"]),
        ("runs that raised", summary["errors"]),
    ):
        if cases:
            lines.append(title + ":")
            for c in cases:
                par = ", ".join(f"{k}={v:.4g}" for k, v in c["parameters"].items())
                lines.append(
                    f"  #{c['index']} {c['status']} margin {c['min_cone_margin']:.4g}"
                    f" N ({par}) {c['message']}"
                )
                lines.append(f"     re-run: {c['rerun']}")
    return "\n".join(lines)


def write_figures(spec: SweepSpec, rows: list[dict], out: Path) -> list[Path]:
    """Success map over two parameters, margin histogram, success rate per parameter."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from casroll.sim.simulator import atomic_write

    files = []

    def save(fig, name):
        path = out / name
        atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
        plt.close(fig)
        files.append(path)

    succ = np.array([bool(r["success"]) for r in rows])
    status = np.array([r["status"] for r in rows])
    pair = spec.report["map"] or list(spec.varied[:2])
    colors = {
        "ok": "tab:green",
        "slip": "tab:red",
        "singular": "tab:purple",
        "diverged": "k",
        "error": "tab:orange",
        "residual": "tab:brown",
        "domain": "tab:olive",
        "squeeze": "tab:pink",
        "off_target": "tab:blue",
    }
    if len(pair) == 2:
        a, b = pair
        fig, ax = plt.subplots(figsize=(6, 5))
        for s in sorted(set(status)):
            sel = status == s
            ax.scatter(
                [r[a] for r, m in zip(rows, sel, strict=True) if m],
                [r[b] for r, m in zip(rows, sel, strict=True) if m],
                c=colors.get(s, "gray"),
                marker="o" if s == "ok" else "x",
                s=18,
                label=f"{s} ({int(sel.sum())})",
            )
        ax.set_xlabel(f"{a} [{PARAMETERS[a].unit}]")
        ax.set_ylabel(f"{b} [{PARAMETERS[b].unit}]")
        ax.set_title(f"success map ({int(succ.sum())}/{len(rows)} succeed)")
        ax.legend(fontsize=8)
        fig.tight_layout()
        save(fig, f"map_{a}_{b}.png")
    m1 = np.array([r["min_cone_margin_1"] for r in rows], float)
    m2 = np.array([r["min_cone_margin_2"] for r in rows], float)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, m, label in ((axes[0], m1, "contact 1"), (axes[1], m2, "contact 2")):
        fin = np.isfinite(m)
        if fin.any():
            bins = np.histogram_bin_edges(m[fin], bins=30)
            ax.hist(
                [m[fin & succ], m[fin & ~succ]],
                bins=bins,
                stacked=True,
                color=["tab:green", "tab:red"],
                label=["success", "failure"],
            )
        ax.axvline(spec.success["min_cone_margin"], color="k", ls="--", lw=0.8)
        ax.set_xlabel(f"least cone margin mu fn - |Ft|, {label} [N]")
        ax.legend(fontsize=8)
    axes[0].set_ylabel("runs")
    fig.tight_layout()
    save(fig, "margins.png")
    if spec.varied:
        summary = summarize(spec, rows, out)["by_parameter"]
        k = len(summary)
        fig, axes = plt.subplots(1, k, figsize=(4 * k, 3.5), squeeze=False)
        for ax, (name, bins) in zip(axes[0], summary.items(), strict=True):
            x = [0.5 * (b["low"] + b["high"]) for b in bins]
            y = [b["rate"] for b in bins]
            err = [
                [b["rate"] - b["ci95"][0] for b in bins],
                [b["ci95"][1] - b["rate"] for b in bins],
            ]
            ax.errorbar(x, y, yerr=np.clip(err, 0.0, None), fmt="o-", capsize=3)
            ax.set_ylim(-0.05, 1.05)
            ax.set_xlabel(f"{name} [{PARAMETERS[name].unit}]")
            ax.set_ylabel("success rate (95 % Wilson)")
        fig.tight_layout()
        save(fig, "success_by_parameter.png")
    return files
