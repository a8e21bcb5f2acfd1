"""The window's responsiveness during a live run, or while the validation wizard runs a grid
(issue: never blocked > 50 ms, ≥ 20 frames/s).

    python benchmarks/bench_gui.py [--runs 3] [--seconds 8] [--flow-rate 500] [--preset fast]
                                   [--model default]
    python benchmarks/bench_gui.py --wizard [--runs 3] [--d 1150:1305:2] [--omega 1000:1300:2]
                                   [--frame-rate 20] [--daq-rate 100000] [--stop-after N]

Each run opens a fresh main window (offscreen) on the virtual bench with its DAQ replaced by
the simulated serial DAQ in a child process (paper scene, paced 100 kS/s; a flow arrival rate
of 500 /s gives ~96 detected bursts/s), waits until the engine process is ready, starts a run
(no recording), lets it run ``--seconds`` and stops it — :func:`angvel.gui.responsiveness.measure_run`.
A 5 ms precise QTimer in the GUI thread records every gap between its ticks from the start
command on. Prints one row per run and the worst over all runs. Not part of the test suite
(timings on shared machines vary); ``tests/test_gui_main.py`` runs one such run with loose
assertions.

``--wizard``: each run opens a fresh validation wizard (offscreen, with the screens of
docs/rigs/simulated-screens.json: an SLM screen of 1024 × 768 and a video-port screen of
912 × 1140) on the rig of simulated devices docs/rigs/simulated-devices.toml (the SDE1024 as a
Qt window read by a simulated panel, the video port as a Qt window driven frame by frame from
the GUI thread's event loop and read by the emulated DLPC350, the LightCrafter driver over
pyusb on the emulator's backend, the simulated DAQ on a pseudo-terminal sampling the light they
make; noise seed 100 + run), walks it to the run page over the grid ``--d`` × ``--omega``
(lo:hi:count, px and rad/s; R = 1200 px, φ = 0) at ``--frame-rate`` Hz and ``--daq-rate``
S/s, and measures the event-loop gaps with the same 5 ms timer from Start until the run has
ended (every point, or ``--stop-after`` points and then Stop); each row also gives the grid's
lowest correlation and, apart ("page ms"), the largest gap in the second between Next and
Start, while the run page is laid out and painted for the first time (a user sees that page
before pressing Start). ``tests/test_gui_wizard_rigs.py`` runs one such grid with a loose bound.
"""

from __future__ import annotations

import argparse
import os
import time
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

ROOT = Path(__file__).resolve().parents[1]
RIGS = ROOT / "docs" / "rigs"


def _range(text: str) -> tuple[float, float, int]:
    parts = text.split(":")
    try:
        if len(parts) == 1:
            return float(parts[0]), float(parts[0]), 1
        lo, hi, n = parts
        return float(lo), float(hi), int(n)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not lo:hi:count or a number: {text!r}") from None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--flow-rate", type=float, default=500.0, help="arrival rate of the paper scene's flow, 1/s")
    ap.add_argument("--preset", default="fast", help="fitter preset (the default model's: fast)")
    ap.add_argument("--model", default="default")
    ap.add_argument("--wizard", action="store_true",
                    help="measure the wizard running a grid on the Qt-SLM + video-display rig of simulated devices")
    ap.add_argument("--d", type=_range, default=(1150.0, 1305.0, 2), help="--wizard: D range lo:hi:count, px")
    ap.add_argument("--omega", type=_range, default=(1000.0, 1300.0, 2), help="--wizard: Ω range lo:hi:count, rad/s")
    ap.add_argument("--frame-rate", type=float, default=20.0, help="--wizard: DMD frames per second")
    ap.add_argument("--daq-rate", type=float, default=100_000.0, help="--wizard: DAQ samples per second")
    ap.add_argument("--stop-after", type=int, default=0, help="--wizard: press Stop after this many points (0: none)")
    args = ap.parse_args()
    if args.wizard:
        # the screens the rig file names, before Qt starts
        os.environ["QT_QPA_PLATFORM"] = f"offscreen:configfile={RIGS / 'simulated-screens.json'}"
        bench_wizard(args)
    else:
        os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
        bench_live(args)


def bench_live(args: argparse.Namespace) -> None:
    """The live run (module docstring): one row per run, the worst gap over all runs."""
    from PySide6.QtCore import QSettings
    from PySide6.QtWidgets import QApplication

    from angvel.drivers.daq.sim.child import SimulatedDaqProcess
    from angvel.gui.main_window import MainWindow
    from angvel.gui.responsiveness import measure_run, wait_in_event_loop
    from angvel.instrument.acquire.rig import virtual_bench
    from angvel.instrument.sim.scene import FlowSettings, load_scene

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


def bench_wizard(args: argparse.Namespace) -> None:
    """The wizard's grid on the rig of simulated devices (module docstring): one row per run."""
    from PySide6.QtWidgets import QApplication

    from angvel.gui.responsiveness import GapMeter, wait_in_event_loop
    from angvel.gui.wizard import ValidationWizard
    from angvel.gui.wizard.grid_fields import GridFields, RangeSpec
    from angvel.gui.wizard.screenshots import wait_for
    from angvel.instrument.acquire.rig import load_rig

    app = QApplication.instance() or QApplication([])
    fields = GridFields(1200.0, 0.0, RangeSpec(*args.d), RangeSpec(*args.omega), frame_rate_hz=args.frame_rate,
                        daq_rate_hz=args.daq_rate)
    config = load_rig(RIGS / "simulated-devices.toml")
    config = replace(config, slm=replace(config.slm, settle_s=0.0), analysis=replace(config.analysis, model="none"))
    n_points = args.d[2] * args.omega[2]
    print(f"cores: {os.cpu_count()}; wizard on the Qt-SLM + video-display rig of simulated devices (offscreen "
          f"screens); grid {args.d[2]} D × {args.omega[2]} Ω = {n_points} points at {args.frame_rate:g} frames/s"
          + (f", Stop after {args.stop_after}" if args.stop_after else "") + "; gaps from Start to the run's end\n")
    head = (f"{'run':>3} {'points':>7} {'frames':>6} {'run s':>6} {'p50 ms':>6} {'p99 ms':>6} {'max ms':>6} "
            f"{'>50 ms':>6} {'ticks':>6} {'min R':>6} {'page ms':>7}")
    print(head)
    print("-" * len(head))
    worst, stalls = 0.0, 0
    with tempfile.TemporaryDirectory(prefix="angvel-bench-wizard-") as tmp:
        for i in range(args.runs):
            w = ValidationWizard(rig=replace(config, seed=100 + i), out_dir=Path(tmp) / f"out{i}")
            w.show()
            try:
                setup, grid, preview, run = w.setup_page, w.grid_page, w.preview_page, w.run_page
                setup.connect_devices()
                wait_for(lambda: setup.isComplete() or setup.message.is_error, [setup.completeChanged],
                         "connect the rig")
                if not setup.isComplete():
                    raise SystemExit(f"the rig did not connect: {setup.message.text()}")
                w.next()
                grid.set_fields(fields)
                wait_for(lambda: not grid.checking, [grid.completeChanged], "check the grid")
                if not grid.isComplete():
                    raise SystemExit(f"the grid was refused: {grid.message.text()}")
                w.next()
                wait_for(lambda: preview.preview is not None or preview.message.is_error,
                         [preview.preview_ready, preview.preview_failed], "render the preview")
                meter = GapMeter()
                meter.start()
                t_page = time.monotonic()
                w.next()
                # a user sees the run page before pressing Start: its first layout and paint
                # are measured apart from the run (the "page" column)
                wait_in_event_loop(1.0)
                port = w.state.rig.port
                frames0 = port.frames_shown
                t0 = time.monotonic()
                run.start()
                if args.stop_after:
                    wait_for(lambda: run.progress.value() >= args.stop_after or not run.running,
                             [w.state.device.signals.progress, run.run_finished], "run the first points", 600.0)
                    run.cancel()
                wait_for(lambda: not run.running, [run.run_finished], "finish the grid", 1800.0)
                t1 = time.monotonic()
                meter.stop()
            finally:
                w.shutdown()
                wait_for(lambda: not w.state.device.alive and not w.state.compute.alive,
                         [w.state.device.signals.stopped, w.state.compute.signals.stopped], "close the rig", 60.0)
                w.hide()
                w.deleteLater()
            outcome = w.state.outcome
            g = meter.summary(since=t0)
            page_ms = 1e3 * max((gap for t, gap in meter.gaps if t_page <= t < t0), default=0.0)
            worst, stalls = max(worst, g["max_ms"]), stalls + g["stalls"]
            print(f"{i + 1:>3} {len(outcome.runs):>3} / {outcome.n_planned:<1} {port.frames_shown - frames0:6d} "
                  f"{t1 - t0:6.1f} {g['p50_ms']:6.1f} {g['p99_ms']:6.1f} {g['max_ms']:6.1f} {g['stalls']:6d} "
                  f"{g['ticks']:6d} {min((r.correlation for r in outcome.runs), default=float('nan')):6.4f} {page_ms:7.1f}"
                  + ("" if not outcome.error else f"  failed: {outcome.error}"))
    print(f"\nlargest event-loop gap over {args.runs} runs while the wizard ran its grid: {worst:.1f} ms; "
          f"{stalls} ticks over 50 ms (target: never over 50 ms)")
    del app


if __name__ == "__main__":
    main()
