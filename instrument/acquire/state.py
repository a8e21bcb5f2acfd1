"""Explicit, thread-safe state machines for the live-path components.

Every long-lived component (DAQ source, processing worker, recorder, session) moves through
the same states::

    idle --start()--> starting --> running --stop()--> stopping --> stopped
      \\                  \\            \\                  \\
       +------------------+------------+------------------+--> failed

``stopped`` and ``failed`` are final: a component is used for one run, then a new one is
made. A move that the table does not allow raises :class:`StateError`, so a bug shows up
where it happens instead of as a stuck thread.
"""

from __future__ import annotations

import threading
from enum import StrEnum

from angvel.instrument.acquire.errors import StateError


class RunState(StrEnum):
    """Where a component is in its life (see the module docstring)."""

    IDLE = "idle"
    STARTING = "starting"
    RUNNING = "running"
    STOPPING = "stopping"
    STOPPED = "stopped"
    FAILED = "failed"


#: Allowed moves: state → states it may go to.
TRANSITIONS: dict[RunState, frozenset[RunState]] = {
    RunState.IDLE: frozenset({RunState.STARTING, RunState.FAILED, RunState.STOPPED}),
    RunState.STARTING: frozenset({RunState.RUNNING, RunState.STOPPING, RunState.FAILED}),
    RunState.RUNNING: frozenset({RunState.STOPPING, RunState.FAILED}),
    RunState.STOPPING: frozenset({RunState.STOPPED, RunState.FAILED}),
    RunState.STOPPED: frozenset(),
    RunState.FAILED: frozenset(),
}

#: States a component does not leave.
FINAL_STATES = frozenset({RunState.STOPPED, RunState.FAILED})


class StateMachine:
    """The state of one component, changed only along :data:`TRANSITIONS`.

    ``name`` appears in error messages. :meth:`wait_for` blocks (with a timeout) until the
    state is one of a set, so callers never poll.
    """

    def __init__(self, name: str) -> None:
        self.name = name
        self._state = RunState.IDLE
        self._cond = threading.Condition()

    @property
    def state(self) -> RunState:
        """The current state."""
        return self._state

    def move(self, new: RunState) -> RunState:
        """Go to ``new``; returns the previous state. Raises StateError for a move the table
        does not allow."""
        with self._cond:
            old = self._state
            if new not in TRANSITIONS[old]:
                raise StateError(f"{self.name}: cannot go from {old.value} to {new.value}")
            self._state = new
            self._cond.notify_all()
            return old

    def move_if(self, allowed_from: set[RunState] | frozenset[RunState], new: RunState) -> bool:
        """Go to ``new`` if the current state is in ``allowed_from``; True if it moved."""
        with self._cond:
            if self._state not in allowed_from or new not in TRANSITIONS[self._state]:
                return False
            self._state = new
            self._cond.notify_all()
            return True

    def require(self, allowed: set[RunState] | frozenset[RunState], action: str) -> None:
        """Raise StateError unless the current state is in ``allowed``."""
        state = self._state
        if state not in allowed:
            names = " or ".join(sorted(s.value for s in allowed))
            raise StateError(f"{self.name}: {action} needs state {names}, it is {state.value}")

    def wait_for(self, states: set[RunState] | frozenset[RunState], timeout_s: float) -> bool:
        """Block until the state is one of ``states`` or ``timeout_s`` (s) passed; True if reached."""
        with self._cond:
            return self._cond.wait_for(lambda: self._state in states, timeout_s)
