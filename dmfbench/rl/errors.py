"""The learning's own failures, importable without torch (the CLI's exit statuses read them)."""

from __future__ import annotations


class TrainingDiverged(RuntimeError):
    """NaN or inf appeared in training; the message gives the env step."""


class LearnerUnsupported(ValueError):
    """A learner has no implementation of something the model holds (a module type, an
    optimiser setting): ``learner=auto`` then takes the next learner in its order, an explicit
    learner fails with this message."""
