"""What a scene lets vary: nuisance distributions, per transit and per run.

A real experiment differs from the ideal scene from particle to particle (the tracer's size)
and from run to run (the detector's noise and gain, a DC offset, the beam the hologram really
makes). A scene's optional ``[nuisance]`` table says which of these vary and how; a model is
trained over exactly that, and its card records the *envelope* — the central 99 % of every
distribution — that an experiment must lie inside for the model to vouch for its estimates.

Keys (each optional; an absent key is the scene's nominal value, so a scene without a
``[nuisance]`` table simulates exactly as before and hashes as before):

=================  ============================================================  =========
key                meaning (unit)                                                 drawn per
=================  ============================================================  =========
particle_radius    tracer radius r (px), replaces ``particle.radius``             transit
noise_std          white detector noise σ (V), replaces ``detector.noise_std``    run
gain               factor on ``detector.gain`` (1)                                run
offset             added to ``detector.offset`` (V)                               run
waist              factor on the beam's scale, w0 → w0·s (1)                      run
imbalance          amplitude ratio a of the −l to the +l beam (1; petal beams)    run
phase_error        added to the ±l relative phase α (rad; petal beams)            run
ellipticity        axis ratio q ≥ 1 of the beam, major axis at a uniform angle    run
pedestal           faint background (zero order, stray light): peak of a broad    run
                   Gaussian of 1/e² radius = the beam's lit radius, as a
                   fraction of the beam's peak intensity (1)
pixel_snap         probability that a run is a pixel-snapped DMD video (1)       run
gain_drift         ``{ rms = …, time_s = … }``: slow relative gain drift within a run
                   (Ornstein–Uhlenbeck, rms fraction, correlation time in s)
offset_drift       ``{ rms = …, time_s = … }``: slow offset drift within a run (V, s)
=================  ============================================================  =========

A distribution is a table ``{ dist = "...", ... }``: ``fixed`` (``value``), ``uniform`` and
``loguniform`` (``low``, ``high``), ``lognormal`` (``median``, ``cv`` = coefficient of
variation), ``normal`` (``mean``, ``std``); a bare number is ``fixed``. Training sets draw the
per-run quantities anew for every transit (each transit is its own "run"), so a model sees the
whole envelope; a stream (``angvel simulate stream``, the virtual bench) draws them once per run.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from angvel.instrument.errors import SceneError

#: z of the central 99 % of a normal distribution (the envelope's definition).
Z99 = 2.5758293035489004
#: The envelope's tail fraction on each side.
TAIL = 0.005


@dataclass(frozen=True)
class Distribution(abc.ABC):
    """A one-dimensional distribution of a nuisance parameter. Subclasses say which."""

    @abc.abstractmethod
    def sample(self, rng: np.random.Generator, n: int | None = None) -> Any:
        """``n`` draws (an array), or one float when ``n`` is None."""

    @abc.abstractmethod
    def envelope(self) -> tuple[float, float]:
        """The central 99 % interval (low, high) in the parameter's unit."""

    @abc.abstractmethod
    def describe(self) -> dict:
        """The distribution as the TOML table that makes it."""

    @property
    def is_fixed(self) -> bool:
        """True when the distribution has a single value."""
        lo, hi = self.envelope()
        return lo == hi


@dataclass(frozen=True)
class Fixed(Distribution):
    """Always ``value``."""

    value: float

    def sample(self, rng: np.random.Generator, n: int | None = None) -> Any:
        return self.value if n is None else np.full(n, self.value)

    def envelope(self) -> tuple[float, float]:
        return (self.value, self.value)

    def describe(self) -> dict:
        return {"dist": "fixed", "value": self.value}


@dataclass(frozen=True)
class Uniform(Distribution):
    """Uniform on [low, high]."""

    low: float
    high: float

    def sample(self, rng: np.random.Generator, n: int | None = None) -> Any:
        v = rng.uniform(self.low, self.high, size=n)
        return float(v) if n is None else v

    def envelope(self) -> tuple[float, float]:
        w = self.high - self.low
        return (self.low + TAIL * w, self.high - TAIL * w)

    def describe(self) -> dict:
        return {"dist": "uniform", "low": self.low, "high": self.high}


@dataclass(frozen=True)
class LogUniform(Distribution):
    """Uniform in log on [low, high] (both > 0)."""

    low: float
    high: float

    def sample(self, rng: np.random.Generator, n: int | None = None) -> Any:
        v = np.exp(rng.uniform(math.log(self.low), math.log(self.high), size=n))
        return float(v) if n is None else v

    def envelope(self) -> tuple[float, float]:
        a, b = math.log(self.low), math.log(self.high)
        return (math.exp(a + TAIL * (b - a)), math.exp(b - TAIL * (b - a)))

    def describe(self) -> dict:
        return {"dist": "loguniform", "low": self.low, "high": self.high}


@dataclass(frozen=True)
class LogNormal(Distribution):
    """Lognormal with the given median and coefficient of variation cv = std/mean."""

    median: float
    cv: float

    @property
    def sigma_ln(self) -> float:
        """Standard deviation of ln X: sqrt(ln(1 + cv²))."""
        return math.sqrt(math.log1p(self.cv * self.cv))

    def sample(self, rng: np.random.Generator, n: int | None = None) -> Any:
        v = self.median * np.exp(self.sigma_ln * rng.standard_normal(size=n))
        return float(v) if n is None else v

    def envelope(self) -> tuple[float, float]:
        s = self.sigma_ln
        return (self.median * math.exp(-Z99 * s), self.median * math.exp(Z99 * s))

    def describe(self) -> dict:
        return {"dist": "lognormal", "median": self.median, "cv": self.cv}


@dataclass(frozen=True)
class Normal(Distribution):
    """Normal with the given mean and standard deviation."""

    mean: float
    std: float

    def sample(self, rng: np.random.Generator, n: int | None = None) -> Any:
        v = rng.normal(self.mean, self.std, size=n)
        return float(v) if n is None else v

    def envelope(self) -> tuple[float, float]:
        return (self.mean - Z99 * self.std, self.mean + Z99 * self.std)

    def describe(self) -> dict:
        return {"dist": "normal", "mean": self.mean, "std": self.std}


_DIST_KEYS: dict[str, tuple[type[Distribution], tuple[str, ...]]] = {
    "fixed": (Fixed, ("value",)),
    "uniform": (Uniform, ("low", "high")),
    "loguniform": (LogUniform, ("low", "high")),
    "lognormal": (LogNormal, ("median", "cv")),
    "normal": (Normal, ("mean", "std")),
}


def _finite(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SceneError(f"{where} must be a finite number, got {value!r}")
    return float(value)


def parse_distribution(value: Any, where: str) -> Distribution:
    """A :class:`Distribution` from a TOML value (a number or a ``{ dist = ... }`` table).

    Raises SceneError naming ``where`` for an unknown kind, a missing or unknown key, a
    non-finite number, low > high, a non-positive bound of a log distribution, cv or std < 0.
    """
    if not isinstance(value, dict):
        return Fixed(_finite(value, where))
    kind = value.get("dist")
    if kind not in _DIST_KEYS:
        raise SceneError(f"{where}.dist must be one of {sorted(_DIST_KEYS)}, got {kind!r}")
    cls, keys = _DIST_KEYS[kind]
    for key in value:
        if key != "dist" and key not in keys:
            raise SceneError(f"unknown key {where}.{key} for dist = {kind!r}; allowed: {list(keys)}")
    args = {}
    for key in keys:
        if key not in value:
            raise SceneError(f"{where}.{key} is required for dist = {kind!r}")
        args[key] = _finite(value[key], f"{where}.{key}")
    if kind in ("uniform", "loguniform") and args["low"] > args["high"]:
        raise SceneError(f"{where}: low must be <= high, got low={args['low']!r}, high={args['high']!r}")
    if kind == "loguniform" and args["low"] <= 0:
        raise SceneError(f"{where}.low must be > 0 for a loguniform distribution, got {args['low']!r}")
    if kind == "lognormal":
        if args["median"] <= 0:
            raise SceneError(f"{where}.median must be > 0, got {args['median']!r}")
        if args["cv"] < 0:
            raise SceneError(f"{where}.cv must be >= 0, got {args['cv']!r}")
    if kind == "normal" and args["std"] < 0:
        raise SceneError(f"{where}.std must be >= 0, got {args['std']!r}")
    return cls(**args)


@dataclass(frozen=True)
class Drift:
    """A slow Ornstein–Uhlenbeck drift within a run: stationary rms ``rms`` (unit of the
    drifting quantity) and correlation time ``time_s`` (s)."""

    rms: float
    time_s: float

    def describe(self) -> dict:
        """The drift as its TOML table."""
        return {"rms": self.rms, "time_s": self.time_s}


def _parse_drift(value: Any, where: str) -> Drift:
    if not isinstance(value, dict) or set(value) != {"rms", "time_s"}:
        raise SceneError(f"{where} must be a table {{ rms = ..., time_s = ... }}, got {value!r}")
    rms = _finite(value["rms"], f"{where}.rms")
    time_s = _finite(value["time_s"], f"{where}.time_s")
    if rms < 0:
        raise SceneError(f"{where}.rms must be >= 0, got {rms!r}")
    if time_s <= 0:
        raise SceneError(f"{where}.time_s must be > 0 s, got {time_s!r}")
    return Drift(rms, time_s)


#: Keys of the beam imperfections (they need the field bank of :mod:`angvel.instrument.sim.fieldbank`).
BEAM_KEYS = ("waist", "imbalance", "phase_error", "ellipticity", "pedestal")
#: Keys drawn once per run in a stream (per transit in a training set).
RUN_KEYS = ("noise_std", "gain", "offset", *BEAM_KEYS, "pixel_snap")
#: Every distribution key of the table.
DIST_KEYS = ("particle_radius", *RUN_KEYS)
DRIFT_KEYS = ("gain_drift", "offset_drift")


@dataclass(frozen=True)
class Nuisances:
    """A scene's ``[nuisance]`` table: which parameters vary, and how (module docstring).

    Each field is a :class:`Distribution` or None (the nominal value, not drawn).
    """

    particle_radius: Distribution | None = None
    noise_std: Distribution | None = None
    gain: Distribution | None = None
    offset: Distribution | None = None
    waist: Distribution | None = None
    imbalance: Distribution | None = None
    phase_error: Distribution | None = None
    ellipticity: Distribution | None = None
    pedestal: Distribution | None = None
    pixel_snap: Distribution | None = None
    gain_drift: Drift | None = None
    offset_drift: Drift | None = None

    @property
    def is_empty(self) -> bool:
        """True when nothing varies (the scene simulates exactly its nominal values)."""
        return all(getattr(self, f.name) is None for f in fields(self))

    @property
    def varies_beam(self) -> bool:
        """True when a beam imperfection or the particle radius is drawn (the field bank is used)."""
        return any(getattr(self, k) is not None for k in ("particle_radius", *BEAM_KEYS))

    def describe(self) -> dict:
        """The table as it appears in a scene file (only the keys that are set)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if v is not None:
                out[f.name] = v.describe()
        return out

    def envelope(self) -> dict[str, list[float]]:
        """The central 99 % interval of each distribution that is set (key → [low, high]).

        Where a distribution's support reaches its parameter's ideal limit — a pedestal of 0,
        an axis ratio of 1, a pixel-snap probability of 0 or 1 — the envelope is closed there:
        the draws come arbitrarily close to the ideal beam, so the ideal beam is inside.
        """
        out: dict[str, list[float]] = {}
        for key in DIST_KEYS:
            d = getattr(self, key)
            if d is None:
                continue
            lo, hi = d.envelope()
            a, b = _support(d)
            limit = _IDEAL_LIMITS.get(key)
            if limit is not None:
                if a == limit[0]:
                    lo = a
                if b == limit[1]:
                    hi = b
            out[key] = [lo, hi]
        return out


def parse_nuisances(table: Any, *, petal: bool) -> Nuisances:
    """A :class:`Nuisances` from a scene's ``[nuisance]`` table.

    petal: the scene's beam is a petal beam (``imbalance`` and ``phase_error`` need one).
    Raises SceneError naming the key for an unknown key or a bad value; physical limits:
    particle_radius > 0, noise_std >= 0, gain > 0, waist > 0, imbalance > 0, ellipticity >= 1,
    pedestal in [0, 1), pixel_snap a probability in [0, 1] (checked on the envelope and, for
    unbounded distributions, on the distribution's parameters).
    """
    if not isinstance(table, dict):
        raise SceneError(f"scene.nuisance must be a table, got {table!r}")
    allowed = (*DIST_KEYS, *DRIFT_KEYS)
    for key in table:
        if key not in allowed:
            raise SceneError(f"unknown key nuisance.{key}; allowed: {sorted(allowed)}")
    if not petal:
        for key in ("imbalance", "phase_error"):
            if key in table:
                raise SceneError(f"nuisance.{key} needs a petal beam (beam.kind = 'petal')")
    args: dict[str, Any] = {}
    for key in DIST_KEYS:
        if key in table:
            args[key] = parse_distribution(table[key], f"nuisance.{key}")
    for key in DRIFT_KEYS:
        if key in table:
            args[key] = _parse_drift(table[key], f"nuisance.{key}")
    n = Nuisances(**args)
    _check_limits(n)
    return n


def _support(d: Distribution) -> tuple[float, float]:
    """Where draws can fall (bounded kinds: their bounds; unbounded: ±inf where they reach)."""
    if isinstance(d, Fixed):
        return (d.value, d.value)
    if isinstance(d, (Uniform, LogUniform)):
        return (d.low, d.high)
    if isinstance(d, LogNormal):
        # positive, unbounded above (never exactly 0)
        return (math.nextafter(0.0, 1.0) if d.cv > 0 else d.median, math.inf if d.cv > 0 else d.median)
    if isinstance(d, Normal):
        return (-math.inf, math.inf) if d.std > 0 else (d.mean, d.mean)
    raise SceneError(f"unknown distribution {d!r}")


#: Ideal ends of the parameters whose ideal value is a bound of their range (low, high).
_IDEAL_LIMITS = {"pedestal": (0.0, None), "ellipticity": (1.0, None), "pixel_snap": (0.0, 1.0)}


def _check_limits(n: Nuisances) -> None:
    # (key, lowest allowed, open at low?, highest allowed, open at high?)
    limits = {
        "particle_radius": (0.0, True, math.inf, True),
        "noise_std": (0.0, False, math.inf, True),
        "gain": (0.0, True, math.inf, True),
        "waist": (0.0, True, math.inf, True),
        "imbalance": (0.0, True, math.inf, True),
        "ellipticity": (1.0, False, math.inf, True),
        "pedestal": (0.0, False, 1.0, True),
        "pixel_snap": (0.0, False, 1.0, False),
    }
    for key, (lo, lo_open, hi, hi_open) in limits.items():
        d = getattr(n, key)
        if d is None:
            continue
        a, b = _support(d)
        bad_lo = a < lo or (lo_open and a <= lo)
        bad_hi = b > hi or (hi_open and b >= hi and math.isfinite(hi))
        if bad_lo or bad_hi:
            raise SceneError(
                f"nuisance.{key} can draw values outside its physical range "
                f"({'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}): "
                f"{d.describe()} reaches [{a:g}, {b:g}] (use a bounded distribution)"
            )


@dataclass(frozen=True)
class Conditions:
    """The values one transit was simulated with (written to the truth table).

    particle_radius: px; noise_std: V; gain: the detector's gain (V per unit); offset: V;
    waist: factor on the beam's scale; imbalance: amplitude ratio a of the −l to the +l beam;
    phase_error: rad; ellipticity: axis ratio q; ellipticity_angle: major axis, rad from +x;
    pedestal: fraction of the beam's peak; pixel_snap: the run is a pixel-snapped video.
    """

    particle_radius: float
    noise_std: float
    gain: float
    offset: float
    waist: float = 1.0
    imbalance: float = 1.0
    phase_error: float = 0.0
    ellipticity: float = 1.0
    ellipticity_angle: float = 0.0
    pedestal: float = 0.0
    pixel_snap: bool = False

    @property
    def ideal_beam(self) -> bool:
        """True when the beam is the scene's own (no imperfection drawn)."""
        return (
            self.waist == 1.0 and self.imbalance == 1.0 and self.phase_error == 0.0
            and self.ellipticity == 1.0 and self.pedestal == 0.0
        )


@dataclass(frozen=True)
class NominalValues:
    """The scene's own values that an absent nuisance keeps: particle radius (px), noise σ (V),
    detector gain and offset (V), and whether the scene is pixel-snapped."""

    particle_radius: float
    noise_std: float
    gain: float
    offset: float
    pixel_snap: bool

    @classmethod
    def of_scene(cls, scene: Any) -> "NominalValues":
        """The nominal values of a :class:`~angvel.instrument.sim.scene.Scene`."""
        det = scene.detector
        return cls(particle_radius=scene.particle.radius, noise_std=det.noise_std, gain=det.gain,
                   offset=det.offset, pixel_snap=scene.pixel_snap)


@dataclass(frozen=True)
class ConditionDrawer:
    """Draws :class:`Conditions` for runs and transits of one scene.

    nuisances: the scene's table; nominal: its own values. Draws come from the generator
    passed to each call (seeded by the caller), in a fixed order of keys, so a seed fixes them.
    """

    nuisances: Nuisances
    nominal: NominalValues

    def draw_run(self, rng: np.random.Generator) -> dict[str, Any]:
        """The per-run values (noise, gain, offset, beam, pixel snap) for one run."""
        n, nom = self.nuisances, self.nominal
        out: dict[str, Any] = {
            "noise_std": nom.noise_std, "gain": nom.gain, "offset": nom.offset, "waist": 1.0,
            "imbalance": 1.0, "phase_error": 0.0, "ellipticity": 1.0, "ellipticity_angle": 0.0,
            "pedestal": 0.0, "pixel_snap": nom.pixel_snap,
        }
        if n.noise_std is not None:
            out["noise_std"] = n.noise_std.sample(rng)
        if n.gain is not None:
            out["gain"] = nom.gain * n.gain.sample(rng)
        if n.offset is not None:
            out["offset"] = nom.offset + n.offset.sample(rng)
        for key in ("waist", "imbalance", "phase_error", "pedestal"):
            d = getattr(n, key)
            if d is not None:
                out[key] = d.sample(rng)
        if n.ellipticity is not None:
            out["ellipticity"] = n.ellipticity.sample(rng)
            out["ellipticity_angle"] = float(rng.uniform(0.0, math.pi))
        if n.pixel_snap is not None:
            out["pixel_snap"] = bool(rng.uniform() < n.pixel_snap.sample(rng))
        return out

    def draw_transit(self, rng: np.random.Generator, run: dict[str, Any]) -> Conditions:
        """One transit's conditions within ``run`` (from :meth:`draw_run`)."""
        radius = self.nominal.particle_radius
        if self.nuisances.particle_radius is not None:
            radius = self.nuisances.particle_radius.sample(rng)
        return Conditions(particle_radius=float(radius), **run)
