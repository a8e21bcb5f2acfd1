"""Soak of the headless daemon: resident memory of every process over a long run.

    python benchmarks/bench_soak.py [--minutes 3] [--flow-rate 20] [--sample-s 5]
                                    [--window-minutes M] [--daq child|in-process]
                                    [--rotate-mb 16] [--in-process [--tracemalloc]]

What runs: ``angvel daemon`` as a user starts it (a subprocess; ``--in-process``: ``run_daemon``
in a thread of this process), recording into a temporary directory with rotation
(``--rotate-mb``), the ``fast`` preset and the bundled ``default`` model. The DAQ is the
simulated serial DAQ on a pty streaming the paper scene with Ω in [300, 1040] rad/s (as
``bench_live.py``'s paced run) at ``--flow-rate`` arrivals/s:

- ``--daq child`` (default): the device runs in a spawned child process (a real DAQ is another
  machine) and the daemon gets a rig file with ``driver = "serial"`` on the child's pty;
- ``--daq in-process``: the virtual bench as ``angvel daemon`` without ``--rig`` runs it
  (``sim-serial``: the device is a thread of the daemon's process), on a scene file with the
  same flow.

The daemon tunes its detector to the rig's scene (``paper``: Ω down to 50 rad/s), as a user's
daemon does; ``--flow-rate 300`` gives ~125 bursts/s (``bench_live.py`` tunes it to the flow).

Every ``--sample-s`` seconds it reads the resident set size (psutil) of the daemon's main
process, of each fit process and of the DAQ child, and the daemon's status file. At the end
(SIGTERM, or the stop event in-process) it prints one row per process: RSS at start (first
sample once running), after warm-up (the start of the window), at the end, the growth over
the window (the last ``--window-minutes``, default the last 2/3 of the run) as end − start
and as a least-squares slope, that slope per second and per burst, and the slopes over the
first and the second half of the window (warm-up flattens out: the second is smaller; a leak
keeps its pace); then the run's bursts/s, lost samples, overruns and skipped bursts.

``--tracemalloc`` (needs ``--in-process``) also traces Python allocations in the daemon's
process: snapshots at the start and the end of the window, and prints the top allocation
sites by growth and the object counts by type that grew (``gc.get_objects``);
``--malloc-trim`` (also ``--in-process``) shows how much of the RSS is freed heap the C
allocator holds on to (RSS before and after glibc ``malloc_trim(0)`` at the end).

Not part of the test suite; a soak on a shared machine is disturbed by its load. The
long soak (≥ 30 min at ≥ 100 bursts/s, on a quiet machine)::

    python benchmarks/bench_soak.py --minutes 30 --flow-rate 300 --sample-s 10
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import tracemalloc
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import psutil  # noqa: E402

from angvel.drivers.daq.sim.child import SimulatedDaqProcess  # noqa: E402
from angvel.instrument.sim.scene import FlowSettings, Scene, load_scene  # noqa: E402

#: Slowest Ω of the soak's flow (rad/s), as bench_live.py's paced run.
FAST_OMEGA_MIN = 300.0


def flow_scene(rate_hz: float) -> Scene:
    """The paper scene with Ω in [FAST_OMEGA_MIN, 1040] rad/s and flow arrival rate ``rate_hz`` (1/s)."""
    scene = load_scene("paper")
    return replace(
        scene,
        training=replace(scene.training, omega=(FAST_OMEGA_MIN, scene.training.omega[1])),
        flow=FlowSettings(rate_hz=rate_hz, min_gap_fraction=scene.flow.min_gap_fraction),
    )


@dataclass
class Series:
    """RSS samples (bytes) of one process: times (s since the run started) and values."""

    label: str
    t: list[float] = field(default_factory=list)
    rss: list[int] = field(default_factory=list)


@dataclass
class StatusSample:
    """What the status file said at time t (s since the run started)."""

    t: float
    published: int
    lost: int
    overruns: int
    skipped: int


def _toml_str(s: str) -> str:
    return json.dumps(s)  # a JSON string is a valid TOML basic string


def write_rig(folder: Path, args: argparse.Namespace, port: str | None) -> Path:
    """The daemon's rig file: the serial driver on the child's pty, or the virtual bench
    (``sim-serial``) on a scene file with the soak's flow."""
    rig = folder / "soak-rig.toml"
    if port is not None:
        daq = f'[daq]\ndriver = "serial"\n\n[daq.options]\nurl = {_toml_str(port)}\n'
    else:
        scene_file = folder / "soak-scene.toml"
        scene_file.write_text(_scene_toml(flow_scene(args.flow_rate)))
        daq = (f'[daq]\ndriver = "sim-serial"\n\n[daq.options]\nscene = {_toml_str(str(scene_file))}\n'
               f"seed = {args.seed}\npaced = true\nframe_samples = 256\n")
    rig.write_text(
        '[rig]\nname = "soak"\n\n' + daq
        + '\n[analysis]\nscene = "paper"\npreset = "fast"\nmodel = "default"\n'
        + f"\n[recording]\nrotate_mb = {args.rotate_mb}\nfsync = true\n"
    )
    return rig


def _scene_toml(scene: Scene) -> str:
    """A scene as TOML (the loader's own layout: its ``to_dict``, tables for dicts)."""
    d = scene.to_dict()
    lines: list[str] = []

    def value(v: object) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return _toml_str(v)
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)

    def table(prefix: str, t: dict) -> None:
        scalars = {k: v for k, v in t.items() if not isinstance(v, dict) and v is not None}
        if prefix:
            lines.append(f"[{prefix}]")
        lines.extend(f"{k} = {value(v)}" for k, v in scalars.items())
        lines.append("")
        for k, v in t.items():
            if isinstance(v, dict):
                table(f"{prefix}.{k}" if prefix else k, v)

    table("", d)
    return "\n".join(lines)


def classify(proc: psutil.Process) -> str | None:
    """'fit' for a multiprocessing worker, None for the resource tracker and anything else."""
    try:
        cmd = " ".join(proc.cmdline())
    except psutil.Error:
        return None
    if "resource_tracker" in cmd:
        return None
    if "spawn_main" in cmd or "--multiprocessing-fork" in cmd:
        return "fit"
    return None


class Sampler:
    """Samples RSS of the daemon (``main_pid``), its fit processes and the DAQ child, and
    the status file, every ``every_s`` seconds, in a thread."""

    def __init__(self, main_pid: int, daq_pid: int | None, status_file: Path, every_s: float) -> None:
        self.main = psutil.Process(main_pid)
        self.daq = psutil.Process(daq_pid) if daq_pid is not None else None
        self.status_file = status_file
        self.every_s = every_s
        self.series: dict[str, Series] = {}
        self.status: list[StatusSample] = []
        self.t0: float | None = None  # when the daemon reported "running"
        self._stop = threading.Event()
        self._fit_labels: dict[int, str] = {}
        self._thread = threading.Thread(target=self._loop, name="soak-sampler", daemon=True)

    def start(self) -> None:
        """Start sampling."""
        self._thread.start()

    def stop(self) -> None:
        """Take a last sample and stop."""
        self._stop.set()
        self._thread.join()

    def read_status(self) -> dict | None:
        """The daemon's status file, or None when it is missing or being replaced."""
        try:
            return json.loads(self.status_file.read_text())
        except (OSError, ValueError):
            return None

    def _record(self, label: str, t: float, proc: psutil.Process) -> None:
        try:
            rss = proc.memory_info().rss
        except psutil.Error:
            return
        s = self.series.setdefault(label, Series(label))
        s.t.append(t)
        s.rss.append(rss)

    def sample(self) -> None:
        """One sample of every process and of the status file."""
        st = self.read_status()
        if self.t0 is None:
            if not st or st.get("state") != "running":
                return
            self.t0 = time.monotonic()
        t = time.monotonic() - self.t0
        self._record("main", t, self.main)
        try:
            children = self.main.children(recursive=True)
        except psutil.Error:
            children = []
        for c in children:
            if self.daq is not None and c.pid == self.daq.pid:
                continue
            if c.pid not in self._fit_labels:
                if classify(c) != "fit":
                    continue
                self._fit_labels[c.pid] = f"fit {len(self._fit_labels) + 1}"
            self._record(self._fit_labels[c.pid], t, c)
        if self.daq is not None:
            self._record("DAQ child", t, self.daq)
        if st and st.get("processing"):
            p = st["processing"]
            self.status.append(StatusSample(t, p["published"], st["lost_samples"], st["overruns"],
                                            p["skipped_overload"]))

    def _loop(self) -> None:
        while not self._stop.wait(self.every_s if self.t0 is not None else 0.5):
            self.sample()
        self.sample()


def _slope(t: np.ndarray, y: np.ndarray) -> float:
    """Least-squares slope of y(t) (per s); 0 with fewer than two distinct times."""
    return float(np.polyfit(t, y, 1)[0]) if t.size >= 2 and np.ptp(t) > 0 else 0.0


def growth_table(sampler: Sampler, window_s: float) -> str:
    """The per-process table (see the module docstring)."""
    status = sampler.status
    if not status:
        return "no status samples (the daemon never ran)"
    end_t = status[-1].t
    w0 = max(0.0, end_t - window_s)
    in_w = [s for s in status if s.t >= w0]
    bursts_w = in_w[-1].published - in_w[0].published if len(in_w) > 1 else 0
    dt_w = in_w[-1].t - in_w[0].t if len(in_w) > 1 else 0.0
    bps_w = bursts_w / dt_w if dt_w > 0 else 0.0
    head = (f"{'process':<10} {'start MiB':>9} {'warm MiB':>9} {'end MiB':>8} {'Δwindow MiB':>11} "
            f"{'slope kB/s':>10} {'B/burst':>8} {'1st½ kB/s':>9} {'2nd½ kB/s':>9} {'samples':>7}")
    lines = [head, "-" * len(head)]
    for label in sorted(sampler.series, key=lambda k: (k != "main", k)):
        s = sampler.series[label]
        t = np.asarray(s.t)
        r = np.asarray(s.rss, dtype=np.float64)
        if t.size < 2:
            continue
        k0 = int(np.searchsorted(t, w0))
        tw, rw = t[k0:], r[k0:]
        slope = _slope(tw, rw)
        half = int(np.searchsorted(tw, 0.5 * (tw[0] + tw[-1]))) if tw.size else 0
        first, second = _slope(tw[: half + 1], rw[: half + 1]), _slope(tw[half:], rw[half:])
        per_burst = slope / bps_w if bps_w > 0 else float("nan")
        mib = 2.0**20
        lines.append(
            f"{label:<10} {r[0] / mib:9.1f} {rw[0] / mib:9.1f} {r[-1] / mib:8.1f} {(rw[-1] - rw[0]) / mib:+11.2f} "
            f"{slope / 1e3:+10.2f} {per_burst:+8.0f} {first / 1e3:+9.2f} {second / 1e3:+9.2f} {t.size:7d}"
        )
    first, last = status[0], status[-1]
    run_bps = (last.published - first.published) / (last.t - first.t) if last.t > first.t else 0.0
    lines.append(
        f"window: last {window_s / 60:.1f} min of {end_t / 60:.1f} min (from t = {w0:.0f} s), {bursts_w} bursts, "
        f"{bps_w:.1f} bursts/s; whole run {last.published} bursts, {run_bps:.1f} bursts/s"
    )
    lines.append(f"lost samples {last.lost}, overruns {last.overruns}, skipped (overload) {last.skipped}")
    return "\n".join(lines)


def run_subprocess(args: argparse.Namespace, rig: Path, folder: Path, daq_pid: int | None) -> tuple[Sampler, dict | None]:
    """``angvel daemon`` in a subprocess for ``--minutes``; then SIGTERM."""
    status = folder / "status.json"
    exe = shutil.which("angvel")
    cmd = [exe] if exe else [sys.executable, "-m", "angvel.instrument.cli"]
    cmd += ["daemon", "--rig", str(rig), "--record-dir", str(folder / "rec"), "--status-file", str(status)]
    log = open(folder / "daemon.log", "wb")
    proc = subprocess.Popen(cmd, stderr=log, stdout=log)
    sampler = Sampler(proc.pid, daq_pid, status, args.sample_s)
    sampler.start()
    try:
        _wait_run(sampler, args.minutes * 60.0, lambda: proc.poll() is not None)
    finally:
        proc.send_signal(signal.SIGTERM)
        sampler.stop()
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()
    print(f"daemon exit status {proc.returncode}; log {folder / 'daemon.log'}")
    final = sampler.read_status()
    return sampler, final


def _wait_run(sampler: Sampler, seconds: float, ended) -> None:
    start_deadline = time.monotonic() + 120.0
    while sampler.t0 is None:
        if ended() or time.monotonic() > start_deadline:
            raise SystemExit("the daemon did not reach 'running'")
        time.sleep(0.2)
    while time.monotonic() - sampler.t0 < seconds:
        if ended():
            print("the daemon ended early", file=sys.stderr)
            return
        time.sleep(0.5)


def run_in_process(args: argparse.Namespace, rig_path: Path, folder: Path, daq_pid: int | None) -> tuple[Sampler, dict | None]:
    """``run_daemon`` in a thread of this process; with ``--tracemalloc`` it traces the
    allocations over the window."""
    from angvel.drivers.compose import build_rig
    from angvel.instrument.acquire.daemon import run_daemon
    from angvel.instrument.acquire.rig import load_rig

    status = folder / "status.json"
    stop = threading.Event()
    codes: list[int] = []
    log_stream = open(folder / "daemon.log", "w")
    rig = load_rig(rig_path)
    devices = build_rig(rig)  # closed by the daemon's session when it stops
    if args.tracemalloc:
        tracemalloc.start(args.trace_frames)
    th = threading.Thread(
        target=lambda: codes.append(run_daemon(rig, driver=devices.daq, record_dir=folder / "rec",
                                               status_file=status, log_stream=log_stream, stop_event=stop)),
        name="soak-daemon",
    )
    th.start()
    sampler = Sampler(os.getpid(), daq_pid, status, args.sample_s)
    sampler.start()
    snap0 = types0 = None
    try:
        _wait_run(sampler, min(args.minutes * 60.0, _window_start(args)), lambda: not th.is_alive())
        if args.tracemalloc:
            gc.collect()
            snap0 = tracemalloc.take_snapshot()
            types0 = Counter(type(o).__name__ for o in gc.get_objects())
        _wait_run(sampler, args.minutes * 60.0, lambda: not th.is_alive())
        if args.tracemalloc:
            gc.collect()
            snap1 = tracemalloc.take_snapshot()
            types1 = Counter(type(o).__name__ for o in gc.get_objects())
            report_tracemalloc(snap0, snap1, types0, types1, args.top)
        if args.malloc_trim:
            report_malloc_trim()
    finally:
        stop.set()
        th.join(30)
        sampler.stop()
        log_stream.close()
        if args.tracemalloc:
            tracemalloc.stop()
    print(f"daemon exit status {codes[0] if codes else '?'}; log {folder / 'daemon.log'}")
    return sampler, sampler.read_status()


def report_malloc_trim() -> None:
    """Print this process's RSS before and after glibc's ``malloc_trim(0)``: the difference
    is heap already freed but still held by the allocator (fragmentation, per-thread arenas),
    not live memory."""
    import ctypes

    proc = psutil.Process()
    gc.collect()
    before = proc.memory_info().rss
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except OSError as exc:
        print(f"malloc_trim unavailable: {exc}")
        return
    after = proc.memory_info().rss
    print(f"\nmain process RSS before / after malloc_trim(0): {before / 2**20:.1f} / {after / 2**20:.1f} MiB "
          f"({(after - before) / 2**20:+.1f} MiB freed heap held by the allocator)")


def _window_start(args: argparse.Namespace) -> float:
    total = args.minutes * 60.0
    return total - _window_s(args)


def _window_s(args: argparse.Namespace) -> float:
    total = args.minutes * 60.0
    return min(total, args.window_minutes * 60.0) if args.window_minutes else total * 2.0 / 3.0


def report_tracemalloc(snap0, snap1, types0: Counter, types1: Counter, top: int) -> None:
    """Print the allocation sites and object types that grew between the two snapshots."""
    filt = [tracemalloc.Filter(False, tracemalloc.__file__), tracemalloc.Filter(False, "<frozen importlib._bootstrap>")]
    s0, s1 = snap0.filter_traces(filt), snap1.filter_traces(filt)
    total0 = sum(st.size for st in s0.statistics("filename"))
    total1 = sum(st.size for st in s1.statistics("filename"))
    print(f"\ntracemalloc over the window: traced {total0 / 2**20:.2f} → {total1 / 2**20:.2f} MiB "
          f"({(total1 - total0) / 1e3:+.1f} kB)")
    print(f"top {top} allocation sites by growth (kB, count):")
    for d in s1.compare_to(s0, "lineno")[:top]:
        fr = d.traceback[0]
        print(f"  {d.size_diff / 1e3:+9.1f} kB {d.count_diff:+8d}  {_short(fr.filename)}:{fr.lineno}")
    grown = sorted(((types1[k] - types0.get(k, 0), k) for k in types1), reverse=True)[:top]
    print("object counts by type that grew (gc.get_objects):")
    for n, k in grown:
        if n > 0:
            print(f"  {n:+8d}  {k} ({types1[k]})")


def _short(path: str) -> str:
    for mark in ("/angvel/", "/site-packages/", "/lib/python"):
        if mark in path:
            return path[path.index(mark) + 1:]
    return path


def main() -> int:
    """Run the soak and print the tables."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=3.0, help="length of the run, min (default 3)")
    ap.add_argument("--flow-rate", type=float, default=20.0, help="flow arrival rate, 1/s (default 20 ≈ 16 bursts/s)")
    ap.add_argument("--sample-s", type=float, default=5.0, help="seconds between memory samples (default 5)")
    ap.add_argument("--window-minutes", type=float, default=None,
                    help="growth over the last M minutes (default: the last 2/3 of the run)")
    ap.add_argument("--daq", choices=("child", "in-process"), default="child",
                    help="simulated DAQ in a child process (default) or inside the daemon (virtual bench)")
    ap.add_argument("--rotate-mb", type=float, default=16.0,
                    help="recording rotation size, MiB (default 16: a new file every ~40 s at 100 kS/s)")
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--in-process", action="store_true", help="run the daemon in a thread of this process")
    ap.add_argument("--tracemalloc", action="store_true", help="trace allocations (with --in-process)")
    ap.add_argument("--malloc-trim", action="store_true",
                    help="(with --in-process) at the end, RSS before and after glibc malloc_trim(0)")
    ap.add_argument("--trace-frames", type=int, default=1, help="tracemalloc frames per allocation (default 1)")
    ap.add_argument("--top", type=int, default=15, help="rows of the tracemalloc tables")
    ap.add_argument("--keep", action="store_true", help="keep the temporary folder (recordings, log, status)")
    args = ap.parse_args()
    if (args.tracemalloc or args.malloc_trim) and not args.in_process:
        ap.error("--tracemalloc and --malloc-trim need --in-process")
    folder = Path(tempfile.mkdtemp(prefix="bench_soak_"))
    print(f"cores {os.cpu_count()}, load {os.getloadavg()[0]:.2f}; daemon {'in this process' if args.in_process else 'subprocess'}, "
          f"DAQ {args.daq}, flow {args.flow_rate:g} /s (Ω in [{FAST_OMEGA_MIN:g}, 1040] rad/s), {args.minutes:g} min, "
          f"sample every {args.sample_s:g} s, rotate {args.rotate_mb:g} MiB; folder {folder}", flush=True)
    dev = None
    try:
        if args.daq == "child":
            dev = SimulatedDaqProcess(flow_scene(args.flow_rate), args.seed, paced=True, frame_samples=256)
        rig = write_rig(folder, args, dev.port if dev else None)
        run = run_in_process if args.in_process else run_subprocess
        sampler, final = run(args, rig, folder, dev.process.pid if dev else None)
    finally:
        if dev is not None:
            dev.close()
    print()
    print(growth_table(sampler, _window_s(args)))
    if final:
        rec = final.get("recorder") or {}
        print(f"final: state {final.get('state')}, stop {final.get('stop_s', float('nan')):.2f} s, "
              f"recorded {len(rec.get('files', []))} files, {rec.get('bytes', 0) / 2**20:.1f} MiB; "
              f"latency p50/p99 {_ms((final.get('processing') or {}).get('latency_p50_s'))}/"
              f"{_ms((final.get('processing') or {}).get('latency_p99_s'))} ms")
    if args.keep:
        print(f"kept {folder}")
    else:
        shutil.rmtree(folder, ignore_errors=True)
    return 0


def _ms(v: float | None) -> str:
    return "-" if v is None else f"{1e3 * v:.0f}"


if __name__ == "__main__":
    sys.exit(main())
