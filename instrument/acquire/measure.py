"""``angvel measure``: one live run in the foreground, a live line, a summary at the end.

The live line (stderr, rewritten in place on a terminal) shows the elapsed time, the sample
rate achieved, bursts/s, acceptance, the fit queue, overruns and lost samples, and — with a
model — the latest Ω. The summary (stdout) gives counts, acceptance and rejection reasons,
result latency, Ω statistics with a Student-t confidence interval of the mean (scipy.stats)
when a model gives Ω, and with a simulated flow the comparison against the truth: results
matched to transits by sample index (the burst core overlaps the transit), detections
missed, split, merged and spurious, and the Ω error against the true Ω.

The flow's Ω (:mod:`angvel.instrument.regress.aggregate`): over the unflagged estimates, the
plain and the σ-weighted mean, the 95 % interval of the flow's Ω (the Student-t interval of the
mean combined with the model's calibrated response and systematic uncertainty from its card),
its half-width, the estimates a ±1 % mean would need, and a χ² check of the estimates against
one Ω. On a simulated flow about one axis the summary also gives the flow's true Ω at the probe
and the mean true Ω of the particles behind the estimates (they differ where Ω varies across
the probe: :meth:`~angvel.instrument.sim.flow.FlowField.particle_mean_factor`).

Results are tallied as they arrive (:class:`RunTally`: counts, Welford moments, log-binned
histograms, a :class:`TruthScorer` that follows the flow's truth), so a run of any length
takes the same memory; nothing is kept per burst.
"""

from __future__ import annotations

import logging
import math
import signal as os_signal
import sys
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

import numpy as np
from scipy import stats

from angvel.drivers.daq.base import DaqDriver
from angvel.instrument.acquire.bus import FullPolicy
from angvel.instrument.acquire.results import LiveResult, flag_names
from angvel.instrument.acquire.rig import RigConfig
from angvel.instrument.acquire.running import LogHistogram, RunningMoments
from angvel.instrument.acquire.session import LiveSession, recording_settings_for
from angvel.instrument.acquire.worker import MAX_REASONS, REASON_OTHER
from angvel.instrument.errors import ParameterError
from angvel.instrument.regress.aggregate import FlowAggregate, FlowOmega, ResponseCalibration
from angvel.instrument.regress.runcheck import WINDOW
from angvel.instrument.sim.stream import TransitTruth

if TYPE_CHECKING:
    from angvel.instrument.regress.flowcal import FlowCalibration, FlowCalibrationSettings

log = logging.getLogger(__name__)

#: Confidence level of the intervals in the summary.
CONFIDENCE = 0.95
#: Latest estimates listed in the summary.
RECENT = 5


@dataclass(frozen=True)
class MeanInterval:
    """Mean of ``n`` values with its sample std and the Student-t confidence interval
    [low, high] at ``confidence`` (None for n < 2)."""

    n: int
    mean: float
    std: float
    low: float | None
    high: float | None
    confidence: float = CONFIDENCE


def student_t_interval(values: np.ndarray, confidence: float = CONFIDENCE) -> MeanInterval | None:
    """Mean, std (ddof 1) and the two-sided Student-t confidence interval of the mean of the
    finite ``values``; None when there are none."""
    x = np.asarray(values, dtype=np.float64)
    x = x[np.isfinite(x)]
    n = int(x.size)
    if n == 0:
        return None
    return _interval(n, float(x.mean()), float(x.std(ddof=1)) if n > 1 else 0.0, confidence)


def moments_interval(m: RunningMoments, confidence: float = CONFIDENCE) -> MeanInterval | None:
    """As :func:`student_t_interval`, from running moments (Welford) instead of the values."""
    if m.n == 0:
        return None
    return _interval(m.n, m.mean, m.std, confidence)


def _interval(n: int, mean: float, std: float, confidence: float) -> MeanInterval:
    if n < 2:
        return MeanInterval(n, mean, 0.0, None, None, confidence)
    half = float(stats.t.ppf(0.5 + confidence / 2, n - 1)) * std / math.sqrt(n)
    return MeanInterval(n, mean, std, mean - half, mean + half, confidence)


#: Range and bin ratio of the |Ω error| / |true Ω| histogram (its median to ±0.5 %).
REL_ERROR_RANGE = (1e-6, 1e3)


@dataclass
class OmegaErrorTally:
    """The Ω error against the truth of the unflagged matches, in fixed memory.

    n_matches: every match (flagged too); error: moments of estimate − true Ω (rad/s; bias,
    std, RMS); relative: histogram of |error| / |true Ω| (its median to ±0.5 %); within: matches
    with |error| ≤ σ_Ω; std_finite: every unflagged match had a finite σ_Ω; true: moments of
    the true Ω of the unflagged matches (rad/s).
    """

    n_matches: int = 0
    error: RunningMoments = field(default_factory=RunningMoments)
    true: RunningMoments = field(default_factory=RunningMoments)
    relative: LogHistogram = field(default_factory=lambda: LogHistogram(*REL_ERROR_RANGE))
    within: int = 0
    std_finite: bool = True

    def add(self, estimate: float, std: float, true: float, flags: int) -> None:
        """Count one match (estimate, σ_Ω and true Ω in rad/s, estimate flags)."""
        self.n_matches += 1
        if flags:
            return
        e = estimate - true
        self.error.add(e)
        self.true.add(true)
        self.relative.add(abs(e) / abs(true) if true else math.inf)
        if math.isfinite(std):
            self.within += abs(e) <= std
        else:
            self.std_finite = False

    @property
    def n(self) -> int:
        """Unflagged matches."""
        return self.error.n


@dataclass
class TruthScore:
    """Results against a simulated flow's truth (transits entirely inside the run).

    transits: transits in the run; detected: transits with at least one burst on them;
    missed, split (more than one burst on one transit), merged (one burst on more than one
    transit), spurious (bursts on no transit); error: the Ω error of the matches (accepted
    results with an Ω on exactly one transit) in fixed memory; matches: those matches as
    (estimate, σ_Ω, true Ω, flags), rad/s — kept by :func:`score_against_truth` only (the
    streaming :class:`TruthScorer` keeps none).
    """

    transits: int = 0
    detected: int = 0
    missed: int = 0
    split: int = 0
    merged: int = 0
    spurious: int = 0
    error: OmegaErrorTally = field(default_factory=OmegaErrorTally)
    matches: list[tuple[float, float, float, int]] = field(default_factory=list)

    @property
    def omega_error(self) -> list[float]:
        """Ω estimate − true Ω (rad/s) of every match."""
        return [e - t for e, _, t, _ in self.matches]

    def unflagged(self) -> list[tuple[float, float, float, int]]:
        """The matches whose estimate carries no flag."""
        return [m for m in self.matches if not m[3]]


@dataclass(frozen=True)
class ResultDigest:
    """What the summary keeps of one result (not its samples): burst core indices, status,
    reason, Ω and σ_Ω (rad/s; None without one), the estimate's flags and its orbit radius R
    (px; None without one)."""

    core_start: int
    core_stop: int
    status: str
    reason: str
    omega: float | None
    omega_std: float | None = None
    flags: int = 0
    R: float | None = None

    @property
    def accepted(self) -> bool:
        """True for an accepted result."""
        return self.status == "accepted"

    @classmethod
    def of(cls, r: LiveResult) -> ResultDigest:
        """The digest of a live result."""
        has = r.has_omega
        return cls(r.burst.core_start, r.burst.core_stop, r.status.value, r.reason,
                   r.omega if has else None, r.omega_std if has else None, r.flags,
                   r.R if has else None)


class TruthIndex:
    """A simulated flow's transits ordered by start, for matching bursts by sample index."""

    def __init__(self, truth: list[TransitTruth]) -> None:
        self.ordered = sorted(truth, key=lambda t: t.start)
        self._starts = np.array([t.start for t in self.ordered], dtype=np.int64)

    def hits(self, core_start: int, core_stop: int) -> list[int]:
        """Indices (into :attr:`ordered`) of the transits that the burst core
        [core_start, core_stop) overlaps. Transits do not overlap one another, so only the few
        that start before the core ends need looking at."""
        k0 = int(np.searchsorted(self._starts, core_stop, side="left"))
        return [k for k in range(max(0, k0 - 8), k0) if self.ordered[k].stop > core_start]


def score_against_truth(results: list[ResultDigest], truth: list[TransitTruth], n_samples: int) -> TruthScore:
    """Match results to transits by sample index: a result belongs to every transit its burst
    core [core_start, core_stop) overlaps. Transits entirely inside [0, n_samples) are
    counted (detected, missed, split); a result on no transit at all is spurious."""
    index = TruthIndex(truth)
    ordered = index.ordered
    inside = {k for k, t in enumerate(ordered) if t.start >= 0 and t.stop <= n_samples}
    score = TruthScore(transits=len(inside))
    owners: dict[int, list[int]] = {k: [] for k in inside}
    for j, r in enumerate(results):
        hits = index.hits(r.core_start, r.core_stop)
        if not hits:
            score.spurious += 1
            continue
        if len(hits) > 1:
            score.merged += 1
        for k in hits:
            if k in owners:
                owners[k].append(j)
        if len(hits) == 1 and r.accepted and r.omega is not None:
            std = r.omega_std if r.omega_std is not None else math.nan
            score.matches.append((r.omega, std, ordered[hits[0]].omega, r.flags))
            score.error.add(r.omega, std, ordered[hits[0]].omega, r.flags)
    for o in owners.values():
        if not o:
            score.missed += 1
        else:
            score.detected += 1
            if len(o) > 1:
                score.split += 1
    return score


@dataclass
class _OpenTransit:
    truth: TransitTruth
    hits: int = 0


class TruthScorer:
    """:func:`score_against_truth` as the run goes, in memory that does not grow with it.

    Feed it the flow's transits as they are scheduled (:meth:`add_transits`, in start order)
    and the results in burst order (:meth:`add`; burst cores come in increasing sample
    order). A transit is settled — detected, missed, split — once a result's core starts at
    or after its end (no later burst can reach it), so it keeps only the transits a coming
    burst can still overlap and those not yet reached. :meth:`finish` settles the rest and
    gives the same counts and error statistics as :func:`score_against_truth` on the whole
    run (``matches`` stays empty).
    """

    def __init__(self) -> None:
        self.score = TruthScore()
        self._ahead: deque[TransitTruth] = deque()  # not yet reached by a burst core
        self._open: deque[_OpenTransit] = deque()  # reached, a later burst may still overlap it

    @property
    def held(self) -> int:
        """Transits held now (bounded by how far the flow runs ahead of the detector)."""
        return len(self._ahead) + len(self._open)

    def add_transits(self, transits: Iterable[TransitTruth]) -> None:
        """Transits newly scheduled (in start order)."""
        self._ahead.extend(transits)

    def add(self, r: ResultDigest) -> int | None:
        """Match one result; returns the index (into :meth:`add_transits`' order, the
        transit's ``index``) of its only transit, or None when it has none or several."""
        cs, ce = r.core_start, r.core_stop
        while self._open and self._open[0].truth.stop <= cs:
            self._settle(self._open.popleft(), None)
        while self._ahead and self._ahead[0].start < ce:
            t = self._ahead.popleft()
            if t.stop <= cs:  # passed between two bursts: nobody hit it
                self._settle(_OpenTransit(t), None)
            else:
                self._open.append(_OpenTransit(t))
        hits = [o for o in self._open if o.truth.stop > cs]
        sc = self.score
        if not hits:
            sc.spurious += 1
            return None
        if len(hits) > 1:
            sc.merged += 1
        for o in hits:
            o.hits += 1
        if len(hits) != 1:
            return None
        if r.accepted and r.omega is not None:
            std = r.omega_std if r.omega_std is not None else math.nan
            sc.error.add(r.omega, std, hits[0].truth.omega, r.flags)
        return hits[0].truth.index

    def true_omega(self, r: ResultDigest) -> float | None:
        """The true Ω of the only transit still held that ``r``'s core overlaps (for the
        latest estimates), or None."""
        hits = [o.truth for o in self._open if o.truth.start < r.core_stop and o.truth.stop > r.core_start]
        return hits[0].omega if len(hits) == 1 else None

    def _settle(self, o: _OpenTransit, n_samples: int | None) -> None:
        t = o.truth
        if t.start < 0 or (n_samples is not None and t.stop > n_samples):
            return  # not entirely inside the run: not counted
        sc = self.score
        sc.transits += 1
        if o.hits:
            sc.detected += 1
            if o.hits > 1:
                sc.split += 1
        else:
            sc.missed += 1

    def finish(self, n_samples: int) -> TruthScore:
        """Settle every transit held (counted when inside [0, n_samples)); the score."""
        while self._open:
            self._settle(self._open.popleft(), n_samples)
        while self._ahead:
            self._settle(_OpenTransit(self._ahead.popleft()), n_samples)
        return self.score


class RunTally:
    """What the summary needs of a run's results, in memory that does not grow with the run:
    counts by status and reason (at most :data:`MAX_REASONS` distinct reasons), running
    moments of the unflagged Ω (Welford), the flagged count and the count of each flag (the
    flags are the runtime's fixed set of names, so this stays small), the latest :data:`RECENT`
    estimates with their true Ω, a :class:`TruthScorer` when the flow's truth is known
    (``truth=True``), and the flow's Ω (:class:`~angvel.instrument.regress.aggregate.FlowAggregate`)
    over the unflagged estimates, or over every estimate with ``include_flagged``: ``flow`` of
    the estimates themselves (what a card calibrates) and, given ``carry`` (Ω̂, R̂ → q, rad/s:
    :meth:`~angvel.instrument.regress.flowcal.FlowSimulation.carry`), ``carried`` of the
    estimates carried to the probe by the stated flow's law (what its simulation calibrates)."""

    def __init__(self, truth: bool = False, include_flagged: bool = False,
                 carry: Callable[[float, float], float] | None = None) -> None:
        self.include_flagged = bool(include_flagged)
        self.bursts = 0
        self.accepted = 0
        self.rejected = 0
        self.reasons: Counter = Counter()
        self.omega = RunningMoments()
        self.flow = FlowAggregate()
        self._carry = carry
        self.carried: FlowAggregate | None = FlowAggregate() if carry is not None else None
        self.flagged = 0
        self.flag_counts: Counter = Counter()
        self.recent: deque[tuple[ResultDigest, float | None]] = deque(maxlen=RECENT)
        self.scorer: TruthScorer | None = TruthScorer() if truth else None

    def add_transits(self, transits: Iterable[TransitTruth]) -> None:
        """The flow's newly scheduled transits (needs ``truth=True``)."""
        if self.scorer is not None:
            self.scorer.add_transits(transits)

    def add(self, r: ResultDigest) -> None:
        """Count one result (in burst order)."""
        self.bursts += 1
        if r.accepted:
            self.accepted += 1
        else:
            if r.status == "rejected":
                self.rejected += 1
            reason = r.reason
            if reason not in self.reasons and len(self.reasons) >= MAX_REASONS:
                reason = REASON_OTHER
            self.reasons[reason] += 1
        if self.scorer is not None:
            self.scorer.add(r)
        if r.accepted and r.omega is not None:
            if r.flags:
                self.flagged += 1
                self.flag_counts.update(flag_names(r.flags))
            else:
                self.omega.add(r.omega)
            if not r.flags or self.include_flagged:
                self.flow.add(r.omega, r.omega_std)
                if self._carry is not None and self.carried is not None:
                    q = float(self._carry(r.omega, r.R if r.R is not None else math.nan))
                    # σ carried by the same factor: R̂'s own error is not in it (the χ² says so)
                    sq = r.omega_std * q / r.omega if r.omega_std is not None and r.omega else None
                    self.carried.add(q, sq)
            true = self.scorer.true_omega(r) if self.scorer is not None else None
            self.recent.append((r, true))

    @classmethod
    def of(cls, results: Iterable[ResultDigest], truth: list[TransitTruth] | None) -> RunTally:
        """The tally of finished results (and the whole truth, if any)."""
        tally = cls(truth is not None)
        if truth is not None:
            tally.add_transits(sorted(truth, key=lambda t: t.start))
        for r in results:
            tally.add(r)
        return tally


@dataclass
class MeasureSummary:
    """What a measurement produced: counts, rates, latency, Ω statistics, truth score,
    recording, and the errors met (the exit status follows from them)."""

    duration_s: float
    samples: int
    fs: float
    bursts: int
    accepted: int
    rejected: int
    skipped_overload: int
    skipped_stopped: int
    reasons: dict
    overruns: int
    lost_samples: int
    latency_p50_s: float | None
    latency_p99_s: float | None
    omega: MeanInterval | None
    truth: TruthScore | None
    flagged: int
    recent: list[ResultDigest]
    recording: dict | None
    failure: str | None
    recorder_error: str | None
    stopped_in_time: bool
    recent_true_omega: list[float | None] = field(default_factory=list)
    run_warning: str | None = None
    tracer_radius_px: float | None = None
    model_identity: dict | None = None
    stated_conditions: dict | None = None
    flow: FlowOmega | None = None
    flow_truth: dict | None = None
    include_flagged: bool = False
    flag_counts: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        """The summary as a JSON-ready dict (``angvel measure --json``): the counts, rates and
        latency, ``model`` and ``model_sha256`` (the model's card name and the SHA-256 of its
        .onnx file; null without a model), ``stated_conditions`` (the run conditions the model is
        told, name → value, what the run's scene fixes; null for a model not told them), the Ω statistics over the unflagged estimates,
        ``flag_counts`` (how many flagged estimates carry each flag; one estimate may carry
        several), ``tracer_radius_px`` (the tracers' radius the model card's radius probe reads
        from the run check's window; null without a probe), the truth score on a simulated flow,
        the recording, errors and the exit status; ``flow``:
        the flow's Ω (:meth:`angvel.instrument.regress.aggregate.FlowOmega.to_json`: ``omega``,
        ``omega_mean``, ``omega_ci95``, ``n_estimates``, ``half_width_rel``, the weighted mean,
        χ², the estimates a ±1 % mean needs) with, on a simulated flow about one axis,
        ``truth_omega`` (the flow's Ω at the probe), ``error_rel`` (Ω / truth_omega − 1),
        ``ci_holds_truth``, ``particle_mean_truth`` (the mean true Ω of the unflagged matched
        particles) and the flow's ``kind``. A value that does not exist (no estimate, a CI of
        one value) is null, never NaN."""

        def num(v: float | None) -> float | None:
            return float(v) if v is not None and math.isfinite(v) else None

        ident = self.model_identity or {}
        o = self.omega
        out: dict = {
            "duration_s": self.duration_s, "samples": self.samples, "fs_hz": self.fs,
            "bursts": self.bursts, "accepted": self.accepted, "acceptance": self.acceptance,
            "rejected": self.rejected, "skipped_overload": self.skipped_overload,
            "skipped_stopped": self.skipped_stopped, "reasons": dict(self.reasons),
            "overruns": self.overruns, "lost_samples": self.lost_samples,
            "latency_p50_s": num(self.latency_p50_s), "latency_p99_s": num(self.latency_p99_s),
            "model": ident.get("name"), "model_sha256": ident.get("sha256"),
            "stated_conditions": self.stated_conditions,
            "omega": None if o is None else {
                "n": o.n, "mean": num(o.mean), "std": num(o.std), "ci_low": num(o.low),
                "ci_high": num(o.high), "confidence": o.confidence,
            },
            "flagged": self.flagged, "flag_counts": dict(self.flag_counts), "truth": None, "recording": self.recording,
            "failure": self.failure, "recorder_error": self.recorder_error,
            "stopped_in_time": self.stopped_in_time, "run_warning": self.run_warning,
            "tracer_radius_px": num(self.tracer_radius_px),
            "exit_status": self.exit_status,
            "flow": None if self.flow is None else {**self.flow.to_json(), **self.flow_checks(),
                                                    "include_flagged": self.include_flagged},
        }
        t = self.truth
        if t is not None:
            te = t.error
            out["truth"] = {
                "transits": t.transits, "detected": t.detected, "missed": t.missed, "split": t.split,
                "merged": t.merged, "spurious": t.spurious, "unflagged_matches": te.n,
                "bias": num(te.error.mean) if te.n else None, "rms": num(te.error.rms) if te.n else None,
                "median_relative_error": num(te.relative.quantile(0.5)),
                "within_sigma": te.within / te.n if te.n and te.std_finite else None,
            }
        return out

    def flow_checks(self) -> dict:
        """The flow's Ω against a simulated flow's truth (``flow_truth``): ``kind``,
        ``truth_omega``, ``error_rel``, ``ci_holds_truth``, ``particle_mean_truth`` and
        ``particle_mean_factor``; empty without a flow about one axis."""
        ft, f = self.flow_truth, self.flow
        if not ft or f is None:
            return {}
        truth = ft["truth_omega"]
        holds = None if f.low is None or f.high is None else bool(f.low <= truth <= f.high)
        pm = self.truth.error.true if self.truth is not None else None
        return {
            "kind": ft["kind"], "truth_omega": truth, "error_rel": f.omega / truth - 1.0 if truth else None,
            "ci_holds_truth": holds, "particle_mean_factor": ft.get("particle_mean_factor"),
            "particle_mean_truth": pm.mean if pm is not None and pm.n else None,
        }

    @property
    def acceptance(self) -> float:
        """Accepted fraction of detected bursts (0 when none)."""
        return self.accepted / self.bursts if self.bursts else 0.0

    @property
    def exit_status(self) -> int:
        """0 when the run went as asked; 1 if the DAQ or processing failed, the recording
        failed or the run did not stop in time."""
        return 1 if (self.failure or self.recorder_error or not self.stopped_in_time) else 0


def _fmt_rate(hz: float) -> str:
    return f"{hz / 1e3:.1f} kS/s" if hz < 1e6 else f"{hz / 1e6:.2f} MS/s"


def live_line(status: dict) -> str:
    """The one-line progress report of a status snapshot (see :meth:`LiveSession.status`)."""
    p = status.get("processing") or {}
    rec = status.get("recorder")
    parts = [
        f"t={status['elapsed_s']:6.1f} s",
        _fmt_rate(status["daq"]["sample_rate_hz"]),
        f"bursts {status['rates']['bursts_per_s']:5.1f}/s",
        f"accepted {100 * p.get('acceptance', 0.0):5.1f} %",
        f"queued {p.get('queued_fits', 0)}",
        f"skipped {p.get('skipped_overload', 0)}",
        f"overruns {status['overruns']}",
        f"lost {status['lost_samples']}",
    ]
    omegas = [e["omega"] for e in status.get("last_estimates", []) if e.get("omega") is not None]
    if omegas:
        parts.append(f"Ω {omegas[-1]:.0f} rad/s")
    if rec is not None:
        parts.append(f"rec {rec['bytes'] / 2**20:.1f} MiB" if rec["state"] != "failed" else "rec FAILED")
    return "  ".join(parts)


def run_measure(
    rig: RigConfig,
    duration_s: float,
    *,
    driver: DaqDriver | None = None,
    record: Path | None = None,
    out: TextIO = sys.stdout,
    err: TextIO = sys.stderr,
    session: LiveSession | None = None,
    line_interval_s: float = 0.5,
    handle_signals: bool = True,
    include_flagged: bool = False,
    flow_calibration: FlowCalibrationSettings | None = None,
) -> MeasureSummary:
    """Run ``rig`` for ``duration_s`` seconds (wall clock; Ctrl-C / SIGTERM end it early),
    print the live line to ``err`` and the summary to ``out``; returns the summary.

    driver: the rig's DAQ driver, closed (``angvel measure`` makes it with
    :func:`angvel.drivers.compose.build_rig`); record: write the run to this HDF5 file (must not
    exist); session: a prepared session to run instead (tests; then ``driver`` and ``record``
    are the session's); include_flagged: the flow's Ω over every estimate, flagged ones too
    (the default leaves them out); flow_calibration: simulate the stated flow before and after
    the run and calibrate the flow's Ω with it (:mod:`angvel.instrument.regress.flowcal`; None:
    with the model card's response; a prepared ``session`` brings its own). Raises
    ParameterError when neither ``driver`` nor ``session`` is given, and the session's start
    errors (AngvelError).
    """
    if session is None:
        if driver is None:
            raise ParameterError("run_measure needs the rig's DAQ driver (driver=) or a prepared session (session=)")
        rec_settings = recording_settings_for(rig, path=Path(record)) if record is not None else None
        session = LiveSession(rig, driver=driver, record=rec_settings, flow_calibration=flow_calibration)
    stop_asked = threading.Event()
    previous: dict = {}
    if handle_signals and threading.current_thread() is threading.main_thread():
        for sig in (os_signal.SIGINT, os_signal.SIGTERM):
            previous[sig] = os_signal.signal(sig, lambda *_: stop_asked.set())
    try:
        return _run(session, rig, duration_s, out, err, line_interval_s, stop_asked, include_flagged)
    finally:
        for sig, handler in previous.items():
            os_signal.signal(sig, handler)


def _run(
    session: LiveSession,
    rig: RigConfig,
    duration_s: float,
    out: TextIO,
    err: TextIO,
    line_interval_s: float,
    stop_asked: threading.Event,
    include_flagged: bool = False,
) -> MeasureSummary:
    tty = hasattr(err, "isatty") and err.isatty()
    print(f"angvel measure: {rig.name} ({rig.daq.driver}), scene {rig.analysis.scene_name}, preset "
          f"{rig.analysis.preset}, model {rig.analysis.model}; starting ...", file=err, flush=True)
    results_sub = session.subscribe("measure", capacity=1 << 14, policy=FullPolicy.BLOCK)
    session.start()
    sim = getattr(session, "flow_simulation", None)  # simulated in start(): its law carries the estimates
    tally = RunTally(truth=session.truth_since(0) is not None, include_flagged=include_flagged,
                     carry=sim.carry if sim is not None else None)
    seen_transits = 0

    def take() -> None:  # the flow's new transits first: a result's transits are scheduled before it
        nonlocal seen_transits
        new = session.truth_since(seen_transits)
        if new is not None:
            tally.add_transits(new[0])
            seen_transits = new[1]
        for m in results_sub.drain():
            if isinstance(m, LiveResult):
                tally.add(ResultDigest.of(m))

    t0 = time.monotonic()
    last_line = 0.0
    try:
        while not stop_asked.is_set():
            elapsed = time.monotonic() - t0
            if elapsed >= duration_s:
                break
            ended = session.wait(min(line_interval_s, duration_s - elapsed))
            take()
            now = time.monotonic()
            if tty or now - last_line >= 5.0 or ended:
                line = live_line(session.status())
                print(("\r" + line + "\x1b[K") if tty else line, end="" if tty else "\n", file=err, flush=True)
                last_line = now
            if ended:
                break
    finally:
        in_time = session.stop(2.0)
        take()
        if tty:
            print(file=err)
    summary = summarize(session, tally, time.monotonic() - t0, in_time, model=rig.analysis.model, err=err)
    print(format_summary(summary, rig, session), file=out, flush=True)
    return summary


def summarize(
    session: LiveSession,
    results: RunTally | Iterable[ResultDigest],
    duration_s: float,
    stopped_in_time: bool,
    model: str | None = None,
    err: TextIO | None = None,
) -> MeasureSummary:
    """Build the :class:`MeasureSummary` of a stopped session from the tally of its results
    (or from the results themselves, tallied here against the session's whole truth); the
    flow's Ω is calibrated by simulating the stated flow when the session simulated its first
    point (:attr:`LiveSession.flow_point`; the further points are simulated here, a line on
    ``err`` says so), else with the card of ``model`` (a spec of
    :func:`~angvel.instrument.acquire.model.check_model_spec`; None: not calibrated)."""
    from angvel.instrument.acquire.model import model_card_of
    st = session.status()
    p = st["processing"] or {}
    n_samples = st["daq"]["samples"]
    tally = results if isinstance(results, RunTally) else RunTally.of(results, session.truth)
    score = tally.scorer.finish(n_samples) if tally.scorer is not None else None
    failure = session.failed
    rec = session.recorder
    card = model_card_of(model) if model else None
    calibration = ResponseCalibration.from_card(card) if card is not None else None
    why = None if calibration is not None else (
        "no model card" if card is None else "the model's card has no held-out evaluation to calibrate with")
    return MeasureSummary(
        duration_s=duration_s,
        samples=n_samples,
        fs=session.fs,
        bursts=tally.bursts,
        accepted=tally.accepted,
        rejected=tally.rejected,
        skipped_overload=p.get("skipped_overload", 0),
        skipped_stopped=p.get("skipped_stopped", 0),
        reasons=dict(tally.reasons),
        overruns=st["overruns"],
        lost_samples=st["lost_samples"],
        latency_p50_s=p.get("latency_p50_s"),
        latency_p99_s=p.get("latency_p99_s"),
        omega=moments_interval(tally.omega),
        truth=score,
        flagged=tally.flagged,
        flag_counts=dict(tally.flag_counts),
        recent=[r for r, _ in tally.recent],
        recording=st["recorder"],
        failure=str(failure) if failure is not None else None,
        recorder_error=str(rec.error) if rec is not None and rec.error is not None else None,
        stopped_in_time=stopped_in_time,
        recent_true_omega=[t for _, t in tally.recent] if score is not None else [],
        run_warning=p.get("run_warning"),
        tracer_radius_px=p.get("tracer_radius_px"),
        model_identity=session.model_identity,
        stated_conditions=session.stated_conditions,
        flow=_flow_omega(session, tally, calibration, why, err),
        flow_truth=session.flow_truth,
        include_flagged=tally.include_flagged,
    )


def _flag_breakdown(counts: dict) -> str:
    """``counts`` (flag name → estimates carrying it) as one line, the most frequent first."""
    return "; ".join(f"{name} {n}" for name, n in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))


def _flow_omega(session: LiveSession, tally: RunTally, calibration: ResponseCalibration | None,
                why: str | None, err: TextIO | None) -> FlowOmega | None:
    """The run's flow Ω: its estimates carried to the probe by the stated flow's law and
    calibrated by simulating that flow when the session simulated it, else the estimates
    themselves with the card's ``calibration`` (``why``: the note when there is none)."""
    geometry = getattr(session, "flow_axis", None)
    if tally.carried is not None:
        simulated = _simulated_calibration(session, tally.carried, err, tally.include_flagged)
        if simulated is not None:
            return tally.carried.result(calibration, why, geometry=geometry, simulated=simulated)
    return tally.flow.result(calibration, why, geometry=geometry)


def _simulated_calibration(session: LiveSession, flow: FlowAggregate, err: TextIO | None,
                           include_flagged: bool = False) -> FlowCalibration | None:
    """The stated flow's simulated calibration of the run's mean estimate carried to the probe
    (``flow``: the tally's ``carried``; over every estimate with ``include_flagged``, as the
    run's), or None (no first point, no positive
    mean, or a simulation that failed: logged, the card calibrates)."""
    from angvel.instrument.errors import AngvelError
    from angvel.instrument.regress.flowcal import calibrate

    sim, first, mean = getattr(session, "flow_simulation", None), getattr(session, "flow_point", None), flow.mean
    if sim is None or first is None or mean is None or not mean > 0:
        return None
    if err is not None:
        print(f"calibrating the flow's Ω: simulating the stated {sim.kind} flow through the model "
              f"({sim.n_transits} transits a point) ...", file=err, flush=True)
    try:
        return calibrate(mean, sim.point, first, sim.kind, max_steps=session.flow_calibration.max_steps,
                         include_flagged=include_flagged)
    except AngvelError as exc:
        log.warning("the flow's Ω could not be calibrated by simulation (%s): the model card calibrates it", exc)
        return None


def _truth_lines(t: TruthScore, recent: list[ResultDigest], true_omega: list[float | None]) -> list[str]:
    """Ω against the simulated truth: the latest estimates (with their true Ω, None when not
    matched to one transit), then bias, RMS, median relative error and ±σ_Ω coverage over
    the unflagged matches."""
    lines = []
    if recent and true_omega:
        lines.append("latest Ω estimates (rad/s)   true Ω   error")
        for r, true_om in zip(recent, true_omega):
            om = r.omega if r.omega is not None else math.nan
            if true_om is not None:
                cols = f"{true_om:7.1f}   {100 * (om - true_om) / true_om:+6.1f} %"
            else:
                cols = "      ?"
            flag = "   flagged" if r.flags else ""
            lines.append(f"  {om:7.1f} ± {r.omega_std or 0.0:5.1f}          {cols}{flag}")
    te = t.error
    if not te.n:
        return lines
    err = moments_interval(te.error)
    rel = te.relative.quantile(0.5) or 0.0
    cover = f", within ±σ_Ω {100 * te.within / te.n:.0f} %" if te.std_finite else ""
    ci = f", {100 * err.confidence:.0f} % CI of the bias [{err.low:.1f}, {err.high:.1f}]" if err and err.low is not None else ""
    lines.append(
        f"Ω error against the truth (unflagged): n {te.n}, bias {te.error.mean:.1f} rad/s{ci}, RMS {te.error.rms:.1f} rad/s, "
        f"median |error| {100 * rel:.1f} %{cover}"
    )
    return lines


def _flow_lines(s: MeasureSummary) -> list[str]:
    """The flow's Ω: its interval, the weighted mean, χ², the estimates a ±1 % mean needs, and
    on a simulated flow about one axis how close it came to the truth."""
    f = s.flow
    if f is None:
        return []
    lines = []
    if s.include_flagged:
        lines.append(f"flow Ω over every estimate, the {s.flagged} flagged ones included (--include-flagged)")
    if f.low is not None and f.high is not None:
        by = "by simulating the stated flow" if f.simulation else "with the model's response"
        how = (f"calibrated {by}, systematic ±{100 * f.systematic_rel:.1f} %" if f.calibrated
               else f"Student t only: {f.calibration_note}")
        lines.append(f"flow Ω: {f.omega:.1f} rad/s, {100 * f.confidence:.0f} % interval [{f.low:.1f}, {f.high:.1f}] "
                     f"(±{100 * (f.half_width_rel or 0):.1f} %, {how})")
    else:
        lines.append(f"flow Ω: {f.omega:.1f} rad/s from {f.n} estimate (no interval)")
    if f.calibrated and f.geometry_note:
        lines.append(f"  {f.geometry_note}")
    kind = (f.simulation or {}).get("kind")
    if kind in ("free-vortex", "rankine") and f.mean:
        lines.append(f"  each estimate carried to the probe by the {kind} law, Ω̂ Ω(D)/Ω(R̂): mean {f.mean:.1f} rad/s, "
                     f"scatter {100 * f.std / abs(f.mean):.0f} % (the estimates themselves: above)")
    if f.skipped:
        lines.append(f"  {f.skipped} estimates left out of the flow's Ω: no usable orbit radius R̂ to carry them by")
    if f.weighted_mean is not None:
        why = (": σ_Ω grows with Ω̂, so the low estimates weigh more" if f.weighted_mean < f.mean else "")
        lines.append(f"  σ-weighted mean {f.weighted_mean:.1f} rad/s (the plain mean {f.mean:.1f}{why})")
    if f.chi2 is not None:
        verdict = ("consistent with one Ω" if f.consistent else
                   f"NOT consistent with one Ω at the probe: each estimate is carried there by the {kind} law "
                   "through its R̂, whose own error σ_Ω leaves out"
                   if kind in ("free-vortex", "rankine") else
                   "NOT consistent with one Ω: the flow is not steady, or σ_Ω is too small for this experiment")
        lines.append(f"  χ² {f.chi2:.1f} on {f.dof} dof (χ²/dof {f.chi2 / max(f.dof, 1):.2f}, p {f.chi2_p:.2g}): {verdict}")
    need = f.n_for_precision(0.01)
    if need is not None:
        lines.append(f"  a ±1 % mean needs ~{need} estimates from the scatter"
                     + ("" if f.reachable(0.01) else
                        f", but the model's systematic ±{196 * (f.systematic_rel or 0):.1f} % (95 %) is wider than ±1 %"))
    c = s.flow_checks()
    if c:
        err = c["error_rel"]
        lines.append(f"  simulated {c['kind']} flow: true Ω at the probe {c['truth_omega']:.1f} rad/s; measured "
                     f"{f.omega:.1f} ({100 * err:+.1f} %), the interval {'holds' if c['ci_holds_truth'] else 'MISSES'} it"
                     + (f"; the particles' mean true Ω {c['particle_mean_truth']:.1f} rad/s"
                        if c.get("particle_mean_truth") is not None else ""))
    return lines


def format_summary(s: MeasureSummary, rig: RigConfig, session: LiveSession | None = None) -> str:
    """The end-of-run summary as text."""
    lines = []
    real = s.samples / s.fs if s.fs else 0.0
    lines.append(
        f"measured {s.duration_s:.1f} s on {rig.name} ({rig.daq.driver}): {s.samples} samples "
        f"({real:.2f} s of signal at {s.fs:g} Hz, {_fmt_rate(s.samples / s.duration_s if s.duration_s else 0)} achieved)"
    )
    lines.append(f"lost samples {s.lost_samples}, ring overruns {s.overruns}")
    rej = ", ".join(f"{k}: {v}" for k, v in sorted(s.reasons.items())) or "none"
    rate = s.bursts / real if real else 0.0
    lines.append(
        f"bursts {s.bursts} ({rate:.1f}/s of signal): accepted {s.accepted} ({100 * s.acceptance:.1f} %), "
        f"rejected {s.rejected}, skipped (overload) {s.skipped_overload}, skipped (stopped) {s.skipped_stopped}"
    )
    lines.append(f"not accepted: {rej}")
    if s.model_identity:
        lines.append(f"model {s.model_identity['name']} (sha256 {s.model_identity['sha256']})")
    if s.stated_conditions is not None:
        told = ", ".join(f"{k} {v:.4g}" for k, v in s.stated_conditions.items()) or "none (the scene draws them)"
        lines.append(f"run conditions the model is told (the scene fixes them): {told}")
    if s.latency_p50_s is not None:
        lines.append(
            f"latency, burst end to result: p50 {1e3 * s.latency_p50_s:.0f} ms, p99 {1e3 * (s.latency_p99_s or 0):.0f} ms"
        )
    if s.omega is not None:
        o = s.omega
        ci = f", {100 * o.confidence:.0f} % CI of the mean (Student t) [{o.low:.1f}, {o.high:.1f}]" if o.low is not None else ""
        lines.append(f"Ω ({rig.analysis.model}): n {o.n} unflagged (+{s.flagged} flagged), mean {o.mean:.1f} rad/s, "
                     f"std {o.std:.1f} rad/s{ci}")
        if s.flag_counts:
            lines.append(f"  flagged: {_flag_breakdown(s.flag_counts)}")
        lines.extend(_flow_lines(s))
    elif s.flagged:
        lines.append(f"Ω ({rig.analysis.model}): {s.flagged} estimates, all flagged: {_flag_breakdown(s.flag_counts)}")
    else:
        lines.append(f"Ω: no estimates (model {rig.analysis.model})")
    t = s.truth
    if t is not None:
        found = 100 * t.detected / t.transits if t.transits else 0.0
        lines.append(
            f"truth (simulated flow): {t.transits} transits in the run, detected {t.detected} ({found:.1f} %), "
            f"missed {t.missed}, split {t.split}, merged {t.merged}, spurious {t.spurious}"
        )
        lines.extend(_truth_lines(t, s.recent, s.recent_true_omega))
    if s.recording is not None:
        r = s.recording
        state = "complete" if r["state"] == "stopped" else r["state"]
        lines.append(
            f"recording: {', '.join(r['files'])} ({r['bytes'] / 2**20:.1f} MiB, {r['raw_samples']} samples, "
            f"{r['results']} results, {state})"
        )
    if s.recorder_error:
        lines.append(f"recording FAILED: {s.recorder_error} (processing went on)")
    if s.failure:
        lines.append(f"run FAILED: {s.failure}")
    if not s.stopped_in_time:
        lines.append("warning: the run did not stop within 2 s")
    if s.tracer_radius_px is not None:
        lines.append(f"tracers read from the bursts' shapes (the model's radius probe, last {WINDOW} bursts at most): "
                     f"about {s.tracer_radius_px:.3g} px")
    if s.run_warning:
        lines.append(f"warning: {s.run_warning}")
    return "\n".join(lines)
