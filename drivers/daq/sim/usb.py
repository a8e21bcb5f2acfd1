"""A tiny pyusb backend that is one simulated vendor-class DAQ, for the USB bulk driver's tests.

:class:`SimUsbBackend` implements just what pyusb's ``usb.core`` calls for one device with one
configuration, one vendor interface and two bulk endpoints (0x01 OUT, 0x81 IN), plus string
descriptors. Bulk OUT bytes go to a :class:`~angvel.drivers.daq.sim.core.SimDaqCore`; bulk IN reads
return the core's frames. No thread: a read produces what is due, and in paced mode sleeps
(at most its timeout) until the next frame is due. :meth:`unplug` / :meth:`replug` model the
cable; reads and writes on a handle from before an unplug fail with ENODEV, as libusb's do.
"""

from __future__ import annotations

import array
import errno
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import usb.backend
import usb.core

from angvel.drivers.daq.sim.core import OutItem, SimDaqCore
from angvel.drivers.daq.usb_bulk import TEST_PRODUCT_ID, TEST_VENDOR_ID

EP_OUT = 0x01
EP_IN = 0x81
PACKET = 512  # high-speed bulk wMaxPacketSize


@dataclass
class _Descriptor:
    """A descriptor: pyusb reads its fields as attributes."""

    fields: dict[str, Any]

    def __getattr__(self, name: str) -> Any:
        try:
            return self.__dict__["fields"][name]
        except KeyError:
            raise AttributeError(name) from None


@dataclass
class _Handle:
    generation: int


@dataclass
class _Dev:
    generation: int
    strings: dict[int, str] = field(default_factory=dict)


class SimUsbBackend(usb.backend.IBackend):
    """One simulated USB DAQ serving ``core``; ``vendor_id``/``product_id``/``serial_number``
    as it enumerates."""

    def __init__(
        self,
        core: SimDaqCore,
        vendor_id: int = TEST_VENDOR_ID,
        product_id: int = TEST_PRODUCT_ID,
        serial_number: str = "SIM0001",
    ) -> None:
        super().__init__()
        self.core = core
        self.vendor_id = vendor_id
        self.product_id = product_id
        self.strings = {1: "angvel", 2: "SIM-DAQ-1 (USB bulk)", 3: serial_number}
        self._generation = 0
        self._plugged = True
        self._configuration = 0
        self._claimed: set[int] = set()
        self._pending = bytearray()
        self.replug_after_s = core.faults.reconnect_after_s
        self._replug_at: float | None = None
        core.on_plugged()

    # -- the cable ---------------------------------------------------------------------------

    @property
    def plugged(self) -> bool:
        """True while the device is attached (it comes back by itself if the plan says so)."""
        if not self._plugged and self._replug_at is not None and time.monotonic() >= self._replug_at:
            self.replug()
        return self._plugged

    def unplug(self) -> None:
        """Detach: pending bytes and the core's FIFO are lost; old handles go stale."""
        if self._plugged:
            self.core.on_unplugged(None)
            self._pending.clear()
            self._plugged = False
            self._generation += 1
            self._configuration = 0
            self._claimed.clear()
            if self.replug_after_s is not None:
                self._replug_at = time.monotonic() + self.replug_after_s

    def replug(self) -> None:
        """Attach again (re-enumerates, power-up settings)."""
        if not self._plugged:
            self._plugged = True
            self._replug_at = None
            self.core.on_plugged()

    def _check(self, handle: _Handle) -> None:
        if not self.plugged or handle.generation != self._generation:
            raise usb.core.USBError("No such device (it may have been disconnected)", -4, errno.ENODEV)

    # -- enumeration and descriptors ---------------------------------------------------------

    def enumerate_devices(self) -> Iterator[_Dev]:
        """The one device, if plugged."""
        if self.plugged:
            yield _Dev(self._generation)

    def get_device_descriptor(self, dev: _Dev) -> _Descriptor:
        """Device descriptor: vendor class at interface level, one configuration."""
        return _Descriptor(
            dict(
                bLength=18,
                bDescriptorType=1,
                bcdUSB=0x0200,
                bDeviceClass=0,
                bDeviceSubClass=0,
                bDeviceProtocol=0,
                bMaxPacketSize0=64,
                idVendor=self.vendor_id,
                idProduct=self.product_id,
                bcdDevice=0x0100,
                iManufacturer=1,
                iProduct=2,
                iSerialNumber=3,
                bNumConfigurations=1,
                address=7,
                bus=1,
                port_number=1,
                port_numbers=(1,),
                speed=3,
            )
        )

    def get_configuration_descriptor(self, dev: _Dev, config: int) -> _Descriptor:
        """The single configuration (value 1, one interface)."""
        return _Descriptor(
            dict(
                bLength=9,
                bDescriptorType=2,
                wTotalLength=32,
                bNumInterfaces=1,
                bConfigurationValue=1,
                iConfiguration=0,
                bmAttributes=0x80,
                bMaxPower=50,
                extra_descriptors=[],
            )
        )

    def get_interface_descriptor(self, dev: _Dev, intf: int, alt: int, config: int) -> _Descriptor:
        """Interface 0: vendor class 0xFF, two endpoints."""
        if intf != 0 or alt != 0:
            raise IndexError("no such interface")
        return _Descriptor(
            dict(
                bLength=9,
                bDescriptorType=4,
                bInterfaceNumber=0,
                bAlternateSetting=0,
                bNumEndpoints=2,
                bInterfaceClass=0xFF,
                bInterfaceSubClass=0,
                bInterfaceProtocol=0,
                iInterface=0,
                extra_descriptors=[],
            )
        )

    def get_endpoint_descriptor(self, dev: _Dev, ep: int, intf: int, alt: int, config: int) -> _Descriptor:
        """Endpoint 0: bulk OUT 0x01; endpoint 1: bulk IN 0x81."""
        if ep not in (0, 1):
            raise IndexError("no such endpoint")
        return _Descriptor(
            dict(
                bLength=7,
                bDescriptorType=5,
                bEndpointAddress=EP_OUT if ep == 0 else EP_IN,
                bmAttributes=2,
                wMaxPacketSize=PACKET,
                bInterval=0,
                bRefresh=0,
                bSynchAddress=0,
                extra_descriptors=[],
            )
        )

    # -- handles -----------------------------------------------------------------------------

    def open_device(self, dev: _Dev) -> _Handle:
        """A handle, valid until the next unplug."""
        if not self.plugged or dev.generation != self._generation:
            raise usb.core.USBError("No such device (it may have been disconnected)", -4, errno.ENODEV)
        return _Handle(self._generation)

    def close_device(self, dev_handle: _Handle) -> None:
        """Nothing to release."""

    def set_configuration(self, dev_handle: _Handle, config_value: int) -> None:
        """Select configuration 1 (or 0: unconfigured)."""
        self._check(dev_handle)
        self._configuration = config_value

    def get_configuration(self, dev_handle: _Handle) -> int:
        """The active configuration value (0 until set)."""
        self._check(dev_handle)
        return self._configuration

    def set_interface_altsetting(self, dev_handle: _Handle, intf: int, altsetting: int) -> None:
        """Only alternate setting 0 exists."""
        self._check(dev_handle)

    def claim_interface(self, dev_handle: _Handle, intf: int) -> None:
        """Claim (one claimer at a time: a second claim raises EBUSY)."""
        self._check(dev_handle)
        if intf in self._claimed:
            raise usb.core.USBError("Resource busy", -6, errno.EBUSY)
        self._claimed.add(intf)

    def release_interface(self, dev_handle: _Handle, intf: int) -> None:
        """Release a claim."""
        self._claimed.discard(intf)

    def is_kernel_driver_active(self, dev_handle: _Handle, intf: int) -> bool:
        """No kernel driver binds a vendor interface."""
        return False

    def clear_halt(self, dev_handle: _Handle, ep: int) -> None:
        """Nothing halts."""

    def ctrl_transfer(
        self,
        dev_handle: _Handle,
        bmRequestType: int,
        bRequest: int,
        wValue: int,
        wIndex: int,
        data: array.array,
        timeout: int,
    ) -> int:  # noqa: N803
        """Standard GET_DESCRIPTOR(STRING) only; fills ``data`` and returns the length."""
        self._check(dev_handle)
        if bmRequestType != 0x80 or bRequest != 6 or wValue >> 8 != 3:
            raise usb.core.USBError("Pipe error (request not supported)", -9, errno.EPIPE)
        index = wValue & 0xFF
        if index == 0:
            body = bytes([4, 3, 0x09, 0x04])  # LANGID en-US
        else:
            text = self.strings.get(index)
            if text is None:
                raise usb.core.USBError("Pipe error (no such string)", -9, errno.EPIPE)
            raw = text.encode("utf-16-le")
            body = bytes([2 + len(raw), 3]) + raw
        n = min(len(body), len(data))
        data[:n] = array.array("B", body[:n])
        return n

    # -- bulk transfers ------------------------------------------------------------------------

    def bulk_write(self, dev_handle: _Handle, ep: int, intf: int, data: array.array, timeout: int) -> int:
        """Host → device bytes (command lines) to the core."""
        self._check(dev_handle)
        if ep != EP_OUT:
            raise usb.core.USBError("Pipe error (not an OUT endpoint)", -9, errno.EPIPE)
        self.core.receive(bytes(data), time.monotonic())
        return len(data)

    def bulk_read(self, dev_handle: _Handle, ep: int, intf: int, buff: array.array, timeout: int) -> int:
        """Device → host: fills ``buff`` with up to its length of frame bytes; raises
        USBTimeoutError if nothing came within ``timeout`` ms, ENODEV after an unplug."""
        self._check(dev_handle)
        if ep != EP_IN:
            raise usb.core.USBError("Pipe error (not an IN endpoint)", -9, errno.EPIPE)
        deadline = time.monotonic() + timeout / 1000.0
        core = self.core
        while True:
            now = time.monotonic()
            wake = core.poll(now)
            while len(self._pending) < len(buff):
                item: OutItem | None = core.take_output(now)
                if item is None:
                    break
                self._pending += item.data
            if self._pending:
                n = min(len(buff), len(self._pending))
                buff[:n] = array.array("B", self._pending[:n])
                del self._pending[:n]
                return n
            if core.wants_disconnect:
                self.unplug()
                self._check(dev_handle)
            if now >= deadline:
                raise usb.core.USBTimeoutError("Operation timed out", -7, errno.ETIMEDOUT)
            time.sleep(max(0.0, min(deadline, wake if wake is not None else deadline) - now))
