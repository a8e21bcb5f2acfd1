"""The serial streaming DAQ: docs/daq-protocol.md over any pyserial URL.

``/dev/ttyACM0`` (a USB-CDC microcontroller), ``/dev/serial/by-id/...``, ``COM3``, a pty from
the simulated device, ``socket://host:port`` — whatever ``serial.serial_for_url`` opens.
The baud rate matters only for a real UART: at 100 kS/s, I16, 256-sample frames the link
carries 212.5 kB/s, so a UART needs ≥ 2.5 Mbit/s; USB-CDC ignores it.

Bench check (prints identity and capabilities, streams for a second)::

    python -m angvel.drivers.daq.serial_driver /dev/ttyACM0 [--rate 100000] [--range 10]
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import os
import select
import time

import serial

from angvel.drivers.daq.errors import DaqDisconnectedError, DaqPortBusyError, DaqPortError, DaqTimeoutError
from angvel.drivers.daq.link import ByteChannel, FramedDaqDriver

#: Default baud rate (only meaningful for a real UART).
DEFAULT_BAUD = 2_000_000


class SerialChannel:
    """A :class:`~angvel.drivers.daq.link.ByteChannel` over pyserial.

    url: anything ``serial.serial_for_url`` accepts; baudrate: bit/s (UART only);
    exclusive: lock the port (POSIX ``flock``) so a second program cannot share it;
    write_timeout_s: how long a write may block (s).
    Raises DaqPortError (missing, permission) or DaqPortBusyError (held by another program).
    """

    def __init__(
        self, url: str, baudrate: int = DEFAULT_BAUD, exclusive: bool = True, write_timeout_s: float = 2.0
    ) -> None:
        self.description = f"serial port {url!r}"
        self._timeout: float | None = None
        try:
            port = serial.serial_for_url(url, do_not_open=True)
            port.baudrate = baudrate
            port.write_timeout = write_timeout_s
            port.timeout = 0.0
            if exclusive and hasattr(port, "exclusive"):
                port.exclusive = True
            port.open()
        except serial.SerialException as exc:
            code = exc.errno
            if code in (errno.EAGAIN, errno.EBUSY, errno.EWOULDBLOCK) or "lock" in str(exc).lower():
                raise DaqPortBusyError(
                    f"{self.description} is busy: another program or driver has it open ({exc})"
                ) from exc
            if code == errno.ENOENT:
                raise DaqPortError(f"{self.description} does not exist (is the device plugged in?)") from exc
            if code == errno.EACCES:
                raise DaqPortError(
                    f"{self.description}: permission denied (on Linux, join the 'dialout' group)"
                ) from exc
            raise DaqPortError(f"cannot open {self.description}: {exc}") from exc
        except (ValueError, OSError) as exc:
            raise DaqPortError(f"cannot open {self.description}: {exc}") from exc
        self._port: serial.SerialBase | None = port
        try:  # a POSIX port: wait on its descriptor, never re-configure the tty per read
            self._fd: int | None = int(port.fileno())
        except (AttributeError, NotImplementedError, TypeError, ValueError, serial.SerialException):
            self._fd = None
        try:
            port.reset_input_buffer()
        except (serial.SerialException, OSError) as exc:
            self.close()
            raise DaqPortError(f"cannot use {self.description}: {exc}") from exc

    def _require(self) -> serial.SerialBase:
        if self._port is None:
            raise DaqDisconnectedError(f"{self.description} is closed")
        return self._port

    def read(self, max_bytes: int, timeout_s: float) -> bytes:
        """Up to ``max_bytes`` bytes: waits for the first byte at most ``timeout_s`` s, then takes
        what else is waiting. Raises DaqDisconnectedError if the port went away."""
        port = self._require()
        try:
            if self._fd is not None:
                ready, _, _ = select.select([self._fd], [], [], timeout_s)
                if not ready:
                    return b""
                # One read(2) of what is waiting (pyserial's read costs ~10x more per call; at
                # 1 MS/s F32 a pty delivers ~1000 reads a second). Readable with nothing to read
                # is a hang-up.
                try:
                    data = os.read(self._fd, max_bytes)
                except BlockingIOError:  # readiness without data (another reader took it)
                    return b""
                if not data:
                    raise DaqDisconnectedError(f"{self.description} disconnected: the port hung up")
                return data
            if self._timeout != timeout_s:
                port.timeout = timeout_s
                self._timeout = timeout_s
            first = port.read(1)
            if not first:
                return b""
            waiting = min(port.in_waiting, max_bytes - 1)
            return first + port.read(waiting) if waiting > 0 else first
        except (serial.SerialException, OSError) as exc:
            raise DaqDisconnectedError(f"{self.description} disconnected: {exc}") from exc

    def write(self, data: bytes) -> None:
        """Send ``data``. Raises DaqTimeoutError if it could not be sent in time,
        DaqDisconnectedError if the port went away."""
        port = self._require()
        try:
            port.write(data)
            port.flush()
        except serial.SerialTimeoutException as exc:
            raise DaqTimeoutError(f"{self.description}: write of {len(data)} bytes timed out") from exc
        except (serial.SerialException, OSError) as exc:
            raise DaqDisconnectedError(f"{self.description} disconnected: {exc}") from exc

    def close(self) -> None:
        """Close the port; never raises."""
        port, self._port = self._port, None
        if port is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                port.close()


class SerialDaqDriver(FramedDaqDriver):
    """DAQ streaming docs/daq-protocol.md over a serial port (registry name ``"serial"``).

    url: pyserial URL or device path; baudrate: bit/s (real UARTs only); sample_format:
    "auto" | "f32" | "i16"; command_timeout_s: reply timeout (s).
    """

    name = "serial"

    def __init__(
        self,
        url: str,
        baudrate: int = DEFAULT_BAUD,
        sample_format: str = "auto",
        command_timeout_s: float = 2.0,
    ) -> None:
        super().__init__(sample_format=sample_format, command_timeout_s=command_timeout_s)
        self.url = str(url)
        self.baudrate = int(baudrate)

    def _describe_port(self) -> str:
        return self.url

    def _open_channel(self) -> ByteChannel:
        return SerialChannel(self.url, self.baudrate)


def main(argv: list[str] | None = None) -> None:
    """Bench check: open a port, print identity and capabilities, stream one second."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("url")
    ap.add_argument("--rate", type=float, default=100_000.0, help="sample rate, Hz")
    ap.add_argument("--range", type=float, default=10.0, dest="range_v", help="input range ±V")
    ap.add_argument("--seconds", type=float, default=1.0)
    args = ap.parse_args(argv)
    with SerialDaqDriver(args.url) as daq:
        print(daq.identity)
        print(daq.capabilities)
        print(daq.configure(args.rate, args.range_v))
        daq.start()
        t0, n = time.monotonic(), 0
        while time.monotonic() - t0 < args.seconds:
            block = daq.read(1.0)
            n += 0 if block is None else block.samples.size
        daq.stop()
        s = daq.stats
        print(f"{n} samples in {args.seconds:g} s; lost {s.lost_samples} in {len(s.recent_lost)} gaps")


if __name__ == "__main__":
    main()
