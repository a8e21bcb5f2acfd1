"""Burst detection (paper Sec. 4.1.1), batch and streaming over one frame-based core.

The signal is smoothed with a long rect wider than the longest null between petals, so a
burst is not split at its nulls; where that smoothed copy exceeds the noise floor by
``k_long`` of its own noise σ, a *cluster* of activity is open. Inside a closed cluster a
short-rect copy above ``k_short`` σ marks the lit runs; their extent is the burst's *core*.
Two transits closer than the long rect fall into one cluster; the cluster is split at a gap
between lit runs that no null inside one transit reaches: the bounds (relative to the lit
spans on both sides, and to the longest lit run on each side) are measured on simulated
transits of the scene at the same relative threshold (:meth:`DetectorSettings.for_scene`).
Tails of random length, drawn from a generator seeded by (tail_seed, core start), are then
added on both sides.

The core processes the stream in fixed frames aligned to absolute sample indices and keeps
its state across calls, so :class:`BurstDetector` fed in chunks of any size returns exactly
what :func:`detect_bursts` returns on the whole array.
"""

from __future__ import annotations

import json
import math
import threading
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage
from scipy import signal as sps

from angvel.instrument.checks import positive_float
from angvel.instrument.errors import ParameterError
from angvel.instrument.signal.noise import NoiseFloor, robust_level_and_sigma

# Rejection reasons (a burst with reason "" is passed on to the fitter).
REASON_NONFINITE = "non-finite samples"
REASON_END = "runs into end of data"
REASON_START = "starts before data"
REASON_SHORT = "too short to parameterize"
REASON_OVERLAP = "overlap: more than one particle"
REASON_TOO_LONG = "too long for one transit"
REASON_SATURATED = "saturated: the burst reaches the DAQ's input range"
#: A sample within this fraction of the input range counts as at it (the end codes of any ADC
#: of 10 bits or more; the simulated 16-bit DAQ clips at range·(1 − 1/32768)).
SATURATION_MARGIN = 1e-3
#: How many samples the noise floor of :meth:`DetectorSettings.for_scene` is followed over (its
#: noise_tau_s × fs): 0.5 s at the paper's 100 kS/s. Counted in samples, not seconds, so a
#: scene at 10 × the rate and Ω sees the same detector; the floor's drifts (laser power, dark
#: level) are slow against either.
NOISE_TAU_SAMPLES = 50_000


@dataclass(frozen=True)
class DetectorSettings:
    """Burst-detector parameters.

    fs: Hz; rect_long_s: long rect (s), wider than the longest null between petals;
    rect_short_s: short rect (s) that finds the lit runs; k_long, k_short: thresholds in
    units of each smoothed copy's noise σ; k_peak: a lit run counts only if its peak reaches
    k_peak σ (hysteresis against noise blips); split_table: rows (q, α, κ, ρ) — at a threshold
    of q × the burst's peak a null inside one transit is shorter than α × the lit spans on both
    sides and κ × the longer lit run on the shorter-run side, and the strongest runs on the two
    sides of it (both ≥ 30 % of the peak) differ in duration by less than a factor ρ: one
    particle crosses bright petals at one speed (measured by :meth:`for_scene`);
    min_samples: fewer core samples cannot be parameterized (3·2|l| + 1); max_peaks: 2|l|,
    more separate peaks mean two particles; max_duration_s: longest core of one transit;
    tail_fraction: (low, high) of the core duration drawn for each tail; tail_seed: seeds the
    tails; frame: samples per processing frame; noise_tau_s: noise-tracking time constant;
    saturation_v: the DAQ's input range ±V (None: unknown) — a burst with a sample within
    :data:`SATURATION_MARGIN` of it is clipped, its shape is not the particle's, and it is
    rejected as saturated.
    """

    fs: float
    rect_long_s: float
    rect_short_s: float
    k_long: float = 6.0
    k_short: float = 4.0
    k_peak: float = 6.0
    split_table: tuple[tuple[float, float, float, float], ...] = ((0.01, 0.3, 7.0, 8.0),)
    min_samples: int = 25
    max_peaks: int = 8
    max_duration_s: float = 0.05
    tail_fraction: tuple[float, float] = (0.05, 0.15)
    tail_seed: int = 0
    frame: int = 4096
    noise_tau_s: float = 0.5
    saturation_v: float | None = None

    def __post_init__(self) -> None:
        for name in ("fs", "rect_long_s", "rect_short_s", "k_long", "k_short", "max_duration_s", "noise_tau_s"):
            positive_float(name, getattr(self, name))
        lo, hi = self.tail_fraction
        if not 0 <= lo <= hi <= 1:
            raise ParameterError(f"tail_fraction must satisfy 0 <= low <= high <= 1, got {self.tail_fraction!r}")
        if self.frame < 64:
            raise ParameterError(f"frame must be >= 64 samples, got {self.frame}")
        if self.rect_short_s >= self.rect_long_s:
            raise ParameterError(
                f"rect_short_s={self.rect_short_s} must be shorter than rect_long_s={self.rect_long_s}"
            )
        if self.saturation_v is not None:
            positive_float("saturation_v", self.saturation_v)

    @property
    def w_long(self) -> int:
        """Long rect width, samples (odd, ≥ 3)."""
        return max(3, 2 * int(round(self.rect_long_s * self.fs / 2)) + 1)

    @property
    def w_short(self) -> int:
        """Short rect width, samples (odd, ≥ 1)."""
        return max(1, 2 * int(round(self.rect_short_s * self.fs / 2)) + 1)

    @classmethod
    def for_scene(cls, scene, fs: float | None = None, **overrides) -> "DetectorSettings":
        """Settings derived from a scene's physics: a pilot of noise-free bursts over the
        training ranges gives the longest null between petals (measured where the burst is
        below 5 % of its peak) and the longest lit burst; the long rect is 1.25 × that null,
        the short rect 1/40 of it; the noise floor is followed over :data:`NOISE_TAU_SAMPLES`
        samples (0.5 s at 100 kS/s), so that a scene and its time-scaled twin
        (:meth:`~angvel.instrument.sim.scene.Scene.time_scaled`) are detected alike, sample for
        sample. ``fs`` (Hz) defaults to the scene's.
        """
        fs = scene.fs if fs is None else positive_float("fs", fs)
        pilot_scene = scene.with_fs(fs).with_detector(noise_std=0.0)
        # The pilot is a pure function of the pilot scene (a fixed seed, no noise) and takes
        # ~2 s: a process that asks again for the same scene (a live run and each simulated
        # point of its stated flow, the datasets of one scene) gets the parameters measured once.
        key = _pilot_key(pilot_scene)
        with _PILOT_LOCK:
            measured = _PILOTS.get(key)
            if measured is not None:
                _PILOTS.move_to_end(key)
        if measured is None:
            measured = _pilot_parameters(pilot_scene)
            with _PILOT_LOCK:
                _PILOTS[key] = measured
                while len(_PILOTS) > MAX_PILOTS:  # bounded: a long-lived GUI may meet many scenes
                    _PILOTS.popitem(last=False)
        params = dict(measured)
        params.update(overrides)
        return cls(**params)


#: Pilot scenes whose parameters a process keeps (the least recently asked is dropped first).
MAX_PILOTS = 16
#: The pilot's parameters per pilot scene (:func:`_pilot_key`), measured once per process and
#: kept for the :data:`MAX_PILOTS` scenes asked for last — a memo of a pure function (fixed
#: seed, no noise), not state: a cleared memo gives the same settings.
_PILOTS: OrderedDict[str, dict] = OrderedDict()
_PILOT_LOCK = threading.Lock()


def _pilot_key(pilot_scene) -> str:
    """What the pilot of :meth:`DetectorSettings.for_scene` depends on: the whole noise-free
    scene at its rate as its file says it (nothing left out, unlike ``content_hash``), and the
    beam's exact pattern (an image beam's pixels, which its file only names)."""
    blob = json.dumps(pilot_scene.to_dict(), sort_keys=True, separators=(",", ":"))
    return blob + "|" + repr(pilot_scene.beam.cache_key())


def _pilot_parameters(pilot_scene) -> dict:
    """The detector parameters :meth:`DetectorSettings.for_scene` measures on a pilot of
    noise-free bursts of ``pilot_scene`` (the scene at the detector's rate, without noise)."""
    from angvel.instrument.sim.sampler import sample_orbits
    from angvel.instrument.sim.simulator import Simulator

    fs = pilot_scene.fs
    sim = Simulator(pilot_scene)
    orbits = sample_orbits(pilot_scene, 2000, np.random.default_rng(20240601))
    longest_null = 1
    longest_lit = 1
    qs = (0.003, 0.01, 0.03, 0.1, 0.2, 0.3, 0.5)
    alpha = {q: 0.0 for q in qs}
    kappa = {q: 0.0 for q in qs}
    rho = {q: 1.0 for q in qs}
    for power in sim.clean_power_batch(orbits):
        if power.size == 0 or power.max() <= 0:
            continue
        lit = np.nonzero(power > 0.05 * power.max())[0]
        if lit.size > 1:
            longest_null = max(longest_null, int(np.diff(lit).max()) - 1)
            longest_lit = max(longest_lit, int(lit[-1] - lit[0] + 1))
        for q in qs:
            runs = [(a, b, float(power[a:b].max())) for a, b in _runs(power > q * power.max())]
            if len(runs) < 2:
                continue
            link = _linkage(runs, float(power.max()), 3 * 2 * abs(getattr(pilot_scene.beam, "l", 4)) + 1)
            step = next(link)
            while not isinstance(step, list):
                _, a_ratio, k_ratio, r_ratio, big_enough = step
                if big_enough:  # the detector never splits off a smaller fragment
                    alpha[q] = max(alpha[q], a_ratio)
                    kappa[q] = max(kappa[q], k_ratio)
                    if r_ratio is not None:
                        rho[q] = max(rho[q], r_ratio)
                step = link.send(True)
    rect_long = 1.25 * longest_null / fs
    l = abs(getattr(pilot_scene.beam, "l", 4))
    # Margins over the largest ratios seen in the pilot (its tail is thin), never
    # decreasing with q.
    table = []
    a_run = k_run = 0.0
    r_run = 0.0
    for q in qs:
        a_run, k_run = max(a_run, 1.25 * alpha[q]), max(k_run, 1.5 * kappa[q])
        r_run = max(r_run, 1.5 * rho[q])
        table.append((q, a_run, k_run, r_run))
    params = dict(
        fs=fs,
        noise_tau_s=NOISE_TAU_SAMPLES / fs,
        rect_long_s=max(rect_long, 5.0 / fs),
        rect_short_s=max(rect_long / 40.0, 1.0 / fs),
        min_samples=3 * 2 * l + 1,
        max_peaks=2 * l,
        max_duration_s=2.0 * longest_lit / fs,
        split_table=tuple(table),
    )
    return params


@dataclass(frozen=True, eq=False)
class Burst:
    """A detected burst.

    start, stop: sample indices [start, stop) including the tails; core_start, core_stop:
    the lit part; reason: "" when the burst can go to the fitter, else why not;
    noise_level, noise_sigma: the tracked floor and σ (V) when it was detected;
    context_start, context: the signal (float64, V) over the widest span any tails of this
    burst may cover, so it can be re-parameterized with other tails (:meth:`with_tails`).
    """

    start: int
    stop: int
    core_start: int
    core_stop: int
    reason: str
    noise_level: float
    noise_sigma: float
    context_start: int
    context: np.ndarray = field(repr=False)
    tail_fraction: tuple[float, float] = (0.05, 0.15)

    @property
    def ok(self) -> bool:
        """True when the burst is passed on to the fitter."""
        return not self.reason

    @property
    def samples(self) -> np.ndarray:
        """The signal over [start, stop), V."""
        return self.context[self.start - self.context_start : self.stop - self.context_start]

    @property
    def core(self) -> np.ndarray:
        """The signal over the lit core [core_start, core_stop), V."""
        return self.context[self.core_start - self.context_start : self.core_stop - self.context_start]

    def key(self) -> tuple:
        """Identity used to compare detections (indices, reason)."""
        return (self.start, self.stop, self.core_start, self.core_stop, self.reason)

    def with_tails(self, rng: np.random.Generator) -> tuple[int, int, np.ndarray]:
        """Another parameterization's window: tails of random length (the same fractions of
        the core), within the span this burst may use. Returns (start, stop, samples)."""
        lo, hi = self.tail_fraction
        d = self.core_stop - self.core_start
        a = max(self.core_start - int(round(rng.uniform(lo, hi) * d)), self.context_start)
        b = min(self.core_stop + int(round(rng.uniform(lo, hi) * d)), self.context_start + self.context.size)
        return a, b, self.context[a - self.context_start : b - self.context_start]


def _moving_mean_centered(x: np.ndarray, w: int, first: int, last: int) -> np.ndarray:
    """Centred mean of width w (odd) of x at indices [first, last), all windows inside x."""
    h = w // 2
    c = np.concatenate(([0.0], np.cumsum(x[first - h : last + h], dtype=np.float64)))
    return (c[w:] - c[:-w]) / w


def _linkage(runs: list[tuple[int, int, float]], peak: float, min_samples: int):
    """Single-linkage over the gaps between runs (start, stop, peak), smallest gap first.

    Yields, for each gap in that order, (j, gap / (span_l + span_r), gap / the shorter of the
    two sides' longest bright runs (0 if a side has none), strong-run duration ratio or None,
    whether both sides reach min_samples),
    then joins the two groups. The detector stops a join where the physics says no; the pilot
    joins always and records the largest ratios one transit needs.
    """
    groups: dict[int, list[tuple[int, int, float]]] = {k: [r] for k, r in enumerate(runs)}
    owner = list(range(len(runs)))
    order = sorted(range(len(runs) - 1), key=lambda j: (runs[j + 1][0] - runs[j][1], j))
    for j in order:
        gl, gr = owner[j], owner[j + 1]
        left, right = groups[gl], groups[gr]
        gap = runs[j + 1][0] - runs[j][1]
        span_l = left[-1][1] - left[0][0]
        span_r = right[-1][1] - right[0][0]
        # Only bright runs (≥ 30 % of the peak) tell the particle's speed; a faint one near the
        # threshold is short whatever the speed.
        strong_l = [b - a for a, b, p in left if p >= 0.3 * peak]
        strong_r = [b - a for a, b, p in right if p >= 0.3 * peak]
        k_ratio = gap / max(min(max(strong_l), max(strong_r)), 1) if strong_l and strong_r else 0.0
        ratio = _strong_run_ratio(left + right, len(left) - 1, peak)
        join = yield (j, gap / max(span_l + span_r, 1), k_ratio, ratio, min(span_l, span_r) >= min_samples)
        if join is None or join:
            groups[gl] = left + right
            del groups[gr]
            for k in range(len(runs)):
                if owner[k] == gr:
                    owner[k] = gl
    yield [(g[0][0], g[-1][1]) for _, g in sorted(groups.items(), key=lambda kv: kv[1][0][0])]


def _strong_run_ratio(runs: list[tuple[int, int, float]], i: int, peak: float) -> float | None:
    """Duration ratio (≥ 1) of the strongest runs left and right of gap i, when both reach
    30 % of ``peak``; None otherwise."""
    left = max(runs[: i + 1], key=lambda r: r[2])
    right = max(runs[i + 1 :], key=lambda r: r[2])
    if min(left[2], right[2]) < 0.3 * peak:
        return None
    dl, dr = left[1] - left[0], right[1] - right[0]
    return max(dl, dr) / max(min(dl, dr), 1)


def _dilate(mask: np.ndarray, w: int) -> np.ndarray:
    """True within w // 2 samples of a True sample."""
    return ndimage.maximum_filter1d(mask.astype(np.uint8), size=w, mode="constant").astype(bool)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) of the True runs of a boolean array."""
    if mask.size == 0:
        return []
    d = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    starts = np.nonzero(d == 1)[0]
    stops = np.nonzero(d == -1)[0]
    return list(zip(starts.tolist(), stops.tolist()))


@dataclass
class _Cluster:
    start: int
    stop: int | None = None
    short_runs: list[tuple[int, int, float]] = field(default_factory=list)
    nan_runs: list[tuple[int, int]] = field(default_factory=list)
    long_peak: float = 0.0


class BurstDetector:
    """Streaming burst detector: :meth:`push` chunks of any size, then :meth:`finish`.

    Bursts are returned in order of their start, each exactly once, as soon as everything
    that decides them (their cluster, their tails, the next cluster's start) has been seen.
    Memory is bounded by the longest allowed burst, not by the stream length.
    """

    def __init__(self, settings: DetectorSettings) -> None:
        self.s = settings
        self._wl = settings.w_long
        self._ws = settings.w_short
        self._hl = self._wl // 2
        self._hs = self._ws // 2
        self._buf = np.empty(0)  # raw samples from absolute index _buf0
        self._buf0 = 0
        self._n = 0  # samples received
        self._done = 0  # samples whose centred masks are decided
        self._pending_frame: list[np.ndarray] = []
        self._pending_len = 0
        self.noise: NoiseFloor | None = None
        self._init_noise_from_smoothed = False
        self._open: _Cluster | None = None
        self._nf_run_start: int | None = None
        self._cores: list[_Core] = []  # cores awaiting their tails
        self._prev_core_stop = 0
        self._max_cluster = int(10 * settings.max_duration_s * settings.fs)
        self._assigned = 0  # lit runs before this index already belong to a cluster
        self._finished = False
        self.bursts_emitted = 0

    # --- public ---------------------------------------------------------------------------

    @property
    def samples_to_frame(self) -> int:
        """How many more samples complete the frame being filled (1 … ``settings.frame``): a
        streaming reader that waits for that many wastes no latency, as the detector decides
        nothing before a frame is complete (:meth:`finish` aside)."""
        return self.s.frame - self._pending_len

    def push(self, chunk: np.ndarray) -> list[Burst]:
        """Feed the next samples (1-D, any dtype convertible to float64); returns the
        bursts now decided. Raises ParameterError for a non-1-D chunk or after finish()."""
        if self._finished:
            raise ParameterError("push() after finish(): make a new BurstDetector")
        x = np.asarray(chunk)
        if x.ndim != 1:
            raise ParameterError(f"signal must be 1-D, got shape {x.shape}")
        x = x.astype(np.float64, copy=False)
        out: list[Burst] = []
        f = self.s.frame
        while x.size:
            take = min(f - self._pending_len, x.size)
            self._pending_frame.append(x[:take])
            self._pending_len += take
            x = x[take:]
            if self._pending_len == f:
                out += self._process(np.concatenate(self._pending_frame), final=False)
                self._pending_frame, self._pending_len = [], 0
        return out

    def finish(self) -> list[Burst]:
        """End of data: process what is left and return the remaining bursts."""
        if self._finished:
            return []
        frame = np.concatenate(self._pending_frame) if self._pending_frame else np.empty(0)
        self._pending_frame, self._pending_len = [], 0
        out = self._process(frame, final=True)
        self._finished = True
        return out

    # --- core -------------------------------------------------------------------------------

    def _process(self, frame: np.ndarray, final: bool) -> list[Burst]:
        self._buf = np.concatenate((self._buf, frame))
        self._n += frame.size
        if self._n == 0:
            return []
        finite_buf = np.isfinite(self._buf)
        if self.noise is None:
            first = self._buf[finite_buf]
            level, sigma = robust_level_and_sigma(first)
            self.noise = NoiseFloor(level, sigma, sigma / math.sqrt(self._ws), sigma / math.sqrt(self._wl))
            self._init_noise_from_smoothed = True
        nz = self.noise
        # Samples that can be decided now: centred long windows must be complete.
        decide_to = self._n if final else self._n - self._hl
        a = self._done
        if decide_to <= a:
            return self._emit(final)
        # Work on a sanitized copy: non-finite → the floor, padded at both ends with the floor.
        lo = a - self._hl
        hi = decide_to + self._hl
        pad_left = max(0, self._buf0 - lo)
        pad_right = max(0, hi - (self._buf0 + self._buf.size))
        seg = self._buf[max(lo - self._buf0, 0) : hi - self._buf0]
        seg_finite = np.isfinite(seg)
        seg = np.where(seg_finite, seg, nz.level)
        seg = np.concatenate((np.full(pad_left, nz.level), seg, np.full(pad_right, nz.level)))
        core = slice(self._hl, self._hl + (decide_to - a))
        raw = seg[core]
        long_ma = _moving_mean_centered(seg, self._wl, self._hl, self._hl + decide_to - a)
        short_ma = _moving_mean_centered(seg, self._ws, self._hl, self._hl + decide_to - a)
        if self._init_noise_from_smoothed:
            # The first estimate of the smoothed copies' σ assumed white noise; refine it from
            # the samples that this assumption already calls quiet (coloured noise is wider).
            on = (long_ma > nz.threshold_long(self.s.k_long, self._wl)) | (short_ma > nz.threshold_short(self.s.k_short, self._ws))
            quiet = ~_dilate(on, self._wl)
            if quiet.sum() >= 64:
                nz.level, nz.sigma = robust_level_and_sigma(raw[quiet])
                _, nz.sigma_short = robust_level_and_sigma(short_ma[quiet])
                _, nz.sigma_long = robust_level_and_sigma(long_ma[quiet])
            self._init_noise_from_smoothed = False
        nz.peak_abs = max(nz.peak_abs, float(np.max(np.abs(raw - nz.level))) if raw.size else 0.0)
        long_on = long_ma > nz.threshold_long(self.s.k_long, self._wl)
        short_on = short_ma > nz.threshold_short(self.s.k_short, self._ws)
        fin = np.ones(decide_to - a, bool)
        fa = a - self._buf0
        fin_part = finite_buf[max(fa, 0) : decide_to - self._buf0]
        fin[fin.size - fin_part.size :] = fin_part
        nonfinite = ~fin
        # A short, strong burst is diluted by the long rect: its short copy opens a cluster too.
        strong = short_ma > nz.level + 2 * self.s.k_peak * nz.sigma_of("short", self._ws)
        # ... spread like the long rect spreads a burst, so its petals form one cluster.
        strong = _dilate(strong, self._wl)
        # A non-finite sample forces activity so its range becomes a reported record.
        active = long_on | strong | nonfinite
        self._track_clusters(a, active, short_on, short_ma, long_ma, nonfinite, final)
        # Noise update from quiet samples (no activity within a long rect).
        quiet = ~_dilate(active, self._wl)
        if quiet.sum() >= max(64, quiet.size // 5):
            nz.update(raw[quiet], short_ma[quiet], long_ma[quiet], quiet.size, self.s.noise_tau_s * self.s.fs)
        self._done = decide_to
        out = self._emit(final)
        self._trim()
        return out

    def _track_clusters(
        self,
        a: int,
        active: np.ndarray,
        short_on: np.ndarray,
        short_ma: np.ndarray,
        long_ma: np.ndarray,
        nonfinite: np.ndarray,
        final: bool,
    ) -> None:
        n = active.size
        short_runs = _runs(short_on)
        nan_runs = _runs(nonfinite)
        for ra, rb in _runs(active):
            if self._open is None:
                self._open = _Cluster(start=a + ra)
            c = self._open
            c.long_peak = max(c.long_peak, float(long_ma[ra:rb].max()) - self.noise.level)  # type: ignore[union-attr]
            for sa, sb in short_runs:
                # each lit run belongs to the first cluster it touches, once
                if sb > ra and sa < rb and a + sa >= self._assigned:
                    c.short_runs.append((a + sa, a + sb, float(short_ma[sa:sb].max()) - self.noise.level))  # type: ignore[union-attr]
                    self._assigned = a + sb
            for na, nb in nan_runs:
                if nb > ra and na < rb:
                    c.short_runs.append((a + na, a + nb, math.inf))
                    c.nan_runs.append((a + na, a + nb))
            if rb < n or final:
                c.stop = a + rb
                self._close(c)
                self._open = None
        if self._open is not None and (a + n) - self._open.start > self._max_cluster:
            # A baseline step or a stuck signal: close it with a reason rather than grow forever.
            self._open.stop = a + n
            self._open.short_runs.append((self._open.start, a + n, math.inf))
            self._close(self._open, too_long=True)
            self._open = None

    def _close(self, c: _Cluster, too_long: bool = False) -> None:
        assert c.stop is not None and self.noise is not None
        sigma_l = self.noise.sigma_of("long", self._wl)
        sigma_s = self.noise.sigma_of("short", self._ws)
        short_peak = max((r[2] for r in c.short_runs), default=0.0)
        if (
            not c.nan_runs
            and not too_long
            and c.long_peak < 1.5 * self.s.k_long * sigma_l
            and short_peak < 2 * self.s.k_peak * sigma_s
        ):
            return  # a flicker of the averages at a burst's decaying edge, not a burst
        merged: list[list[float]] = []
        for ra, rb, pk in sorted(c.short_runs):  # runs straddling frame edges come in two pieces
            if merged and ra <= merged[-1][1]:
                merged[-1][1] = max(merged[-1][1], rb)
                merged[-1][2] = max(merged[-1][2], pk)
            else:
                merged.append([ra, rb, pk])
        # Hysteresis: a run counts only if it rises well above the noise somewhere.
        kept = [(int(r[0]), int(r[1]), float(r[2])) for r in merged if r[2] >= self.s.k_peak * sigma_s]
        if kept:
            peak = max(r[2] for r in merged)
            q = self.s.k_short * sigma_s / peak if math.isfinite(peak) and peak > 0 else 0.0
            groups = self._split(kept, peak, *self._split_limits(q))
        else:
            # Only the long rect saw it: the core is the cluster less the rect's spread.
            cs, ce = c.start + self._hl, c.stop - self._hl
            groups = [(cs, ce)] if ce > cs else [(c.start, c.stop)]
        for k, (cs, ce) in enumerate(groups):
            nan = any(nb > cs and na < ce for na, nb in c.nan_runs)
            self._cores.append(
                _Core(
                    cs=cs,
                    ce=ce,
                    cluster_start=c.start,
                    left_limit=self._prev_core_stop if k == 0 else groups[k - 1][1],
                    right_limit=None if k == len(groups) - 1 else groups[k + 1][0],
                    nonfinite=nan,
                    too_long=too_long,
                    level=self.noise.level,
                    sigma=self.noise.sigma,
                )
            )
            self._prev_core_stop = ce

    def _split_limits(self, q: float) -> tuple[float, float, float]:
        """(α, κ, ρ) at relative threshold q, interpolated in log q from the split table."""
        table = self.s.split_table
        qs = np.log([row[0] for row in table])
        lq = math.log(min(max(q, table[0][0]), table[-1][0]))
        return tuple(float(np.interp(lq, qs, [row[j] for row in table])) for j in (1, 2, 3))  # type: ignore[return-value]

    def _split(
        self, runs: list[tuple[int, int, float]], peak: float, alpha: float, kappa: float, rho: float
    ) -> list[tuple[int, int]]:
        """Split a cluster's lit runs (start, stop, peak) into transits at gaps no single
        transit has: gaps are judged from the smallest up, each against the groups that the
        smaller gaps around it have already joined (see :func:`_linkage`)."""
        link = _linkage(runs, peak, self.s.min_samples)
        step = next(link)
        while not isinstance(step, list):
            _, a_ratio, k_ratio, r_ratio, big_enough = step
            separate = a_ratio > alpha or k_ratio > kappa or (r_ratio is not None and r_ratio > rho)
            step = link.send(not (separate and big_enough))
        return step

    def _tails(self, core: "_Core") -> tuple[int, int]:
        lo, hi = self.s.tail_fraction
        d = core.ce - core.cs
        rng = np.random.default_rng([self.s.tail_seed, core.cs])
        return int(round(rng.uniform(lo, hi) * d)), int(round(rng.uniform(lo, hi) * d))

    def _emit(self, final: bool) -> list[Burst]:
        out: list[Burst] = []
        hi_frac = self.s.tail_fraction[1]
        while self._cores:
            c = self._cores[0]
            d = c.ce - c.cs
            reach = int(math.ceil(hi_frac * d)) + 1
            if not final and c.ce + reach > self._done:
                break  # the longest tail, and whether another cluster starts in it, are not known yet
            limit = c.right_limit
            if limit is None:
                later = [k.cluster_start for k in self._cores[1:] if k.cluster_start != c.cluster_start]
                if later:
                    limit = later[0]
                elif self._open is not None:
                    limit = self._open.start
            ctx_start = max(c.cs - reach, c.left_limit, 0)
            ctx_stop = min(c.ce + reach, self._n, limit if limit is not None else self._n)
            left, right = self._tails(c)
            start = max(c.cs - left, ctx_start)
            stop = min(c.ce + right, ctx_stop)
            reason = ""
            context = self._buf[ctx_start - self._buf0 : ctx_stop - self._buf0].copy()
            sat = self.s.saturation_v
            if c.nonfinite:
                reason = REASON_NONFINITE
            elif sat is not None and stop > start and float(
                np.max(np.abs(context[start - ctx_start : stop - ctx_start]))
            ) >= sat * (1 - SATURATION_MARGIN):
                reason = REASON_SATURATED
            elif c.too_long or d > self.s.max_duration_s * self.s.fs:
                reason = REASON_TOO_LONG
            elif c.cs - self._hs <= 0:
                reason = REASON_START
            elif final and c.ce + self._hs >= self._n:
                reason = REASON_END
            elif d < self.s.min_samples:
                reason = REASON_SHORT
            burst = Burst(start, stop, c.cs, c.ce, reason, c.level, c.sigma, ctx_start, context,
                          self.s.tail_fraction)
            if not reason and self._too_many_peaks(burst.samples, c):
                burst = Burst(start, stop, c.cs, c.ce, REASON_OVERLAP, c.level, c.sigma, ctx_start,
                              context, self.s.tail_fraction)
            out.append(burst)
            self._cores.pop(0)
            self.bursts_emitted += 1
        return out

    def _too_many_peaks(self, samples: np.ndarray, c: "_Core") -> bool:
        if samples.size < 3:
            return False
        w = self._ws
        sm = np.convolve(samples - c.level, np.ones(w) / w, mode="same")
        height = float(sm.max())
        if height <= 0:
            return False
        sigma = max(c.sigma / math.sqrt(w), 1e-12 * height)
        peaks, _ = sps.find_peaks(sm, prominence=max(6 * sigma, 0.15 * height))
        return peaks.size > self.s.max_peaks

    def _trim(self) -> None:
        """Drop raw samples no pending or future burst can reach (bounded memory)."""
        hi = self.s.tail_fraction[1]
        keep = self._done - self._hl
        for c in self._cores:
            keep = min(keep, max(c.cs - int(math.ceil(hi * (c.ce - c.cs))) - 2, c.left_limit, 0))
        reach = int(math.ceil(hi * self._max_cluster)) + 1
        if self._open is not None:
            keep = min(keep, max(self._open.start - reach, self._prev_core_stop))
        else:
            keep = min(keep, max(self._done - self._hl - reach, self._prev_core_stop))
        if keep > self._buf0:
            self._buf = self._buf[keep - self._buf0 :]
            self._buf0 = keep


@dataclass
class _Core:
    cs: int
    ce: int
    cluster_start: int
    left_limit: int
    right_limit: int | None
    nonfinite: bool
    too_long: bool
    level: float
    sigma: float


def detect_bursts(signal: np.ndarray, settings: DetectorSettings) -> list[Burst]:
    """All bursts of a whole 1-D signal (the batch front end of :class:`BurstDetector`)."""
    det = BurstDetector(settings)
    return det.push(signal) + det.finish()
