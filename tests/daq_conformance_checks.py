"""The DAQ driver conformance checks that need a device, as plain functions of an opened-or-not
driver, so that the same checks run against the simulated devices (tests/test_daq_conformance.py)
and against a real rig (tests/test_hardware.py, ``pytest --hardware RIG.toml``)."""

from __future__ import annotations

import numpy as np
import pytest

from angvel.drivers.daq import DaqDriver, DaqState
from angvel.drivers.daq.errors import DaqStateError


def check_lifecycle(daq: DaqDriver, rate_hz: float = 100_000.0, range_v: float = 10.0, channel: int = 0) -> None:
    """The lifecycle contract on a closed driver ``daq``: identity and start refused while
    closed; open gives the identity and constraints that allow ``rate_hz`` (Hz) and ``range_v``
    (±V); read refused before start; configure on ``channel``; two start → two contiguous
    reads from sample 0 → stop runs; close twice. Leaves ``daq`` closed."""
    assert daq.state == DaqState.CLOSED
    with pytest.raises(DaqStateError):
        _ = daq.identity
    with pytest.raises(DaqStateError):
        daq.start()
    ident = daq.open()
    assert daq.state == DaqState.OPEN and ident == daq.identity and ident.model
    c = daq.constraints
    assert c.min_rate_hz <= rate_hz <= c.max_rate_hz and range_v in c.ranges_v
    with pytest.raises(DaqStateError):
        daq.read()
    cfg = daq.configure(rate_hz, range_v, channel)
    assert daq.state == DaqState.CONFIGURED and cfg == daq.config
    for _run in range(2):
        daq.start()
        assert daq.state == DaqState.RUNNING
        first = daq.read(timeout_s=5.0)
        assert first is not None and first.first_index == 0 and first.samples.dtype == np.float64
        second = daq.read(timeout_s=5.0)
        assert second is not None and second.first_index == first.stop_index
        daq.stop()
        assert daq.state == DaqState.CONFIGURED
    daq.close()
    daq.close()
    assert daq.state == DaqState.CLOSED
