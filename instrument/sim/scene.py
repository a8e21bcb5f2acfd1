"""Scenes: what is simulated, as data (TOML).

A scene names the beam, the grid, the particle, the sampling, the detector, the training
ranges of the regressor, the particle flow of a stream, and (optional ``[nuisance]`` table,
:mod:`angvel.instrument.sim.nuisance`) what varies from transit to transit and run to run. Loading validates every key:
unknown keys, wrong types and out-of-range values raise :class:`SceneError` naming the key.
Built-in scenes live in ``instrument/sim/scenes/*.toml`` (``paper`` is the paper's scene).
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from angvel.instrument.errors import AngvelError, ParameterError, SceneError
from angvel.instrument.sim.beams import (
    Beam,
    FringeBeam,
    ImageBeam,
    PetalBeam,
    RandomPhaseBeam,
    RingBeam,
    SuperpositionBeam,
    lg_modes,
)
from angvel.instrument.sim.detector import DetectorModel, LowPass
from angvel.instrument.sim.flow import FLOW_KEYS, FlowField, flow_from_table
from angvel.instrument.sim.grid import Grid
from angvel.instrument.sim.nuisance import Nuisances, parse_nuisances
from angvel.instrument.sim.particle import Particle

DIRECTIONS = ("ccw", "cw", "both")


@dataclass(frozen=True)
class TrainingRanges:
    """Ranges the regressor is trained over (paper Sec. 4.2).

    D, R: px; omega: rad/s (magnitudes, > 0); phi: rad; direction: "ccw", "cw" or "both";
    constrain_R: also require D − r_p − r < R < D + r_p + r (Sec. 2); critical_radius: R_c, px
    (Sec. 6.1), above which an estimate is ambiguous; orbits: ``"ranges"`` — training orbits
    drawn independently over these ranges (Sec. 4.2) — or ``"flow"`` — drawn from the scene's
    ``[flow]`` kind with its axis distance over D, its axis angle over phi and its Ω parameter
    over omega (R from the flow's crossing band; "model only what a scene requires").
    """

    D: tuple[float, float] = (300.0, 700.0)
    R: tuple[float, float] = (100.0, 920.0)
    omega: tuple[float, float] = (50.0, 1040.0)
    phi: tuple[float, float] = (math.pi / 8, 3 * math.pi / 8)
    direction: str = "ccw"
    constrain_R: bool = True
    critical_radius: float = 1000.0
    orbits: str = "ranges"


@dataclass(frozen=True)
class FlowSettings:
    """A stream's particle flow: Poisson arrivals at ``rate_hz`` (1/s) with gaps of at least
    ``min_gap_fraction`` × the mean transit time between transits; ``velocity``: how the
    particles orbit (:class:`~angvel.instrument.sim.flow.FlowField`: a solid-body, free-vortex
    or Rankine flow about one axis, or the default ``orbits``, independent draws over the
    training ranges)."""

    rate_hz: float = 20.0
    min_gap_fraction: float = 0.5
    velocity: FlowField = field(default_factory=FlowField)


@dataclass(frozen=True)
class Scene:
    """Everything the simulator needs to produce bursts. See the module docstring."""

    name: str
    beam: Beam
    grid: Grid
    particle: Particle
    fs: float
    detector: DetectorModel
    training: TrainingRanges = field(default_factory=TrainingRanges)
    flow: FlowSettings = field(default_factory=FlowSettings)
    pixel_snap: bool = False
    description: str = ""
    nuisance: Nuisances = field(default_factory=Nuisances)

    def with_flow(self, table: dict) -> "Scene":
        """A copy whose flow velocity is that of a ``[flow]``-shaped table (``kind``,
        ``omega``, ``axis_D``, …; :func:`~angvel.instrument.sim.flow.flow_from_table`), the
        arrival rate kept unless the table has ``rate_hz``. Raises SceneError naming a bad key."""
        if not isinstance(table, dict):
            raise SceneError(f"a flow must be a table, got {table!r}")
        flow = _flow_from(table, self.flow)
        if flow.velocity.is_orbits and self.training.orbits == "flow":
            raise SceneError(f"scene {self.name!r} trains on its flow (training.orbits = 'flow'): its flow.kind "
                             "cannot be 'orbits'")
        return replace(self, flow=flow)

    def with_detector(self, **changes: Any) -> "Scene":
        """A copy with detector parameters changed (e.g. ``noise_std=0``)."""
        return replace(self, detector=replace(self.detector, **changes))

    @property
    def fit_slots(self) -> int:
        """How many Gaussians the burst fit may use (the feature schema's slots): 2·|l| for an
        LG beam, the beam's ``gaussians`` for an image, fringe, superposition or random-phase
        beam (the last two always have one: by default derived from the pattern).

        Raises SceneError for an image or fringe beam that does not declare ``gaussians``.
        """
        l = getattr(self.beam, "l", None)
        if l is not None:
            return 2 * abs(int(l))
        g = getattr(self.beam, "gaussians", None)
        if g is None:
            kind = self.beam.describe()["kind"]
            raise SceneError(
                f"scene {self.name!r}: a {kind} beam has no l: give beam.gaussians, the number of "
                "Gaussians the burst fit may use (e.g. the number of bright lobes a transit crosses)"
            )
        return int(g)

    def with_fs(self, fs: float) -> "Scene":
        """A copy sampled at ``fs`` Hz."""
        if not (isinstance(fs, (int, float)) and math.isfinite(fs) and fs > 0):
            raise ParameterError(f"fs must be a finite rate > 0 Hz, got {fs!r}")
        return replace(self, fs=float(fs))

    def time_scaled(self, factor: float) -> "Scene":
        """The same experiment ``factor`` times faster: fs, the training and flow Ω, the arrival
        rate and a low-pass cutoff × factor, a flow's correlation time ÷ factor; everything in
        px and per sample kept. A transit at Ω sampled at fs is then, sample for sample, the
        transit at factor·Ω sampled at factor·fs (the particle moves Ω/fs rad per sample in
        both; paper Sec. 2: the Ω range scales with the sample rate), so a model of this scene
        is a model of the other with its time inputs rescaled
        (:mod:`angvel.instrument.regress.timescale`).

        Raises ParameterError for a factor that is not finite and > 0, SceneError for a scene
        with a ``[nuisance]`` table (its drifts have time constants in s that would not scale
        with the bursts: the similarity would not be exact)."""
        if not (isinstance(factor, (int, float)) and not isinstance(factor, bool)
                and math.isfinite(factor) and factor > 0):
            raise ParameterError(f"time-scale factor must be a finite number > 0, got {factor!r}")
        if not self.nuisance.is_empty:
            raise SceneError(f"scene {self.name!r} has a [nuisance] table: its drifts and their time constants "
                             "do not scale with the bursts, so it has no exact time-scaled twin")
        f = float(factor)
        t = self.training
        velocity = self.flow.velocity
        if not velocity.is_orbits:
            velocity = replace(velocity, omega=float(velocity.omega) * f,  # type: ignore[arg-type]
                               correlation_s=velocity.correlation_s / f)
        lowpass = self.detector.lowpass
        detector = self.detector if lowpass is None else replace(
            self.detector, lowpass=replace(lowpass, cutoff_hz=lowpass.cutoff_hz * f))
        return replace(
            self, fs=self.fs * f, detector=detector,
            training=replace(t, omega=(t.omega[0] * f, t.omega[1] * f)),
            flow=replace(self.flow, rate_hz=self.flow.rate_hz * f, velocity=velocity),
        )

    def to_dict(self) -> dict:
        """The scene as the plain dict a TOML scene file holds."""
        t = self.training
        return {
            "name": self.name,
            "description": self.description,
            "beam": self.beam.describe(),
            "grid": {
                "width": self.grid.width,
                "height": self.grid.height,
                "pixel_pitch_um": self.grid.pixel_pitch_um,
            },
            "particle": {"radius": self.particle.radius, "kernel": self.particle.kernel},
            "sampling": {"fs": self.fs, "pixel_snap": self.pixel_snap},
            "detector": self.detector.describe(),
            "training": {
                "D": list(t.D),
                "R": list(t.R),
                "omega": list(t.omega),
                "phi": list(t.phi),
                "direction": t.direction,
                "constrain_R": t.constrain_R,
                "critical_radius": t.critical_radius,
                **({"orbits": t.orbits} if t.orbits != "ranges" else {}),
            },
            "flow": {"rate_hz": self.flow.rate_hz, "min_gap_fraction": self.flow.min_gap_fraction,
                     **({} if self.flow.velocity.is_orbits else self.flow.velocity.describe())},
            **({"nuisance": self.nuisance.describe()} if not self.nuisance.is_empty else {}),
        }

    def content_hash(self) -> str:
        """SHA-256 over the scene's physics (beam, grid, particle, sampling, detector,
        training ranges, the nuisance table when it has one — a scene without one hashes as
        before nuisances existed — and a flow about one axis, ``[flow]`` ``kind`` other than
        ``orbits``: a scene of independent orbits hashes as before flows existed; the arrival
        rate does not enter); an image beam enters by the digest of its pixels."""
        d = self.to_dict()
        d.pop("name")
        d.pop("description")
        d.pop("flow")
        if not self.flow.velocity.is_orbits:
            d["flow_velocity"] = self.flow.velocity.describe()
        d["beam_key"] = repr(self.beam.cache_key())
        blob = json.dumps(d, sort_keys=True, separators=(",", ":")).encode()
        return hashlib.sha256(blob).hexdigest()


# --- loading -------------------------------------------------------------------------------

_SCHEMA: dict[str, set[str] | None] = {
    "": {"name", "description", "beam", "grid", "particle", "sampling", "detector", "training", "flow",
         "nuisance"},
    "beam": {"kind", "l", "p", "w0", "phase", "fringe_spacing", "angle", "path", "scale", "gaussians", "petal_radius",
             "modes", "seed", "radius", "correlation_length", "phase_std", "aperture", "input_waist", "field_stop"},
    "grid": {"width", "height", "pixel_pitch_um"},
    "particle": {"radius", "kernel"},
    "sampling": {"fs", "pixel_snap"},
    "detector": {
        "gain", "offset", "noise_std", "shot_counts_per_unit", "lowpass", "adc_bits", "adc_range",
    },
    "detector.lowpass": {"kind", "cutoff_hz", "order"},
    "training": {"D", "R", "omega", "phi", "direction", "constrain_R", "critical_radius", "orbits"},
    "flow": set(FLOW_KEYS),
}

_BEAM_KEYS = {
    "petal": ({"l", "w0"}, {"p", "phase"}),
    "ring": ({"l", "w0"}, {"p"}),
    "fringe": ({"fringe_spacing", "w0"}, {"angle", "gaussians"}),
    "image": ({"path"}, {"scale", "gaussians", "petal_radius"}),
    "superposition": ({"w0", "modes"}, {"gaussians"}),
    "random_phase": (
        {"seed", "radius"},
        {"correlation_length", "phase_std", "aperture", "input_waist", "field_stop", "gaussians"},
    ),
}

#: Keys of one ``[beam] modes`` entry of a superposition beam.
_MODE_KEYS = ({"l"}, {"p", "weight", "phase"})


def _check_keys(table: dict, where: str) -> None:
    allowed = _SCHEMA[where]
    label = where or "scene"
    for key in table:
        if allowed is not None and key not in allowed:
            raise SceneError(f"unknown key {label + '.' if where else ''}{key!r} in {label}; allowed: {sorted(allowed)}")


def _table(d: dict, key: str) -> dict:
    value = d.get(key, {})
    if not isinstance(value, dict):
        raise SceneError(f"scene.{key} must be a table, got {value!r}")
    return value


def _number(table: dict, key: str, where: str, default: Any = None) -> Any:
    value = table.get(key, default)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SceneError(f"{where}.{key} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise SceneError(f"{where}.{key} must be finite, got {value!r}")
    return value


def _pair(table: dict, key: str, where: str, default: tuple[float, float]) -> tuple[float, float]:
    value = table.get(key, default)
    if (
        not isinstance(value, (list, tuple))
        or len(value) != 2
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    ):
        raise SceneError(f"{where}.{key} must be a [low, high] pair of numbers, got {value!r}")
    lo, hi = float(value[0]), float(value[1])
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        raise SceneError(f"{where}.{key} must be finite with low <= high, got {value!r}")
    return lo, hi


def _beam_from(table: dict, base_dir: Path | None) -> Beam:
    kind = table.get("kind")
    if kind not in _BEAM_KEYS:
        raise SceneError(f"beam.kind must be one of {sorted(_BEAM_KEYS)}, got {kind!r}")
    required, optional = _BEAM_KEYS[kind]
    for key in table:
        if key != "kind" and key not in required | optional:
            raise SceneError(f"unknown key beam.{key!r} for beam.kind = {kind!r}")
    for key in required:
        if key not in table:
            raise SceneError(f"beam.{key} is required for beam.kind = {kind!r}")
    if kind == "petal":
        return PetalBeam(
            l=table["l"],
            p=table.get("p", 0),
            w0=_number(table, "w0", "beam"),
            phase=_number(table, "phase", "beam", 0.0),
        )
    if kind == "ring":
        return RingBeam(l=table["l"], p=table.get("p", 0), w0=_number(table, "w0", "beam"))
    if kind == "fringe":
        return FringeBeam(
            fringe_spacing=_number(table, "fringe_spacing", "beam"),
            angle=_number(table, "angle", "beam", 0.0),
            w0=_number(table, "w0", "beam"),
            gaussians=table.get("gaussians"),
        )
    if kind == "superposition":
        return SuperpositionBeam(
            w0=_number(table, "w0", "beam"),
            modes=lg_modes(_modes_from(table["modes"])),
            gaussians=table.get("gaussians"),
        )
    if kind == "random_phase":
        return RandomPhaseBeam(
            seed=table["seed"],
            radius=_number(table, "radius", "beam"),
            correlation_length=_number(table, "correlation_length", "beam", 32.0),
            phase_std=_number(table, "phase_std", "beam", math.pi),
            aperture=_number(table, "aperture", "beam", 64.0),
            input_waist=_number(table, "input_waist", "beam", 64.0),
            field_stop=_number(table, "field_stop", "beam", 3.0),
            gaussians=table.get("gaussians"),
        )
    path = Path(str(table["path"]))
    if not path.is_absolute() and base_dir is not None:
        path = base_dir / path
    try:
        image = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise SceneError(f"beam.path {str(path)!r} could not be read as a .npy image: {exc}") from exc
    return ImageBeam(
        image=image, scale=_number(table, "scale", "beam", 1.0), source=str(path),
        gaussians=table.get("gaussians"), petal_radius=_number(table, "petal_radius", "beam"),
    )


def _modes_from(value: Any) -> list[dict]:
    """The ``modes`` of a superposition beam: a non-empty array of tables ``{l, p, weight,
    phase}`` (l required). Raises SceneError naming ``beam.modes[i].key`` for a bad entry."""
    if not isinstance(value, list) or not value:
        raise SceneError(f"beam.modes must be a non-empty array of tables {{ l, p, weight, phase }}, got {value!r}")
    required, optional = _MODE_KEYS
    out = []
    for i, entry in enumerate(value):
        where = f"beam.modes[{i}]"
        if not isinstance(entry, dict):
            raise SceneError(f"{where} must be a table {{ l, p, weight, phase }}, got {entry!r}")
        for key in entry:
            if key not in required | optional:
                raise SceneError(f"unknown key {where}.{key!r}; allowed: {sorted(required | optional)}")
        for key in required:
            if key not in entry:
                raise SceneError(f"{where}.{key} is required")
        for key in ("weight", "phase"):
            _number(entry, key, where)
        out.append(dict(entry))
    return out


def scene_from_dict(d: dict, base_dir: Path | None = None) -> Scene:
    """Build and validate a :class:`Scene` from a dict shaped like a scene file.

    base_dir: where relative paths (an image beam's ``path``) are resolved.
    Raises SceneError naming the key for any unknown key, wrong type or bad value.
    """
    if not isinstance(d, dict):
        raise SceneError(f"a scene must be a table, got {type(d).__name__}")
    _check_keys(d, "")
    for sub in ("beam", "grid", "particle", "sampling", "detector", "training", "flow"):
        _check_keys(_table(d, sub), sub)
    det_t = _table(d, "detector")
    if "lowpass" in det_t:
        _check_keys(_table(det_t, "lowpass"), "detector.lowpass")
    name = d.get("name", "unnamed")
    if not isinstance(name, str) or not name:
        raise SceneError(f"scene.name must be a non-empty string, got {name!r}")
    try:
        if "beam" not in d:
            raise SceneError("scene.beam is required")
        beam = _beam_from(_table(d, "beam"), base_dir)
        part_t = _table(d, "particle")
        particle = Particle(
            radius=_number(part_t, "radius", "particle", 20.0),
            kernel=part_t.get("kernel", "area"),
        )
        grid_t = _table(d, "grid")
        if grid_t:
            for key in ("width", "height"):
                if key not in grid_t:
                    raise SceneError(f"grid.{key} is required when [grid] is given")
            grid = Grid(
                width=_number(grid_t, "width", "grid"),
                height=_number(grid_t, "height", "grid"),
                pixel_pitch_um=_number(grid_t, "pixel_pitch_um", "grid", 7.637),
            )
        else:
            # Sized to what the scene needs: the lit disc plus the particle, on both sides.
            side = 2 * int(math.ceil(beam.extent() + particle.radius)) + 3
            grid = Grid(width=side, height=side)
        samp_t = _table(d, "sampling")
        fs = _number(samp_t, "fs", "sampling", 100_000.0)
        if fs <= 0:
            raise SceneError(f"sampling.fs must be > 0 Hz, got {fs!r}")
        snap = samp_t.get("pixel_snap", False)
        if not isinstance(snap, bool):
            raise SceneError(f"sampling.pixel_snap must be true or false, got {snap!r}")
        lowpass = None
        if "lowpass" in det_t:
            lp = _table(det_t, "lowpass")
            for key in ("kind", "cutoff_hz"):
                if key not in lp:
                    raise SceneError(f"detector.lowpass.{key} is required")
            lowpass = LowPass(
                kind=lp["kind"],
                cutoff_hz=_number(lp, "cutoff_hz", "detector.lowpass"),
                order=lp.get("order", 1),
            )
        adc_range = det_t.get("adc_range")
        if adc_range is not None:
            adc_range = _pair(det_t, "adc_range", "detector", (0.0, 1.0))
        detector = DetectorModel(
            gain=_number(det_t, "gain", "detector", 1.0),
            offset=_number(det_t, "offset", "detector", 0.0),
            noise_std=_number(det_t, "noise_std", "detector", 0.0),
            shot_counts_per_unit=_number(det_t, "shot_counts_per_unit", "detector"),
            lowpass=lowpass,
            adc_bits=det_t.get("adc_bits"),
            adc_range=adc_range,
        )
        if lowpass is not None:
            lowpass.sos(fs)  # the cutoff must lie below Nyquist
        training = _training_from(_table(d, "training"), beam, particle)
        flow = _flow_from(_table(d, "flow"), FlowSettings())
        if training.orbits == "flow" and flow.velocity.is_orbits:
            raise SceneError("training.orbits = 'flow' needs a [flow] kind about one axis (solid-body, "
                             "free-vortex or rankine)")
        description = d.get("description", "")
        if not isinstance(description, str):
            raise SceneError(f"scene.description must be a string, got {description!r}")
        nuisance = parse_nuisances(d.get("nuisance", {}), petal=isinstance(beam, PetalBeam))
    except SceneError:
        raise
    except AngvelError as exc:
        raise SceneError(f"scene {name!r}: {exc}") from exc
    return Scene(
        name=name,
        beam=beam,
        grid=grid,
        particle=particle,
        fs=float(fs),
        detector=detector,
        training=training,
        flow=flow,
        pixel_snap=snap,
        description=description,
        nuisance=nuisance,
    )


def _flow_from(t: dict, base: FlowSettings) -> FlowSettings:
    """The :class:`FlowSettings` of a ``[flow]`` table, ``base``'s arrival keys where it has
    none. Raises SceneError naming a bad key."""
    flow = FlowSettings(
        rate_hz=_number(t, "rate_hz", "flow", base.rate_hz),
        min_gap_fraction=_number(t, "min_gap_fraction", "flow", base.min_gap_fraction),
        velocity=flow_from_table(t),
    )
    if flow.rate_hz <= 0:
        raise SceneError(f"flow.rate_hz must be > 0, got {flow.rate_hz!r}")
    if flow.min_gap_fraction < 0:
        raise SceneError(f"flow.min_gap_fraction must be >= 0, got {flow.min_gap_fraction!r}")
    return flow


def _training_from(t: dict, beam: Beam, particle: Particle) -> TrainingRanges:
    D = _pair(t, "D", "training", (300.0, 700.0))
    R = _pair(t, "R", "training", (100.0, 920.0))
    omega = _pair(t, "omega", "training", (50.0, 1040.0))
    phi = _pair(t, "phi", "training", (math.pi / 8, 3 * math.pi / 8))
    if D[0] < 0:
        raise SceneError(f"training.D must be >= 0 px, got {list(D)!r}")
    if R[0] <= 0:
        raise SceneError(f"training.R must be > 0 px, got {list(R)!r}")
    if omega[0] <= 0:
        raise SceneError(f"training.omega must be > 0 rad/s (magnitudes; see direction), got {list(omega)!r}")
    direction = t.get("direction", "ccw")
    if direction not in DIRECTIONS:
        raise SceneError(f"training.direction must be one of {DIRECTIONS}, got {direction!r}")
    is_lg = getattr(beam, "petal_radius", None) is not None
    # a fringe beam has an r_p (its envelope's w0) but, as before it had one, is not constrained
    # unless its scene says so: fringe scenes written without constrain_R keep their orbits
    constrain = t.get("constrain_R", is_lg and not isinstance(beam, FringeBeam))
    if not isinstance(constrain, bool):
        raise SceneError(f"training.constrain_R must be true or false, got {constrain!r}")
    if constrain and not is_lg:
        raise SceneError("training.constrain_R needs a beam with an r_p (petal, ring, superposition, random_phase, "
                         "fringe, or an image beam with petal_radius)")
    rc = _number(t, "critical_radius", "training", 1000.0)
    if rc <= 0:
        raise SceneError(f"training.critical_radius must be > 0 px, got {rc!r}")
    orbits = t.get("orbits", "ranges")
    if orbits not in ("ranges", "flow"):
        raise SceneError(f"training.orbits must be 'ranges' or 'flow', got {orbits!r}")
    return TrainingRanges(D=D, R=R, omega=omega, phi=phi, direction=direction,
                          constrain_R=constrain, critical_radius=float(rc), orbits=orbits)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise SceneError(f"cannot write {v!r} to a scene file")


def scene_toml(d: dict, header: str = "") -> str:
    """A scene dict (as :meth:`Scene.to_dict` makes) as TOML text that :func:`load_scene`
    reads back: scalars first, then one table per sub-dict. (Hand-written: the standard library
    reads TOML but does not write it, and a scene is a flat two-level table.) Raises SceneError
    for a value TOML cannot hold here."""
    lines = [f"# {ln}" for ln in header.splitlines()]
    for k, v in d.items():
        if not isinstance(v, dict):
            lines.append(f"{k} = {_toml_value(v)}")
    for k, v in d.items():
        if isinstance(v, dict):
            lines.append("")
            lines.append(f"[{k}]")
            for kk, vv in v.items():
                lines.append(f"{kk} = {_toml_value(vv)}")
    return "\n".join(lines) + "\n"


def builtin_scene_names() -> list[str]:
    """Names of the scenes shipped with angvel."""
    folder = resources.files("angvel.instrument.sim") / "scenes"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def load_scene(name_or_path: str | Path) -> Scene:
    """Load a built-in scene by name (e.g. ``"paper"``) or a scene TOML file by path.

    Raises SceneError for an unknown name, an unreadable file, invalid TOML or invalid content.
    """
    text: str
    base_dir: Path | None
    candidate = Path(name_or_path)
    if isinstance(name_or_path, str) and name_or_path in builtin_scene_names():
        text = (resources.files("angvel.instrument.sim") / "scenes" / f"{name_or_path}.toml").read_text()
        base_dir = None
        where = f"built-in scene {name_or_path!r}"
    elif candidate.suffix == ".toml" or candidate.exists():
        try:
            text = candidate.read_text()
        except OSError as exc:
            raise SceneError(f"scene file {str(candidate)!r} could not be read: {exc}") from exc
        base_dir = candidate.parent
        where = f"scene file {str(candidate)!r}"
    else:
        raise SceneError(
            f"unknown scene {str(name_or_path)!r}: not a built-in ({', '.join(builtin_scene_names())}) "
            "and not a .toml file"
        )
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{where} is not valid TOML: {exc}") from exc
    try:
        return scene_from_dict(data, base_dir)
    except SceneError as exc:
        raise SceneError(f"{where}: {exc}") from exc
