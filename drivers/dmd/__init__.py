"""The DMD: a TI DLP LightCrafter 4500 (DLPC350 controller) that plays validation videos.

Modules, bottom up:

* ``protocol`` — 64-byte HID reports, messages, replies, multi-report reassembly, NACK;
* ``commands`` — typed DLPC350 commands (opcodes, payload encodings, reply decodings);
* ``rules`` / ``sequence`` — the device's timing and LUT rules; a checked pattern sequence;
* ``usb_transport`` — pyusb transport (find, detach usbhid, configure, timeouts, retries);
* ``controller`` — the command set as methods, with TI's waits and read-back polls;
* ``bitplanes`` / ``video`` — binary frames (drawn on the diamond mirror array by
  :mod:`angvel.instrument.optics.dmd_render`) packed into 24-bit video-port frames;
* ``base`` — the abstract DMD device: template methods, state machine, async upload, and
  device-neutral playback states, identity and diagnostics (what the rest of angvel uses);
* ``lightcrafter`` — the LightCrafter 4500 adapter, which decodes the DLPC350's registers;
* ``qt_video`` — the video port: frames shown on a pixel-exact display output (Qt);
* ``emulator`` / ``emulator_usb`` — the simulated DLPC350 and its pyusb backend;
* ``clock`` — real and manual time sources.

Importing this package imports nothing that needs pyusb; the USB modules do.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from angvel.drivers.dmd.errors import DmdError

__all__ = ["BUILTIN_DISPLAY_KINDS", "BUILTIN_KINDS", "DISPLAY_DRIVERS_GROUP", "DMD_DRIVERS_GROUP",
           "display_registry", "dmd_registry"]

#: ``[dmd] kind`` of the built-in DMDs: short name → "module:class" (imported when looked up):
#: the DLPC350 emulator (the virtual bench's), the LightCrafter 4500 driver.
BUILTIN_KINDS = {
    "simulated": "angvel.drivers.dmd.emulator:SimulatedDlpc350",
    "lightcrafter": "angvel.drivers.dmd.lightcrafter:LightCrafter4500",
}
#: ``[display] kind`` of the built-in video ports: the emulator's in-process port (the virtual
#: bench's), a Qt window on a screen.
BUILTIN_DISPLAY_KINDS = {
    "simulated": "angvel.drivers.bench.video_port:SimulatedVideoPort",
    "qt": "angvel.drivers.dmd.qt_video:QtVideoPort",
}
#: Entry-point groups of third-party DMDs (subclasses of :class:`~angvel.drivers.dmd.base.DmdDevice`)
#: and video ports (:class:`~angvel.drivers.dmd.base.VideoPort`).
DMD_DRIVERS_GROUP = "angvel.dmd_drivers"
DISPLAY_DRIVERS_GROUP = "angvel.display_drivers"


def dmd_registry() -> Mapping[str, Any]:
    """``[dmd] kind`` → DMD class (read-only): the built-in kinds and the third-party ones of
    entry-point group ``angvel.dmd_drivers`` (:class:`angvel.drivers.registry.DeviceRegistry`),
    imported when looked up. Raises DmdError for a third-party name that clashes with a built-in's."""
    from angvel.drivers.registry import DeviceRegistry

    return DeviceRegistry("DMD kind", BUILTIN_KINDS, DMD_DRIVERS_GROUP, DmdError)


def display_registry() -> Mapping[str, Any]:
    """``[display] kind`` (the DMD's video port) → video-port class (read-only): the built-in
    kinds and the third-party ones of entry-point group ``angvel.display_drivers``, imported
    when looked up. It lives with the DMD, whose port it is (the display package is the
    pixel-exact windows both screens use). Raises DmdError for a clash with a built-in name."""
    from angvel.drivers.registry import DeviceRegistry

    return DeviceRegistry("display kind", BUILTIN_DISPLAY_KINDS, DISPLAY_DRIVERS_GROUP, DmdError)
