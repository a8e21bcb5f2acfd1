"""The results bus: the processing worker publishes, the recorder, the daemon and the GUI read.

Each subscriber has its own bounded queue and its own, explicit policy for a full queue
(INSTRUMENT_ANCHORS lesson 7):

- :attr:`FullPolicy.BLOCK` — the publisher waits for room and raises an *alarm* (logged,
  counted, passed to ``on_alarm``) every ``alarm_after_s`` it has to wait. Nothing is lost.
  The recorder subscribes like this: results are never dropped from a recording.
- :attr:`FullPolicy.LATEST` — the oldest queued message makes room for the new one (counted
  as dropped). A display wants the newest estimates, not a backlog.
- :attr:`FullPolicy.DROP` — the new message is dropped and counted (a best-effort logger).

A subscriber that leaves (:meth:`Subscription.close`) is never waited on again, so a
recorder that failed cannot stall processing, and is forgotten at the next publish (a GUI
that subscribes anew after each reconnect does not grow the subscriber list). :meth:`ResultsBus.end` marks the end of the
run: subscribers drain what is queued, then see :attr:`Subscription.exhausted`.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

from angvel.instrument.acquire.errors import StateError
from angvel.instrument.checks import integer, positive_float
from angvel.instrument.errors import ParameterError

log = logging.getLogger(__name__)


class FullPolicy(StrEnum):
    """What publishing does when a subscriber's queue is full (see the module docstring)."""

    BLOCK = "block"
    LATEST = "latest"
    DROP = "drop"


@dataclass
class SubscriptionStats:
    """Counters of one subscription: messages queued, dropped (LATEST/DROP), alarms raised
    while the publisher waited (BLOCK), time the publisher spent waiting (s), deepest queue."""

    queued: int = 0
    dropped: int = 0
    alarms: int = 0
    blocked_s: float = 0.0
    max_depth: int = 0


class Subscription:
    """One subscriber's bounded queue. Made by :meth:`ResultsBus.subscribe`; read it from one thread.

    name: for logs; capacity: messages held; policy: see :class:`FullPolicy`; alarm_after_s:
    BLOCK only, seconds of waiting per alarm; on_alarm: called (from the publisher's thread)
    with (subscription, seconds waited so far) at each alarm.
    """

    def __init__(
        self,
        name: str,
        capacity: int,
        policy: FullPolicy,
        alarm_after_s: float = 1.0,
        on_alarm: Callable[[Subscription, float], None] | None = None,
    ) -> None:
        cap = integer("capacity", capacity)
        if cap < 1:
            raise ParameterError(f"subscription {name!r}: capacity must be >= 1, got {capacity!r}")
        self.name = name
        self.capacity = cap
        self.policy = FullPolicy(policy)
        self.alarm_after_s = positive_float("alarm_after_s", alarm_after_s)
        self.on_alarm = on_alarm
        self.stats = SubscriptionStats()
        self._queue: deque[Any] = deque()
        self._cond = threading.Condition()
        self._closed = False  # the subscriber left
        self._ended = False  # the publisher will send nothing more

    @property
    def closed(self) -> bool:
        """True once the subscriber called :meth:`close`."""
        return self._closed

    @property
    def exhausted(self) -> bool:
        """True when the bus has ended and everything queued has been taken (or the
        subscriber left)."""
        with self._cond:
            return self._closed or (self._ended and not self._queue)

    def __len__(self) -> int:
        return len(self._queue)

    def get(self, timeout_s: float) -> Any | None:
        """The next message, waiting at most ``timeout_s`` seconds; None on timeout or when
        exhausted."""
        deadline = time.monotonic() + positive_float("timeout_s", timeout_s)
        with self._cond:
            while not self._queue:
                if self._closed or self._ended:
                    return None
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self._cond.wait(remaining)
            msg = self._queue.popleft()
            self._cond.notify_all()  # room for a blocked publisher
            return msg

    def drain(self, max_messages: int | None = None) -> list[Any]:
        """Everything queued now (at most ``max_messages``), without waiting."""
        with self._cond:
            n = len(self._queue) if max_messages is None else min(len(self._queue), max_messages)
            out = [self._queue.popleft() for _ in range(n)]
            if out:
                self._cond.notify_all()
            return out

    def close(self) -> None:
        """Leave the bus: queued messages are discarded and the publisher never waits on this
        subscription again. Idempotent."""
        with self._cond:
            self._closed = True
            self._queue.clear()
            self._cond.notify_all()

    # -- publisher side -------------------------------------------------------------------------

    def _end(self) -> None:
        with self._cond:
            self._ended = True
            self._cond.notify_all()

    def _offer(self, msg: Any) -> None:
        with self._cond:
            if self._closed:
                return
            if len(self._queue) >= self.capacity:
                if self.policy is FullPolicy.DROP:
                    self.stats.dropped += 1
                    return
                if self.policy is FullPolicy.LATEST:
                    self._queue.popleft()
                    self.stats.dropped += 1
                else:
                    self._wait_for_room()
                    if self._closed:
                        return
            self._queue.append(msg)
            self.stats.queued += 1
            self.stats.max_depth = max(self.stats.max_depth, len(self._queue))
            self._cond.notify_all()

    def _wait_for_room(self) -> None:
        t0 = time.monotonic()
        while len(self._queue) >= self.capacity and not self._closed:
            if self._cond.wait(self.alarm_after_s):
                continue
            if len(self._queue) < self.capacity or self._closed:
                break
            waited = time.monotonic() - t0
            self.stats.alarms += 1
            log.warning(
                "results bus: subscriber %r is full (%d messages) and has not taken one for %.1f s; "
                "the publisher waits (policy block)",
                self.name,
                self.capacity,
                waited,
            )
            if self.on_alarm is not None:
                self._cond.release()
                try:
                    self.on_alarm(self, waited)
                finally:
                    self._cond.acquire()
        self.stats.blocked_s += time.monotonic() - t0


class ResultsBus:
    """Fan-out of published messages to bounded, per-subscriber queues (see the module docstring).

    Thread-safe: subscribe and unsubscribe from any thread; publish from one thread (the
    processing worker's publisher).
    """

    def __init__(self) -> None:
        self._subs: list[Subscription] = []
        self._lock = threading.Lock()
        self._ended = False
        self.published = 0

    def subscribe(
        self,
        name: str,
        capacity: int,
        policy: FullPolicy | str,
        alarm_after_s: float = 1.0,
        on_alarm: Callable[[Subscription, float], None] | None = None,
    ) -> Subscription:
        """A new subscription that receives every message published from now on.

        Raises ParameterError for a bad capacity or policy, StateError after :meth:`end`.
        """
        try:
            pol = FullPolicy(policy)
        except ValueError:
            raise ParameterError(
                f"subscription {name!r}: unknown full policy {policy!r}; known: {', '.join(p.value for p in FullPolicy)}"
            ) from None
        sub = Subscription(name, capacity, pol, alarm_after_s, on_alarm)
        with self._lock:
            if self._ended:
                raise StateError(f"results bus: subscribe({name!r}) after the run ended")
            self._subs.append(sub)
        return sub

    def unsubscribe(self, sub: Subscription) -> None:
        """Remove ``sub`` (and close it). Idempotent."""
        sub.close()
        with self._lock:
            if sub in self._subs:
                self._subs.remove(sub)

    def publish(self, msg: Any) -> None:
        """Offer ``msg`` to every subscriber, each by its own policy (may block on a BLOCK
        subscriber with a full queue). Raises StateError after :meth:`end`."""
        with self._lock:
            if self._ended:
                raise StateError("results bus: publish after the run ended")
            subs = [s for s in self._subs if not s.closed]
            if len(subs) != len(self._subs):  # forget subscribers that left without unsubscribing
                self._subs = subs
        for sub in subs:
            sub._offer(msg)
        self.published += 1

    def end(self) -> None:
        """No more messages: every subscriber drains its queue and then is exhausted. Idempotent."""
        with self._lock:
            self._ended = True
            subs = list(self._subs)
        for sub in subs:
            sub._end()

    @property
    def subscriptions(self) -> list[Subscription]:
        """The current subscriptions (a copy)."""
        with self._lock:
            return list(self._subs)
