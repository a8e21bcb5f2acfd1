"""The streaming burst detector alone, on one core: samples per second at a dense flow.

    python benchmarks/bench_detector.py [--scene paper-1ms] [--flow-rate 400] [--seconds 20]
                                        [--chunks 256,4096,65536] [--profile]

The stream is bench_live's paced flow of the scene (``bench_live.flow_scene``: Ω from 300 rad/s ×
f_s/100 kHz to its top, so transits come at up to several hundred per second) made beforehand; then one
:class:`~angvel.instrument.signal.detector.BurstDetector` is fed it in chunks of each size, as
the live path feeds it a DAQ's frames, and the whole array once (``detect_bursts``). Prints
MS/s, × real time, bursts/s of signal, and whether every chunking found the same bursts.
Target (issue 12): ≥ 3 MS/s on one core at 1 MS/s with ≥ 200 bursts/s. ``--profile`` prints
the top functions of a cProfile run of the 4096-sample chunking.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from bench_live import flow_scene  # noqa: E402  (this folder is on sys.path when run as a script)

from angvel.instrument.signal.detector import BurstDetector, DetectorSettings, detect_bursts  # noqa: E402
from angvel.instrument.sim.stream import FlowStream  # noqa: E402


def stream_chunks(x: np.ndarray, settings: DetectorSettings, chunk: int) -> list:
    det = BurstDetector(settings)
    out = []
    for a in range(0, x.size, chunk):
        out += det.push(x[a : a + chunk])
    return out + det.finish()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default="paper-1ms")
    ap.add_argument("--flow-rate", type=float, default=400.0, help="arrival rate, 1/s (default 400)")
    ap.add_argument("--seconds", type=float, default=20.0, help="seconds of signal (default 20)")
    ap.add_argument("--chunks", default="256,4096,65536")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--profile", action="store_true")
    args = ap.parse_args()
    scene = flow_scene(args.scene, args.flow_rate)
    settings = DetectorSettings.for_scene(scene)
    t0 = time.perf_counter()
    x = FlowStream(scene, np.random.default_rng(args.seed)).read(int(args.seconds * scene.fs))
    print(f"scene {args.scene} at {scene.fs / 1e6:g} MS/s, Ω {scene.training.omega[0]:g}–{scene.training.omega[1]:g} "
          f"rad/s, arrivals {args.flow_rate:g} /s; {x.size / 1e6:.1f} M samples made in {time.perf_counter() - t0:.1f} s; "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    head = f"{'chunk':>9} {'MS/s':>7} {'x RT':>6} {'bursts/s':>9}  same bursts as the whole array"
    print(head)
    print("-" * len(head))
    t0 = time.perf_counter()
    ref = detect_bursts(x, settings)
    dt = time.perf_counter() - t0
    print(f"{'whole':>9} {x.size / dt / 1e6:7.2f} {x.size / scene.fs / dt:6.1f} {len(ref) / args.seconds:9.1f}  (reference)")
    keys = [b.key() for b in ref]
    for chunk in (int(c) for c in args.chunks.split(",")):
        t0 = time.perf_counter()
        got = stream_chunks(x, settings, chunk)
        dt = time.perf_counter() - t0
        same = "yes" if [b.key() for b in got] == keys else "NO"
        print(f"{chunk:9d} {x.size / dt / 1e6:7.2f} {x.size / scene.fs / dt:6.1f} {len(got) / args.seconds:9.1f}  {same}")
    if args.profile:
        prof = cProfile.Profile()
        prof.enable()
        stream_chunks(x, settings, 4096)
        prof.disable()
        pstats.Stats(prof).sort_stats("cumulative").print_stats(25)


if __name__ == "__main__":
    main()
