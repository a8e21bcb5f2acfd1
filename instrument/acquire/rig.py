"""Rig configuration: one TOML file for a whole rig — the DAQ driver with its settings, the SLM,
the DMD and its video port, the scene, fitter preset and Ω model, processing and recording —
validated completely when it is loaded. The live path (``angvel measure``, ``angvel daemon``,
the lab window) uses ``[daq]``, ``[analysis]``, ``[processing]`` and ``[recording]``; the
validation (``angvel validate``, the wizard) uses ``[slm]``, ``[dmd]``, ``[display]`` and the
DAQ. Every one of them gets its devices from :func:`angvel.drivers.compose.build_rig`, in the
command-line layer; this module is data only and builds no device (the DAQ registry is
looked up when a file is loaded, to check the driver's name and options, never on import).

Every error names the key (``daq.driver``, ``slm.kind``, ``daq.options.url``) and the
offending value; unknown sections and keys are errors, not silently ignored
(INSTRUMENT_ANCHORS lesson 13). Without a file, :func:`virtual_bench` is the default rig: the
simulated serial DAQ on a pseudo-terminal streaming the paper scene's flow in real time, and
the virtual bench's simulated SLM, emulated DMD and video port for validation.

Example (docs/daemon.md and docs/validation.md have every key; docs/rigs/ has whole rigs)::

    [rig]
    name = "bench A"

    [daq]
    driver = "serial"          # serial | usb-bulk | nidaqmx | sim-serial | bench
    rate_hz = 100000.0
    range_v = 10.0
    channel = 0

    [daq.options]              # the driver's own options
    url = "/dev/serial/by-id/usb-angvel_SIM-DAQ-1-if00"

    [slm]                      # validation: the SLM
    kind = "qt"                # simulated | qt (a screen) | external (not driven by angvel)
    model = "SDE1024"
    screen = "HDMI-1"

    [dmd]
    kind = "lightcrafter"      # simulated (the DLPC350 emulator) | lightcrafter
    transport = "usb"          # lightcrafter: usb (the device) | emulated (the DLPC350 emulator)

    [display]                  # the DMD's video port
    kind = "qt"                # simulated (with dmd simulated) | qt (with dmd lightcrafter)
    screen = "HDMI-2"

    [analysis]
    scene = "paper"            # a built-in name, a .toml path, or an inline [analysis.scene] table
    preset = "fast"            # the preset the default model was trained on
    model = "default"          # none, default, paper-ideal, paper-mlp or a path to an .onnx model

    [recording]
    directory = "/var/lib/angvel"
    rotate_mb = 1024

What may be combined, and why (checked on load): a simulated DMD makes no real light, so it
needs a simulated DAQ (``sim-serial`` or ``bench``) and the emulator's in-process video port
(``display.kind = "simulated"``, the default with it); a real DMD needs a real DAQ, real light
(``slm.kind`` "qt" or "external") and a screen as its video port (``display.kind = "qt"``).
``rig.clock``, ``rig.seed`` and ``rig.imperfections`` set up the virtual bench and are allowed
only with ``dmd.kind = "simulated"``. There, ``daq.driver = "bench"`` is a DAQ on the bench's
own photodetector — one bench: what its SLM shows and its DMD plays is what that DAQ samples —
so its seed, imperfections and clock are the rig's, never ``daq.options``.

A rig of simulated devices behind their real transports (``dmd.transport = "emulated"``,
docs/rigs/simulated-devices.toml): the LightCrafter driver over pyusb on the DLPC350
emulator's backend, the Qt SLM (``slm.kind = "qt"``) and the video port (``display.kind =
"qt"``) as windows on screens (offscreen ones in tests), and the simulated DAQ on a
pseudo-terminal (``daq.driver = "sim-serial"``), which samples the simulated photodetector of
the light those windows make (:mod:`angvel.drivers.bench.coupled`) instead of a simulated flow —
so its flow's options (``scene``, ``seed``, ``noise``) are refused and ``paced`` must stay
true. ``rig.seed`` and ``rig.imperfections`` set up that light; ``rig.clock`` is refused (the
devices run in real time).

Validation rig files of the old format (``[daq] kind = "bench"``, ``options = {...}``) still
load: ``daq.kind`` is read as ``daq.driver`` (with one warning line saying to rename it).
"""

from __future__ import annotations

import inspect
import logging
import math
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from angvel.instrument.acquire.model import check_model_spec
from angvel.instrument.errors import AngvelError, RigConfigError
from angvel.instrument.signal.presets import PRESETS

if TYPE_CHECKING:
    from angvel.drivers.daq import DaqDriver
    from angvel.instrument.sim.scene import Scene

log = logging.getLogger(__name__)

#: The live path's default fitter preset: the one the default model was trained on (its fits
#: cost ~2.5× less than ``balanced``, and that model on them is the more accurate one).
DEFAULT_PRESET = "fast"
#: Driver name of the virtual bench's live-path DAQ (a simulated particle flow).
VIRTUAL_DRIVER = "sim-serial"
#: Driver name of the virtual bench's photodetector (what the simulated DMD's mirrors send).
BENCH_DRIVER = "bench"
#: DAQ drivers that measure simulated light (they go with a simulated DMD, never a real one).
SIMULATED_DRIVERS = (VIRTUAL_DRIVER, BENCH_DRIVER)
#: The built-in ``slm.kind``, ``dmd.kind`` and ``display.kind`` names. What a rig file may give is
#: the kind's device registry (these and third-party drivers' names, docs/devices.md), looked
#: up when the section is read: :func:`angvel.drivers.slm.slm_registry`,
#: :func:`angvel.drivers.dmd.dmd_registry`, :func:`angvel.drivers.dmd.display_registry`.
SLM_KINDS = ("simulated", "qt", "external")
DMD_KINDS = ("simulated", "lightcrafter")
#: ``dmd.transport`` of a LightCrafter: the device over USB, or the DLPC350 emulator behind the
#: pyusb backend (a rig of simulated devices).
DMD_TRANSPORTS = ("usb", "emulated")
DISPLAY_KINDS = ("simulated", "qt")
#: ``rig.clock`` of the virtual bench: simulated time running free, or paced to the wall clock.
CLOCKS = ("free", "paced")
#: ``rig.imperfections`` of the virtual bench (:class:`angvel.drivers.bench.BenchImperfections`).
IMPERFECTIONS = ("default", "none")

_SECTIONS = ("rig", "daq", "slm", "dmd", "display", "analysis", "processing", "recording")


@dataclass(frozen=True)
class DaqSection:
    """``[daq]``: registry name of the driver, sample rate (Hz), input range ±V, channel, the
    driver's own ``options``, and ``[daq.reconnect]`` (attempts, first and longest delay, s)."""

    driver: str = VIRTUAL_DRIVER
    rate_hz: float = 100_000.0
    range_v: float = 10.0
    channel: int = 0
    options: dict = field(default_factory=dict)
    reconnect_attempts: int = 10
    reconnect_first_delay_s: float = 0.1
    reconnect_max_delay_s: float = 2.0


@dataclass(frozen=True)
class SlmSection:
    """``[slm]``: ``kind`` (simulated, qt: a fullscreen window on ``screen``, a name or an
    index; external: an SLM angvel does not drive), the panel ``model``, its ``serial`` and
    how long a new hologram takes to settle (``settle_s``, s)."""

    kind: str = "simulated"
    model: str = "SDE1024"
    screen: str | int | None = None
    serial: str = ""
    settle_s: float = 0.2


@dataclass(frozen=True)
class DmdSection:
    """``[dmd]``: ``kind`` (simulated: the DLPC350 emulator on the virtual bench;
    lightcrafter: the LightCrafter 4500 driver) and, for a LightCrafter, its ``transport``
    (usb: the device; emulated: the DLPC350 emulator behind the pyusb backend)."""

    kind: str = "simulated"
    transport: str = "usb"


@dataclass(frozen=True)
class DisplaySection:
    """``[display]``, the DMD's video port: ``kind`` (simulated: the emulator's in-process
    port; qt: a fullscreen window on ``screen``, a name or an index)."""

    kind: str = "simulated"
    screen: str | int | None = None


@dataclass(frozen=True)
class AnalysisSection:
    """``[analysis]``: scene (built-in name, .toml path, or an inline scene table, kept as a
    dict with ``scene_dir`` for its relative paths), fitter preset, Ω model (``none``,
    ``default``, ``paper-ideal``, ``paper-mlp`` or an .onnx path; the bundled models are for the paper probe),
    seed of the detector's random tails."""

    scene: str | dict = "paper"
    preset: str = DEFAULT_PRESET
    model: str = "default"
    tail_seed: int = 0
    scene_dir: str | None = None

    @property
    def scene_name(self) -> str:
        """The scene as a short text: its name or path, or ``"inline scene"``."""
        return self.scene if isinstance(self.scene, str) else "inline scene"

    def load_scene(self) -> Scene:
        """The scene, loaded (a name or path) or built from the inline table. Raises SceneError."""
        from angvel.instrument.sim.scene import load_scene, scene_from_dict

        if isinstance(self.scene, dict):
            return scene_from_dict(self.scene, Path(self.scene_dir) if self.scene_dir else None)
        return load_scene(self.scene)


@dataclass(frozen=True)
class ProcessingSection:
    """``[processing]``: fit processes, fits queued before bursts are skipped (overload),
    ring-buffer length (s of samples)."""

    fit_workers: int = 2
    max_queued_bursts: int = 64
    ring_seconds: float = 20.0


@dataclass(frozen=True)
class RecordingSection:
    """``[recording]``: directory for the daemon's files (None: no recording unless asked on
    the command line), flush cadence (s), rotation by size (MiB) and age (minutes), free-space
    reserve (MiB), fsync after each flush."""

    directory: str | None = None
    flush_interval_s: float = 1.0
    rotate_mb: float | None = None
    rotate_minutes: float | None = None
    min_free_mb: float = 64.0
    fsync: bool = True


@dataclass(frozen=True)
class RigConfig:
    """A validated rig: name, description, the virtual bench's ``clock``, ``seed`` and
    ``imperfections`` (``[rig]``), the sections above (``slm``, ``dmd``, ``display``: None when
    the file has no such section — a rig for the live path only); ``source``: the file it
    came from ("" for a built-in rig)."""

    name: str = "virtual bench"
    description: str = ""
    daq: DaqSection = field(default_factory=DaqSection)
    analysis: AnalysisSection = field(default_factory=AnalysisSection)
    processing: ProcessingSection = field(default_factory=ProcessingSection)
    recording: RecordingSection = field(default_factory=RecordingSection)
    source: str = ""
    slm: SlmSection | None = None
    dmd: DmdSection | None = None
    display: DisplaySection | None = None
    clock: str = "free"
    seed: int = 0
    imperfections: str = "default"

    def to_dict(self) -> dict:
        """The rig as plain data (for recordings and status files)."""
        return _plain(asdict(self))

    @property
    def simulated(self) -> bool:
        """True when the DAQ streams a simulated flow (its truth is known)."""
        return self.daq.driver.startswith("sim") and not self.simulated_devices

    @property
    def is_virtual(self) -> bool:
        """True when the validation light is simulated (the virtual bench: a simulated DMD)."""
        return self.dmd is not None and self.dmd.kind == "simulated"

    @property
    def simulated_devices(self) -> bool:
        """True for a rig of simulated devices behind their real transports
        (``dmd.transport = "emulated"``; module docstring): its light is simulated, its
        devices are driven like a lab rig's."""
        return self.dmd is not None and self.dmd.kind == "lightcrafter" and self.dmd.transport == "emulated"

    @property
    def can_validate(self) -> bool:
        """True when the rig has what a validation run drives: an SLM, a DMD and its video port."""
        return self.slm is not None and self.dmd is not None and self.display is not None

    def require_validation(self) -> None:
        """Raise RigConfigError, naming the missing section, if the rig lacks a device a
        validation run drives (an SLM, a DMD, its video port)."""
        where = f"rig file {self.source!r}" if self.source else f"rig {self.name!r}"
        for table in ("dmd", "slm", "display"):
            if getattr(self, table) is None:
                raise RigConfigError(
                    f"{where} has no [{table}] section: a validation run needs an SLM, a DMD and its video port; "
                    "for the virtual bench add [dmd] kind = 'simulated' (docs/rigs/virtual-bench.toml), for a lab "
                    "rig see docs/rigs/paper-lab.toml"
                )

    @classmethod
    def virtual(cls, imperfections: str = "default", seed: int = 0, clock: str = "free") -> RigConfig:
        """The virtual bench (:func:`virtual_bench`) with the validation's bench settings."""
        return virtual_bench(seed=seed, imperfections=imperfections, clock=clock)


def _plain(obj: Any) -> Any:
    """JSON-ready copy: sets become sorted lists, mapping keys strings."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (set, frozenset)):
        return sorted(_plain(v) for v in obj)
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    return obj


def virtual_bench(*, seed: int = 0, paced: bool = True, scene: str = "paper", preset: str = DEFAULT_PRESET,
                  frame_samples: int = 256, model: str = AnalysisSection.model, imperfections: str = "default",
                  clock: str = "free") -> RigConfig:
    """The default rig, all simulated. Live path: the simulated serial DAQ on a pty
    (``sim-serial``) streaming the ``scene``'s flow at the scene's sample rate (100 kS/s for the
    paper scene; above 250 kS/s, e.g. ``paper-1ms``, the driver picks its fast device model), real
    time (``paced``) or as fast as the host reads, seeded by ``seed``, analyzed with fitter
    ``preset`` and Ω ``model``. Validation: the virtual bench (simulated SLM, emulated DMD and video port, the
    bench's photodetector) with ``imperfections``, its noise seeded by ``seed``, on a ``clock``
    running ``free`` or ``paced``. Raises RigConfigError for an unknown imperfections or clock."""
    if imperfections not in IMPERFECTIONS:
        raise RigConfigError(f"rig.imperfections must be one of {', '.join(IMPERFECTIONS)}, got {imperfections!r}")
    if clock not in CLOCKS:
        raise RigConfigError(f"rig.clock must be one of {', '.join(CLOCKS)}, got {clock!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise RigConfigError(f"rig.seed must be an integer >= 0, got {seed!r}")
    from angvel.instrument.sim.scene import load_scene

    fs = load_scene(scene).fs
    options = {"scene": scene, "seed": int(seed), "paced": bool(paced), "frame_samples": int(frame_samples)}
    return RigConfig(
        name="virtual bench",
        description="simulated serial DAQ on a pseudo-terminal, streaming a simulated flow; "
        "simulated SLM and emulated DMD for validation",
        daq=DaqSection(driver=VIRTUAL_DRIVER, rate_hz=fs, options=options),
        analysis=AnalysisSection(scene=scene, preset=preset, model=model),
        slm=SlmSection("simulated"),
        dmd=DmdSection("simulated"),
        display=DisplaySection("simulated"),
        clock=clock,
        seed=int(seed),
        imperfections=imperfections,
    )


# --- loading ------------------------------------------------------------------------------------


class _Table:
    """One TOML table being validated: typed getters that name the key, then :meth:`done`
    reports keys nobody asked for."""

    def __init__(self, data: Any, where: str, key: str) -> None:
        if not isinstance(data, dict):
            raise RigConfigError(f"{where}: {key or 'the file'} must be a table, got {type(data).__name__}")
        self.data = data
        self.where = where
        self.key = key
        self.seen: set[str] = set()

    def name(self, k: str) -> str:
        return f"{self.key}.{k}" if self.key else k

    def fail(self, k: str, msg: str) -> RigConfigError:
        return RigConfigError(f"{self.where}: {self.name(k)}: {msg}")

    def get(self, k: str, kind: type | tuple[type, ...], default: Any, *, required: bool = False) -> Any:
        self.seen.add(k)
        if k not in self.data:
            if required:
                raise self.fail(k, "is required")
            return default
        v = self.data[k]
        kinds = kind if isinstance(kind, tuple) else (kind,)
        if float in kinds and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        if isinstance(v, bool) and bool not in kinds:
            raise self.fail(k, f"must be {_kind_names(kinds)}, got {v!r}")
        if not isinstance(v, kinds):
            raise self.fail(k, f"must be {_kind_names(kinds)}, got {v!r}")
        if isinstance(v, float) and not math.isfinite(v):
            raise self.fail(k, f"must be finite, got {v!r}")
        return v

    def positive(self, k: str, kind: type, default: Any, minimum: float = 0.0, strict: bool = True) -> Any:
        v = self.get(k, kind, default)
        if v is None:
            return v
        if (strict and v <= minimum) or (not strict and v < minimum):
            raise self.fail(k, f"must be {'>' if strict else '>='} {minimum:g}, got {v!r}")
        return v

    def table(self, k: str) -> _Table:
        self.seen.add(k)
        return _Table(self.data.get(k, {}), self.where, self.name(k))

    def done(self) -> None:
        unknown = sorted(set(self.data) - self.seen)
        if unknown:
            known = ", ".join(sorted(self.seen))
            raise RigConfigError(
                f"{self.where}: unknown key {self.name(unknown[0])!r}"
                + (f" (and {', '.join(self.name(u) for u in unknown[1:])})" if len(unknown) > 1 else "")
                + f"; known keys here: {known}"
            )


def _kind_names(kinds: tuple[type, ...]) -> str:
    names = {bool: "true or false", int: "an integer", float: "a number", str: "a string", dict: "a table",
             list: "a list", type(None): "absent"}
    return " or ".join(names.get(k, k.__name__) for k in kinds)


def load_rig(path: str | Path) -> RigConfig:
    """Read and validate a rig TOML file. Raises RigConfigError naming the file and the key
    (unknown keys, wrong types, bad values, unknown driver / preset / model / scene, devices
    that cannot work together)."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise RigConfigError(f"rig file {str(p)!r} cannot be read: {exc}") from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise RigConfigError(f"rig file {str(p)!r} is not valid TOML: {exc}") from exc
    return rig_from_dict(data, where=f"rig file {str(p)!r}", base_dir=p.parent, source=str(p))


def rig_from_dict(data: dict, where: str = "rig", base_dir: Path | None = None, source: str = "") -> RigConfig:
    """Validate a rig given as a dict (as TOML parses it); see :func:`load_rig`."""
    top = _Table(data, where, "")
    unknown = sorted(set(data) - set(_SECTIONS))
    if unknown:
        raise RigConfigError(
            f"{where}: unknown section [{unknown[0]}]; the sections are: {', '.join(sorted(_SECTIONS))}"
        )
    rig_t = top.table("rig")
    name = rig_t.get("name", str, "rig")
    if not name:
        raise rig_t.fail("name", "must be a non-empty string, got ''")
    description = rig_t.get("description", str, "")
    clock = _choice(rig_t, "clock", CLOCKS, "free")
    seed = rig_t.positive("seed", int, 0, strict=False)
    imperfections = _choice(rig_t, "imperfections", IMPERFECTIONS, "default")
    rig_t.done()
    daq = _daq(top.table("daq"))
    slm = _slm(top.table("slm")) if "slm" in data else None
    dmd = _dmd(top.table("dmd")) if "dmd" in data else None
    display = _display(top.table("display")) if "display" in data else None
    slm, display = _check_devices(top, daq, slm, dmd, display, {k for k in ("clock", "seed", "imperfections")
                                                                 if k in rig_t.data})
    analysis = _analysis(top.table("analysis"), base_dir)
    processing = _processing(top.table("processing"))
    recording = _recording(top.table("recording"), base_dir)
    top.seen |= set(_SECTIONS)
    top.done()
    return RigConfig(name=name, description=description, daq=daq, analysis=analysis, processing=processing,
                     recording=recording, source=source, slm=slm, dmd=dmd, display=display, clock=clock,
                     seed=seed, imperfections=imperfections)


def _choice(t: _Table, k: str, allowed: tuple[str, ...], default: str | None, *, required: bool = False) -> str:
    v = t.get(k, str, default, required=required)
    if v not in allowed:
        raise t.fail(k, f"must be one of {', '.join(allowed)}, got {v!r}")
    return v


def _kind(t: _Table, registry_of: Any) -> str:
    """``kind`` of a device section, one of the names of the kind's device registry (made by
    ``registry_of()``). Raises RigConfigError naming the key and the known names."""
    try:
        registry = registry_of()
    except AngvelError as exc:  # a third-party driver's name clashes with a built-in's
        raise t.fail("kind", str(exc)) from exc
    return _choice(t, "kind", tuple(registry), None, required=True)


def _screen(t: _Table, kind: str) -> str | int | None:
    screen = t.get("screen", (str, int), None)
    if kind == "qt" and screen is None:
        raise t.fail("screen", f"(a screen name or an index) is required for {t.name('kind')} = 'qt'")
    if isinstance(screen, int) and screen < 0:
        raise t.fail("screen", f"a screen index must be >= 0, got {screen!r}")
    return screen


def _slm(t: _Table) -> SlmSection:
    from angvel.drivers.slm import slm_registry
    from angvel.instrument.optics.slm_models import slm_model

    kind = _kind(t, slm_registry)
    model = t.get("model", str, "SDE1024")
    try:
        slm_model(model)
    except AngvelError as exc:
        raise t.fail("model", str(exc)) from exc
    screen = _screen(t, kind)
    serial = t.get("serial", str, "")
    settle = t.positive("settle_s", float, 0.2, strict=False)
    t.done()
    return SlmSection(kind, model, screen, serial, settle)


def _dmd(t: _Table) -> DmdSection:
    from angvel.drivers.dmd import dmd_registry

    kind = _kind(t, dmd_registry)
    if kind != "lightcrafter" and "transport" in t.data:
        raise t.fail("transport", f"is the transport of a LightCrafter; {t.name('kind')} = {kind!r} has none")
    transport = _choice(t, "transport", DMD_TRANSPORTS, "usb")
    t.done()
    return DmdSection(kind, transport)


def _display(t: _Table) -> DisplaySection:
    from angvel.drivers.dmd import display_registry

    kind = _kind(t, display_registry)
    screen = _screen(t, kind)
    t.done()
    return DisplaySection(kind, screen)


def _check_devices(
    top: _Table,
    daq: DaqSection,
    slm: SlmSection | None,
    dmd: DmdSection | None,
    display: DisplaySection | None,
    bench_keys: set[str],
) -> tuple[SlmSection | None, DisplaySection | None]:
    """What can work together (module docstring); fills the simulated SLM and video port a
    simulated DMD implies. Returns (slm, display)."""
    where = top.where

    def fail(msg: str) -> RigConfigError:
        return RigConfigError(f"{where}: {msg}")

    if dmd is None:
        for table, section in (("slm", slm), ("display", display)):
            if section is not None:
                raise fail(f"[{table}] is part of the validation rig and needs a [dmd] section "
                           "(kind = 'simulated' for the virtual bench, or 'lightcrafter')")
        if bench_keys:
            raise fail(f"rig.{sorted(bench_keys)[0]} sets up the virtual bench and needs [dmd] kind = 'simulated' "
                       "(rig.seed and rig.imperfections also a LightCrafter with transport = 'emulated')")
        return slm, display
    if dmd.kind == "simulated":
        display = display if display is not None else DisplaySection("simulated")
        slm = slm if slm is not None else SlmSection("simulated")
        if display.kind != "simulated":
            raise fail("display.kind must be 'simulated' with dmd.kind = 'simulated' (the emulator's video port "
                       f"is in-process), got {display.kind!r}")
        if daq.driver not in SIMULATED_DRIVERS:
            raise fail(f"daq.driver = {daq.driver!r} measures real light, but dmd.kind = 'simulated' makes none: "
                       "use daq.driver = 'sim-serial' (a simulated flow) or 'bench' (the bench's photodetector), "
                       "or a real DMD")
        if daq.driver == BENCH_DRIVER:
            given = sorted(set(daq.options) & {"seed", "imperfections", "paced"})
            if given:
                raise fail(f"daq.options.{given[0]}: on the virtual bench (dmd.kind = 'simulated') the bench DAQ "
                           "is the bench's own; set rig.seed, rig.imperfections and rig.clock instead")
        return slm, display
    if dmd.transport == "emulated":
        return _check_simulated_devices(fail, daq, slm, display, bench_keys)
    # a real DMD
    if bench_keys:
        raise fail(f"rig.{sorted(bench_keys)[0]} sets up the virtual bench; it has no meaning with "
                   "dmd.kind = 'lightcrafter' over USB (remove it)")
    if display is None or display.kind == "simulated":  # 'qt', or a third-party video port
        raise fail(f"display.kind must be 'qt' with dmd.kind = {dmd.kind!r} (frames reach it over HDMI)"
                   + ("" if display is not None else ": the [display] section is missing"))
    if daq.driver in SIMULATED_DRIVERS:
        raise fail(f"daq.driver = {daq.driver!r} sees only simulated light; with dmd.kind = {dmd.kind!r} "
                   "use a real DAQ")
    if slm is None or slm.kind == "simulated":
        raise fail(f"slm.kind = 'simulated' makes no real light for dmd.kind = {dmd.kind!r}; use 'qt' or 'external'"
                   if slm is not None else
                   f"slm.kind is required with dmd.kind = {dmd.kind!r} (the [slm] section is missing): "
                   "'qt' or 'external'")
    return slm, display


#: ``daq.options`` of ``sim-serial`` that describe a simulated flow (refused on a rig of
#: simulated devices, whose DAQ samples the simulated detector's light).
FLOW_OPTIONS = ("scene", "seed", "noise")


def _check_simulated_devices(
    fail: Any, daq: DaqSection, slm: SlmSection | None, display: DisplaySection | None, bench_keys: set[str],
) -> tuple[SlmSection | None, DisplaySection | None]:
    """What a rig of simulated devices (``dmd.transport = "emulated"``) needs (module
    docstring). Returns (slm, display); raises RigConfigError naming the key."""
    why = "with dmd.transport = 'emulated' (a rig of simulated devices)"
    if "clock" in bench_keys:
        raise fail(f"rig.clock sets up the virtual bench's clock; {why} every device runs in real time (remove it)")
    if display is None or display.kind != "qt":
        raise fail(f"display.kind must be 'qt' {why}: the emulated DLPC350 reads its video port's screen"
                   + ("" if display is not None else "; the [display] section is missing"))
    if slm is None or slm.kind != "qt":
        raise fail(f"slm.kind must be 'qt' {why}: the simulated panel reads the SLM's screen, got "
                   + (f"{slm.kind!r}" if slm is not None else "no [slm] section"))
    if daq.driver != VIRTUAL_DRIVER:
        raise fail(f"daq.driver must be {VIRTUAL_DRIVER!r} {why}: the simulated DAQ on a pseudo-terminal samples "
                   f"the simulated detector; got {daq.driver!r}")
    given = [k for k in FLOW_OPTIONS if k in daq.options]
    if given:
        raise fail(f"daq.options.{given[0]}: describes a simulated flow, but {why} the DAQ samples the simulated "
                   "detector's light (its noise: rig.imperfections, rig.seed); remove it")
    if daq.options.get("paced", True) is not True:
        raise fail(f"daq.options.paced must be true {why}: the light is made in real time")
    return slm, display


def _daq(t: _Table) -> DaqSection:
    from angvel.drivers.daq import driver_registry

    try:
        registry = driver_registry()
    except AngvelError as exc:  # a third-party driver's name clashes with a built-in's
        raise t.fail("driver", str(exc)) from exc
    if "kind" in t.data:  # the old validation rig file's name of the key
        if "driver" in t.data:
            raise t.fail("kind", "is the old name of daq.driver; give only daq.driver")
        kind = t.data["kind"]
        log.warning("%s: daq.kind is the old name of daq.driver; rename it (daq.driver = %r)", t.where, kind)
        t.data = {("driver" if k == "kind" else k): v for k, v in t.data.items()}
    driver = t.get("driver", str, VIRTUAL_DRIVER)
    if driver not in registry:
        raise t.fail("driver", f"unknown DAQ driver {driver!r}; known: {', '.join(sorted(registry))}")
    rate = t.positive("rate_hz", float, 100_000.0)
    range_v = t.positive("range_v", float, 10.0)
    channel = t.positive("channel", int, 0, strict=False)
    options = _driver_options(t.table("options"), driver, registry[driver])
    rc = t.table("reconnect")
    attempts = rc.positive("attempts", int, 10, minimum=1, strict=False)
    first = rc.positive("first_delay_s", float, 0.1)
    longest = rc.positive("max_delay_s", float, 2.0)
    rc.done()
    t.done()
    return DaqSection(driver, rate, range_v, channel, options, attempts, first, longest)


def _driver_options(t: _Table, driver: str, cls: type[DaqDriver]) -> dict:
    params = {k: p for k, p in inspect.signature(cls.__init__).parameters.items() if k != "self"}
    out: dict[str, Any] = {}
    for key, value in t.data.items():
        if key not in params:
            raise t.fail(key, f"DAQ driver {driver!r} has no option {key!r}; it takes: {', '.join(params) or 'none'}")
        default = params[key].default
        if isinstance(value, dict):  # a structured option: the driver converts its own table
            t.seen.add(key)
            try:
                out[key] = cls.table_option(key, value, t.name(key))
            except AngvelError as exc:
                raise RigConfigError(f"{t.where}: {exc}") from exc
            continue
        kinds: tuple[type, ...]
        if isinstance(default, bool):
            kinds = (bool,)
        elif isinstance(default, int):
            kinds = (int,)
        elif isinstance(default, float):
            kinds = (float,)
        elif isinstance(default, str):
            kinds = (str,)
        else:
            kinds = (str, int, float, bool)
        out[key] = t.get(key, kinds, default)
    for key, p in params.items():
        if p.default is inspect.Parameter.empty and key not in out:
            raise t.fail(key, f"is required by DAQ driver {driver!r}")
    return out


def _analysis(t: _Table, base_dir: Path | None) -> AnalysisSection:
    from angvel.instrument.sim.scene import builtin_scene_names, load_scene, scene_from_dict

    t.seen.add("scene")
    scene: str | dict = t.data.get("scene", "paper")
    scene_dir = None
    if isinstance(scene, dict):  # an inline [analysis.scene] table
        scene_dir = str(base_dir) if base_dir is not None else None
        try:
            scene_from_dict(scene, base_dir)
        except AngvelError as exc:
            raise t.fail("scene", str(exc)) from exc
    else:
        scene = t.get("scene", (str, dict), "paper")
        if scene not in builtin_scene_names() and base_dir is not None and not Path(scene).is_absolute():
            candidate = base_dir / scene
            if candidate.exists():
                scene = str(candidate)
        try:
            load_scene(scene)
        except AngvelError as exc:
            raise t.fail("scene", str(exc)) from exc
    preset = t.get("preset", str, DEFAULT_PRESET)
    if preset not in PRESETS:
        raise t.fail("preset", f"unknown fitter preset {preset!r}; known: {', '.join(PRESETS)}")
    model = t.get("model", str, AnalysisSection.model)
    try:
        model = check_model_spec(model, base_dir)
    except AngvelError as exc:
        raise t.fail("model", str(exc)) from exc
    tail_seed = t.positive("tail_seed", int, 0, strict=False)
    t.done()
    return AnalysisSection(scene, preset, model, tail_seed, scene_dir)


def _processing(t: _Table) -> ProcessingSection:
    workers = t.positive("fit_workers", int, 2, minimum=1, strict=False)
    queued = t.positive("max_queued_bursts", int, 64, minimum=1, strict=False)
    ring = t.positive("ring_seconds", float, 20.0, minimum=0.5, strict=False)
    t.done()
    return ProcessingSection(workers, queued, ring)


def _recording(t: _Table, base_dir: Path | None) -> RecordingSection:
    directory = t.get("directory", str, None)
    if directory is not None and base_dir is not None and not Path(directory).is_absolute():
        directory = str(base_dir / directory)
    flush = t.positive("flush_interval_s", float, 1.0)
    rotate_mb = t.positive("rotate_mb", float, None, minimum=1.0, strict=False)
    rotate_min = t.positive("rotate_minutes", float, None)
    free = t.positive("min_free_mb", float, 64.0, strict=False)
    fsync = t.get("fsync", bool, True)
    t.done()
    return RecordingSection(directory, flush, rotate_mb, rotate_min, free, fsync)
