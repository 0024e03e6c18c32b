"""The one TOML reader and validator of casroll's input files (run configurations, sweeps).

Both the run configuration (:func:`casroll.scenario.config.load_config`) and the sweep spec
(:func:`casroll.sweep.spec.load_sweep`) read their file, parse ``--set`` overrides and check
their values here, so a file gets the same messages for the same fault whichever command
reads it:

* :func:`read_toml` -- a file to a dict; a missing file, a folder, text that is not UTF-8, an
  unreadable file or invalid TOML is a one-line error naming the file;
* :func:`parse_override` -- ``section.key=value`` (nested keys allowed) to keys and a TOML value
  (a bare word is a string);
* :func:`like` -- a value of the same type as a default (bool, int, float, str, list of numbers),
  finite, numbers converted to float where the default is a float;
* :func:`number` and :func:`integer` -- a finite number, an integer with a lower bound;
* :func:`known_keys` -- the keys of a table among those allowed.

Every check raises the error class it is given (a :class:`~casroll.base.errors.ConfigError` by
default, :class:`~casroll.sweep.spec.SweepError` for sweeps), whose message starts with where
the value came from.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from casroll.base.errors import ConfigError

__all__ = ["integer", "known_keys", "like", "number", "parse_override", "read_toml"]


def read_toml(path: str | Path, what: str = "config file", error: type = ConfigError) -> dict:
    """The tables of the TOML file ``path`` (``what`` names it in messages)."""
    p = Path(path)
    try:
        return tomllib.loads(p.read_text(encoding="utf-8-sig"))  # a BOM is harmless
    except FileNotFoundError:
        raise error(f"{what} {p} does not exist") from None
    except IsADirectoryError:
        raise error(f"{what} {p} is a folder, not a TOML file") from None
    except UnicodeDecodeError as err:
        raise error(
            f"{what} {p} is not UTF-8 text (byte {err.start}): TOML files are UTF-8"
        ) from None
    except OSError as err:
        raise error(f"cannot read {what} {p}: {err.strerror or err}") from None
    except tomllib.TOMLDecodeError as err:
        raise error(f"{what} {p} is not valid TOML: {err}") from None


def parse_override(
    text: str, example: str = "control.mu=0.6", error: type = ConfigError
) -> tuple[list[str], Any]:
    """``section.key=value`` -> ``(["section", "key"], value)``; the value is read as TOML
    (``0.6``, ``true``, ``[1, 2]``, ``"text"``), a bare word as a string."""
    lhs, eq, rhs = text.partition("=")
    keys = [k.strip() for k in lhs.split(".")]
    if not eq or len(keys) < 2 or not all(keys) or not rhs.strip():
        raise error(f"override {text!r}: use section.key=value, e.g. {example}")
    try:
        value = tomllib.loads(f"v = {rhs.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = rhs.strip()  # a bare word is a string
    return keys, value


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def like(where: str, default: Any, value: Any, error: type = ConfigError) -> Any:
    """``value`` checked to be of ``default``'s kind (and finite); returned converted."""
    if isinstance(default, bool):
        ok = isinstance(value, bool)
    elif isinstance(default, int):
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif isinstance(default, float):
        ok = _is_number(value)
        if ok:
            value = float(value)
            ok = math.isfinite(value)
    elif isinstance(default, str):
        ok = isinstance(value, str)
    elif isinstance(default, list):
        ok = isinstance(value, list) and all(_is_number(v) for v in value)
        if ok:
            value = [float(v) for v in value]
            bad = [v for v in value if not math.isfinite(v)]
            if bad:
                raise error(
                    f"{where}: every entry must be a finite number, got {bad[0]} in {value}"
                )
    else:  # pragma: no cover - all defaults are of the types above
        ok = True
    if not ok:
        raise error(
            f"{where}: expected a value like {default!r} ({type(default).__name__}), got {value!r}"
        )
    return value


def number(where: str, value: Any, error: type = ConfigError) -> float:
    """A finite number (not a bool), as float."""
    if not _is_number(value) or not math.isfinite(value):
        raise error(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def integer(where: str, value: Any, low: int, error: type = ConfigError) -> int:
    """An integer (not a bool) of at least ``low``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise error(f"{where}: expected an integer >= {low}, got {value!r}")
    return int(value)


def known_keys(
    where: str,
    table: dict,
    allowed: Iterable[str],
    error: type = ConfigError,
    prefix: str = "",
    kind: str = "key",
    suffix: str = "",
) -> None:
    """Every key of ``table`` is in ``allowed``; the message names the bad ones (with
    ``prefix``, e.g. ``"control."``) and the valid ones (``kind``: key, section, ...)."""
    allowed = tuple(allowed)
    bad = [k for k in table if k not in allowed]
    if bad:
        keys = ", ".join(f"{prefix}{k}{suffix}" for k in bad)
        raise error(f"{where}: unknown {kind} {keys}; valid {kind}s: {', '.join(allowed)}")
