"""Errors of bad input that every layer may raise (the CLI maps them to exit status 2)."""

from __future__ import annotations

__all__ = ["ConfigError"]


class ConfigError(ValueError):
    """A configuration file or override is invalid."""
