"""What is attached to this computer and usable by angvel, and what is wrong (``angvel devices``).

Each probe looks at one kind of device and returns a list of :class:`Finding`: serial ports
(pyserial's ``serial.tools.list_ports``), the USB devices angvel drives (the DLP LightCrafter
4500 and the USB-bulk DAQ, found with pyusb's ``usb.core.find(find_all=True)``), the udev rule
for the LightCrafter, screens (Qt's ``QGuiApplication.screens()``, only when PySide6 is
installed) and NI-DAQmx devices (only when ``nidaqmx`` is installed). A finding that is a
problem carries its fix in one line.

Every probe takes what it looks through as a parameter (the list_ports function, the pyusb
backend, the file-mode check, the rule directories, the screen lister, the nidaqmx loader), so
the tests run them against the simulated pyusb backends and a pseudo-terminal. Probes never
open a serial port: opening one resets most microcontroller boards (DTR), so "can open" is a
check of the device node's permissions.
"""

from __future__ import annotations

import errno
import importlib
import os
import stat
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import usb.core
import usb.util

from angvel.drivers.daq.usb_bulk import TEST_PRODUCT_ID, TEST_VENDOR_ID
from angvel.drivers.dmd.usb_transport import LCR4500_PRODUCT_ID, LCR4500_VENDOR_ID
from angvel.instrument.errors import AngvelError, ParameterError

#: Finding statuses: usable / worth knowing / something to fix.
OK, NOTE, PROBLEM = "ok", "note", "problem"
STATUSES = (OK, NOTE, PROBLEM)
#: Finding kinds, in the order ``angvel devices`` prints them.
KINDS = ("serial", "usb", "screen", "ni")

#: USB devices angvel drives: (VID, PID) → what it is.
KNOWN_USB_DEVICES: Mapping[tuple[int, int], str] = {
    (LCR4500_VENDOR_ID, LCR4500_PRODUCT_ID): "DLP LightCrafter 4500 (DLPC350)",
    (TEST_VENDOR_ID, TEST_PRODUCT_ID): "angvel USB-bulk DAQ (pid.codes test ID)",
}
#: Where udev rules are looked for (the first is where an administrator installs them).
UDEV_RULE_DIRS = (Path("/etc/udev/rules.d"), Path("/usr/lib/udev/rules.d"), Path("/lib/udev/rules.d"))
#: The rule angvel ships for the LightCrafter, relative to the checkout.
LCR_RULE_FILE = "docs/udev/99-lightcrafter4500.rules"
LCR_RULE_FIX = (
    f"sudo cp {LCR_RULE_FILE} /etc/udev/rules.d/ && sudo udevadm control --reload-rules "
    "&& sudo udevadm trigger (from the angvel checkout), then replug the EVM"
)
LIBUSB_FIX = "install libusb-1.0 (Debian/Ubuntu: sudo apt install libusb-1.0-0; Fedora: sudo dnf install libusb1)"


class DiscoveryError(ParameterError):
    """A probe was given something it cannot use (an unknown status or kind)."""


@dataclass(frozen=True)
class Finding:
    """One thing a probe found: ``kind`` (one of :data:`KINDS`), ``name`` (a device path, a
    USB device, a screen, a check), a one-line ``summary``, ``status`` (``ok``: present and
    usable; ``note``: worth knowing; ``problem``: something to fix), the ``fix`` in one line
    (for notes and problems; "" when there is nothing to do) and ``details`` (plain values for
    ``--json``). Raises DiscoveryError for an unknown kind or status."""

    kind: str
    name: str
    summary: str
    status: str = OK
    fix: str = ""
    details: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise DiscoveryError(f"finding kind must be one of {', '.join(KINDS)}, got {self.kind!r}")
        if self.status not in STATUSES:
            raise DiscoveryError(f"finding status must be one of {', '.join(STATUSES)}, got {self.status!r}")

    def to_dict(self) -> dict[str, Any]:
        """The finding as plain data (JSON-ready)."""
        d = asdict(self)
        d["details"] = dict(self.details)
        return d


# --- serial ports ----------------------------------------------------------------------------


def default_list_ports() -> list[Any]:
    """pyserial's list of the serial ports (``ListPortInfo`` objects)."""
    from serial.tools import list_ports

    return list(list_ports.comports())


def user_can_open(path: str) -> bool:
    """True when this user may read and write the device node ``path`` (file modes only;
    nothing is opened)."""
    return os.access(path, os.R_OK | os.W_OK)


def _node_mode(path: str) -> tuple[str | None, str | None]:
    """(group name, mode string) of the node ``path``, or Nones when it cannot be stat'ed."""
    try:
        st = os.stat(path)
    except OSError:
        return None, None
    group: str | None = str(st.st_gid)
    try:
        import grp

        group = grp.getgrgid(st.st_gid).gr_name
    except (ImportError, KeyError):
        pass
    return group, stat.filemode(st.st_mode)


def _by_id_links(device: str, by_id_dir: Path) -> list[str]:
    """The stable ``/dev/serial/by-id`` names that point at ``device``."""
    try:
        entries = sorted(by_id_dir.iterdir())
    except OSError:
        return []
    real = os.path.realpath(device)
    return [str(p) for p in entries if os.path.realpath(p) == real]


def probe_serial(
    list_ports: Callable[[], Iterable[Any]] = default_list_ports,
    can_open: Callable[[str], bool] = user_can_open,
    by_id_dir: Path = Path("/dev/serial/by-id"),
) -> list[Finding]:
    """One finding per serial port that ``list_ports`` reports (pyserial ``ListPortInfo``-like
    objects: device, description, vid, pid, serial_number, manufacturer): its description,
    VID:PID, serial number, stable by-id names, and whether ``can_open(device)`` lets this user
    open it — a problem with the fix (the group to join) when not."""
    found: list[Finding] = []
    for port in list_ports():
        device = str(port.device)
        vid, pid = getattr(port, "vid", None), getattr(port, "pid", None)
        vid_pid = f"{vid:04x}:{pid:04x}" if vid is not None and pid is not None else None
        description = str(getattr(port, "description", "") or "n/a")
        serial_number = getattr(port, "serial_number", None)
        links = _by_id_links(device, by_id_dir)
        usable = bool(can_open(device))
        details = {
            "device": device,
            "description": description,
            "vid_pid": vid_pid,
            "serial_number": serial_number,
            "manufacturer": getattr(port, "manufacturer", None),
            "by_id": links,
            "can_open": usable,
        }
        parts = [description]
        parts.append(f"USB {vid_pid}" if vid_pid else "not a USB device")
        if serial_number:
            parts.append(f"s/n {serial_number}")
        if links:
            parts.append(f"also {links[0]}")
        summary = ", ".join(parts)
        if usable:
            found.append(Finding("serial", device, summary, OK, "", details))
            continue
        group, mode = _node_mode(device)
        if mode is None and not os.path.exists(device):
            found.append(Finding(
                "serial", device, f"{summary}; listed, but the device node {device} does not exist",
                PROBLEM, "replug the device; if it stays missing, check `dmesg` for the USB serial driver", details,
            ))
            continue
        who = f" (group {group!r}, mode {mode})" if mode else ""
        join = group if group and not group.isdigit() and group != "root" else "dialout"
        found.append(Finding(
            "serial", device, f"{summary}; permission denied: this user may not open {device}{who}",
            PROBLEM, f"sudo usermod -aG {join} $USER, then log out and in again", details,
        ))
    if not found:
        found.append(Finding("serial", "serial ports", "no serial port found", NOTE,
                             "plug in the DAQ (a USB-CDC board shows up as /dev/ttyACM*), check `dmesg`", {}))
    return found


# --- USB -------------------------------------------------------------------------------------


def _usb_string(dev: Any, attr: str) -> tuple[str | None, OSError | ValueError | None]:
    """A string descriptor of ``dev`` (``serial_number``, ``product``), or the error reading
    it (pyusb: USBError, or ValueError "no langid" when the device may not be opened)."""
    try:
        return getattr(dev, attr), None
    except (usb.core.USBError, ValueError) as exc:
        return None, exc


def _permission_error(exc: BaseException | None) -> bool:
    if exc is None:
        return False
    if isinstance(exc, ValueError):  # pyusb's "The device has no langid (permission issue, ...)"
        return "langid" in str(exc)
    return getattr(exc, "errno", None) == errno.EACCES or getattr(exc, "backend_error_code", None) == -3


def _usb_rule_fix(vid: int, pid: int) -> str:
    if (vid, pid) == (LCR4500_VENDOR_ID, LCR4500_PRODUCT_ID):
        return LCR_RULE_FIX
    return (
        f'add a udev rule like {LCR_RULE_FILE} for {vid:04x}:{pid:04x}: SUBSYSTEM=="usb", '
        f'ATTR{{idVendor}}=="{vid:04x}", ATTR{{idProduct}}=="{pid:04x}", MODE="0660", GROUP="plugdev", TAG+="uaccess"'
    )


def _usb_finding(dev: Any, what: str) -> Finding:
    vid, pid = int(dev.idVendor), int(dev.idProduct)
    vid_pid = f"{vid:04x}:{pid:04x}"
    where = f"bus {dev.bus} address {dev.address}"
    serial_number, err = _usb_string(dev, "serial_number")
    details: dict[str, Any] = {
        "vid_pid": vid_pid, "device": what, "bus": dev.bus, "address": dev.address,
        "serial_number": serial_number, "kernel_driver": None, "can_open": err is None,
    }
    name = f"{vid_pid} {what}"
    if err is not None:
        if _permission_error(err):
            return Finding("usb", name, f"{where}; permission denied: this user may not open it",
                           PROBLEM, _usb_rule_fix(vid, pid), details)
        return Finding("usb", name, f"{where}; cannot read its descriptors: {err}", PROBLEM,
                       "replug it (and check `dmesg`); if another program holds it, close that program", details)
    summary = f"{where}, s/n {serial_number}" if serial_number else where
    if (vid, pid) == (LCR4500_VENDOR_ID, LCR4500_PRODUCT_ID):
        try:
            held = [i for i in (0, 1) if dev.is_kernel_driver_active(i)]
        except NotImplementedError:  # Windows/macOS backends cannot tell: no kernel driver to detach
            held = []
        except (usb.core.USBError, ValueError) as exc:
            details["can_open"] = False
            fix = _usb_rule_fix(vid, pid) if _permission_error(exc) else "replug the EVM"
            return Finding("usb", name, f"{summary}; cannot ask which kernel driver holds it: {exc}",
                           PROBLEM, fix, details)
        if held:
            details["kernel_driver"] = f"usbhid on interface(s) {', '.join(map(str, held))}"
            return Finding(
                "usb", name,
                f"{summary}; the kernel's usbhid holds interface(s) {', '.join(map(str, held))} "
                "(angvel's driver detaches it when it opens the EVM and gives it back on close)",
                NOTE,
                "nothing for angvel; other pyusb tools must call dev.detach_kernel_driver(0) first "
                "(else 'Resource busy')",
                details,
            )
    return Finding("usb", name, summary, OK, "", details)


def probe_usb(
    backend: Any = None,
    known: Mapping[tuple[int, int], str] = KNOWN_USB_DEVICES,
) -> list[Finding]:
    """One finding per USB device with one of the ``known`` VID:PIDs that pyusb finds through
    ``backend`` (None: pyusb's default libusb backend; the tests pass the simulated ones):
    bus, address, serial number, whether this user may open it and, for the LightCrafter,
    whether usbhid holds it. No libusb, or enumeration failing, is a problem finding with its
    fix (never an exception)."""
    try:
        devices = list(usb.core.find(find_all=True, backend=backend))
    except usb.core.NoBackendError:
        return [Finding("usb", "USB backend", "pyusb found no USB backend (libusb-1.0 is missing): "
                        "the LightCrafter 4500 and the USB-bulk DAQ cannot be reached", PROBLEM, LIBUSB_FIX,
                        {"backend": None})]
    except usb.core.USBError as exc:
        fix = "run as a user with access to /dev/bus/usb, or install the udev rules" if _permission_error(exc) \
            else "check `dmesg` for USB errors"
        return [Finding("usb", "USB backend", f"cannot enumerate USB devices: {exc}", PROBLEM, fix, {})]
    found: list[Finding] = []
    try:
        for dev in devices:
            what = known.get((int(dev.idVendor), int(dev.idProduct)))
            if what is not None:
                found.append(_usb_finding(dev, what))
    finally:
        for dev in devices:
            usb.util.dispose_resources(dev)
    if not found:
        ids = ", ".join(f"{v:04x}:{p:04x} ({w})" for (v, p), w in known.items())
        found.append(Finding("usb", "USB devices", f"none of angvel's USB devices attached "
                             f"({len(devices)} other USB device(s)); looked for {ids}", NOTE, "",
                             {"other_devices": len(devices)}))
    return found


def installed_rule(rule_dirs: Sequence[Path], vendor_id: int, product_id: int) -> Path | None:
    """The first ``*.rules`` file in ``rule_dirs`` that names both ``vendor_id`` and
    ``product_id`` (as 4-digit hex), or None."""
    vid, pid = f"{vendor_id:04x}", f"{product_id:04x}"
    for d in rule_dirs:
        try:
            files = sorted(d.glob("*.rules"))
        except OSError:
            continue
        for f in files:
            try:
                text = f.read_text(errors="replace").lower()
            except OSError:
                continue
            if vid in text and pid in text:
                return f
    return None


def probe_udev(
    rule_dirs: Sequence[Path] = UDEV_RULE_DIRS,
    usb_findings: Sequence[Finding] = (),
    linux: bool = sys.platform.startswith("linux"),
) -> list[Finding]:
    """On Linux, whether a udev rule for the LightCrafter 4500 (0451:6401) is installed in
    ``rule_dirs``: a problem when it is missing and ``usb_findings`` hold a LightCrafter this
    user may not open, a note when it is just missing. Nothing off Linux."""
    if not linux:
        return []
    rule = installed_rule(rule_dirs, LCR4500_VENDOR_ID, LCR4500_PRODUCT_ID)
    if rule is not None:
        return [Finding("usb", "udev rule", f"LightCrafter 4500 rule installed: {rule}", OK, "", {"rule": str(rule)})]
    lcr = f"{LCR4500_VENDOR_ID:04x}:{LCR4500_PRODUCT_ID:04x}"
    denied = any(f.details.get("vid_pid") == lcr and f.details.get("can_open") is False for f in usb_findings)
    where = ", ".join(map(str, rule_dirs))
    return [Finding(
        "usb", "udev rule",
        f"no udev rule for the LightCrafter 4500 ({lcr}) in {where}: only root may open it",
        PROBLEM if denied else NOTE, LCR_RULE_FIX, {"rule": None, "looked_in": [str(d) for d in rule_dirs]},
    )]


# --- screens ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class ScreenReport:
    """A screen as the windowing system reports it: ``index`` in Qt's list, ``name``,
    geometry in logical px (``x``, ``y``, ``width``, ``height``), ``refresh_hz``,
    ``device_pixel_ratio``."""

    index: int
    name: str
    x: int
    y: int
    width: int
    height: int
    refresh_hz: float
    device_pixel_ratio: float


@dataclass(frozen=True)
class ScreenList:
    """What a screen lister saw: Qt's ``platform`` name ("xcb", "wayland", "offscreen", ...),
    the ``screens``, and ``offscreen_fallback``: True when no display was reachable and the
    offscreen platform was used instead (its screen is virtual, not a monitor)."""

    platform: str
    screens: tuple[ScreenReport, ...]
    offscreen_fallback: bool = False


def qt_screen_list(environ: Mapping[str, str] | None = None) -> ScreenList:
    """The screens through PySide6 (``QGuiApplication.screens()``). With no display
    (Linux, neither DISPLAY nor WAYLAND_DISPLAY set, no QT_QPA_PLATFORM) Qt is started on its
    offscreen platform, which this process keeps afterwards. Raises ImportError without PySide6."""
    import PySide6  # noqa: F401  (ImportError: the caller reports the missing extra)

    env = os.environ if environ is None else environ
    fallback = False
    from PySide6 import QtGui

    if QtGui.QGuiApplication.instance() is None and sys.platform.startswith("linux") and not (
        env.get("DISPLAY") or env.get("WAYLAND_DISPLAY") or env.get("QT_QPA_PLATFORM")
    ):
        os.environ["QT_QPA_PLATFORM"] = "offscreen"
        fallback = True
    from angvel.drivers.display.qt import qt_application

    app = qt_application()
    screens = []
    for i, s in enumerate(QtGui.QGuiApplication.screens()):
        g = s.geometry()
        screens.append(ScreenReport(i, s.name(), g.x(), g.y(), g.width(), g.height(),
                                    float(s.refreshRate()), float(s.devicePixelRatio())))
    return ScreenList(str(app.platformName()), tuple(screens), fallback)


def _panel_matches(width: int, height: int) -> list[str]:
    """The devices whose native mode is ``width`` × ``height``: the LightCrafter's video port
    and the SLM panels angvel knows."""
    from angvel.drivers.dmd.lightcrafter import LCR4500_CONSTRAINTS
    from angvel.instrument.optics.slm_models import SLM_MODELS

    out = []
    if (width, height) == (LCR4500_CONSTRAINTS.columns, LCR4500_CONSTRAINTS.rows):
        out.append("LightCrafter 4500 video port")
    out += [f"SLM {m.name}" for m in SLM_MODELS.values() if (m.width, m.height) == (width, height)]
    return out


def probe_screens(list_screens: Callable[[], ScreenList] = qt_screen_list) -> list[Finding]:
    """One finding per screen (name, geometry, refresh rate, and which of angvel's panels has
    that native size), through ``list_screens``; a note when PySide6 is missing (screens not
    looked for) or when only the offscreen platform could be used."""
    try:
        listed = list_screens()
    except ImportError:
        return [Finding("screen", "screens", "PySide6 is not installed: screens (SLM, DMD video port) not looked for",
                        NOTE, "pip install 'angvel[gui]'", {})]
    except AngvelError as exc:  # the display layer's DisplayBackendError: Qt is there but unusable
        return [Finding("screen", "screens", f"Qt cannot list the screens: {exc}", PROBLEM,
                        "run angvel devices in a desktop session (or set QT_QPA_PLATFORM)", {})]
    found: list[Finding] = []
    if listed.offscreen_fallback or listed.platform == "offscreen":
        why = "no display (DISPLAY and WAYLAND_DISPLAY unset)" if listed.offscreen_fallback else "QT_QPA_PLATFORM=offscreen"
        found.append(Finding(
            "screen", "display", f"{why}: Qt ran on its offscreen platform; the screen below is virtual, not a monitor",
            NOTE, "run angvel devices in the desktop session the SLM and the DMD's HDMI are attached to",
            {"platform": listed.platform},
        ))
    for s in listed.screens:
        matches = _panel_matches(s.width, s.height)
        fits = f"; native size of: {', '.join(matches)}" if matches else ""
        summary = (f"{s.width}x{s.height} px at ({s.x}, {s.y}), {s.refresh_hz:.4g} Hz, "
                   f"devicePixelRatio {s.device_pixel_ratio:g}, platform {listed.platform}{fits}")
        found.append(Finding("screen", f"{s.index}: {s.name or '(no name)'}", summary, OK, "",
                             {**asdict(s), "platform": listed.platform, "fits": matches}))
    if not listed.screens:
        found.append(Finding("screen", "screens", f"Qt ({listed.platform}) reports no screen", PROBLEM,
                             "connect and switch on the monitors (SLM, LightCrafter HDMI)", {"platform": listed.platform}))
    return found


# --- NI-DAQmx ----------------------------------------------------------------------------------


def _import_nidaqmx() -> Any:
    return importlib.import_module("nidaqmx")


def probe_ni(load_nidaqmx: Callable[[], Any] = _import_nidaqmx) -> list[Finding]:
    """One finding per NI-DAQmx device (``nidaqmx.system.System.local().devices``: name,
    product type, serial number) when the ``nidaqmx`` package loads through ``load_nidaqmx``;
    a note when it is not installed, a problem when NI's runtime is missing."""
    try:
        nidaqmx = load_nidaqmx()
        system_mod = getattr(nidaqmx, "system", None) or importlib.import_module("nidaqmx.system")
        errors_mod = getattr(nidaqmx, "errors", None) or importlib.import_module("nidaqmx.errors")
    except ImportError:
        return [Finding("ni", "nidaqmx", "the nidaqmx package is not installed: NI devices not looked for",
                        NOTE, "pip install 'angvel[ni]' (and NI's NI-DAQmx runtime)", {})]
    try:
        devices = list(system_mod.System.local().devices)
        found = []
        for d in devices:
            serial = f"{int(d.serial_num):X}" if getattr(d, "serial_num", None) else None
            product = str(d.product_type)
            found.append(Finding("ni", str(d.name), f"{product}" + (f", s/n {serial}" if serial else ""), OK, "",
                                 {"device": str(d.name), "product_type": product, "serial_number": serial}))
    except errors_mod.Error as exc:
        return [Finding("ni", "NI-DAQmx runtime", f"nidaqmx is installed but NI's runtime cannot be used: {exc}",
                        PROBLEM, "install NI-DAQmx from NI (Linux: python -m nidaqmx installdriver)", {})]
    if not found:
        found.append(Finding("ni", "NI-DAQmx", "the NI-DAQmx runtime reports no device", NOTE,
                             "plug in the device and check it in NI MAX / nilsdev", {}))
    return found


# --- all of it ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class DiscoverySetup:
    """What :func:`discover` looks through: ``list_ports`` (pyserial's), ``can_open`` (the
    file-mode check of a device node), the ``usb_backends`` (None: pyusb's default libusb
    backend), the udev ``rule_dirs``, ``list_screens`` (None: do not look for screens),
    ``load_nidaqmx`` (None: do not look for NI devices), ``linux`` (check udev rules),
    ``as_root`` (say that the permission checks are root's, not the lab user's)."""

    list_ports: Callable[[], Iterable[Any]] = default_list_ports
    can_open: Callable[[str], bool] = user_can_open
    by_id_dir: Path = Path("/dev/serial/by-id")
    usb_backends: tuple[Any, ...] = (None,)
    rule_dirs: tuple[Path, ...] = UDEV_RULE_DIRS
    list_screens: Callable[[], ScreenList] | None = qt_screen_list
    load_nidaqmx: Callable[[], Any] | None = _import_nidaqmx
    linux: bool = sys.platform.startswith("linux")
    as_root: bool = hasattr(os, "geteuid") and os.geteuid() == 0


def discover(setup: DiscoverySetup | None = None) -> dict[str, list[Finding]]:
    """Run every probe of ``setup`` (default: this machine): findings by kind, in the order
    of :data:`KINDS`."""
    s = setup if setup is not None else DiscoverySetup()
    usb_found: list[Finding] = []
    for backend in s.usb_backends:
        usb_found += probe_usb(backend)
    usb_found += probe_udev(s.rule_dirs, usb_found, s.linux)
    serial_found = probe_serial(s.list_ports, s.can_open, s.by_id_dir)
    if s.as_root:
        serial_found.append(Finding(
            "serial", "permissions", "running as root: every device node is open to root, so these checks say "
            "nothing about the lab user's access", NOTE, "run angvel devices as the lab user to check its permissions", {},
        ))
    return {
        "serial": serial_found,
        "usb": usb_found,
        "screen": probe_screens(s.list_screens) if s.list_screens is not None else [],
        "ni": probe_ni(s.load_nidaqmx) if s.load_nidaqmx is not None else [],
    }
