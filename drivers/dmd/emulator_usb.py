"""The simulated DLPC350 as a pyusb backend, so that ``usb.core.find(backend=...)`` returns it
and unmodified pyusb code — our driver, or pycrafter4500 — talks to it.

It presents a LightCrafter 4500 as the host sees it: VID 0x0451 / PID 0x6401, one
configuration with two HID interfaces (0 carries commands: interrupt OUT 0x01 and IN 0x81;
1 has an IN endpoint 0x82), string descriptors, and the kernel's usbhid driver attached to
both interfaces until the host detaches it. Like the real thing on Linux:

* ``set_configuration`` or ``claim_interface`` with usbhid still attached fail with
  "[Errno 16] Resource busy";
* transfers before the host has set the configuration time out (the "bare find object"
  timeouts users reported);
* reading with no reply pending raises :class:`usb.core.USBTimeoutError` (never zeros).

Fault hooks: :meth:`SimulatedDlpc350Backend.inject_read_timeouts`,
:meth:`~SimulatedDlpc350Backend.inject_write_timeouts`,
:meth:`~SimulatedDlpc350Backend.drop_replies`, :meth:`~SimulatedDlpc350Backend.force_nack`,
:meth:`~SimulatedDlpc350Backend.disconnect` / :meth:`~SimulatedDlpc350Backend.reconnect`.
"""

from __future__ import annotations

import array
import errno
from dataclasses import dataclass, field

import usb.backend
import usb.core

from angvel.drivers.dmd.clock import Clock
from angvel.drivers.dmd.emulator import EmulatorBehaviour, SimulatedDlpc350
from angvel.drivers.dmd.errors import DmdProtocolError

_VENDOR_ID, _PRODUCT_ID = 0x0451, 0x6401
_OUT_EP, _IN_EP, _IN_EP_2 = 0x01, 0x81, 0x82
_STRINGS = {1: "Texas Instruments", 2: "DLPC350", 3: "SIM-LCR4500-0001"}
_LANGID_EN_US = 0x0409

# libusb error codes, with the errno pyusb attaches to them.
_TIMEOUT = ("Operation timed out", -7, errno.ETIMEDOUT)
_NO_DEVICE = ("No such device (it may have been disconnected)", -4, errno.ENODEV)
_BUSY = ("Resource busy", -6, errno.EBUSY)
_NOT_FOUND = ("Entity not found", -5, errno.ENOENT)
_PIPE = ("Pipe error", -9, errno.EPIPE)
_INVALID = ("Invalid parameter", -2, errno.EINVAL)


def _error(kind: tuple[str, int, int]) -> usb.core.USBError:
    return usb.core.USBError(kind[0], kind[1], kind[2])


def _timeout() -> usb.core.USBTimeoutError:
    return usb.core.USBTimeoutError(*_TIMEOUT)


@dataclass
class _DeviceDescriptor:
    bLength: int = 18
    bDescriptorType: int = 1
    bcdUSB: int = 0x0200
    bDeviceClass: int = 0
    bDeviceSubClass: int = 0
    bDeviceProtocol: int = 0
    bMaxPacketSize0: int = 64
    idVendor: int = _VENDOR_ID
    idProduct: int = _PRODUCT_ID
    bcdDevice: int = 0x0100
    iManufacturer: int = 1
    iProduct: int = 2
    iSerialNumber: int = 3
    bNumConfigurations: int = 1
    address: int = 7
    bus: int = 1
    port_number: int = 1
    port_numbers: tuple = (1,)
    speed: int = 2  # full speed


@dataclass
class _ConfigurationDescriptor:
    bLength: int = 9
    bDescriptorType: int = 2
    wTotalLength: int = 9 + 2 * (9 + 9) + 3 * 7
    bNumInterfaces: int = 2
    bConfigurationValue: int = 1
    iConfiguration: int = 0
    bmAttributes: int = 0xC0
    bMaxPower: int = 250
    extra_descriptors: list = field(default_factory=list)


@dataclass
class _InterfaceDescriptor:
    bInterfaceNumber: int
    bNumEndpoints: int
    bLength: int = 9
    bDescriptorType: int = 4
    bAlternateSetting: int = 0
    bInterfaceClass: int = 3  # HID
    bInterfaceSubClass: int = 0
    bInterfaceProtocol: int = 0
    iInterface: int = 0
    extra_descriptors: list = field(default_factory=list)


@dataclass
class _EndpointDescriptor:
    bEndpointAddress: int
    bLength: int = 7
    bDescriptorType: int = 5
    bmAttributes: int = 3  # interrupt
    wMaxPacketSize: int = 64
    bInterval: int = 1
    bRefresh: int = 0
    bSynchAddress: int = 0
    extra_descriptors: list = field(default_factory=list)


_ENDPOINTS = {0: (_IN_EP, _OUT_EP), 1: (_IN_EP_2,)}


@dataclass(frozen=True)
class _DeviceId:
    """What ``enumerate_devices`` yields; a new one after every re-enumeration, so that
    pyusb objects of the old enumeration stay dead."""

    generation: int


@dataclass
class _Handle:
    device: _DeviceId


@dataclass
class UsbFaults:
    """Pending USB faults: read_timeouts / write_timeouts: the next N IN / OUT transfers
    time out (a reply already queued stays queued and arrives late); drop_replies: the
    replies to the next N messages are lost."""

    read_timeouts: int = 0
    write_timeouts: int = 0
    drop_replies: int = 0


class SimulatedDlpc350Backend(usb.backend.IBackend):
    """pyusb backend presenting one simulated LightCrafter 4500.

    device: the :class:`~angvel.drivers.dmd.emulator.SimulatedDlpc350` behind it (a new one from
    ``clock`` and ``behaviour`` if None); kernel_driver_attached: start with usbhid bound to
    both interfaces (Linux; False is like Windows with a libusb driver installed by Zadig).
    ``wire_log`` records every transfer as ("out" | "in", bytes).
    """

    def __init__(
        self,
        device: SimulatedDlpc350 | None = None,
        *,
        clock: Clock | None = None,
        behaviour: EmulatorBehaviour | None = None,
        kernel_driver_attached: bool = True,
    ) -> None:
        super().__init__()
        self.device = device if device is not None else SimulatedDlpc350(clock, behaviour)
        self.faults = UsbFaults()
        self.wire_log: list[tuple[str, bytes]] = []
        self._connected = True
        self._generation = 0
        self._kernel_driver_default = kernel_driver_attached
        self._kernel_drivers: set[int] = {0, 1} if kernel_driver_attached else set()
        self._claimed: set[int] = set()
        self._host_configured = False
        self._was_on_bus = True

    # --- fault hooks -----------------------------------------------------------------------

    def inject_read_timeouts(self, count: int = 1) -> None:
        """The next ``count`` IN transfers time out; queued replies stay queued."""
        self.faults.read_timeouts += count

    def inject_write_timeouts(self, count: int = 1) -> None:
        """The next ``count`` OUT transfers time out without reaching the device."""
        self.faults.write_timeouts += count

    def drop_replies(self, count: int = 1) -> None:
        """The replies to the next ``count`` messages are lost (the host's reads time out)."""
        self.faults.drop_replies += count

    def force_nack(self, opcode: int | None = None, count: int = 1) -> None:
        """Refuse the next ``count`` messages with ``opcode`` (None: any opcode)."""
        self.device.forced_nacks.extend([opcode] * count)

    def disconnect(self) -> None:
        """Unplug: every transfer raises a no-device error and the device is not enumerated."""
        self._connected = False

    def reconnect(self) -> None:
        """Plug back in: a new enumeration (old pyusb objects stay invalid), usbhid bound
        again if it was bound at the start, configuration not yet set by the host."""
        self._connected = True
        self._re_enumerate()

    def _re_enumerate(self) -> None:
        self._generation += 1
        self._claimed.clear()
        # The operating system binds usbhid again to a freshly enumerated device.
        self._kernel_drivers = {0, 1} if self._kernel_driver_default else set()
        self._host_configured = False
        self.device.usb_reset()

    # --- presence ----------------------------------------------------------------------------

    def _present(self) -> bool:
        on_bus = self.device.on_bus
        if on_bus and not self._was_on_bus:
            # Came back from a software reset: the host sees a fresh enumeration.
            self._re_enumerate()
        self._was_on_bus = on_bus
        return self._connected and on_bus

    def _check(self, handle: _Handle) -> None:
        if not self._present() or handle.device.generation != self._generation:
            raise _error(_NO_DEVICE)

    # --- IBackend: enumeration and descriptors -----------------------------------------------

    def enumerate_devices(self):
        """Yield the device identifier while the device is plugged in and on the bus."""
        if self._present():
            yield _DeviceId(self._generation)

    def get_parent(self, dev):
        """No hub is simulated."""
        return None

    def get_device_descriptor(self, dev):
        """The LightCrafter 4500's device descriptor."""
        return _DeviceDescriptor()

    def get_configuration_descriptor(self, dev, config):
        """The single configuration (logical index 0)."""
        if config != 0:
            raise IndexError(f"configuration index {config} out of range")
        return _ConfigurationDescriptor()

    def get_interface_descriptor(self, dev, intf, alt, config):
        """Interfaces 0 and 1 (HID), alternate setting 0 only."""
        if config != 0 or alt != 0 or intf not in _ENDPOINTS:
            raise IndexError(f"interface {intf} alt {alt} config {config} out of range")
        return _InterfaceDescriptor(intf, len(_ENDPOINTS[intf]))

    def get_endpoint_descriptor(self, dev, ep, intf, alt, config):
        """Interrupt endpoints of interface ``intf``."""
        self.get_interface_descriptor(dev, intf, alt, config)
        eps = _ENDPOINTS[intf]
        if not 0 <= ep < len(eps):
            raise IndexError(f"endpoint index {ep} out of range")
        return _EndpointDescriptor(eps[ep])

    # --- IBackend: device handling -----------------------------------------------------------

    def open_device(self, dev):
        """A handle, or a no-device error if the device is gone or ``dev`` is stale."""
        if not self._present() or dev.generation != self._generation:
            raise _error(_NO_DEVICE)
        return _Handle(dev)

    def close_device(self, dev_handle):
        """Nothing to free."""

    def set_configuration(self, dev_handle, config_value):
        """Select configuration 1 (or 0); refused while usbhid holds an interface."""
        self._check(dev_handle)
        if self._kernel_drivers:
            raise _error(_BUSY)
        if config_value not in (0, 1):
            raise _error(_NOT_FOUND)
        self._claimed.clear()
        self._host_configured = config_value == 1

    def get_configuration(self, dev_handle):
        """1: the operating system configured the device when it enumerated it."""
        self._check(dev_handle)
        return 1

    def set_interface_altsetting(self, dev_handle, intf, altsetting):
        """Only alternate setting 0 exists."""
        self._check(dev_handle)
        if intf not in _ENDPOINTS or altsetting != 0:
            raise _error(_NOT_FOUND)

    def claim_interface(self, dev_handle, intf):
        """Claim ``intf``; busy if usbhid is still attached to it."""
        self._check(dev_handle)
        if intf not in _ENDPOINTS:
            raise _error(_NOT_FOUND)
        if intf in self._kernel_drivers:
            raise _error(_BUSY)
        self._claimed.add(intf)

    def release_interface(self, dev_handle, intf):
        """Release ``intf``."""
        self._check(dev_handle)
        self._claimed.discard(intf)

    def is_kernel_driver_active(self, dev_handle, intf):
        """True while usbhid is bound to ``intf``."""
        self._check(dev_handle)
        if intf not in _ENDPOINTS:
            raise _error(_NOT_FOUND)
        return intf in self._kernel_drivers

    def detach_kernel_driver(self, dev_handle, intf):
        """Unbind usbhid from ``intf`` (not-found error if none is bound)."""
        self._check(dev_handle)
        if intf not in self._kernel_drivers:
            raise _error(_NOT_FOUND)
        self._kernel_drivers.discard(intf)

    def attach_kernel_driver(self, dev_handle, intf):
        """Bind usbhid to ``intf`` again (busy if the host still claims it)."""
        self._check(dev_handle)
        if intf in self._claimed:
            raise _error(_BUSY)
        self._kernel_drivers.add(intf)

    def reset_device(self, dev_handle):
        """USB reset: unread replies and partial messages are lost, device state survives."""
        self._check(dev_handle)
        self._claimed.clear()
        self.device.usb_reset()

    def clear_halt(self, dev_handle, ep):
        """Nothing halts."""
        self._check(dev_handle)

    # --- IBackend: transfers -------------------------------------------------------------------

    def _check_transfer(self, dev_handle: _Handle, ep: int, intf: int, expected_ep: int) -> None:
        self._check(dev_handle)
        if ep != expected_ep or intf != 0:
            raise _error(_INVALID)
        if intf not in self._claimed:
            raise _error(_BUSY)
        if not self._host_configured:
            raise _timeout()

    def intr_write(self, dev_handle, ep, intf, data, timeout):
        """Send one report to the device; returns the bytes written."""
        self._check_transfer(dev_handle, ep, intf, _OUT_EP)
        if self.faults.write_timeouts:
            self.faults.write_timeouts -= 1
            self.device.clock.sleep(timeout / 1000.0)
            raise _timeout()
        report = bytes(data)
        self.wire_log.append(("out", report))
        before = self.device.pending_reports
        try:
            self.device.receive(report)
        except DmdProtocolError:
            # A report of the wrong size: the device stalls the endpoint.
            raise _error(_PIPE) from None
        if self.faults.drop_replies and self.device.pending_reports > before:
            self.faults.drop_replies -= 1
            self.device.discard_reports(before)
        return len(report)

    def intr_read(self, dev_handle, ep, intf, buff, timeout):
        """Fill ``buff`` with the next reply report; time out if none is pending."""
        self._check_transfer(dev_handle, ep, intf, _IN_EP)
        report = None
        if self.faults.read_timeouts:
            self.faults.read_timeouts -= 1
        else:
            report = self.device.take_report()
        if report is None:
            # The real read blocks for the whole timeout before failing.
            self.device.clock.sleep(timeout / 1000.0)
            raise _timeout()
        self.wire_log.append(("in", report))
        n = min(len(buff), len(report))
        buff[:n] = array.array("B", report[:n])
        return n

    def ctrl_transfer(self, dev_handle, bmRequestType, bRequest, wValue, wIndex, data, timeout):
        """Standard GET_DESCRIPTOR for string descriptors; anything else stalls."""
        self._check(dev_handle)
        if bmRequestType == 0x80 and bRequest == 6 and wValue >> 8 == 3:
            index = wValue & 0xFF
            if index == 0:
                desc = bytes([4, 3]) + _LANGID_EN_US.to_bytes(2, "little")
            elif index in _STRINGS:
                text = _STRINGS[index].encode("utf-16-le")
                desc = bytes([2 + len(text), 3]) + text
            else:
                raise _error(_PIPE)
            n = min(len(data), len(desc))
            data[:n] = array.array("B", desc[:n])
            return n
        raise _error(_PIPE)
