"""USB transport to a DLPC350 (DLP LightCrafter 4500) through pyusb: find the device, detach
the kernel's HID driver, set the configuration, claim interface 0, and exchange messages as
64-byte interrupt reports (OUT endpoint 0x01, IN endpoint 0x81).

This is the pure transport layer: it moves :class:`~angvel.drivers.dmd.protocol.Message` objects and
returns :class:`~angvel.drivers.dmd.protocol.Reply` objects, with timeouts, retries and sequence
numbers, and knows nothing of what the commands mean. Every pyusb error is re-raised as a
:class:`~angvel.drivers.dmd.errors.DmdUsbError` subclass that says what was being done, with the
pyusb error as its cause — nothing is swallowed.

Run ``python -m angvel.drivers.dmd.usb_transport`` for a bench check (version and status of the
attached device; ``--emulator`` to try it on the simulated one).
"""

from __future__ import annotations

import errno
import threading
from dataclasses import dataclass
from typing import Any

import usb.core
import usb.util

from angvel.drivers.dmd.clock import Clock, MonotonicClock
from angvel.drivers.dmd.commands import COMMANDS, opcode_name
from angvel.drivers.dmd.errors import (
    DmdDisconnectedError,
    DmdNackError,
    DmdNotFoundError,
    DmdParameterError,
    DmdProtocolError,
    DmdStateError,
    DmdTimeoutError,
    DmdUsbError,
)
from angvel.drivers.dmd.protocol import (
    REPORT_SIZE,
    Message,
    Reply,
    decode_reply,
    decode_reply_header,
    encode_message,
    reports_needed,
)

#: USB IDs of the DLPC350 on the LightCrafter 4500 EVM.
LCR4500_VENDOR_ID = 0x0451
LCR4500_PRODUCT_ID = 0x6401

_LIBUSB_NO_DEVICE = -4
_UDEV_HINT = "see docs/udev/99-lightcrafter4500.rules and docs/dmd.md"


@dataclass(frozen=True)
class UsbSettings:
    """How to reach the device.

    vendor_id, product_id: USB IDs; interface: the HID interface that carries commands (0);
    detach_interfaces: interfaces from which to detach the kernel's usbhid driver (the EVM
    enumerates two HID interfaces); out_endpoint / in_endpoint: interrupt endpoints;
    timeout_ms: per-transfer timeout, ms (TI's host code uses 2000 ms); retries: extra
    attempts after a timeout, for commands that are safe to resend; command_gap_s: pause
    after sending a message before reading the reply, s (without a few ms the first read
    can come back empty on hardware); max_stale_replies: replies with a wrong sequence
    number (late answers to an earlier, timed-out attempt) discarded before giving up.
    Raises DmdParameterError for out-of-range values.
    """

    vendor_id: int = LCR4500_VENDOR_ID
    product_id: int = LCR4500_PRODUCT_ID
    interface: int = 0
    detach_interfaces: tuple[int, ...] = (0, 1)
    out_endpoint: int = 0x01
    in_endpoint: int = 0x81
    timeout_ms: int = 2000
    retries: int = 2
    command_gap_s: float = 0.003
    max_stale_replies: int = 4

    def __post_init__(self) -> None:
        for name in ("vendor_id", "product_id"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 0xFFFF:
                raise DmdParameterError(f"{name} must be a 16-bit integer, got {v!r}")
        if not isinstance(self.timeout_ms, int) or self.timeout_ms <= 0:
            raise DmdParameterError(
                f"timeout_ms must be a positive integer, got {self.timeout_ms!r}"
            )
        if not isinstance(self.retries, int) or self.retries < 0:
            raise DmdParameterError(f"retries must be an integer >= 0, got {self.retries!r}")
        if not isinstance(self.max_stale_replies, int) or self.max_stale_replies < 0:
            raise DmdParameterError(
                f"max_stale_replies must be an integer >= 0, got {self.max_stale_replies!r}"
            )
        if not self.command_gap_s >= 0:
            raise DmdParameterError(f"command_gap_s must be >= 0 s, got {self.command_gap_s!r}")


def wrap_usb_error(exc: Exception, what: str) -> DmdUsbError:
    """A DmdUsbError subclass describing ``what`` failed because of pyusb error ``exc``
    (timeout → DmdTimeoutError; device gone → DmdDisconnectedError). The caller raises it
    ``from exc``."""
    err_no = getattr(exc, "errno", None)
    code = getattr(exc, "backend_error_code", None)
    if isinstance(exc, usb.core.USBTimeoutError):
        return DmdTimeoutError(f"{what}: USB timeout ({exc})")
    if err_no == errno.ENODEV or code == _LIBUSB_NO_DEVICE:
        return DmdDisconnectedError(f"{what}: the device is gone ({exc})")
    hint = ""
    if err_no == errno.EBUSY:
        hint = " — another driver holds the interface (usbhid not detached, or another program)"
    elif err_no == errno.EACCES:
        hint = f" — no permission to open the device; {_UDEV_HINT}"
    return DmdUsbError(f"{what}: USB error ({exc}){hint}")


class Dlpc350UsbTransport:
    """Message exchange with one DLPC350 over pyusb.

    settings: :class:`UsbSettings`; backend: a pyusb backend (None: pyusb's default libusb
    backend; pass the emulator's backend to talk to the simulated device); clock: used for
    the pause between a message and its reply. Not usable before :meth:`open`. Thread-safe:
    one message exchange at a time.
    """

    def __init__(
        self,
        settings: UsbSettings | None = None,
        backend: Any = None,
        clock: Clock | None = None,
    ) -> None:
        self.settings = settings if settings is not None else UsbSettings()
        self._backend = backend
        self._clock = clock if clock is not None else MonotonicClock()
        self._dev: Any = None
        self._detached: list[int] = []
        self._sequence = 0
        self._lock = threading.RLock()

    # --- connection ----------------------------------------------------------------------

    @property
    def is_open(self) -> bool:
        """True between a successful :meth:`open` and :meth:`close`."""
        return self._dev is not None

    @property
    def description(self) -> str:
        """The USB IDs this transport looks for, as text."""
        s = self.settings
        return f"USB VID 0x{s.vendor_id:04X} PID 0x{s.product_id:04X}"

    def open(self) -> None:
        """Find the device, detach usbhid, set the configuration and claim the interface.

        Raises DmdNotFoundError if no device has the IDs, DmdUsbError (with the pyusb error
        as cause) if any set-up step fails. Opening an open transport does nothing.
        """
        with self._lock:
            if self._dev is not None:
                return
            s = self.settings
            try:
                dev = usb.core.find(
                    idVendor=s.vendor_id, idProduct=s.product_id, backend=self._backend
                )
            except usb.core.NoBackendError as exc:
                raise DmdUsbError(
                    f"looking for {self.description}: pyusb found no libusb backend "
                    f"(install libusb-1.0)"
                ) from exc
            except usb.core.USBError as exc:
                raise wrap_usb_error(exc, f"looking for {self.description}") from exc
            if dev is None:
                raise DmdNotFoundError(
                    f"no DLP LightCrafter 4500 found ({self.description}): is it plugged in and "
                    f"powered, and may this user open it? ({_UDEV_HINT})"
                )
            detached: list[int] = []
            try:
                present = {i.bInterfaceNumber for i in dev[0]}
                for intf in s.detach_interfaces:
                    if intf not in present:
                        continue
                    try:
                        active = dev.is_kernel_driver_active(intf)
                    except NotImplementedError:
                        # Windows/macOS backends cannot tell; there is no kernel driver to detach.
                        active = False
                    if active:
                        dev.detach_kernel_driver(intf)
                        detached.append(intf)
                dev.set_configuration()
                usb.util.claim_interface(dev, s.interface)
            except usb.core.USBError as exc:
                usb.util.dispose_resources(dev)
                raise wrap_usb_error(exc, f"setting up {self.description}") from exc
            self._dev = dev
            self._detached = detached

    def close(self) -> None:
        """Release the interface, give detached interfaces back to usbhid and free the
        handle. A device that has already gone away closes quietly; any other USB error is
        raised as DmdUsbError after the handle has been freed."""
        with self._lock:
            dev, self._dev = self._dev, None
            if dev is None:
                return
            first: Exception | None = None
            try:
                usb.util.release_interface(dev, self.settings.interface)
                for intf in self._detached:
                    dev.attach_kernel_driver(intf)
            except (usb.core.USBError, NotImplementedError) as exc:
                first = exc
            finally:
                self._detached = []
                usb.util.dispose_resources(dev)
            if first is not None:
                err = wrap_usb_error(first, f"closing {self.description}")
                if not isinstance(err, DmdDisconnectedError):
                    raise err from first

    # --- message exchange ----------------------------------------------------------------

    def _next_sequence(self) -> int:
        # 1..255: a fresh number per attempt, so a late reply to an earlier attempt is
        # recognised and dropped.
        self._sequence = self._sequence % 255 + 1
        return self._sequence

    def _require_open(self) -> Any:
        if self._dev is None:
            raise DmdStateError(f"the USB transport to {self.description} is not open")
        return self._dev

    def _write_reports(self, dev: Any, reports: list[bytes], what: str) -> None:
        s = self.settings
        for k, report in enumerate(reports):
            try:
                n = dev.write(s.out_endpoint, report, s.timeout_ms)
            except (usb.core.USBError, ValueError) as exc:
                raise wrap_usb_error(
                    exc,
                    f"{what}: writing report {k + 1}/{len(reports)} to endpoint 0x{s.out_endpoint:02X}",
                ) from exc
            if n != len(report):
                raise DmdUsbError(
                    f"{what}: short write of report {k + 1}/{len(reports)} ({n} of {len(report)} bytes)"
                )

    def _read_report(self, dev: Any, what: str) -> bytes:
        s = self.settings
        try:
            data = bytes(dev.read(s.in_endpoint, REPORT_SIZE, s.timeout_ms))
        except (usb.core.USBError, ValueError) as exc:
            raise wrap_usb_error(
                exc,
                f"{what}: reading from endpoint 0x{s.in_endpoint:02X} (timeout {s.timeout_ms} ms)",
            ) from exc
        if len(data) != REPORT_SIZE:
            raise DmdProtocolError(
                f"{what}: reply report of {len(data)} bytes, expected {REPORT_SIZE}"
            )
        return data

    def _read_reply(self, dev: Any, sequence: int, what: str) -> Reply:
        for _ in range(self.settings.max_stale_replies + 1):
            first = self._read_report(dev, what)
            head = decode_reply_header(first)
            reports = [first] + [self._read_report(dev, what) for _ in range(head.reports - 1)]
            if head.sequence == sequence:
                return decode_reply(reports)
            # A late reply to an earlier attempt: drop it and read on.
        raise DmdProtocolError(
            f"{what}: no reply with sequence {sequence} among "
            f"{self.settings.max_stale_replies + 1} replies"
        )

    def transact(self, message: Message, *, retry_safe: bool | None = None) -> Reply | None:
        """Send ``message`` (its sequence byte is replaced) and return the device's reply,
        or None when the message asks for none.

        retry_safe: resend after a timeout (default: the command table's ``retry_safe``,
        True for unknown opcodes that are reads). Raises DmdStateError if not open,
        DmdTimeoutError when every attempt timed out, DmdDisconnectedError / DmdUsbError for
        other USB failures, DmdNackError when the device answers with the error bit.
        """
        with self._lock:
            dev = self._require_open()
            if retry_safe is None:
                cmd = COMMANDS.get(message.opcode)
                retry_safe = cmd.retry_safe if cmd is not None else message.read
            # A multi-report message cut short by a timeout leaves the device waiting for
            # continuations; a resend would be read as one. Only single reports are resent.
            single = reports_needed(len(message.body)) == 1
            attempts = 1 + (self.settings.retries if retry_safe and single else 0)
            kind = "read" if message.read else "write"
            name = opcode_name(message.opcode)
            last: DmdTimeoutError | None = None
            for attempt in range(1, attempts + 1):
                seq = self._next_sequence()
                what = f"{kind} {name}, attempt {attempt}/{attempts}"
                try:
                    self._write_reports(dev, encode_message(message.with_sequence(seq)), what)
                    if not message.reply:
                        return None
                    self._clock.sleep(self.settings.command_gap_s)
                    reply = self._read_reply(dev, seq, what)
                except DmdTimeoutError as exc:
                    last = exc
                    continue
                if reply.nack:
                    raise DmdNackError(
                        f"the DLPC350 refused {kind} {name} (NACK; payload {message.payload.hex() or 'none'})",
                        message.opcode,
                        name,
                    )
                return reply
            assert last is not None
            raise DmdTimeoutError(
                f"{kind} {name}: no reply after {attempts} attempt(s) of {self.settings.timeout_ms} ms"
            ) from last


def _bench_check(argv: list[str] | None = None) -> int:
    """Print version and status of the attached (or simulated) device."""
    import argparse

    from angvel.drivers.dmd.controller import Dlpc350Controller

    p = argparse.ArgumentParser(description="DLPC350 bench check: version and status")
    p.add_argument("--emulator", action="store_true", help="talk to the simulated DLPC350")
    args = p.parse_args(argv)
    backend = None
    if args.emulator:
        from angvel.drivers.dmd.emulator_usb import SimulatedDlpc350Backend

        backend = SimulatedDlpc350Backend(kernel_driver_attached=True)
    transport = Dlpc350UsbTransport(backend=backend)
    transport.open()
    try:
        ctl = Dlpc350Controller(transport)
        print("version:", ctl.version())
        print("firmware tag:", ctl.firmware_tag())
        print("hardware status:", ctl.hardware_status())
        print("system status:", ctl.system_status())
        print("main status:", ctl.main_status())
        print("display mode:", ctl.display_mode().name)
    finally:
        transport.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(_bench_check())
