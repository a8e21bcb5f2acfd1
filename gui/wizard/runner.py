"""The wizard's run (on its device thread): :func:`angvel.instrument.validate.run.run_validation`
itself, reporting each run and stoppable between runs. The wizard adds no science: its
numbers are those of ``angvel validate``.

A run that is stopped or fails part-way keeps what a report of the partial grid needs: the
runs made, the rig's description and the hologram shown (:attr:`RunOutcome.partial`, a
:class:`~angvel.instrument.validate.run.ValidationResult` of the runs made over the whole grid).
"""

from __future__ import annotations

import threading
import time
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
    made, how many were planned, whether it was cancelled, the error text if it failed, and
    ``partial``: the runs made as a ValidationResult over the whole grid (with the rig's
    description and the hologram shown; None when no run was made or the run is complete)."""

    result: ValidationResult | None
    runs: tuple[RunResult, ...]
    n_planned: int
    cancelled: bool = False
    error: str = ""
    threshold: float = PAPER_THRESHOLD
    partial: ValidationResult | None = None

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


class _ObservedRig:
    """The rig as run_validation sees it, remembering the hologram it showed (for the report
    of a partial grid); everything else is the rig's own."""

    def __init__(self, rig: Any) -> None:
        self._rig = rig
        self.hologram: Any = None

    def __getattr__(self, name: str) -> Any:
        return getattr(self._rig, name)

    @property
    def panel(self) -> Any:
        """The rig's SLM panel."""
        return self._rig.panel

    def show_hologram(self, hologram: Any) -> None:
        """Show it on the rig and remember it."""
        self._rig.show_hologram(hologram)
        self.hologram = hologram


def partial_result(rig: Any, grid: ValidationGrid, runs: tuple[RunResult, ...], settings: ValidationSettings,
                   hologram: Any, elapsed_s: float) -> ValidationResult | None:
    """The runs made of ``grid`` as a ValidationResult (None if there are none): the rig's
    description (read from ``rig``, on its thread) and the hologram shown."""
    if not runs:
        return None
    try:
        described = rig.describe()
    except (AngvelError, OSError) as exc:  # a rig that failed may not answer: the report says so
        described = {"rig": str(getattr(rig, "name", type(rig).__name__)), "describe_error": str(exc)}
    return ValidationResult(grid, runs, settings.threshold, settings, described,
                            {} if hologram is None else {k: str(v) for k, v in hologram.describe().items()},
                            elapsed_s)


def run_cancellable(rig: Any, grid: ValidationGrid, scene: Scene, settings: ValidationSettings,
                    token: CancelToken, on_run: Callable[[int, int, RunResult], None]) -> RunOutcome:
    """:func:`angvel.instrument.validate.run.run_validation` itself, stopped after the current run
    once ``token`` is cancelled; ``on_run(i, n, result)`` after each run (worker thread).

    A device error ends the run with the error in the outcome (the runs made so far kept);
    bad input raises ValidationInputError before any device call, as run_validation does. A
    stopped or failed run carries :attr:`RunOutcome.partial`.
    """
    runs: list[RunResult] = []
    observed = _ObservedRig(rig)
    start = time.perf_counter()

    def progress(i: int, n: int, result: RunResult) -> None:
        runs.append(result)
        on_run(i, n, result)
        if token.cancelled and i + 1 < n:
            raise _Cancelled

    def partial() -> ValidationResult | None:
        return partial_result(rig, grid, tuple(runs), settings, observed.hologram, time.perf_counter() - start)

    n = len(grid)
    try:
        result = run_validation(observed, grid, scene, settings, progress)
    except _Cancelled:
        return RunOutcome(None, tuple(runs), n, cancelled=True, threshold=settings.threshold, partial=partial())
    except ValidationInputError:
        raise
    except (AngvelError, OSError) as exc:  # a device's failure: the runs made are kept
        text = str(exc) if isinstance(exc, AngvelError) else f"{type(exc).__name__}: {exc}"
        return RunOutcome(None, tuple(runs), n, error=text, threshold=settings.threshold, partial=partial())
    return RunOutcome(result, result.runs, n, threshold=settings.threshold)
