"""The same protocol over a raw USB bulk endpoint pair (pyusb), for vendor-class devices.

The device exposes one vendor-class interface (bInterfaceClass 0xFF) with a bulk OUT
endpoint (host → device: command lines) and a bulk IN endpoint (device → host: the frames of
docs/daq-protocol.md, packed into transfers with no further framing). The bulk IN transfers
are fed to the same incremental parser as the serial bytes, so a frame may span transfers.

Needs a libusb backend (libusb-1.0 on the system) unless a pyusb backend is passed in — the
tests pass :class:`angvel.drivers.daq.sim.usb.SimUsbBackend`. On Linux a udev rule must give the
user access to the device.
"""

from __future__ import annotations

import contextlib
import errno
from typing import Any

import usb.core
import usb.util

from angvel.drivers.daq.errors import (
    DaqDisconnectedError,
    DaqPortBusyError,
    DaqPortError,
    DaqRuntimeMissingError,
    DaqTimeoutError,
)
from angvel.drivers.daq.link import ByteChannel, FramedDaqDriver

#: pid.codes' test VID:PID, fine on a bench, never in a product.
TEST_VENDOR_ID = 0x1209
TEST_PRODUCT_ID = 0x0001


def _usb_id(vendor_id: int, product_id: int, serial_number: str | None) -> str:
    sn = f" s/n {serial_number}" if serial_number else ""
    return f"USB device {vendor_id:04x}:{product_id:04x}{sn}"


class UsbBulkChannel:
    """A :class:`~angvel.drivers.daq.link.ByteChannel` over the bulk endpoints of interface
    ``interface`` of the device ``vendor_id:product_id`` (optionally with ``serial_number``).

    backend: a pyusb backend (None: pyusb's default libusb backend); write_timeout_s: s.
    Raises DaqPortError if no such device, DaqPortBusyError if another program claimed it,
    DaqRuntimeMissingError if pyusb finds no libusb.
    """

    def __init__(
        self,
        vendor_id: int,
        product_id: int,
        serial_number: str | None = None,
        interface: int = 0,
        backend: Any = None,
        write_timeout_s: float = 2.0,
    ) -> None:
        self.description = _usb_id(vendor_id, product_id, serial_number)
        self._write_ms = max(1, int(write_timeout_s * 1000))

        def wanted(dev: usb.core.Device) -> bool:
            return serial_number is None or dev.serial_number == serial_number

        try:
            dev = usb.core.find(
                idVendor=vendor_id, idProduct=product_id, custom_match=wanted, backend=backend
            )
        except usb.core.NoBackendError as exc:
            raise DaqRuntimeMissingError(
                "pyusb found no USB backend: install libusb-1.0 (Debian/Ubuntu: apt install libusb-1.0-0)"
            ) from exc
        except usb.core.USBError as exc:
            raise DaqPortError(f"cannot enumerate USB devices: {exc}") from exc
        if dev is None:
            raise DaqPortError(f"{self.description} not found (is it plugged in? udev permissions?)")
        self.description = f"{self.description} (bus {dev.bus} address {dev.address})"
        self._dev: usb.core.Device | None = dev
        try:
            try:
                if dev.is_kernel_driver_active(interface):
                    dev.detach_kernel_driver(interface)
            except NotImplementedError:
                pass
            try:
                cfg = dev.get_active_configuration()
            except usb.core.USBError:
                dev.set_configuration()
                cfg = dev.get_active_configuration()
            intf = cfg[(interface, 0)]
            self._out = usb.util.find_descriptor(
                intf,
                custom_match=lambda e: (
                    usb.util.endpoint_direction(e.bEndpointAddress) == usb.util.ENDPOINT_OUT
                    and usb.util.endpoint_type(e.bmAttributes) == usb.util.ENDPOINT_TYPE_BULK
                ),
            )
            self._in = usb.util.find_descriptor(
                intf,
                custom_match=lambda e: (
                    usb.util.endpoint_direction(e.bEndpointAddress) == usb.util.ENDPOINT_IN
                    and usb.util.endpoint_type(e.bmAttributes) == usb.util.ENDPOINT_TYPE_BULK
                ),
            )
            if self._out is None or self._in is None:
                raise DaqPortError(
                    f"{self.description}: interface {interface} lacks a bulk IN/OUT endpoint pair"
                )
            usb.util.claim_interface(dev, intf)
            self._interface = intf
            self._packet = int(self._in.wMaxPacketSize)
        except usb.core.USBError as exc:
            self.close()
            if exc.errno == errno.EBUSY:
                raise DaqPortBusyError(f"{self.description} is claimed by another program ({exc})") from exc
            if exc.errno == errno.EACCES:
                raise DaqPortError(f"{self.description}: permission denied (add a udev rule)") from exc
            raise DaqPortError(f"cannot open {self.description}: {exc}") from exc
        except BaseException:
            self.close()
            raise

    def read(self, max_bytes: int, timeout_s: float) -> bytes:
        """One bulk IN transfer of up to ``max_bytes`` (rounded down to whole packets), waiting
        at most ``timeout_s`` s; b"" on timeout. Raises DaqDisconnectedError."""
        if self._in is None:
            raise DaqDisconnectedError(f"{self.description} is closed")
        size = max(self._packet, max_bytes - max_bytes % self._packet)
        try:
            return bytes(self._in.read(size, timeout=max(1, int(timeout_s * 1000))))
        except usb.core.USBTimeoutError:
            return b""
        except usb.core.USBError as exc:
            raise DaqDisconnectedError(f"{self.description} disconnected: {exc}") from exc

    def write(self, data: bytes) -> None:
        """One bulk OUT transfer. Raises DaqTimeoutError, DaqDisconnectedError."""
        if self._out is None:
            raise DaqDisconnectedError(f"{self.description} is closed")
        try:
            n = self._out.write(data, timeout=self._write_ms)
        except usb.core.USBTimeoutError as exc:
            raise DaqTimeoutError(f"{self.description}: bulk OUT of {len(data)} bytes timed out") from exc
        except usb.core.USBError as exc:
            raise DaqDisconnectedError(f"{self.description} disconnected: {exc}") from exc
        if n != len(data):
            raise DaqDisconnectedError(f"{self.description}: bulk OUT sent {n} of {len(data)} bytes")

    def close(self) -> None:
        """Release the interface and the device; never raises."""
        dev, self._dev = self._dev, None
        self._in = self._out = None
        if dev is not None:
            with contextlib.suppress(usb.core.USBError, NotImplementedError, ValueError):
                usb.util.dispose_resources(dev)


class UsbBulkDaqDriver(FramedDaqDriver):
    """DAQ speaking docs/daq-protocol.md over USB bulk endpoints (registry name ``"usb-bulk"``).

    vendor_id, product_id: the device's USB ids; serial_number: pick one of several;
    interface: vendor interface number; backend: pyusb backend (None: libusb);
    sample_format, command_timeout_s: as for the serial driver.
    """

    name = "usb-bulk"

    def __init__(
        self,
        vendor_id: int = TEST_VENDOR_ID,
        product_id: int = TEST_PRODUCT_ID,
        serial_number: str | None = None,
        interface: int = 0,
        backend: Any = None,
        sample_format: str = "auto",
        command_timeout_s: float = 2.0,
    ) -> None:
        super().__init__(sample_format=sample_format, command_timeout_s=command_timeout_s)
        self.vendor_id = int(vendor_id)
        self.product_id = int(product_id)
        self.serial_number = serial_number
        self.interface = int(interface)
        self.backend = backend

    def _describe_port(self) -> str:
        return _usb_id(self.vendor_id, self.product_id, self.serial_number)

    def _open_channel(self) -> ByteChannel:
        return UsbBulkChannel(
            self.vendor_id, self.product_id, self.serial_number, self.interface, self.backend
        )
