"""The live path end to end: simulated serial DAQ → ring → recorder (HDF5) + detector → fit pool.

    python benchmarks/bench_live.py [--paced-seconds 60 | --long] [--trial-seconds 8]
                                    [--flow-rate 300] [--preset fast] [--model default]
                                    [--scene paper] [--replay] [--frame N] [--min-bursts B]
                                    [--device-in-process]

    # 1 MS/s (issue 12): the paper scene ten times faster, its model, a replayed stream
    python benchmarks/bench_live.py --scene paper-1ms --model paper-1ms --replay --skip-sweep \
        --paced-seconds 120 --flow-rate 400 --frame 4096 --min-bursts 200

1. Free-running sweep. The simulated DAQ (paper scene, 100 kS/s stream, 4096-sample F32
   frames) runs free (it sends as fast as the host reads); the acquisition thread paces its
   reads to a target rate. For each rate the full live path runs ``--trial-seconds``: the
   recorder writes every sample to HDF5, the detector sees every sample, every burst is
   fitted by the pool (2 processes) and every fit goes through the Ω model (``--model``,
   batched onnxruntime; ``none`` leaves it out). A rate is *sustained* when no consumer overran the ring,
   no sample was lost and no burst was skipped for overload. Prints the table and the
   highest sustained rate (× real time at 100 kS/s) with the bursts/s processed there.
2. Paced. The DAQ streams at 100 kS/s in real time with a flow of ≥ 100 bursts/s
   (``--flow-rate``: Poisson arrival rate after the scene's minimum gap) for
   ``--paced-seconds`` (60 s; ``--long``: 600 s), recorded; prints overruns, lost samples,
   bursts/s, skipped, and the result latency (arrival of a burst's last sample at the host →
   result published) p50 / p99.

The device runs in a child process by default (a real DAQ is a separate machine; the child
costs one of the two cores all the same); ``--device-in-process`` runs it as a thread here,
as the virtual bench of ``angvel measure`` does. ``--replay`` writes the device's stream to a
file first and has the device send that file (:mod:`angvel.drivers.daq.sim.replay`): making the
flow then costs the device nothing while it streams, so at 1 MS/s the second core is the live
path's. ``--scene`` sets the rate (the scene's fs; the paced flow's slowest Ω scales with it);
above 250 kS/s the device is the fast simulated model, SIM-DAQ-2. Targets: ≥ 5× real time at
100 kS/s sustained; paced, zero lost samples and skipped bursts, p99 latency < 200 ms and at least
``--min-bursts`` bursts/s (100; 200 at 1 MS/s). Not part of the test suite (timings on shared
machines vary).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from angvel.drivers.daq.serial_driver import SerialDaqDriver  # noqa: E402
from angvel.drivers.daq.sim.child import SimulatedDaqProcess  # noqa: E402
from angvel.drivers.daq.sim.core import sim_model_for_rate  # noqa: E402
from angvel.drivers.daq.sim.pty import SimulatedSerialDaq  # noqa: E402
from angvel.drivers.daq.sim.replay import write_replay  # noqa: E402
from angvel.instrument.sim.stream import FlowStream  # noqa: E402
from angvel.instrument.acquire.rig import virtual_bench  # noqa: E402
from angvel.instrument.acquire.livesweep import LiveTrial, run_live, sweep_live_rate, trial_of  # noqa: E402
from angvel.instrument.acquire.worker import make_fit_pool  # noqa: E402
from angvel.instrument.signal.detector import DetectorSettings  # noqa: E402
from angvel.instrument.sim.scene import FlowSettings, Scene, load_scene  # noqa: E402

#: Slowest Ω of the paced run's flow at 100 kS/s, rad/s (× the rate / 100 kS/s at other rates):
#: slow particles make long transits with nulls of up to 7.6 ms between petals, and two
#: transits closer than that cannot be told apart, so the paper scene's flow cannot carry 100
#: separable transits per second (~55 /s at most).
FAST_OMEGA_MIN = 300.0


def flow_scene(name: str, rate_hz: float | None) -> Scene:
    """The scene ``name`` (rate_hz None), or — for the paced run — that scene with Ω from
    FAST_OMEGA_MIN (scaled to its rate) to its top and the flow's arrival rate ``rate_hz`` (1/s)."""
    scene = load_scene(name)
    if rate_hz is None:
        return scene
    return replace(
        scene,
        training=replace(scene.training, omega=(FAST_OMEGA_MIN * scene.fs / 1e5, scene.training.omega[1])),
        flow=FlowSettings(rate_hz=rate_hz, min_gap_fraction=scene.flow.min_gap_fraction),
    )


class Device:
    """A simulated DAQ in a child process (or a thread here) and the port to open; with
    ``replay_s`` it sends that many seconds of the flow written to ``folder`` beforehand."""

    def __init__(self, scene_name: str, paced: bool, frame_samples: int, flow_rate: float | None, seed: int,
                 in_process: bool, replay_s: float | None = None, folder: Path | None = None) -> None:
        self.proc = None
        self.dev = None
        scene = flow_scene(scene_name, flow_rate)
        options = dict(paced=paced, frame_samples=frame_samples, daq_model=sim_model_for_rate(scene.fs))
        if replay_s is not None:
            assert folder is not None
            n = int(round(replay_s * scene.fs))
            t0 = time.perf_counter()
            stream = FlowStream(scene, np.random.default_rng(seed))
            path = write_replay(folder / f"replay-{seed}.npy", n, stream.read)
            print(f"replay: {n / 1e6:.4g} M samples of the flow written in {time.perf_counter() - t0:.1f} s "
                  f"({path.stat().st_size / 2**20:.0f} MiB)", flush=True)
            options["replay"] = str(path)
        if in_process:
            self.dev = SimulatedSerialDaq(scene, np.random.default_rng(seed), **options)
            self.port = self.dev.port
        else:
            self.proc = SimulatedDaqProcess(scene, seed, **options)
            self.port = self.proc.port

    def close(self) -> None:
        if self.dev is not None:
            self.dev.close()
        if self.proc is not None:
            self.proc.close()


def run_once(port: str, pool, detector: DetectorSettings, args, seconds: float,
             throttle: float | None, folder: Path, tag: str) -> dict:
    """One live run on the device at ``port`` (scene, preset, model and queue from ``args``);
    returns its status plus timing (:func:`angvel.instrument.acquire.livesweep.run_live`)."""
    rig = virtual_bench(scene=args.scene, preset=args.preset, model=args.model)
    return run_live(rig, SerialDaqDriver(port), pool, detector, seconds, throttle, folder / f"{tag}.h5",
                    args.max_queued)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trial-seconds", type=float, default=8.0)
    ap.add_argument("--paced-seconds", type=float, default=60.0)
    ap.add_argument("--long", action="store_true", help="paced run of 600 s")
    ap.add_argument("--flow-rate", type=float, default=300.0, help="arrival rate of the paced flow, 1/s")
    ap.add_argument("--preset", default="fast", help="fitter preset (the default model needs fast, paper-mlp balanced)")
    ap.add_argument("--model", default="default", help="Ω model: default, paper-mlp, none or an .onnx file")
    ap.add_argument("--max-queued", type=int, default=64)
    ap.add_argument("--device-in-process", action="store_true")
    ap.add_argument("--skip-sweep", action="store_true")
    ap.add_argument("--skip-paced", action="store_true")
    ap.add_argument("--scene", default="paper", help="the flow's scene; its fs is the rate (paper-1ms: 1 MS/s)")
    ap.add_argument("--replay", action="store_true",
                    help="the device sends a stream written beforehand instead of simulating it while it streams")
    ap.add_argument("--frame", type=int, default=256, help="samples per DAQ frame of the paced run (default 256)")
    ap.add_argument("--min-bursts", type=float, default=100.0, help="bursts/s the paced run must hold (default 100)")
    args = ap.parse_args()
    args.rate = load_scene(args.scene).fs
    paced_s = 600.0 if args.long else args.paced_seconds
    print(f"cores: {os.cpu_count()}, preset {args.preset}, model {args.model}, fit processes 2, device "
          f"{'in this process' if args.device_in_process else 'in a child process'}", flush=True)
    detector = DetectorSettings.for_scene(load_scene(args.scene))
    pool = make_fit_pool(2)
    folder = Path(tempfile.mkdtemp(prefix="bench_live_"))
    try:
        if not args.skip_sweep:
            sweep(args, pool, detector, folder)
        if not args.skip_paced:
            paced(args, pool, detector, folder, paced_s)
    finally:
        pool.shutdown()
        for p in folder.iterdir():
            p.unlink()
        folder.rmdir()


def sweep(args, pool, detector, folder: Path) -> None:
    print(f"\n1. free-running simulated DAQ (4096-sample frames, scene flow 20 /s), full live path, "
          f"{args.trial_seconds:g} s per rate", flush=True)
    head = f"{'target':>10} {'achieved':>10} {'x RT':>6} {'bursts/s':>9} {'skipped':>8} {'overruns':>9} {'lost':>6} " \
           f"{'p50 ms':>7} {'p99 ms':>7}  sustained"
    print(head)
    print("-" * len(head))
    dev = Device(args.scene, False, 4096, None, 1, args.device_in_process,
                 replay_s=4 * args.trial_seconds if args.replay else None, folder=folder)
    try:
        best, _ = sweep_live_rate(args.scene, args.model, args.preset, pool, lambda: SerialDaqDriver(dev.port),
                                  trial_s=args.trial_seconds, max_queued=args.max_queued,
                                  on_trial=lambda t: print_row(t, args.rate))
        st = run_once(dev.port, pool, detector, args, args.trial_seconds, None, folder, "unpaced")
        print_row(trial_of(st, None), args.rate)
    finally:
        dev.close()
    if best is not None:
        print(f"highest sustained: {best.achieved_hz / 1e3:.0f} kS/s = {best.achieved_hz / args.rate:.1f}x real time at "
              f"{args.rate / 1e3:g} kS/s, {best.bursts_per_s:.0f} bursts/s processed (recorded + detected + fitted, "
              f"zero overruns, zero skipped)")
    else:
        print("no rate sustained")


def print_row(t: LiveTrial, fs: float) -> None:
    target = f"{t.target_hz / 1e3:.0f}k" if t.target_hz else "unpaced"
    print(f"{target:>10} {t.achieved_hz / 1e3:9.0f}k {t.achieved_hz / fs:6.1f} {t.bursts_per_s:9.1f} {t.skipped:8d} "
          f"{t.overruns:9d} {t.lost:6d} {(t.latency_p50_s or 0) * 1e3:7.0f} {(t.latency_p99_s or 0) * 1e3:7.0f}  "
          f"{'yes' if t.sustained else 'no'}", flush=True)


def paced(args, pool, detector, folder: Path, seconds: float) -> None:
    print(f"\n2. paced {args.rate / 1e3:g} kS/s ({args.frame}-sample frames), flow arrival rate {args.flow_rate:g} /s, "
          f"{seconds:g} s, recorded + detected + fitted{', replayed' if args.replay else ''}", flush=True)
    scene = flow_scene(args.scene, args.flow_rate)
    detector = DetectorSettings.for_scene(scene)
    print(f"flow: scene {args.scene} with Ω in [{scene.training.omega[0]:g}, {scene.training.omega[1]:g}] rad/s; "
          f"detector long rect {detector.rect_long_s * 1e3:.2f} ms", flush=True)
    dev = Device(args.scene, True, args.frame, args.flow_rate, 2, args.device_in_process,
                 replay_s=seconds + 30.0 if args.replay else None, folder=folder)
    try:
        st = run_once(dev.port, pool, detector, args, seconds, None, folder, "paced")
    finally:
        dev.close()
    p = st["processing"]
    samples = st["daq"]["samples"]
    sig_s = samples / args.rate
    print(f"ran {st['run_s']:.1f} s: {samples} samples ({samples / st['run_s'] / 1e3:.1f} kS/s), "
          f"lost {st['lost_samples']}, overruns {st['overruns']}, recorder overruns {st['recorder']['overruns']}")
    print(f"bursts {p['published']} = {p['published'] / sig_s:.1f} /s of signal; accepted {p['accepted']} "
          f"({100 * p['acceptance']:.1f} %), skipped (overload) {p['skipped_overload']}, reasons {p['reasons']}")
    print(f"latency burst end → result published: p50 {p['latency_p50_s'] * 1e3:.0f} ms, "
          f"p99 {p['latency_p99_s'] * 1e3:.0f} ms; stop took {st['stop_s']:.2f} s; "
          f"recording {st['file_bytes'] / 2**20:.1f} MiB")
    ok = (trial_of(st, None).sustained and p["published"] / sig_s >= args.min_bursts
          and (p["latency_p99_s"] or 0.0) < 0.2)
    print(f"held (zero lost, zero skipped, ≥ {args.min_bursts:g} bursts/s, p99 < 200 ms): " + ("yes" if ok else "NO"))


if __name__ == "__main__":
    sys.exit(main())
