"""The highest sample rate the live path keeps up with on this machine: a free-running sweep.

A simulated serial DAQ in a child process (its own process, as a real DAQ is its own machine)
sends a scene's flow as fast as the host reads, in 4096-sample frames; the session paces its
reads to a target rate and runs the whole live path for ``trial_s``: the recorder (HDF5 with
fsync, into a temporary folder), the streaming detector, the fit pool and the Ω model. A rate is
*sustained* when no sample was lost, no consumer overran the ring, no burst was skipped for
overload and the session stopped in time. The sweep tries :data:`SWEEP_RATES` upward until one
fails, then bisects twice between the last sustained and the first failed rate.

Used by ``angvel tradeoff --live`` (the ``live_rate_hz`` column) and by
``benchmarks/bench_live.py``; the device and its driver are the caller's (the command-line layer
composes them: :func:`angvel.instrument.acquire.commands.free_running_daq`). Timings on a shared
machine vary from run to run: a sweep is a measurement of this machine now, not a property of
the model.
"""

from __future__ import annotations

import concurrent.futures as cf
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from angvel.drivers.daq.base import DaqDriver
from angvel.instrument.acquire.recorder import RecordingSettings
from angvel.instrument.acquire.rig import RigConfig, virtual_bench
from angvel.instrument.acquire.session import LiveSession
from angvel.instrument.acquire.worker import ProcessingSettings
from angvel.instrument.checks import positive_float
from angvel.instrument.errors import ParameterError
from angvel.instrument.signal.detector import DetectorSettings
from angvel.instrument.sim.scene import load_scene

#: Target rates of the sweep, S/s (upward until one is not sustained).
SWEEP_RATES = (200e3, 400e3, 600e3, 800e3, 1.2e6, 1.6e6, 2.4e6, 3.2e6, 4.8e6)
#: Samples per frame of the free-running simulated DAQ (the wire protocol's largest).
SWEEP_FRAME = 4096
#: Bisection steps between the last sustained and the first failed rate.
BISECTIONS = 2


@dataclass(frozen=True)
class LiveTrial:
    """One run of the live path at ``target_hz`` (S/s; None: unpaced): what it reached
    (``achieved_hz``, S/s; ``bursts_per_s``), what it lost (``skipped`` bursts for overload,
    ``overruns``, ``lost`` samples), result latency percentiles (s, None without results), and
    whether it was ``sustained`` (module docstring)."""

    target_hz: float | None
    achieved_hz: float
    bursts_per_s: float
    skipped: int
    overruns: int
    lost: int
    latency_p50_s: float | None
    latency_p99_s: float | None
    sustained: bool


def run_live(rig: RigConfig, driver: DaqDriver, pool: cf.Executor, detector: DetectorSettings, seconds: float,
             throttle_hz: float | None, path: Path, max_queued: int = 64) -> dict:
    """Run ``rig``'s live path on ``driver`` (a DAQ driver not yet opened; the session opens
    and closes it) for ``seconds`` (reads paced to ``throttle_hz`` S/s, None: as fast as they
    come), recording to ``path`` (deleted afterwards), fits on ``pool``. Returns the session's
    status plus ``run_s``, ``stop_s``, ``in_time`` and ``file_bytes``. Raises SessionError if
    the session cannot start."""
    session = LiveSession(
        rig, record=RecordingSettings(path=path, fsync=True), driver=driver, executor=pool,
        detector=detector, throttle_hz=throttle_hz,
        processing=ProcessingSettings(fit_workers=2, max_queued_bursts=max_queued),
    )
    session.start()
    t0 = time.monotonic()
    session.wait(seconds)
    run_s = time.monotonic() - t0
    t1 = time.monotonic()
    in_time = session.stop(5.0)
    st = session.status()
    st.update(run_s=run_s, stop_s=time.monotonic() - t1, in_time=in_time,
              file_bytes=path.stat().st_size if path.exists() else 0)
    path.unlink(missing_ok=True)
    return st


def trial_of(status: dict, target_hz: float | None) -> LiveTrial:
    """The :class:`LiveTrial` of a :func:`run_live` status."""
    p = status["processing"]
    run_s = max(status["run_s"], 1e-9)
    sustained = (status["overruns"] == 0 and status["lost_samples"] == 0 and p["skipped_overload"] == 0
                 and bool(status["in_time"]))
    return LiveTrial(target_hz, status["daq"]["samples"] / run_s, p["published"] / run_s, int(p["skipped_overload"]),
                     int(status["overruns"]), int(status["lost_samples"]), p.get("latency_p50_s"),
                     p.get("latency_p99_s"), sustained)


def sweep_live_rate(scene: str, model: str, preset: str, pool: cf.Executor, make_driver: Callable[[], DaqDriver],
                    *, trial_s: float = 8.0, rates: tuple[float, ...] = SWEEP_RATES, max_queued: int = 64,
                    on_trial: Callable[[LiveTrial], None] | None = None) -> tuple[LiveTrial | None, list[LiveTrial]]:
    """The highest sustained rate of the live path for ``model`` with fitter ``preset`` on
    ``scene``'s flow (module docstring): (the best sustained trial or None, every trial in the
    order run). ``make_driver`` gives a fresh driver of the free-running device for each trial;
    ``max_queued``: the fit queue's bound (:class:`ProcessingSettings`); ``on_trial`` sees each
    trial as it ends. Raises ParameterError for no rates or a non-positive trial length;
    SessionError / DaqError when the live path cannot run."""
    trial = positive_float("trial_s", trial_s)
    if not rates or any(not r > 0 for r in rates):
        raise ParameterError(f"sweep rates must be > 0 S/s, got {list(rates)}")
    detector = DetectorSettings.for_scene(load_scene(scene))
    rig = virtual_bench(scene=scene, preset=preset, model=model)
    trials: list[LiveTrial] = []
    with tempfile.TemporaryDirectory(prefix="angvel-livesweep-") as tmp:

        def run(rate: float) -> LiveTrial:
            path = Path(tmp) / f"trial{len(trials)}.h5"
            t = trial_of(run_live(rig, make_driver(), pool, detector, trial, rate, path, max_queued), rate)
            trials.append(t)
            if on_trial is not None:
                on_trial(t)
            return t

        best = bisect_sustained(run, rates)
    return best, trials


def bisect_sustained(run: Callable[[float], LiveTrial], rates: tuple[float, ...]) -> LiveTrial | None:
    """Try ``rates`` upward with ``run`` until one is not sustained, then :data:`BISECTIONS`
    steps between the last sustained and the first failed rate; the best sustained trial (None
    when the first rate already fails)."""
    best: LiveTrial | None = None
    last_ok = first_bad = None
    for r in rates:
        t = run(r)
        if t.sustained:
            last_ok, best = r, t
        else:
            first_bad = r
            break
    if last_ok is not None and first_bad is not None:
        for _ in range(BISECTIONS):
            mid = 0.5 * (last_ok + first_bad)
            t = run(mid)
            if t.sustained:
                last_ok, best = mid, t
            else:
                first_bad = mid
    return best
