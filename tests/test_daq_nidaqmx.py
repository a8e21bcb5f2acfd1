"""The NI-DAQmx driver where NI's package or runtime is absent: a clear error at open."""

from __future__ import annotations

import importlib.util
import sys

import pytest

from angvel.drivers.daq import DaqState, create_driver
from angvel.drivers.daq.errors import DaqConfigError, DaqRuntimeMissingError, DaqStateError
from angvel.drivers.daq.nidaqmx_driver import NiDaqmxDriver


def test_missing_package_is_named_at_open(monkeypatch):
    monkeypatch.setitem(sys.modules, "nidaqmx", None)  # as if not installed, even where it is
    daq = NiDaqmxDriver("Dev1")
    with pytest.raises(DaqRuntimeMissingError) as info:
        daq.open()
    msg = str(info.value)
    assert "'nidaqmx'" in msg and "not installed" in msg and "pip install 'angvel[ni]'" in msg
    assert "NI-DAQmx runtime" in msg
    assert daq.state == DaqState.CLOSED
    with pytest.raises(DaqStateError):
        daq.configure(100_000.0, 10.0)


def test_open_here_says_what_is_missing():
    """On this machine: without the package, the package message; with the package but
    without NI's runtime, the runtime message."""
    daq = create_driver("nidaqmx", device="Dev1")
    with pytest.raises(DaqRuntimeMissingError) as info:
        daq.open()
    if importlib.util.find_spec("nidaqmx") is None:
        assert "'nidaqmx', which is not installed" in str(info.value)
    else:
        assert "NI-DAQmx runtime (NI's driver software" in str(info.value)
    daq.close()
    assert daq.state == DaqState.CLOSED


def test_bad_options_are_refused():
    with pytest.raises(DaqConfigError, match="'SINGLE'"):
        NiDaqmxDriver(terminal="SINGLE")
