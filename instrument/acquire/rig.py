"""Rig configuration: which DAQ driver with which settings, the scene, fitter preset, model,
processing and recording — one TOML file, validated completely when it is loaded.

Every error names the key (``daq.options.url``, ``recording.flush_interval_s``) and the
offending value; unknown sections and keys are errors, not silently ignored
(INSTRUMENT_ANCHORS lesson 13). Without a file, :func:`virtual_bench` is the default rig: the
simulated serial DAQ on a pseudo-terminal, streaming the paper scene's flow in real time.

Example (docs/daemon.md has every key)::

    [rig]
    name = "bench A"

    [daq]
    driver = "serial"          # serial | usb-bulk | nidaqmx | sim-serial
    rate_hz = 100000.0
    range_v = 10.0
    channel = 0

    [daq.options]              # the driver's own options
    url = "/dev/serial/by-id/usb-angvel_SIM-DAQ-1-if00"

    [analysis]
    scene = "paper"
    preset = "fast"            # the preset the default model was trained on
    model = "default"          # none, default, paper-mlp or a path to an .onnx model

    [recording]
    directory = "/var/lib/angvel"
    rotate_mb = 1024
"""

from __future__ import annotations

import inspect
import math
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from angvel.drivers.daq import DaqDriver, create_driver, driver_registry
from angvel.drivers.daq.errors import DaqError
from angvel.instrument.acquire.errors import RigConfigError
from angvel.instrument.acquire.model import check_model_spec
from angvel.instrument.errors import AngvelError
from angvel.instrument.signal.presets import PRESETS

#: The live path's default fitter preset: the one the default model was trained on (its fits
#: cost ~2.5× less than ``balanced``, and that model on them is the more accurate one).
DEFAULT_PRESET = "fast"
#: Driver name of the virtual bench.
VIRTUAL_DRIVER = "sim-serial"

_SECTIONS = {"rig", "daq", "analysis", "processing", "recording"}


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
class AnalysisSection:
    """``[analysis]``: scene (built-in name or .toml path), fitter preset, Ω model (``none``,
    ``default``, ``paper-mlp`` or an .onnx path; the bundled models are for the paper scene),
    seed of the detector's random tails."""

    scene: str = "paper"
    preset: str = DEFAULT_PRESET
    model: str = "default"
    tail_seed: int = 0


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
    """A validated rig: name, description, and the sections above; ``source``: the file it
    came from ("" for a built-in rig)."""

    name: str = "virtual bench"
    description: str = ""
    daq: DaqSection = field(default_factory=DaqSection)
    analysis: AnalysisSection = field(default_factory=AnalysisSection)
    processing: ProcessingSection = field(default_factory=ProcessingSection)
    recording: RecordingSection = field(default_factory=RecordingSection)
    source: str = ""

    def to_dict(self) -> dict:
        """The rig as plain data (for recordings and status files)."""
        return _plain(asdict(self))

    @property
    def simulated(self) -> bool:
        """True when the DAQ is a simulated device (its flow's truth is known)."""
        return self.daq.driver.startswith("sim")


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
                  frame_samples: int = 256, model: str = AnalysisSection.model) -> RigConfig:
    """The default rig: the simulated serial DAQ on a pty (``sim-serial``), the ``scene``'s
    flow at 100 kS/s, real time (``paced``) or as fast as the host reads, seeded by ``seed``,
    analyzed with fitter ``preset`` and Ω ``model``."""
    return RigConfig(
        name="virtual bench",
        description="simulated serial DAQ on a pseudo-terminal, streaming a simulated flow",
        daq=DaqSection(
            driver=VIRTUAL_DRIVER,
            options={"scene": scene, "seed": int(seed), "paced": bool(paced), "frame_samples": int(frame_samples)},
        ),
        analysis=AnalysisSection(scene=scene, preset=preset, model=model),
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
    (unknown keys, wrong types, bad values, unknown driver / preset / model / scene)."""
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
    unknown = sorted(set(data) - _SECTIONS)
    if unknown:
        raise RigConfigError(
            f"{where}: unknown section [{unknown[0]}]; the sections are: {', '.join(sorted(_SECTIONS))}"
        )
    rig_t = top.table("rig")
    name = rig_t.get("name", str, "rig")
    description = rig_t.get("description", str, "")
    rig_t.done()
    daq = _daq(top.table("daq"))
    analysis = _analysis(top.table("analysis"), base_dir)
    processing = _processing(top.table("processing"))
    recording = _recording(top.table("recording"), base_dir)
    top.seen |= _SECTIONS
    top.done()
    return RigConfig(name, description, daq, analysis, processing, recording, source)


def _daq(t: _Table) -> DaqSection:
    registry = driver_registry()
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
    from angvel.instrument.sim.scene import builtin_scene_names, load_scene

    scene = t.get("scene", str, "paper")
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
    return AnalysisSection(scene, preset, model, tail_seed)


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


def build_driver(rig: RigConfig) -> DaqDriver:
    """A new, closed driver for the rig's ``[daq]`` section. Raises RigConfigError naming
    ``daq.options`` if the driver refuses its options."""
    try:
        return create_driver(rig.daq.driver, **rig.daq.options)
    except DaqError as exc:
        raise RigConfigError(f"{rig.source or 'rig'}: daq.options: {exc}") from exc
