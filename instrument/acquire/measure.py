"""``angvel measure``: one live run in the foreground, a live line, a summary at the end.

The live line (stderr, rewritten in place on a terminal) shows the elapsed time, the sample
rate achieved, bursts/s, acceptance, the fit queue, overruns and lost samples, and — with a
model — the latest Ω. The summary (stdout) gives counts, acceptance and rejection reasons,
result latency, Ω statistics with a Student-t confidence interval of the mean (scipy.stats)
when a model gives Ω, and with a simulated flow the comparison against the truth: results
matched to transits by sample index (the burst core overlaps the transit), detections
missed, split, merged and spurious, and the Ω error against the true Ω.
"""

from __future__ import annotations

import math
import signal as os_signal
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import numpy as np
from scipy import stats

from angvel.instrument.acquire.bus import FullPolicy
from angvel.instrument.acquire.results import LiveResult
from angvel.instrument.acquire.rig import RigConfig
from angvel.instrument.acquire.session import LiveSession, recording_settings_for
from angvel.instrument.sim.stream import TransitTruth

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
    mean = float(x.mean())
    if n < 2:
        return MeanInterval(n, mean, 0.0, None, None, confidence)
    std = float(x.std(ddof=1))
    half = float(stats.t.ppf(0.5 + confidence / 2, n - 1)) * std / math.sqrt(n)
    return MeanInterval(n, mean, std, mean - half, mean + half, confidence)


@dataclass
class TruthScore:
    """Results against a simulated flow's truth (transits entirely inside the run).

    transits: transits in the run; detected: transits with at least one burst on them;
    missed, split (more than one burst on one transit), merged (one burst on more than one
    transit), spurious (bursts on no transit); matches: (estimate, σ_Ω, true Ω, flags), rad/s,
    of the accepted results with an Ω on exactly one transit (empty without a model).
    """

    transits: int = 0
    detected: int = 0
    missed: int = 0
    split: int = 0
    merged: int = 0
    spurious: int = 0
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
    reason, Ω and σ_Ω (rad/s; None without one) and the estimate's flags."""

    core_start: int
    core_stop: int
    status: str
    reason: str
    omega: float | None
    omega_std: float | None = None
    flags: int = 0

    @property
    def accepted(self) -> bool:
        """True for an accepted result."""
        return self.status == "accepted"

    @classmethod
    def of(cls, r: LiveResult) -> ResultDigest:
        """The digest of a live result."""
        has = r.has_omega
        return cls(r.burst.core_start, r.burst.core_stop, r.status.value, r.reason,
                   r.omega if has else None, r.omega_std if has else None, r.flags)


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
    for o in owners.values():
        if not o:
            score.missed += 1
        else:
            score.detected += 1
            if len(o) > 1:
                score.split += 1
    return score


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
    record: Path | None = None,
    out: TextIO = sys.stdout,
    err: TextIO = sys.stderr,
    session: LiveSession | None = None,
    line_interval_s: float = 0.5,
    handle_signals: bool = True,
) -> MeasureSummary:
    """Run ``rig`` for ``duration_s`` seconds (wall clock; Ctrl-C / SIGTERM end it early),
    print the live line to ``err`` and the summary to ``out``; returns the summary.

    record: write the run to this HDF5 file (must not exist). session: a prepared session to
    run instead of building one (tests). Raises the session's start errors (AngvelError).
    """
    if session is None:
        rec_settings = recording_settings_for(rig, path=Path(record)) if record is not None else None
        session = LiveSession(rig, record=rec_settings)
    stop_asked = threading.Event()
    previous: dict = {}
    if handle_signals and threading.current_thread() is threading.main_thread():
        for sig in (os_signal.SIGINT, os_signal.SIGTERM):
            previous[sig] = os_signal.signal(sig, lambda *_: stop_asked.set())
    try:
        return _run(session, rig, duration_s, out, err, line_interval_s, stop_asked)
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
) -> MeasureSummary:
    tty = hasattr(err, "isatty") and err.isatty()
    print(f"angvel measure: {rig.name} ({rig.daq.driver}), scene {rig.analysis.scene}, preset "
          f"{rig.analysis.preset}, model {rig.analysis.model}; starting ...", file=err, flush=True)
    results_sub = session.subscribe("measure", capacity=1 << 14, policy=FullPolicy.BLOCK)
    session.start()
    results: list[ResultDigest] = []
    t0 = time.monotonic()
    last_line = 0.0
    try:
        while not stop_asked.is_set():
            elapsed = time.monotonic() - t0
            if elapsed >= duration_s:
                break
            ended = session.wait(min(line_interval_s, duration_s - elapsed))
            results.extend(ResultDigest.of(m) for m in results_sub.drain() if isinstance(m, LiveResult))
            now = time.monotonic()
            if tty or now - last_line >= 5.0 or ended:
                line = live_line(session.status())
                print(("\r" + line + "\x1b[K") if tty else line, end="" if tty else "\n", file=err, flush=True)
                last_line = now
            if ended:
                break
    finally:
        in_time = session.stop(2.0)
        results.extend(ResultDigest.of(m) for m in results_sub.drain() if isinstance(m, LiveResult))
        if tty:
            print(file=err)
    summary = summarize(session, results, time.monotonic() - t0, in_time)
    print(format_summary(summary, rig, session), file=out, flush=True)
    return summary


def summarize(session: LiveSession, results: list[ResultDigest], duration_s: float, stopped_in_time: bool) -> MeasureSummary:
    """Build the :class:`MeasureSummary` of a stopped session and its results."""
    st = session.status()
    p = st["processing"] or {}
    n_samples = st["daq"]["samples"]
    reasons = Counter(r.reason for r in results if not r.accepted)
    with_omega = [r for r in results if r.accepted and r.omega is not None]
    omegas = np.array([r.omega for r in with_omega if not r.flags], dtype=np.float64)
    truth = session.truth
    score = score_against_truth(results, truth, n_samples) if truth is not None else None
    failure = session.failed
    rec = session.recorder
    return MeasureSummary(
        duration_s=duration_s,
        samples=n_samples,
        fs=session.fs,
        bursts=len(results),
        accepted=sum(r.accepted for r in results),
        rejected=sum(r.status == "rejected" for r in results),
        skipped_overload=p.get("skipped_overload", 0),
        skipped_stopped=p.get("skipped_stopped", 0),
        reasons=dict(reasons),
        overruns=st["overruns"],
        lost_samples=st["lost_samples"],
        latency_p50_s=p.get("latency_p50_s"),
        latency_p99_s=p.get("latency_p99_s"),
        omega=student_t_interval(omegas) if omegas.size else None,
        truth=score,
        flagged=sum(bool(r.flags) for r in with_omega),
        recent=with_omega[-RECENT:],
        recording=st["recorder"],
        failure=str(failure) if failure is not None else None,
        recorder_error=str(rec.error) if rec is not None and rec.error is not None else None,
        stopped_in_time=stopped_in_time,
    )


def _truth_lines(t: TruthScore, recent: list[ResultDigest], session: LiveSession | None) -> list[str]:
    """Ω against the simulated truth: the latest estimates, then bias, RMS, median relative
    error and ±σ_Ω coverage over the unflagged matches."""
    lines = []
    truth = session.truth if session is not None else None
    if recent and truth:
        index = TruthIndex(truth)
        ordered = index.ordered
        lines.append("latest Ω estimates (rad/s)   true Ω   error")
        for r in recent:
            hits = index.hits(r.core_start, r.core_stop)
            om = r.omega if r.omega is not None else math.nan
            if len(hits) == 1:
                true_om = ordered[hits[0]].omega
                cols = f"{true_om:7.1f}   {100 * (om - true_om) / true_om:+6.1f} %"
            else:
                cols = "      ?"
            flag = "   flagged" if r.flags else ""
            lines.append(f"  {om:7.1f} ± {r.omega_std or 0.0:5.1f}          {cols}{flag}")
    good = t.unflagged()
    if not good:
        return lines
    est = np.array([m[0] for m in good])
    std = np.array([m[1] for m in good])
    true = np.array([m[2] for m in good])
    e = est - true
    err = student_t_interval(e)
    rms = float(np.sqrt(np.mean(np.square(e))))
    rel = float(np.median(np.abs(e) / true))
    cover = f", within ±σ_Ω {100 * float(np.mean(np.abs(e) <= std)):.0f} %" if np.all(np.isfinite(std)) else ""
    ci = f", {100 * err.confidence:.0f} % CI of the bias [{err.low:.1f}, {err.high:.1f}]" if err and err.low is not None else ""
    lines.append(
        f"Ω error against the truth (unflagged): n {e.size}, bias {e.mean():.1f} rad/s{ci}, RMS {rms:.1f} rad/s, "
        f"median |error| {100 * rel:.1f} %{cover}"
    )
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
    if s.latency_p50_s is not None:
        lines.append(
            f"latency, burst end to result: p50 {1e3 * s.latency_p50_s:.0f} ms, p99 {1e3 * (s.latency_p99_s or 0):.0f} ms"
        )
    if s.omega is not None:
        o = s.omega
        ci = f", {100 * o.confidence:.0f} % CI of the mean (Student t) [{o.low:.1f}, {o.high:.1f}]" if o.low is not None else ""
        lines.append(f"Ω ({rig.analysis.model}): n {o.n} unflagged (+{s.flagged} flagged), mean {o.mean:.1f} rad/s, "
                     f"std {o.std:.1f} rad/s{ci}")
    elif s.flagged:
        lines.append(f"Ω ({rig.analysis.model}): {s.flagged} estimates, all flagged")
    else:
        lines.append(f"Ω: no estimates (model {rig.analysis.model})")
    t = s.truth
    if t is not None:
        found = 100 * t.detected / t.transits if t.transits else 0.0
        lines.append(
            f"truth (simulated flow): {t.transits} transits in the run, detected {t.detected} ({found:.1f} %), "
            f"missed {t.missed}, split {t.split}, merged {t.merged}, spurious {t.spurious}"
        )
        lines.extend(_truth_lines(t, s.recent, session))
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
    return "\n".join(lines)
