"""The window's responsiveness during a live run (issue: never blocked > 50 ms, ≥ 20 frames/s).

    python benchmarks/bench_gui.py [--runs 3] [--seconds 8] [--flow-rate 500] [--preset fast]
                                   [--model default]

Each run opens a fresh main window (offscreen) on the virtual bench with its DAQ replaced by
the simulated serial DAQ in a child process (paper scene, paced 100 kS/s; a flow arrival rate
of 500 /s gives ~96 detected bursts/s), waits until the engine process is ready, starts a run
(no recording), lets it run ``--seconds`` and stops it — :func:`angvel.gui.responsiveness.measure_run`.
A 5 ms precise QTimer in the GUI thread records every gap between its ticks from the start
command on. Prints one row per run and the worst over all runs. Not part of the test suite
(timings on shared machines vary); ``tests/test_gui_main.py`` runs one such run with loose
assertions.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from PySide6.QtCore import QSettings  # noqa: E402
from PySide6.QtWidgets import QApplication  # noqa: E402

from angvel.drivers.daq.sim.child import SimulatedDaqProcess  # noqa: E402
from angvel.gui.main_window import MainWindow  # noqa: E402
from angvel.gui.responsiveness import measure_run, wait_in_event_loop  # noqa: E402
from angvel.instrument.acquire.rig import virtual_bench  # noqa: E402
from angvel.instrument.sim.scene import FlowSettings, load_scene  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--flow-rate", type=float, default=500.0, help="arrival rate of the paper scene's flow, 1/s")
    ap.add_argument("--preset", default="fast", help="fitter preset (the default model's: fast)")
    ap.add_argument("--model", default="default")
    args = ap.parse_args()

    app = QApplication.instance() or QApplication([])
    base = load_scene("paper")
    scene = replace(base, flow=FlowSettings(rate_hz=args.flow_rate, min_gap_fraction=base.flow.min_gap_fraction))
    print(f"cores: {os.cpu_count()}, preset {args.preset}, model {args.model}, engine in its own process, "
          f"simulated DAQ in a child process, flow {args.flow_rate:g} /s, {args.seconds:g} s per run\n")
    head = f"{'run':>3} {'kS/s':>6} {'bursts/s':>8} {'start s':>7} {'fps':>5} {'p50 ms':>6} {'p99 ms':>6} {'max ms':>6} {'>50 ms':>6} {'lost':>5}"
    print(head)
    print("-" * len(head))
    worst = 0.0
    with tempfile.TemporaryDirectory(prefix="angvel-bench-gui-") as tmp:
        for i in range(args.runs):
            with SimulatedDaqProcess(scene, 100 + i, paced=True) as dev:
                bench = virtual_bench(seed=100 + i, paced=True)
                rig = replace(bench, daq=replace(bench.daq, driver="serial", options={"url": dev.port}))
                win = MainWindow(rig, settings=QSettings(str(Path(tmp) / f"s{i}.ini"), QSettings.Format.IniFormat))
                win.controls.preset.setCurrentText(args.preset)
                win.controls.model.setCurrentText(args.model)
                win.show()
                try:
                    m = measure_run(win, seconds=args.seconds)
                finally:
                    win.close()
                    wait_in_event_loop(30.0, lambda: win.closed)
            g = m["gaps"]
            worst = max(worst, g["max_ms"])
            print(f"{i + 1:>3} {m['samples_per_s'] / 1e3:6.1f} {m['bursts_per_s']:8.1f} {m['start_up_s']:7.2f} "
                  f"{m['fps']:5.1f} {g['p50_ms']:6.1f} {g['p99_ms']:6.1f} {g['max_ms']:6.1f} {g['stalls']:6d} "
                  f"{m['lost_samples']:5d}  gc max {m['gc_max_ms']:5.1f} ms  largest at " + ", ".join(f"{s:.2f} s" for s, _ in m["worst"][:3]))
    print(f"\nlargest event-loop gap over {args.runs} runs, from the start command on: {worst:.1f} ms "
          f"(target: never over 50 ms)")
    del app


if __name__ == "__main__":
    main()
