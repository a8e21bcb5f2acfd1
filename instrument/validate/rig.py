"""What a validation run needs from a rig, and the rig configuration file (data only).

A *rig* is the SLM, the DMD with its video port, and the DAQ behind the photodetector. The
validation (:mod:`angvel.instrument.validate.run`) talks to any rig through :class:`ValidationRig`;
the concrete rigs — the virtual bench and the hardware rig — are built from a
:class:`RigConfig` by :func:`angvel.drivers.bench.build_rig`, so ``instrument`` never imports a
device class.

Rig file (TOML), one table per device; ``kind`` chooses real or simulated::

    [rig]
    name = "lab"
    clock = "free"            # virtual bench only: "free" (simulated time) or "paced" (real time)
    seed = 1                  # of the simulated noise
    imperfections = "default" # or "none" (virtual bench)

    [slm]
    kind = "qt"               # "simulated" | "qt" (a screen) | "external" (not driven by angvel)
    model = "SDE1024"
    screen = "HDMI-1"         # qt only: name or index

    [dmd]
    kind = "lightcrafter"     # "simulated" (DLPC350 emulator) | "lightcrafter" (USB)

    [display]                 # the DMD's video port
    kind = "qt"               # "simulated" (needs dmd simulated) | "qt" (needs dmd lightcrafter)
    screen = "HDMI-2"

    [daq]
    kind = "serial"           # "bench" (the bench's simulated detector) | a angvel.drivers.daq registry name
    range_v = 5.0
    options = { url = "/dev/ttyACM0" }   # the driver's own options (serial: url)

What may be combined, and why: a simulated detector (``daq.kind = "bench"``) sees only the
simulated mirrors, so it needs ``dmd.kind = "simulated"``, and a real DAQ needs the real DMD;
the emulator's video port is in-process (``display.kind = "simulated"``), the LightCrafter's is
a screen (``"qt"``); with a simulated DMD the light comes from the bench's SLM model, which may
also show the hologram on a real screen (``slm.kind = "qt"``); a real DMD needs real light
(``slm.kind`` "qt" or "external"). Every error names the key.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from angvel.instrument.errors import ParameterError

SLM_KINDS = ("simulated", "qt", "external")
DMD_KINDS = ("simulated", "lightcrafter")
DISPLAY_KINDS = ("simulated", "qt")
CLOCKS = ("free", "paced")
IMPERFECTIONS = ("default", "none")


class RigConfigError(ParameterError):
    """A rig file or table is malformed or combines devices that cannot work together; the
    message names the key."""


@dataclass(frozen=True)
class AcquisitionSettings:
    """How the DAQ records a video: ``rate_hz`` (Hz), input range ±``range_v`` (V), channel,
    and ``dark_s``: seconds of dark mirrors recorded before and after the video (for the
    background)."""

    rate_hz: float = 100_000.0
    range_v: float = 5.0
    channel: int = 0
    dark_s: float = 0.1


@dataclass(frozen=True, eq=False)
class Recording:
    """The DAQ's samples while a video played.

    samples: float64 V, sample 0 at the start of the acquisition; fs_hz; frame_start_s: when
    binary frame k appeared on the mirrors, s after sample 0 (one per binary frame);
    frame_duration_s: how long each binary frame stays; dark_before_s / dark_after_s:
    (start, stop) in s of stretches with every mirror off; lost_samples: samples the DAQ lost
    (0 on a healthy link).
    """

    samples: np.ndarray
    fs_hz: float
    frame_start_s: np.ndarray
    frame_duration_s: float
    dark_before_s: tuple[float, float]
    dark_after_s: tuple[float, float]
    lost_samples: int = 0


class ValidationRig(Protocol):
    """A rig the validation can drive (see :mod:`angvel.drivers.bench`)."""

    name: str

    @property
    def panel(self) -> Any:
        """The :class:`angvel.instrument.optics.slm_models.SLMModel` holograms must be designed for."""

    def show_hologram(self, hologram: Any) -> None:
        """Show a :class:`angvel.instrument.optics.hologram.Hologram` on the SLM (and wait for it)."""

    def upload(self, video: Any) -> Any:
        """Configure, validate and start a :class:`angvel.drivers.dmd.video.DmdVideo` on the DMD."""

    def record(self, video: Any, acquisition: AcquisitionSettings) -> Recording:
        """Play the uploaded video on the video port while the DAQ records; return it."""

    def describe(self) -> dict:
        """What the rig is (devices, imperfections) as a plain dict for the report."""

    def close(self) -> None:
        """Release every device."""


@dataclass(frozen=True)
class DeviceChoice:
    """One device of a rig: ``kind`` and its other keys (``options``)."""

    kind: str
    options: dict = field(default_factory=dict)


@dataclass(frozen=True)
class RigConfig:
    """A validated rig file (see the module docstring)."""

    name: str
    clock: str
    seed: int
    imperfections: str
    slm: DeviceChoice
    dmd: DeviceChoice
    display: DeviceChoice
    daq: DeviceChoice

    @property
    def is_virtual(self) -> bool:
        """True when the light is simulated (simulated DMD and bench DAQ)."""
        return self.dmd.kind == "simulated"

    @classmethod
    def virtual(cls, imperfections: str = "default", seed: int = 0, clock: str = "free") -> "RigConfig":
        """The all-simulated virtual bench."""
        return rig_from_dict(
            {
                "rig": {"name": "virtual", "clock": clock, "seed": seed, "imperfections": imperfections},
                "slm": {"kind": "simulated"},
                "dmd": {"kind": "simulated"},
                "display": {"kind": "simulated"},
                "daq": {"kind": "bench"},
            }
        )


_TABLES = {"rig", "slm", "dmd", "display", "daq"}
_RIG_KEYS = {"name", "clock", "seed", "imperfections"}
_DEVICE_KEYS = {
    "slm": {"kind", "model", "screen", "serial", "settle_s"},
    "dmd": {"kind"},
    "display": {"kind", "screen"},
    "daq": {"kind", "range_v", "options"},
}


def _kind(d: dict, table: str, allowed: tuple[str, ...] | None) -> str:
    if "kind" not in d:
        raise RigConfigError(f"{table}.kind is required")
    kind = d["kind"]
    if not isinstance(kind, str) or (allowed is not None and kind not in allowed):
        want = f"one of {allowed}" if allowed else "a string"
        raise RigConfigError(f"{table}.kind must be {want}, got {kind!r}")
    return kind


def rig_from_dict(d: dict) -> RigConfig:
    """Validate a rig table (as read from TOML). Raises RigConfigError naming the key."""
    if not isinstance(d, dict):
        raise RigConfigError(f"a rig configuration must be a table, got {type(d).__name__}")
    for key in d:
        if key not in _TABLES:
            raise RigConfigError(f"unknown table {key!r} in the rig file; allowed: {sorted(_TABLES)}")
    tables = {}
    for name in sorted(_TABLES):
        t = d.get(name, {} if name == "rig" else None)
        if t is None:
            raise RigConfigError(f"[{name}] is required in the rig file")
        if not isinstance(t, dict):
            raise RigConfigError(f"[{name}] must be a table, got {t!r}")
        allowed = _RIG_KEYS if name == "rig" else _DEVICE_KEYS[name]
        for key in t:
            if key not in allowed:
                raise RigConfigError(f"unknown key {name}.{key}; allowed: {sorted(allowed)}")
        tables[name] = t
    rig = tables["rig"]
    name = rig.get("name", "rig")
    if not isinstance(name, str) or not name:
        raise RigConfigError(f"rig.name must be a non-empty string, got {name!r}")
    clock = rig.get("clock", "free")
    if clock not in CLOCKS:
        raise RigConfigError(f"rig.clock must be one of {CLOCKS}, got {clock!r}")
    seed = rig.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise RigConfigError(f"rig.seed must be an integer >= 0, got {seed!r}")
    imperfections = rig.get("imperfections", "default")
    if imperfections not in IMPERFECTIONS:
        raise RigConfigError(f"rig.imperfections must be one of {IMPERFECTIONS}, got {imperfections!r}")
    slm_kind = _kind(tables["slm"], "slm", SLM_KINDS)
    dmd_kind = _kind(tables["dmd"], "dmd", DMD_KINDS)
    display_kind = _kind(tables["display"], "display", DISPLAY_KINDS)
    daq_kind = _kind(tables["daq"], "daq", None)
    for table, kind in (("slm", slm_kind), ("display", display_kind)):
        if kind == "qt" and "screen" not in tables[table]:
            raise RigConfigError(f"{table}.screen (a name or an index) is required for {table}.kind = 'qt'")
    if "range_v" in tables["daq"]:
        r = tables["daq"]["range_v"]
        if isinstance(r, bool) or not isinstance(r, (int, float)) or not math.isfinite(r) or r <= 0:
            raise RigConfigError(f"daq.range_v must be a positive number of volts, got {r!r}")
    if not isinstance(tables["daq"].get("options", {}), dict):
        raise RigConfigError(f"daq.options must be a table, got {tables['daq']['options']!r}")
    # what can work together
    if dmd_kind == "simulated" and display_kind != "simulated":
        raise RigConfigError(
            "display.kind must be 'simulated' with dmd.kind = 'simulated' (the emulator's video port "
            f"is in-process), got {display_kind!r}"
        )
    if dmd_kind == "lightcrafter" and display_kind != "qt":
        raise RigConfigError("display.kind must be 'qt' with dmd.kind = 'lightcrafter' (frames reach it over HDMI)")
    if dmd_kind == "simulated" and daq_kind != "bench":
        raise RigConfigError(
            f"daq.kind = {daq_kind!r} measures real light, but dmd.kind = 'simulated' makes none: "
            "use daq.kind = 'bench' (the simulated detector) or a real DMD"
        )
    if dmd_kind == "lightcrafter" and daq_kind == "bench":
        raise RigConfigError(
            "daq.kind = 'bench' sees only simulated mirrors; with dmd.kind = 'lightcrafter' use a real DAQ"
        )
    if dmd_kind == "lightcrafter" and slm_kind == "simulated":
        raise RigConfigError("slm.kind = 'simulated' makes no real light for dmd.kind = 'lightcrafter'; use 'qt' or 'external'")
    def choice(table: str) -> DeviceChoice:
        t = dict(tables[table])
        return DeviceChoice(t.pop("kind"), t)

    return RigConfig(name, clock, seed, imperfections, choice("slm"), choice("dmd"), choice("display"), choice("daq"))


def load_rig(path: str | Path) -> RigConfig:
    """Read and validate a rig TOML file. Raises RigConfigError (bad content, naming the key)
    or OSError (unreadable)."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise RigConfigError(f"rig file {str(p)!r} is not valid TOML: {exc}") from exc
    try:
        return rig_from_dict(data)
    except RigConfigError as exc:
        raise RigConfigError(f"rig file {str(p)!r}: {exc}") from exc
