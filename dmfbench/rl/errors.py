"""The learning's own failures, importable without torch (the CLI's exit statuses read them)."""

from __future__ import annotations


class TrainingDiverged(RuntimeError):
    """NaN or inf appeared in training; the message gives the env step."""
