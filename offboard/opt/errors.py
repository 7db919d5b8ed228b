"""The optimiser's exception tree; each also mixes in the standard type a caller would expect."""

from __future__ import annotations


class OptimiseError(Exception):
    """Root of the optimiser's errors."""


class RunLogError(OptimiseError, ValueError):
    """``trials.jsonl`` cannot be read as a log of this run (a corrupt line other than a torn last one)."""


class ResumeError(OptimiseError, ValueError):
    """A run cannot be resumed as asked (nothing to resume, or settings that contradict the log)."""


class SchedulerError(OptimiseError, ConnectionError):
    """The Dask scheduler named with ``--scheduler`` cannot be reached or has no workers."""


class EvaluatorError(OptimiseError, ValueError):
    """An evaluator named as ``module:function`` cannot be imported or is not callable."""


class StudyError(OptimiseError, ValueError):
    """The settings of a run are invalid (an unknown terrain, objective or method, a bad budget)."""
