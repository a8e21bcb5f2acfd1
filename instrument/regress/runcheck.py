"""Does this run look like the scene the model was trained for? A run-level check.

Per-estimate flags judge one burst; a run whose noise, brightness or burst shapes all differ
from the model's scene deserves one clear warning instead of a stream of flags nobody reads.
:class:`RunCheck` keeps the last :attr:`RunCheck.window` accepted bursts' noise σ (the
detector's, V), peak SNR, duration (10–90 % of the core's energy) and sample count, and whether
their features were unlike the training set, and compares them with what the model card says
the model was trained on:

- the median noise σ with the envelope's noise range (``envelope.ranges.noise_std``), widened
  by :data:`NOISE_TOLERANCE` on each side for the detector's estimate of σ (on the paper
  scene's streams it reads 2.00 for σ = 2 and 6.01 for σ = 6; a one-point range, a model of one
  noise level, needs the allowance);
- the fraction of bursts whose peak SNR, duration or sample count lies outside what the model
  was trained on: the card's ``feature_support`` (the least and largest value over the training
  set), or, on a card made before it existed, its ``feature_ranges`` (the 0.1–99.9 % quantiles,
  which the per-estimate flags use). The support, because a run is one draw of the scene's
  per-run nuisances where a training set draws them anew for every transit: a clean, bright run
  inside the envelope (noise σ 1.5, gain × 2 on paper-lab) had 22 % of its bursts above the
  99.9 % quantile of peak SNR, and no burst above the support;
- the fraction flagged "features unlike the training set" (its threshold is a quantile of the
  validation split; 0.5 % of the model's own bursts exceed it);
- the tracers' size, where the card holds a radius probe
  (:mod:`angvel.instrument.regress.radiusprobe`): the median of the window's readings of the
  particle radius from each burst's shape — told the run's per-run conditions when its declared
  scene fixes them all — must lie within what tracers inside the card's radius envelope give,
  widened by the probe's bias bound and six standard errors of the median; and the readings'
  spread (interquartile, as an sd) must not exceed what the model's tracer sizes and the
  probe's own scatter give (:meth:`~angvel.instrument.regress.radiusprobe.RadiusProbe.max_spread`).
  Tracers 30 % smaller or larger than the model's make bursts that look like bursts of other
  orbits of its own scene: no per-estimate flag sees them, and the model is confidently wrong
  (unflagged coverage 44–47 %). Bursts of an l = 3 beam read as tracers of a size inside the
  envelope but disagree among themselves (spread 0.14 against at most 0.128 over 500 bursts of
  orbits spanning the model's prior — on a flow about one axis they do not: 0.09, and only a
  stated flow's shapes, below, see it);
- the fraction of estimates less certain than the model's trust limit on σ_Ω/Ω: by its
  definition 1 − ``trust_quantile`` (10 %) of the validation bursts are, but a noisy, dim run
  inside the envelope has more of them (23 % in a paper-lab run at noise σ 6.8, gain × 0.56) and
  a clean one fewer. So the expected rate is the run's own: the card's ``uncertain_by_snr``
  holds the validation bursts' rate per bin of ln(peak SNR) (:func:`uncertain_rate_table`),
  each kept burst expects the rate p_i of its bin (for a model told the run's conditions whose
  run states its noise σ, the larger of that rate and the told rate of the noise σ's bin,
  :func:`uncertain_by_noise_table`: told a noisy detector the model is unsure of 26–28 % of a
  lab run's bursts where told nothing it expects 14 %), and a run is unlike the model's scene when
  its fraction exceeds the mean p̄ by :data:`BINOMIAL_Z` standard deviations of the count,
  p̄ + Z · √(Σ p_i (1 − p_i)) / n. A card without the table expects its single rate,
  rate + Z · √(rate (1 − rate) / n) (35 % for 50 bursts, 18 % for 500). The check looks after
  every burst, so the bound must hold over millions of looks of an overnight run: at 6
  standard deviations a run of the model's own scene crosses it about once in 10⁹ windows. A flow the model cannot resolve (tracers far from its size) mostly shows as
  estimates it is unsure of, not as features far from its training set. A flow about one axis
  sits at one geometry, where the model may be unsure of far more (or fewer) bursts than over
  its whole prior (36 % for the default model on the paper probe's solid-body flow at D = 500
  px, φ = π/4); when the run states its flow, the rate is that flow's, simulated
  (:mod:`angvel.instrument.regress.flowcal`, :meth:`ModelExpectation.for_flow`), and the
  bound adds the simulation's own binomial variance, rate + Z · √(rate (1 − rate) (1/n + 1/N)),
  N the estimates simulated;
- the bursts' shapes, when the run states its flow about one axis: every particle of such a flow
  crosses the probe on one family of paths, so the mean of each of the burst's own-scale shape
  inputs (``shape_1`` … ``shape_32``: the core resampled on its own time and amplitude scale, so
  neither Ω nor gain nor noise moves them much) is the simulated flow's (:class:`FlowShape`,
  :attr:`~angvel.instrument.regress.flowcal.FlowPoint.shape_mean`). Once
  :data:`SHAPE_MIN_BURSTS` are in, the window's mean of input j must lie within
  :data:`BINOMIAL_Z` standard errors of the simulation's, z_j = (m̄_j − m̂_j) / √(s_j²/n + ŝ_j²/N).
  An l = 3 beam declared as the paper's l = 2 scene under a stated solid-body flow reads as
  tracers of 16.9 px with a spread inside the radius probe's bound, but its mean shape differs by
  0.9 of a shape input's spread (z ≈ 12 for 500 bursts against 300 simulated); within the
  envelope the paper scene's nuisances (waist − 3 %, petal imbalance, noise × 3, tracers − 10 %)
  and Ω 400 → 900 rad/s move it by at most 0.14 of the spread (z ≤ 2).

A run is judged once :data:`MIN_BURSTS` bursts are in; a fraction above :data:`MAX_FRACTION`
— a hundred times what the model's own scene gives — or a median noise outside the range makes
the warning, which is issued once per run (:meth:`RunCheck.add` returns it the first time). The
numbers are not tuned to any test scene: they follow from the card's quantiles.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from angvel.instrument.regress.radiusprobe import IQR_PER_SD

#: Bursts needed before a run is judged.
MIN_BURSTS = 50
#: Fraction of bursts outside a training range that makes a run unlike the model's scene.
MAX_FRACTION = 0.2
#: Relative allowance on the noise range for the detector's estimate of σ.
NOISE_TOLERANCE = 0.25
#: Bursts kept for the check (the latest).
WINDOW = 500
#: Standard deviations above the model's own rate of uncertain estimates that make a run unlike
#: its scene (about 1e-9 per look: the check looks after every burst of runs lasting hours).
BINOMIAL_Z = 6.0
#: Bins of ln(peak SNR), equally filled by the validation bursts, of the card's ``uncertain_by_snr``.
SNR_BINS = 10
#: Bursts needed before the window's mean shape is compared with a stated flow's simulated one
#: (the mean of a shape input over fewer is not yet near-normal enough for a 6-σ bound).
SHAPE_MIN_BURSTS = 100


def _sorted_median(values: list[float]) -> float:
    """The median of a non-empty list kept sorted."""
    n = len(values)
    mid = n // 2
    return values[mid] if n % 2 else 0.5 * (values[mid - 1] + values[mid])


def uncertain_rate_table(peak_snr: np.ndarray, uncertain: np.ndarray, n_bins: int = SNR_BINS,
                         inner_edges: list[float] | None = None) -> dict:
    """The card's ``uncertain_by_snr``: of validation bursts with peak SNR ``peak_snr`` and
    ``uncertain`` (σ_Ω/Ω above the trust limit), the rate per bin of ln(peak SNR) — ``n_bins``
    bins holding equally many bursts, given by their ``inner_edges`` (a burst below the first
    edge is in the first bin, above the last in the last) — as (k + ½)/(n + 1) of k uncertain
    among n (so that no bin's rate is 0 or 1 from counting alone), with ``n`` per bin. Raises
    ParameterError for arrays of different lengths, fewer bursts than 10 per bin, or a peak SNR
    that is not positive and finite. With ``inner_edges`` (another table's) the bins are those,
    and a bin of fewer than 10 bursts has no rate (None)."""
    from angvel.instrument.errors import ParameterError

    snr = np.asarray(peak_snr, dtype=np.float64)
    unc = np.asarray(uncertain, dtype=bool)
    if snr.shape != unc.shape or snr.ndim != 1:
        raise ParameterError(f"peak SNR and uncertain flags must be 1-d of one length, got {snr.shape} and {unc.shape}")
    if not isinstance(n_bins, int) or isinstance(n_bins, bool) or n_bins < 1:
        raise ParameterError(f"n_bins must be an integer >= 1, got {n_bins!r}")
    if snr.size < 10 * n_bins and inner_edges is None:
        raise ParameterError(f"{snr.size} bursts are too few for {n_bins} bins of 10 or more")
    if not np.all(np.isfinite(snr) & (snr > 0)):
        raise ParameterError(f"peak SNR must be positive and finite, got {snr[~(np.isfinite(snr) & (snr > 0))][:3].tolist()}")
    ln = np.log(snr)
    inner = np.quantile(ln, np.arange(1, n_bins) / n_bins) if inner_edges is None else np.asarray(inner_edges)
    n_bins = inner.size + 1
    idx = np.searchsorted(inner, ln, side="right")
    n = np.bincount(idx, minlength=n_bins)
    k = np.bincount(idx, weights=unc.astype(np.float64), minlength=n_bins)
    rate = (k + 0.5) / (n + 1.0)
    return {"inner_edges": [float(e) for e in inner],
            "rate": [float(v) if c >= 10 or inner_edges is None else None for v, c in zip(rate, n)],
            "n": [int(v) for v in n]}


#: Bins of ln(noise σ), equally filled by the validation bursts, of the told model's tables.
NOISE_BINS = 5


def uncertain_by_noise_table(peak_snr: np.ndarray, noise_std: np.ndarray, uncertain: np.ndarray,
                             inner_snr_edges: list[float], n_noise: int = NOISE_BINS) -> dict:
    """A told model's ``conditions.uncertain_by_snr_told``: the rates of
    :func:`uncertain_rate_table` on the bins ``inner_snr_edges`` of ln(peak SNR), one table per
    bin of ln(noise σ) (``noise_inner_edges``, ``n_noise`` bins equally filled) — at one peak
    SNR a model told a noisy detector is less sure of its bursts than of a clean dim one's.
    Raises ParameterError as :func:`uncertain_rate_table` or for a noise σ that is not positive."""
    from angvel.instrument.errors import ParameterError

    noise = np.asarray(noise_std, dtype=np.float64)
    if noise.shape != np.shape(peak_snr) or not np.all(np.isfinite(noise) & (noise > 0)):
        raise ParameterError("the noise σ of every burst must be positive and finite, one per burst")
    ln = np.log(noise)
    inner = np.quantile(ln, np.arange(1, n_noise) / n_noise)
    idx = np.searchsorted(inner, ln, side="right")
    unc = np.asarray(uncertain, dtype=bool)
    snr = np.asarray(peak_snr, dtype=np.float64)
    tables = [uncertain_rate_table(snr[idx == j], unc[idx == j], inner_edges=inner_snr_edges)["rate"]
              for j in range(n_noise)]
    return {"noise_inner_edges": [float(e) for e in inner], "inner_edges": [float(e) for e in inner_snr_edges],
            "rate_by_noise": tables}


def _uncertain_table(card: dict, scene: Any) -> dict | None:
    """The card's rates of uncertain estimates by peak SNR for a run of ``scene`` (None: the
    card's own). A model told a run's conditions (:mod:`angvel.instrument.regress.conditions`)
    has, besides the rates told nothing (``uncertain_by_snr``), the rates told everything by
    bins of the noise σ (``conditions.uncertain_by_snr_told``, :func:`uncertain_by_noise_table`):
    told a noisy detector it is less sure of more bursts than at the same peak SNR told
    nothing. A run that states its noise σ expects, per bin of peak SNR, the larger of the
    told-nothing rate and the told rate of its noise σ's bin (a run that states only part of
    its conditions lies between the two); one that does not, the told-nothing rates."""
    table = card.get("uncertain_by_snr")
    told = card.get("conditions", {}).get("uncertain_by_snr_told")
    if not table or not told or scene is None:
        return table
    from angvel.instrument.regress.conditions import declared_conditions

    noise = declared_conditions(scene).get("noise_std")
    if noise is None:
        return table
    j = int(np.searchsorted(np.asarray(told["noise_inner_edges"]), math.log(noise), side="right"))
    rates = [a if b is None else max(a, b) for a, b in zip(table["rate"], told["rate_by_noise"][j])]
    return {**table, "rate": rates}


@dataclass(frozen=True)
class ModelExpectation:
    """What a model card says its bursts look like.

    noise_std: (low, high) V, or None; peak_snr, duration, n_samples: (low, high) of the training
    bursts (the card's ``feature_ranges``), or None; model: the model's name (for messages);
    uncertain_rate: the fraction of the model's validation bursts above its trust limit on
    σ_Ω/Ω (1 − the card's ``trust_quantile``), or None for a model without one — or of a
    simulated flow's estimates (:meth:`for_flow`); uncertain_n: the simulated estimates behind
    that rate (None: the card's, exact by definition); uncertain_source: where the rate comes
    from (for the warning); radius: (low, high) px of the model's envelope of particle radii;
    radius_probe: the card's :class:`~angvel.instrument.regress.radiusprobe.RadiusProbe`, or
    None; radius_state: the per-run conditions the run's declared scene states
    (:func:`~angvel.instrument.regress.radiusprobe.declared_state`; None: it draws some);
    radius_spread: the sd of ln r of the model's scene's tracers (0 for one size); flow_shape:
    the stated flow's simulated mean shape (:meth:`for_flow`; None: no flow stated).
    """

    model: str
    noise_std: tuple[float, float] | None
    peak_snr: tuple[float, float] | None
    duration: tuple[float, float] | None
    n_samples: tuple[float, float] | None
    uncertain_rate: float | None = None
    uncertain_n: int | None = None
    uncertain_source: str = "on its own scene"
    uncertain_by_snr: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    radius: tuple[float, float] | None = None
    radius_probe: Any = None
    radius_state: dict[str, float] | None = None
    radius_spread: float = 0.0
    flow_shape: "FlowShape | None" = None

    def read_radius(self, features: np.ndarray) -> np.ndarray | None:
        """The radius probe's readings of rows ``features`` (n, F), told the run's stated
        conditions; None without a probe."""
        if self.radius_probe is None:
            return None
        return self.radius_probe.read(features, self.radius_state)

    def expected_uncertain(self, peak_snr: float) -> float | None:
        """The rate of uncertain estimates a burst of this ``peak_snr`` expects from the card's
        table (:func:`uncertain_rate_table`), or None without a table."""
        if self.uncertain_by_snr is None:
            return None
        edges, rates = self.uncertain_by_snr
        ln = math.log(peak_snr) if peak_snr > 0 else -math.inf
        return rates[bisect.bisect_right(edges, ln)]

    def for_flow(self, rate: float, n: int, kind: str, shape: "FlowShape | None" = None) -> "ModelExpectation":
        """This expectation with the rate of uncertain estimates of a simulated ``kind`` flow
        (``rate`` of ``n`` simulated estimates, :mod:`angvel.instrument.regress.flowcal`) and,
        when given, the simulated bursts' mean ``shape``. Raises ParameterError for a rate
        outside [0, 1] or n < 1."""
        from dataclasses import replace

        from angvel.instrument.errors import ParameterError

        if not (isinstance(rate, (int, float)) and 0.0 <= rate <= 1.0):
            raise ParameterError(f"a rate of uncertain estimates must lie in [0, 1], got {rate!r}")
        if not (isinstance(n, int) and n >= 1):
            raise ParameterError(f"the simulated estimates behind a rate must be >= 1, got {n!r}")
        return replace(self, uncertain_rate=float(rate), uncertain_n=n, uncertain_by_snr=None,
                       uncertain_source=f"for the stated {kind} flow, simulated", flow_shape=shape)

    @classmethod
    def from_card(cls, card: dict, scene: Any = None) -> "ModelExpectation":
        """The expectation of a model card (an older card without an envelope: its scene's
        noise σ as a one-point range) for a run of the declared ``scene`` (a
        :class:`~angvel.instrument.sim.scene.Scene`; None: the card's own scene), which sets
        the conditions the card's radius probe allows for. Raises ParameterError for a card
        whose radius probe is malformed."""
        from angvel.instrument.regress.envelope import card_envelope
        from angvel.instrument.regress.radiusprobe import RadiusProbe, declared_state, ln_radius_spread
        from angvel.instrument.sim.scene import scene_from_dict

        # the run is judged against what the model was trained on: the training set's support
        # where the card has it, else (older cards) the per-estimate flags' quantile ranges
        fr = {**card.get("feature_ranges", {}), **card.get("feature_support", {})}
        table = _uncertain_table(card, scene)

        def pair(v: object) -> tuple[float, float] | None:
            if isinstance(v, (list, tuple)) and len(v) == 2:
                return float(v[0]), float(v[1])
            return None

        try:
            ranges = card_envelope(card)["ranges"]
        except Exception:  # a card without a usable scene: the noise and radius are not checked
            ranges = {}
        noise = pair(ranges.get("noise_std"))
        probe = radius = state = None
        spread = 0.0
        if "radius_probe" in card and pair(ranges.get("particle_radius")) is not None:
            probe = RadiusProbe(card["radius_probe"])
            radius = pair(ranges.get("particle_radius"))
            own = scene_from_dict(card["scene"]["parameters"])
            state = declared_state(scene if scene is not None else own)
            spread = ln_radius_spread(own.nuisance.particle_radius)
        return cls(
            model=str(card.get("name", "model")),
            noise_std=noise,
            peak_snr=pair(fr.get("peak_snr")),
            duration=pair(fr.get("duration_10_90")),
            n_samples=pair(fr.get("n_samples")),
            uncertain_rate=(1.0 - float(card["trust_quantile"])) if "trust_quantile" in card else None,
            uncertain_by_snr=(None if not table else
                              (tuple(float(e) for e in table["inner_edges"]), tuple(float(r) for r in table["rate"]))),
            radius=radius, radius_probe=probe, radius_state=state, radius_spread=spread,
        )


@dataclass(frozen=True)
class FlowShape:
    """The mean and variance of a simulated flow's shape inputs over its ``n`` bursts.

    names: the inputs (the schema's ``shape_*``); mean, var: per input (dimensionless: the
    burst's own scale). Raises ParameterError for lengths that differ, a negative or non-finite
    value, or n < 2.
    """

    names: tuple[str, ...]
    mean: tuple[float, ...]
    var: tuple[float, ...]
    n: int

    def __post_init__(self) -> None:
        from angvel.instrument.errors import ParameterError

        if not (len(self.names) == len(self.mean) == len(self.var)) or not self.names:
            raise ParameterError(f"a flow's shape needs one mean and one variance per input, got {len(self.names)} "
                                 f"names, {len(self.mean)} means, {len(self.var)} variances")
        if not (isinstance(self.n, int) and self.n >= 2):
            raise ParameterError(f"a flow's shape needs at least 2 simulated bursts, got {self.n!r}")
        if not all(math.isfinite(m) for m in self.mean) or not all(math.isfinite(v) and v >= 0 for v in self.var):
            raise ParameterError("a flow's shape has a non-finite mean or a negative or non-finite variance")

    @classmethod
    def of(cls, features: np.ndarray, feature_names: list[str]) -> "FlowShape | None":
        """The shape statistics of rows ``features`` (n, F) of a schema with ``feature_names``;
        None when the schema has no shape inputs or there are fewer than 2 rows."""
        idx = shape_columns(feature_names)
        x = np.asarray(features, dtype=np.float64)
        if not idx or x.ndim != 2 or x.shape[0] < 2:
            return None
        cols = x[:, idx]
        return cls(tuple(feature_names[i] for i in idx), tuple(float(v) for v in cols.mean(axis=0)),
                   tuple(float(v) for v in cols.var(axis=0, ddof=1)), int(x.shape[0]))


def shape_columns(feature_names: list[str]) -> list[int]:
    """The indices of a schema's own-scale shape inputs (``shape_1`` …; empty without them)."""
    return [i for i, n in enumerate(feature_names) if n.startswith("shape_")]


@dataclass(frozen=True)
class BurstSummary:
    """What the run check needs of one accepted burst: noise σ (V), peak SNR, duration (s),
    samples in the burst, whether its features were unlike the training set, whether its
    estimate was less certain than the model's trust limit, the radius probe's reading of
    it (ln units; None without a probe), and its shape inputs (None unless a stated flow's
    shape is compared)."""

    noise_sigma: float
    peak_snr: float
    duration: float
    n_samples: int
    unlike: bool = False
    uncertain: bool = False
    radius_reading: float | None = None
    shape: np.ndarray | tuple[float, ...] | None = None


def burst_summary(result: Any, feature_names: list[str], unlike: bool, uncertain: bool = False,
                  expect: ModelExpectation | None = None) -> BurstSummary:
    """The :class:`BurstSummary` of an accepted burst (a
    :class:`~angvel.instrument.signal.analysis.BurstResult` with features), read by the radius
    probe of ``expect`` when it has one."""
    b, f = result.burst, result.features
    reading = None if expect is None else expect.read_radius(np.asarray(f)[None, :])
    shape = None
    if expect is not None and expect.flow_shape is not None:
        idx = shape_columns(feature_names)  # FlowShape.of's columns of the same schema
        if len(idx) == len(expect.flow_shape.names):
            shape = np.asarray(f, dtype=np.float64)[idx]
    return BurstSummary(
        noise_sigma=float(b.noise_sigma), peak_snr=float(f[feature_names.index("peak_snr")]),
        duration=float(f[feature_names.index("duration_10_90")]), n_samples=int(b.core_stop - b.core_start),
        unlike=unlike, uncertain=uncertain,
        radius_reading=None if reading is None else float(reading[0]),
        shape=shape,
    )


class RunCheck:
    """Compares a run's bursts with a :class:`ModelExpectation` (module docstring).

    window: bursts kept (the latest); min_bursts: bursts before the first verdict. The window's
    counts (bursts outside each training range, unlike, uncertain) and its sorted noise σ are
    kept up to date as bursts come and go, so that a look costs the same whatever the window
    (the live path looks after every burst: recounting 500 bursts each time cost ~0.5 ms a
    burst, a tenth of a core at 200 bursts/s).
    """

    def __init__(self, expect: ModelExpectation, window: int = WINDOW, min_bursts: int = MIN_BURSTS) -> None:
        self.expect = expect
        self.min_bursts = int(min_bursts)
        self._bursts: deque[BurstSummary] = deque(maxlen=int(window))
        self._marks: deque[tuple[int, ...]] = deque()
        self._counts = [0] * 5  # outside peak SNR, duration, samples; unlike; uncertain
        self._noise: list[float] = []  # the window's noise σ, sorted
        self._readings: list[float] = []  # the window's radius readings, sorted
        self._expected: deque[float] = deque()  # each kept burst's expected rate of uncertain estimates
        self._p_sum = 0.0  # Σ p_i over the window
        self._pq_sum = 0.0  # Σ p_i (1 − p_i)
        k = 0 if expect.flow_shape is None else len(expect.flow_shape.names)
        self._shape_sum = np.zeros(k)  # Σ and Σ² of the window's shape inputs
        self._shape_sq = np.zeros(k)
        self._shape_n = 0
        self.warning: str | None = None
        self.seen = 0  # bursts added over the run

    def _mark(self, b: BurstSummary) -> tuple[int, ...]:
        e = self.expect

        def out(rng: tuple[float, float] | None, v: float) -> int:
            return int(rng is not None and (v < rng[0] or v > rng[1]))

        return (out(e.peak_snr, b.peak_snr), out(e.duration, b.duration), out(e.n_samples, float(b.n_samples)),
                int(bool(b.unlike)), int(bool(b.uncertain)))

    def add(self, burst: BurstSummary) -> str | None:
        """Add one accepted burst; returns the run's warning the first time there is one."""
        if len(self._bursts) == self._bursts.maxlen:
            old = self._bursts[0]
            for k, m in enumerate(self._marks.popleft()):
                self._counts[k] -= m
            del self._noise[bisect.bisect_left(self._noise, float(old.noise_sigma))]
            if old.radius_reading is not None:
                del self._readings[bisect.bisect_left(self._readings, float(old.radius_reading))]
            if self._expected:
                p = self._expected.popleft()
                self._p_sum -= p
                self._pq_sum -= p * (1.0 - p)
            if old.shape is not None and self._shape_n:
                v = np.asarray(old.shape)
                self._shape_sum -= v
                self._shape_sq -= v * v
                self._shape_n -= 1
        self._bursts.append(burst)
        if burst.shape is not None and len(burst.shape) == self._shape_sum.size:
            v = np.asarray(burst.shape, dtype=np.float64)
            self._shape_sum += v
            self._shape_sq += v * v
            self._shape_n += 1
            if (self.seen + 1) % (self._bursts.maxlen or 1) == 0:  # once a window, the sums afresh (no drift)
                rows = np.array([b.shape for b in self._bursts if b.shape is not None], dtype=np.float64)
                self._shape_sum, self._shape_sq, self._shape_n = rows.sum(axis=0), (rows * rows).sum(axis=0), len(rows)
        p_new = self.expect.expected_uncertain(float(burst.peak_snr))
        if p_new is not None:
            self._expected.append(p_new)
            self._p_sum += p_new
            self._pq_sum += p_new * (1.0 - p_new)
        marks = self._mark(burst)
        self._marks.append(marks)
        for k, m in enumerate(marks):
            self._counts[k] += m
        bisect.insort(self._noise, float(burst.noise_sigma))
        if burst.radius_reading is not None:
            bisect.insort(self._readings, float(burst.radius_reading))
        self.seen += 1
        if self.warning is not None or len(self._bursts) < self.min_bursts:
            return None
        problems = self.problems()
        if problems:
            self.warning = (
                f"this run does not look like the scene model {self.expect.model!r} was trained for: "
                + "; ".join(problems)
                + ": its estimates are not to be trusted; train a model for this scene (angvel dataset + angvel train)"
            )
            return self.warning
        return None

    def problems(self) -> list[str]:
        """Why the kept bursts do not look like the model's (empty when they do)."""
        n = len(self._bursts)
        if not n:
            return []
        out = []
        e = self.expect
        if e.noise_std is not None:
            sigma = _sorted_median(self._noise)
            lo, hi = e.noise_std
            if sigma > hi * (1 + NOISE_TOLERANCE):
                out.append(f"noise σ {sigma:.3g} V is {sigma / hi:.1f} × the top of the model's range {lo:.3g}–{hi:.3g} V")
            elif sigma < lo / (1 + NOISE_TOLERANCE):
                ratio = lo / sigma if sigma > 0 else math.inf
                out.append(f"noise σ {sigma:.3g} V is {ratio:.1f} × below the model's range {lo:.3g}–{hi:.3g} V")
        for k, (label, rng, value) in enumerate((
            ("peak SNR", e.peak_snr, lambda x: x.peak_snr),
            ("burst duration", e.duration, lambda x: x.duration),
            ("samples per burst", e.n_samples, lambda x: float(x.n_samples)),
        )):
            if rng is None or self._counts[k] / n <= MAX_FRACTION:
                continue
            median = float(np.median([value(x) for x in self._bursts]))  # only for the message
            out.append(f"{100 * self._counts[k] / n:.0f} % of bursts have a {label} outside the model's training range "
                       f"{rng[0]:.3g}–{rng[1]:.3g} (median {median:.3g})")
        radius = self._radius_problem()
        if radius is not None:
            out.append(radius)
        shape = self._shape_problem()
        if shape is not None:
            out.append(shape)
        unlike = self._counts[3] / n
        if unlike > MAX_FRACTION:
            out.append(f"{100 * unlike:.0f} % of bursts have features unlike the model's training set")
        rate = e.uncertain_rate
        if e.uncertain_by_snr is not None:
            frac, mean = self._counts[4] / n, self._p_sum / n
            bound = mean + BINOMIAL_Z * math.sqrt(max(self._pq_sum, 0.0)) / n
            if frac > bound:
                out.append(f"{100 * frac:.0f} % of estimates are less certain than the model's trust limit "
                           f"(at this run's peak SNR its own scene gives {100 * mean:.0f} %)")
        elif rate is not None and 0.0 < rate < 1.0:
            frac = self._counts[4] / n
            var = 1.0 / n + (1.0 / e.uncertain_n if e.uncertain_n else 0.0)
            bound = rate + BINOMIAL_Z * math.sqrt(rate * (1.0 - rate) * var)
            if frac > bound:
                out.append(f"{100 * frac:.0f} % of estimates are less certain than the model's trust limit "
                           f"({e.uncertain_source} {100 * rate:.0f} %)")
        return out


    def shape_z(self) -> np.ndarray | None:
        """z_j of the window's mean shape input j against the stated flow's simulated one
        (module docstring); None without a stated flow's shape or before
        :data:`SHAPE_MIN_BURSTS` bursts with a shape."""
        fs, n = self.expect.flow_shape, self._shape_n
        if fs is None or n < max(SHAPE_MIN_BURSTS, 2):
            return None
        mean = self._shape_sum / n
        var = np.maximum(self._shape_sq / n - mean * mean, 0.0) * n / (n - 1)
        se2 = var / n + np.asarray(fs.var) / fs.n
        diff = mean - np.asarray(fs.mean)
        # an input constant here and in the simulation (se 0) says nothing
        return np.where(se2 > 1e-24, diff / np.sqrt(np.maximum(se2, 1e-300)), 0.0)

    def _shape_problem(self) -> str | None:
        """Why the window's bursts are not shaped as the stated flow's (:meth:`shape_z` beyond
        :data:`BINOMIAL_Z`), or None."""
        z = self.shape_z()
        fs = self.expect.flow_shape
        if z is None or fs is None or not z.size:
            return None
        j = int(np.argmax(np.abs(z)))
        if abs(z[j]) <= BINOMIAL_Z:
            return None
        return (f"the bursts are not shaped as the stated flow's, simulated: the mean of {fs.names[j]} differs by "
                f"{abs(z[j]):.1f} standard errors ({self._shape_n} bursts against {fs.n} simulated): another beam "
                "or probe than the declared scene's?")

    def tracer_radius(self) -> float | None:
        """The tracers' radius (px) the radius probe reads from the window's median, once
        :attr:`min_bursts` are read; None without a probe."""
        e, rd = self.expect, self._readings
        n = len(rd)
        if e.radius_probe is None or n < self.min_bursts:
            return None
        median = _sorted_median(rd)
        return e.radius_probe.radius_of(median, e.radius_state is not None)

    def _radius_problem(self) -> str | None:
        """Why the window's tracers are unlike the model's (the median radius reading outside
        :meth:`~angvel.instrument.regress.radiusprobe.RadiusProbe.expected_readings`), or None."""
        e, rd = self.expect, self._readings
        n = len(rd)
        if e.radius_probe is None or e.radius is None or n < self.min_bursts:
            return None
        median = _sorted_median(rd)
        known = e.radius_state is not None
        lo, hi = e.radius_probe.expected_readings(e.radius, known, n)
        if not lo <= median <= hi:
            size = e.radius_probe.radius_of(median, known)
            return (f"the bursts' shapes read as tracers of about {size:.3g} px, "
                    f"{'smaller' if median < lo else 'larger'} than the model's {e.radius[0]:.3g}–{e.radius[1]:.3g} px")
        q1, q3 = rd[(n - 1) // 4], rd[(3 * (n - 1)) // 4]  # the window's quartiles (sorted)
        spread = (q3 - q1) / IQR_PER_SD
        most = e.radius_probe.max_spread(e.radius, e.radius_spread, known, n)
        if spread > most:
            return (f"the bursts' shapes vary more than tracers of the model's sizes make them (spread {spread:.3g} "
                    f"of ln r against at most {most:.3g}): another beam or probe than the model's?")
        return None


class RunJudge:
    """The scene and run checks of one model over one run, applied to its estimates.

    model: an :class:`~angvel.instrument.regress.runtime.OmegaModel`; scene: the run's declared
    scene; feature_names: the schema's input names. :meth:`judge` adds to an estimate's flags
    ``scene outside the model's envelope`` when the declared scene leaves the model's envelope,
    and ``run unlike the model's scene`` once the :class:`RunCheck` has warned (every estimate
    after the warning; :attr:`warned` says so for those before, which a caller still holding
    them flags too). Raises ModelMismatchError when the scene's fixed parts differ.
    """

    def __init__(self, model: Any, scene: Any, feature_names: list[str]) -> None:
        from angvel.instrument.regress.runtime import FLAG_AMBIGUOUS, FLAG_ENVELOPE, FLAG_RUN, FLAG_UNLIKE

        self.verdict = model.check_scene(scene)
        self.check = RunCheck(ModelExpectation.from_card(model.card, scene))
        self._scene_flags: tuple[str, ...] = () if self.verdict.inside else (FLAG_ENVELOPE,)
        self._run_flag = FLAG_RUN
        self._unlike = FLAG_UNLIKE
        self._uncertain = FLAG_AMBIGUOUS
        self._names = feature_names

    @property
    def warned(self) -> bool:
        """True once the run check has warned."""
        return self.check.warning is not None

    def judge(self, result: Any, estimate: Any) -> tuple[Any, str | None]:
        """``estimate`` with the run's flags added, and the run warning if this burst raised it.
        result: the burst's :class:`~angvel.instrument.signal.analysis.BurstResult`."""
        from dataclasses import replace

        warning = self.check.add(burst_summary(result, self._names, self._unlike in estimate.flags,
                                               self._uncertain in estimate.flags, self.check.expect))
        extra = self._scene_flags + ((self._run_flag,) if self.warned else ())
        extra = tuple(f for f in extra if f not in estimate.flags)
        return (replace(estimate, flags=tuple(estimate.flags) + extra) if extra else estimate), warning

    def scene_warning(self) -> str | None:
        """One line when the declared scene is outside the model's envelope, else None."""
        if self.verdict.inside:
            return None
        return ("the run's scene is outside the model's envelope (" + "; ".join(self.verdict.outside)
                + "): every estimate is flagged")
