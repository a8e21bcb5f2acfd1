"""The results bus: each subscriber's full policy (block and alarm, keep latest, drop) and
leaving / ending without stalling the publisher."""

from __future__ import annotations

import threading
import time

import pytest

from angvel.instrument.acquire.bus import FullPolicy, ResultsBus
from angvel.instrument.acquire.errors import StateError
from angvel.instrument.errors import ParameterError


pytestmark = pytest.mark.usefixtures("no_leaked_threads")


def test_block_policy_waits_raises_alarms_and_loses_nothing():
    bus = ResultsBus()
    alarms = []
    sub = bus.subscribe("recorder", 3, FullPolicy.BLOCK, alarm_after_s=0.05, on_alarm=lambda s, w: alarms.append(w))
    done = threading.Event()

    def publish():
        for i in range(10):
            bus.publish(i)
        done.set()

    t = threading.Thread(target=publish)
    t.start()
    assert not done.wait(0.3)  # the queue is full: the publisher waits ...
    assert sub.stats.alarms >= 2 and len(alarms) == sub.stats.alarms  # ... and raises alarms
    got = []
    while len(got) < 10:
        m = sub.get(5.0)
        assert m is not None
        got.append(m)
    t.join(5.0)
    assert got == list(range(10)) and sub.stats.dropped == 0 and sub.stats.blocked_s > 0.2


def test_latest_policy_keeps_the_newest():
    bus = ResultsBus()
    display = bus.subscribe("display", 4, FullPolicy.LATEST)
    for i in range(10):
        bus.publish(i)
    assert display.drain() == [6, 7, 8, 9]
    assert display.stats.dropped == 6


def test_drop_policy_drops_new_messages_and_counts_them():
    bus = ResultsBus()
    log = bus.subscribe("log", 4, FullPolicy.DROP)
    for i in range(10):
        bus.publish(i)
    assert log.drain() == [0, 1, 2, 3]
    assert log.stats.dropped == 6


def test_each_subscriber_gets_every_message_by_its_own_policy():
    bus = ResultsBus()
    a = bus.subscribe("a", 100, "block")
    b = bus.subscribe("b", 2, "latest")
    for i in range(5):
        bus.publish(i)
    assert a.drain() == [0, 1, 2, 3, 4] and b.drain() == [3, 4]


def test_a_subscriber_that_leaves_releases_a_blocked_publisher():
    bus = ResultsBus()
    sub = bus.subscribe("recorder", 1, FullPolicy.BLOCK, alarm_after_s=0.05)
    bus.publish(0)
    t = threading.Thread(target=bus.publish, args=(1,))
    t.start()
    time.sleep(0.1)
    assert t.is_alive()
    sub.close()
    t.join(5.0)
    assert not t.is_alive()
    bus.publish(2)  # never waits on a closed subscription
    assert sub.exhausted and sub.get(0.01) is None


def test_end_drains_then_exhausts():
    bus = ResultsBus()
    sub = bus.subscribe("s", 10, FullPolicy.BLOCK)
    bus.publish("x")
    bus.end()
    assert not sub.exhausted
    assert sub.get(1.0) == "x"
    assert sub.exhausted
    t0 = time.monotonic()
    assert sub.get(10.0) is None and time.monotonic() - t0 < 1.0  # no wait once exhausted
    with pytest.raises(StateError):
        bus.publish("y")
    with pytest.raises(StateError):
        bus.subscribe("late", 1, FullPolicy.DROP)


def test_bad_subscriptions_are_refused():
    bus = ResultsBus()
    with pytest.raises(ParameterError, match="policy"):
        bus.subscribe("x", 1, "forever")
    with pytest.raises(ParameterError, match="capacity"):
        bus.subscribe("x", 0, FullPolicy.DROP)


def test_subscribers_that_leave_are_forgotten():
    bus = ResultsBus()
    keep = bus.subscribe("recorder", 8, FullPolicy.BLOCK)
    for k in range(1000):  # a display that subscribes anew after every reconnect
        bus.subscribe(f"display {k}", 4, FullPolicy.LATEST).close()
        bus.publish(k)
        keep.get(0.1)
    assert bus.subscriptions == [keep]
    assert keep.stats.queued == 1000
