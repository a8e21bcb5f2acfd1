"""The wizard's run (on its device thread): :func:`angvel.instrument.validate.run.run_validation`
itself, reporting each run and stoppable between runs. The wizard adds no science: its
numbers are those of ``angvel validate``.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from angvel.instrument.errors import AngvelError
from angvel.instrument.sim.scene import Scene
from angvel.instrument.validate.grid import ValidationGrid
from angvel.instrument.validate.run import (
    PAPER_THRESHOLD,
    RunResult,
    ValidationInputError,
    ValidationResult,
    ValidationSettings,
    run_validation,
)


class _Cancelled(Exception):
    """Raised from run_validation's progress callback to stop after the run just made."""


@dataclass(frozen=True, eq=False)
class RunOutcome:
    """What a wizard run gave: the full ``result`` (None when cancelled or failed), the runs
    made, how many were planned, whether it was cancelled, and the error text if it failed."""

    result: ValidationResult | None
    runs: tuple[RunResult, ...]
    n_planned: int
    cancelled: bool = False
    error: str = ""
    threshold: float = PAPER_THRESHOLD

    @property
    def correlations(self) -> np.ndarray:
        """Eq. 2 of every run made."""
        return np.array([r.correlation for r in self.runs])

    @property
    def complete(self) -> bool:
        """True if every planned run was made."""
        return self.result is not None


@dataclass
class CancelToken:
    """Set from the GUI thread, read by the run between runs."""

    event: threading.Event = field(default_factory=threading.Event)

    def cancel(self) -> None:
        """Ask the run to stop after the run in progress."""
        self.event.set()

    @property
    def cancelled(self) -> bool:
        """True once cancel() was called."""
        return self.event.is_set()


def run_cancellable(rig: Any, grid: ValidationGrid, scene: Scene, settings: ValidationSettings,
                    token: CancelToken, on_run: Callable[[int, int, RunResult], None]) -> RunOutcome:
    """:func:`angvel.instrument.validate.run.run_validation` itself, stopped after the current run
    once ``token`` is cancelled; ``on_run(i, n, result)`` after each run (worker thread).

    A device error ends the run with the error in the outcome (the runs made so far kept);
    bad input raises ValidationInputError before any device call, as run_validation does.
    """
    runs: list[RunResult] = []

    def progress(i: int, n: int, result: RunResult) -> None:
        runs.append(result)
        on_run(i, n, result)
        if token.cancelled and i + 1 < n:
            raise _Cancelled

    n = len(grid)
    try:
        result = run_validation(rig, grid, scene, settings, progress)
    except _Cancelled:
        return RunOutcome(None, tuple(runs), n, cancelled=True, threshold=settings.threshold)
    except ValidationInputError:
        raise
    except AngvelError as exc:
        return RunOutcome(None, tuple(runs), n, error=str(exc), threshold=settings.threshold)
    return RunOutcome(result, result.runs, n, threshold=settings.threshold)
