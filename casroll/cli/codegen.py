"""The code-generation jobs of the front end: ``casroll codegen``, ``casroll bench`` and
``python -m casroll.codegen`` (the library, :mod:`casroll.codegen`, never imports this)."""

from __future__ import annotations

import argparse
import contextlib
import logging
import time
from pathlib import Path

from casroll import codegen
from casroll.cli.jobs import law_params, make_task
from casroll.control.law import OUTPUT_I, Tracker
from casroll.scenario.config import ConfigError, build_system
from casroll.sim.simulator import reference_layout

__all__ = [
    "bench_rows",
    "bench_table",
    "codegen_flags",
    "codegen_job",
    "codegen_lines",
    "format_bench",
    "main",
]

log = logging.getLogger("casroll.codegen")


def _cfg_tracker(cfg: dict) -> tuple[Tracker, float, int]:
    s = cfg["simulate"]
    dt = float(s["dt"])
    return Tracker(build_system(cfg), OUTPUT_I, lean=True), dt, int(round(s["T"] / dt))


def codegen_flags(cfg: dict) -> str | None:
    """The config's ``codegen.flags``: ``""`` (the default) means the library's documented
    per-group defaults (:data:`casroll.codegen.DEFAULT_FLAGS`), anything else is used for
    every source group. Returned as ``None`` for the defaults."""
    flags = str(cfg.get("codegen", {}).get("flags", "")).strip()
    return flags or None


def codegen_job(cfg: dict, out: Path | None = None, steps=None) -> dict:
    """The ``casroll codegen`` job: build the configured model's controller.

    Without ``out`` the default model goes to the repository's ``generated/paper_outI``
    (a source checkout; the per-user cache for an installed casroll) and any other model
    to the per-user cache (``casroll.codegen.model_dir``), never the cwd. Returns the
    facts of the build (library, sources, hash, cache hit, the flags actually used,
    timings).
    """
    tracker, dt, n = _cfg_tracker(cfg)
    flags = codegen_flags(cfg)
    ctx = steps("code generation") if steps is not None else contextlib.nullcontext()
    try:
        with ctx:
            cm = codegen.build(tracker, out, dt, n, flags=flags)
    except codegen.OutputDirError as err:
        raise ConfigError(str(err)) from None
    return {
        "model": cm.model,
        "library": str(cm.library),
        "sources": str(cm.out_dir),
        "hash": cm.manifest["hash"],
        "cache_hit": cm.cache_hit,
        "flags": cm.build.get("flags"),
        **cm.timings,
    }


def codegen_lines(info: dict) -> list[str]:
    """The facts of a build (:func:`codegen_job`'s dict) as readable lines for the log.

    One line per fact, numbers as plain numbers (seconds with two decimals), the flags
    one source group per entry::

        paper_outI: library /.../libpaper_outI_2596ba06f4c1b577.so (cache hit)
          sources  /.../generated/paper_outI
          hash     3e85b75d99d7b2ec...
          flags    control: -O2 ..., dynamics: -O0, forces: -O0
          times    generate 0.45 s, compile 0.01 s
    """
    state = "cache hit" if info.get("cache_hit") else "compiled now"
    lines = [f"{info.get('model', '?')}: library {info.get('library', '?')} ({state})"]
    if info.get("sources"):
        lines.append(f"  sources  {info['sources']}")
    if info.get("hash"):
        lines.append(f"  hash     {info['hash']}")
    flags = info.get("flags")
    if isinstance(flags, dict):
        flags = ", ".join(f"{group}: {f}" for group, f in flags.items())
    lines.append(f"  flags    {flags if flags else 'the defaults'}")
    times = [
        f"{k.removesuffix('_s')} {float(v):.2f} s"
        for k, v in info.items()
        if k.endswith("_s") and isinstance(v, (int, float))
    ]
    if times:
        lines.append(f"  times    {', '.join(times)}")
    return lines


def _time_per_call(fn, n: int) -> float:
    fn()
    tic = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - tic) / n


def bench_table(cfg: dict, steps=None) -> str:
    """A quick timing table of the law's call paths (``casroll bench``)."""
    return format_bench(bench_rows(cfg, steps))


def format_bench(rows: list[tuple[str, float]]) -> str:
    """The table of :func:`bench_rows` (microseconds per call)."""
    lines = [f"{'control law path':28s} {'us/call':>10s}"]
    lines += [f"{name:28s} {1e6 * t:10.2f}" for name, t in rows]
    return "\n".join(lines)


def bench_rows(cfg: dict, steps=None) -> list[tuple[str, float]]:
    """``(path, seconds per call)`` of the law's call paths, measured."""
    info = codegen_job(cfg, None, steps)
    tracker = _cfg_tracker(cfg)[0]
    cm = codegen.load(info["sources"], flags=codegen_flags(cfg))
    task = make_task(tracker.system, "centering", cfg)
    r = task.reference.sample([0.0])[:, 0]
    iy, iyd, iydd = reference_layout(tracker.layout)
    args = [task.x0, r[iy], r[iyd], r[iydd], law_params(cfg, tracker)]
    ref = Tracker(tracker.system, OUTPUT_I, lean=False)
    ext, d = cm.external("law"), cm.fast("law")
    for buf, a in zip(d.in_np, args, strict=True):
        buf[:] = a
    rows = [
        ("SX VM, reference law", _time_per_call(lambda: ref.law(*args), 200)),
        ("SX VM, lean law", _time_per_call(lambda: tracker.law(*args), 500)),
        ("casadi.external", _time_per_call(lambda: ext(*args), 2000)),
        ("buffer() call", _time_per_call(d.call, 20000)),
    ]
    return rows


def main(argv: list[str] | None = None) -> int:
    """``python -m casroll.codegen``: regenerate (and compile) the default model."""
    ap = argparse.ArgumentParser(prog="python -m casroll.codegen", description=main.__doc__)
    ap.add_argument("--out", help="output directory (default: the repository's generated/)")
    ap.add_argument("--no-compile", action="store_true", help="only write the sources")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        if args.no_compile:
            gen = codegen.generate(out_dir=args.out)
            log.info("sources in %s (hash %s)", gen.out_dir, gen.manifest["hash"][:12])
        else:
            cm = codegen.build(out_dir=args.out)
            log.info("library %s", cm.library)
    except codegen.CodegenError as err:
        log.error("%s", err)
        return 1
    except KeyboardInterrupt:
        log.error("interrupted")
        return 130
    return 0
