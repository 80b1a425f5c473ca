"""Errors that the CLI turns into one clear message (no traceback)."""

from __future__ import annotations


class LiftbenchError(Exception):
    """Base of the benchmark layer's user-facing errors."""


class SuiteError(LiftbenchError, ValueError):
    """A suite file or run option that cannot be used; the message names the file and field."""
