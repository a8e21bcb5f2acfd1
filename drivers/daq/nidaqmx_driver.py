"""NI-DAQmx driver: continuous buffered analog input (the paper's NI USB-6215).

Uses the ``nidaqmx`` package (optional extra ``ni``: ``pip install "angvel[ni]"``), imported
only at :meth:`NiDaqmxDriver.open`, and NI's own NI-DAQmx runtime (driver software installed
from NI). When either is absent, ``open`` raises :class:`DaqRuntimeMissingError` saying which.

The task samples one voltage channel ``<device>/ai<channel>`` on the device's sample clock
into NI's circular buffer (``buffer_s`` seconds deep); :meth:`read` takes blocks of
``block_s`` seconds. The run index is the number of samples read since start; NI's buffer
does not overwrite unread samples, so a host that falls behind gets DaqOverrunError
(NI error -200279) rather than a silent gap.
"""

from __future__ import annotations

import contextlib
import importlib
import time
from types import ModuleType
from typing import Any

import numpy as np

from angvel.drivers.daq.base import DaqConfig, DaqConstraints, DaqDriver, DaqIdentity, RawBlock
from angvel.drivers.daq.errors import (
    DaqConfigError,
    DaqDisconnectedError,
    DaqOverrunError,
    DaqPortError,
    DaqRuntimeMissingError,
)
from angvel.instrument.checks import positive_float

#: NI error codes handled specially.
NI_READ_TIMEOUT = -200284
NI_OVERWRITTEN = -200279
NI_TERMINALS = ("DEFAULT", "RSE", "NRSE", "DIFF")


def import_nidaqmx() -> ModuleType:
    """Import ``nidaqmx`` lazily. Raises DaqRuntimeMissingError saying how to install it."""
    try:
        return importlib.import_module("nidaqmx")
    except ImportError as exc:
        raise DaqRuntimeMissingError(
            "the NI-DAQmx driver needs the Python package 'nidaqmx', which is not installed: "
            "pip install 'angvel[ni]' (and install the NI-DAQmx runtime from NI); "
            f"import failed: {exc}"
        ) from exc


class NiDaqmxDriver(DaqDriver):
    """NI-DAQmx continuous analog input (registry name ``"nidaqmx"``).

    device: NI device name as in NI MAX ("Dev1"); terminal: "DEFAULT" | "RSE" | "NRSE" |
    "DIFF"; block_s: seconds per block read; buffer_s: NI buffer depth in seconds.
    """

    name = "nidaqmx"

    def __init__(
        self, device: str = "Dev1", terminal: str = "DEFAULT", block_s: float = 0.01, buffer_s: float = 2.0
    ) -> None:
        super().__init__()
        if terminal not in NI_TERMINALS:
            raise DaqConfigError(f"terminal must be one of {NI_TERMINALS}, got {terminal!r}")
        self.device = str(device)
        self.terminal = terminal
        self.block_s = positive_float("block_s", block_s)
        self.buffer_s = positive_float("buffer_s", buffer_s)
        self._ni: ModuleType | None = None
        self._task: Any = None
        self._reader: Any = None
        self._buf: np.ndarray | None = None
        self._read_count = 0

    def _describe_port(self) -> str:
        return self.device

    def _do_open(self) -> tuple[DaqIdentity, DaqConstraints]:
        ni = import_nidaqmx()
        importlib.import_module("nidaqmx.system")
        self._ni = ni
        errors = ni.errors
        try:
            system = ni.system.System.local()
            version = system.driver_version
            names = list(system.devices.device_names)
            if self.device not in names:
                raise DaqPortError(
                    f"NI device {self.device!r} not found; NI-DAQmx sees {names or 'no devices'}"
                )
            dev = system.devices[self.device]
            identity = DaqIdentity(
                vendor="National Instruments",
                model=str(dev.product_type),
                serial_number=f"{int(dev.serial_num):X}",
                firmware=f"NI-DAQmx {version.major_version}.{version.minor_version}.{version.update_version}",
                port=self.device,
            )
            pairs = list(dev.ai_voltage_rngs)
            ranges = tuple(
                sorted(
                    {float(hi) for lo, hi in zip(pairs[::2], pairs[1::2], strict=True) if lo == -hi},
                    reverse=True,
                )
            )
            constraints = DaqConstraints(
                min_rate_hz=float(dev.ai_min_rate),
                max_rate_hz=float(dev.ai_max_single_chan_rate),
                ranges_v=ranges,
                channels=tuple(range(len(dev.ai_physical_chans))),
            )
        except (errors.DaqNotFoundError, errors.DaqNotSupportedError) as exc:
            raise DaqRuntimeMissingError(
                f"the NI-DAQmx runtime (NI's driver software, not the Python package) is missing "
                f"or unsupported here: {exc}"
            ) from exc
        except errors.Error as exc:
            raise DaqPortError(f"NI device {self.device!r}: {exc}") from exc
        return identity, constraints

    def _do_close(self) -> None:
        self._close_task()

    def _close_task(self) -> None:
        task, self._task, self._reader = self._task, None, None
        if task is not None:
            with contextlib.suppress(Exception):  # closing anyway; NI may have dropped the device
                task.close()

    def _do_configure(self, config: DaqConfig) -> DaqConfig:
        return config  # applied when the task is created at start

    def _do_start(self) -> None:
        ni = self._ni
        cfg = self._config
        assert ni is not None and cfg is not None
        from nidaqmx.constants import AcquisitionType, TerminalConfiguration
        from nidaqmx.stream_readers import AnalogSingleChannelReader

        self._close_task()
        try:
            task = ni.Task()
            self._task = task
            task.ai_channels.add_ai_voltage_chan(
                f"{self.device}/ai{cfg.channel}",
                terminal_config=TerminalConfiguration[self.terminal],
                min_val=-cfg.range_v,
                max_val=cfg.range_v,
            )
            buffer = max(2, int(self.buffer_s * cfg.rate_hz))
            task.timing.cfg_samp_clk_timing(
                cfg.rate_hz, sample_mode=AcquisitionType.CONTINUOUS, samps_per_chan=buffer
            )
            actual = float(task.timing.samp_clk_rate)
            self._config = DaqConfig(actual, cfg.range_v, cfg.channel)
            self._reader = AnalogSingleChannelReader(task.in_stream)
            self._buf = np.empty(max(1, int(self.block_s * actual)))
            self._read_count = 0
            task.start()
        except ni.errors.DaqError as exc:
            self._close_task()
            raise DaqDisconnectedError(f"NI device {self.device!r}: cannot start acquisition: {exc}") from exc

    def _do_read(self, timeout_s: float) -> RawBlock | None:
        ni = self._ni
        assert ni is not None and self._buf is not None
        buf = self._buf
        try:
            n = int(
                self._reader.read_many_sample(buf, number_of_samples_per_channel=buf.size, timeout=timeout_s)
            )
        except ni.errors.DaqReadError as exc:
            if exc.error_code == NI_READ_TIMEOUT:
                n = int(exc.samps_per_chan_read)
                if n == 0:
                    return None
            elif exc.error_code == NI_OVERWRITTEN:
                raise DaqOverrunError(
                    f"NI device {self.device!r}: the host fell behind and NI's buffer overflowed: {exc}"
                ) from exc
            else:
                raise DaqDisconnectedError(f"NI device {self.device!r}: read failed: {exc}") from exc
        except ni.errors.DaqError as exc:
            raise DaqDisconnectedError(f"NI device {self.device!r}: read failed: {exc}") from exc
        first = self._read_count
        self._read_count += n
        return RawBlock(first, buf[:n].copy(), time.time())

    def _do_stop(self) -> int | None:
        ni = self._ni
        assert ni is not None
        try:
            if self._task is not None:
                self._task.stop()
        except ni.errors.DaqError as exc:
            raise DaqDisconnectedError(f"NI device {self.device!r}: stop failed: {exc}") from exc
        finally:
            self._close_task()
        return None
