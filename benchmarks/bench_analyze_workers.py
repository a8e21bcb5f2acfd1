"""``angvel analyze --workers N`` on a long recording: wall time, bursts, speed-up over one
worker, and whether the output files are byte for byte the one worker's.

    python benchmarks/bench_analyze_workers.py [--minutes 10] [--workers 1,2] [--model default]
                                               [--scheduler processes] [--input RUN.h5|S.npy] [--keep DIR]

Without ``--input`` it first writes a recording of the paper scene's simulated flow (the
virtual bench's: F32 samples at 100 kS/s, noise σ = 2 V, the scene's arrival rate) of
``--minutes`` into a temporary directory, block by block (10 min = 60 M samples, 229 MiB;
never all in memory: :func:`angvel.instrument.acquire.offline.record_simulated_stream`). Each
run is a fresh ``angvel analyze`` process (its start-up, the model's and the detector's set-up
included), as a user runs it; CPU is the user + system time of that process and its workers.
The machine's load average is printed before and after: compare ratios within one run.
"""

from __future__ import annotations

import argparse
import filecmp
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f}, {five:.2f}, {fifteen:.2f} on {os.cpu_count()} cores"


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


#: Fields of a record that carry a verdict (a difference there is more than round-off).
VERDICT_KEYS = ("start", "stop", "core_start", "core_stop", "accepted", "reason", "n_gaussians", "flags")


def compare_outputs(ref: Path, other: Path) -> str:
    """"yes" if the two JSONL files are byte for byte equal, else how they differ: records
    that differ, how many of them in a verdict (:data:`VERDICT_KEYS`), and the largest relative
    difference of Ω."""
    if filecmp.cmp(ref, other, shallow=False):
        return "yes"
    with open(ref) as fa, open(other) as fb:
        a = [json.loads(line) for line in fa]
        b = [json.loads(line) for line in fb]
    if len(a) != len(b):
        return f"NO: {len(a)} against {len(b)} records"
    differ = [(x, y) for x, y in zip(a, b) if x != y]
    verdicts = sum(any(x.get(k) != y.get(k) for k in VERDICT_KEYS) for x, y in differ)
    rel = [abs(x["omega"] - y["omega"]) / abs(x["omega"]) for x, y in differ
           if isinstance(x.get("omega"), float) and isinstance(y.get("omega"), float) and x["omega"]]
    worst = f", Ω differs by at most {max(rel):.1e} (relative)" if rel and math.isfinite(max(rel)) else ""
    return f"NO: {len(differ)} of {len(a)} records differ, {verdicts} in a verdict{worst}"


def run_analyze(source: Path, out: Path, workers: int, model: str, scheduler: str) -> tuple[float, float]:
    """One ``angvel analyze`` process; returns (wall s, CPU s). Raises CalledProcessError if it fails."""
    cmd = [sys.executable, "-m", "angvel.instrument.cli", "analyze", str(source), "--out", str(out),
           "--workers", str(workers), "--scheduler", scheduler, "--model", model, "--quiet"]
    cpu0, t0 = _children_cpu(), time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall, cpu = time.perf_counter() - t0, _children_cpu() - cpu0
    if proc.returncode != 0:
        raise subprocess.CalledProcessError(proc.returncode, cmd, proc.stdout, proc.stderr)
    print(f"  --workers {workers}: {proc.stdout.strip().splitlines()[0]}", flush=True)
    return wall, cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=10.0, help="length of the simulated recording (default 10)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the simulated flow (default 0)")
    ap.add_argument("--workers", default="1,2", help="comma-separated worker counts, repeats allowed (1,1,2: is one worker the same from run to run?); the first is the reference")
    ap.add_argument("--model", default="default", help="--model of angvel analyze (default: the bundled default)")
    ap.add_argument("--scheduler", default="processes", help="--scheduler of angvel analyze (default processes)")
    ap.add_argument("--input", type=Path, default=None, help="analyze this recording or .npy signal instead")
    ap.add_argument("--keep", type=Path, default=None, help="write the recording and outputs here and keep them")
    args = ap.parse_args()
    counts = [int(w) for w in args.workers.split(",")]
    print(f"before: {_load()}", flush=True)
    with tempfile.TemporaryDirectory(prefix="angvel-bench-analyze-") as tmp:
        work = args.keep if args.keep is not None else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        source = args.input
        if source is None:
            from angvel.instrument.acquire.offline import record_simulated_stream

            source = work / f"flow-{args.minutes:g}min.h5"
            n = int(round(args.minutes * 60 * 100_000))
            t0 = time.perf_counter()
            record_simulated_stream(source, n, seed=args.seed, preset="fast", model=args.model)
            print(f"wrote {source} ({n / 1e6:.4g} M samples, {source.stat().st_size / 2**20:.0f} MiB) in "
                  f"{time.perf_counter() - t0:.1f} s", flush=True)
        rows = []
        for i, w in enumerate(counts):
            out = work / f"run{i}-workers-{w}.jsonl"
            wall, cpu = run_analyze(source, out, w, args.model, args.scheduler)
            with open(out) as fh:
                bursts = sum(1 for _ in fh)
            rows.append((w, wall, cpu, bursts, out))
        print(f"after: {_load()}\n")
        print(f"angvel analyze {source.name} --model {args.model} --scheduler {args.scheduler}")
        head = f"{'workers':>7s} {'wall s':>8s} {'CPU s':>8s} {'bursts':>7s} {'speed-up':>8s}  identical to --workers {counts[0]}"
        print(head)
        print("-" * len(head))
        ref = rows[0]
        for w, wall, cpu, bursts, out in rows:
            same = "(reference)" if out == ref[4] else compare_outputs(ref[4], out)
            print(f"{w:7d} {wall:8.1f} {cpu:8.1f} {bursts:7d} {ref[1] / wall:8.2f}  {same}")


if __name__ == "__main__":
    main()
