"""A sweep's results folder: finished runs kept on disk atomically, resumable.

Layout::

    sweep.json          the sweep's identity (spec, configuration, hash) -- written first
    parts/part-*.json   finished runs, one file per completed task, each written to a
                        temporary file, fsynced and renamed (never half a file)
    runs.csv            the table, one row per run (written when the sweep completes)

A folder holding another sweep (different hash) is refused; one holding the same sweep is
resumed: its finished runs are kept and only the missing ones run.
"""

from __future__ import annotations

import csv
import io
import json
import math
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from casroll.sim.simulator import atomic_write
from casroll.sweep.spec import SweepError, SweepSpec

__all__ = ["Store", "read_table", "write_table"]


def _dump(obj) -> str:
    return json.dumps(obj, sort_keys=True, indent=1, allow_nan=True, default=str)


@dataclass
class Store:
    """The results folder of one sweep."""

    root: Path
    spec: SweepSpec
    rows: dict[int, dict] = field(default_factory=dict)

    @property
    def parts(self) -> Path:
        return self.root / "parts"

    def open(self) -> Store:
        """Create the folder or resume it; raises :class:`SweepError` for another sweep."""
        root = self.root
        ident = {"hash": self.spec.hash(), **self.spec.identity()}
        meta = root / "sweep.json"
        if meta.is_file():
            try:
                old = json.loads(meta.read_text())
            except json.JSONDecodeError:
                old = {}
            if old.get("hash") != ident["hash"]:
                raise SweepError(
                    f"{root} holds results of another sweep (hash {old.get('hash')} != "
                    f"{ident['hash']}): choose another --out folder, or delete it"
                )
        else:
            try:
                root.mkdir(parents=True, exist_ok=True)
                atomic_write(meta, lambda tmp: Path(tmp).write_text(_dump(ident) + "\n"))
            except OSError as err:
                raise SweepError(
                    f"cannot write to the results folder {root}: {err.strerror or err}. "
                    f"Choose another with --out DIR."
                ) from None
        self.parts.mkdir(exist_ok=True)
        for p in sorted(self.parts.glob("part-*.json")):
            data = json.loads(p.read_text())
            if data.get("hash") == ident["hash"]:
                for row in data["rows"]:
                    self.rows[int(row["index"])] = row
        return self

    def pending(self, indices) -> list[int]:
        return [i for i in indices if i not in self.rows]

    def add(self, rows: list[dict]) -> None:
        """Keep finished runs: one atomic file, then in memory."""
        if not rows:
            return
        first = min(int(r["index"]) for r in rows)
        path = self.parts / f"part-{first:07d}-{uuid.uuid4().hex[:8]}.json"
        body = _dump({"hash": self.spec.hash(), "rows": rows})
        atomic_write(path, lambda tmp: Path(tmp).write_text(body + "\n"))
        for r in rows:
            self.rows[int(r["index"])] = r

    def table(self) -> list[dict]:
        return [self.rows[i] for i in sorted(self.rows)]


def _cell(v) -> str:
    if isinstance(v, bool):
        return "True" if v else "False"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else repr(v))
    return "" if v is None else str(v)


def write_table(path: Path, rows: list[dict], columns: list[str]) -> Path:
    """The table as CSV (floats with 17 significant digits: they read back exactly)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_cell(r.get(c)) for c in columns])
    text = buf.getvalue()
    atomic_write(Path(path), lambda tmp: Path(tmp).write_text(text))
    return Path(path)


def read_table(path: Path) -> list[dict]:
    """Rows of a ``runs.csv`` with numbers and booleans parsed (no pandas needed)."""

    def parse(s: str):
        if s in ("True", "False"):
            return s == "True"
        try:
            return int(s) if s.lstrip("-").isdigit() else float(s)
        except ValueError:
            return s

    with open(path, newline="") as fh:
        return [{k: parse(v) for k, v in row.items()} for row in csv.DictReader(fh)]
