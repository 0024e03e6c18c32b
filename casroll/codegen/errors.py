"""The errors of code generation, compiling and loading (one line each: what and what to do)."""

from __future__ import annotations

__all__ = ["CodegenError", "CompilerError", "OutputDirError"]


class CodegenError(RuntimeError):
    """Code generation, compilation or loading failed; the message says why and what to do."""


class CompilerError(CodegenError):
    """The C compiler is missing or failed."""


class OutputDirError(CodegenError, PermissionError):
    """The output directory cannot be written."""
