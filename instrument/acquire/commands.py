"""Argument parsing for ``angvel measure`` and ``angvel daemon``.

``instrument/cli.py`` calls :func:`add_subcommands` with its sub-parsers; each sub-command
sets ``func`` to a function of the parsed arguments that returns the exit status (errors of
the project's own types propagate to ``cli.main``, which prints them and exits with 2).
:func:`main` runs these commands on their own (``python -m angvel.instrument.acquire.commands``).
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path
from typing import Sequence

MEASURE_EPILOG = """\
examples:
  angvel measure --duration 10                      the virtual bench (simulated DAQ), 10 s
  angvel measure --rig rig.toml --record run.h5      a real rig, recorded to run.h5
The live line shows the sample rate achieved, bursts/s, acceptance, the fit queue, bursts
skipped for overload, ring overruns and lost samples. The summary adds rejection reasons,
latency (burst end to result), Ω statistics with a Student-t 95 % CI (with a model) and, on
the virtual bench, the comparison with the simulated flow's truth.
units: time s, rates Hz, Ω rad/s.
"""

DAEMON_EPILOG = """\
Runs until SIGTERM or SIGINT, then stops within 2 s with every file flushed and closed.
Logs JSON lines to stderr; writes the status file (JSON, atomically) every second.
Exit status: 0 after a clean stop, 1 after a fatal error (see the log and the status file).
See docs/daemon.md (and docs/angvel.service for systemd).
"""


def _count(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}")
    return v


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return v


def add_subcommands(subparsers: argparse._SubParsersAction) -> None:
    """Add ``measure``, ``daemon`` and ``recording repair`` to ``subparsers`` (of the ``angvel`` parser)."""
    from angvel.instrument.acquire.model import MODEL_NAMES
    from angvel.instrument.signal.presets import PRESETS

    m = subparsers.add_parser(
        "measure",
        help="run a measurement in the foreground: live rates, a summary at the end",
        epilog=MEASURE_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    src = m.add_mutually_exclusive_group()
    src.add_argument("--bench", choices=["virtual"], default=None,
                     help="the virtual bench: simulated serial DAQ on a pty, paper scene (the default)")
    src.add_argument("--rig", type=Path, default=None, metavar="RIG.toml", help="rig configuration file")
    m.add_argument("--duration", type=_positive, default=10.0, metavar="S", help="how long to measure, s (default 10)")
    m.add_argument("--record", type=Path, default=None, metavar="FILE", help="record the run to this HDF5 file (new)")
    m.add_argument("--preset", choices=list(PRESETS), default=None,
                   help="fitter preset (default: the one --model was trained on, else the rig's)")
    m.add_argument("--model", default=None, metavar="MODEL",
                   help=f"Ω regressor: {', '.join(MODEL_NAMES)} or an .onnx file; 'none' stops after the fit "
                        "(default: the rig's, else 'default')")
    m.add_argument("--seed", type=int, default=0, help="seed of the virtual bench's simulated flow (default 0)")
    m.add_argument("--scene", default=None, metavar="SCENE",
                   help="the virtual bench's scene: built-in name or .toml (default paper); its own [flow] is "
                        "measured when it has one")
    _add_flow_options(m)
    m.add_argument("--include-flagged", action="store_true",
                   help="the flow's Ω over every estimate, flagged ones too (default: unflagged only)")
    m.add_argument("--flow-calibration-transits", type=_count, default=None, metavar="N",
                   help="a flow about one axis: transits of the stated flow simulated through the model per "
                        "calibration point, before and after the run (default 1000; 0: calibrate from the model "
                        "card instead)")
    m.add_argument("--json", type=Path, default=None, metavar="FILE",
                   help="also write the summary as JSON to FILE (with the model's name and SHA-256)")
    m.set_defaults(func=cmd_measure)

    d = subparsers.add_parser(
        "daemon",
        help="run the live path headless until SIGTERM/SIGINT (recording, JSON logs, status file)",
        epilog=DAEMON_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    d.add_argument("--rig", type=Path, default=None, metavar="RIG.toml",
                   help="rig configuration file (default: the virtual bench)")
    d.add_argument("--record-dir", type=Path, default=None, metavar="DIR",
                   help="record into this directory (default: the rig's [recording] directory; none: no recording)")
    d.add_argument("--status-file", type=Path, default=None, metavar="FILE", help="JSON status, rewritten every second")
    d.add_argument("--rotate-mb", type=_positive, default=None, metavar="MB", help="start a new file past this size, MiB")
    d.add_argument("--rotate-minutes", type=_positive, default=None, metavar="MIN",
                   help="start a new file after this many minutes")
    d.add_argument("--preset", choices=list(PRESETS), default=None,
                   help="fitter preset (default: the one --model was trained on, else the rig's)")
    d.add_argument("--model", default=None, metavar="MODEL",
                   help=f"Ω regressor: {', '.join(MODEL_NAMES)} or an .onnx file (default: the rig's)")
    d.add_argument("--seed", type=int, default=0, help="seed of the virtual bench's simulated flow (default 0)")
    d.set_defaults(func=cmd_daemon)

    from angvel.instrument.acquire.repair import add_subcommands as add_recording

    add_recording(subparsers)  # angvel recording repair


#: The flow ``angvel measure`` on the virtual bench measures unless told otherwise.
DEFAULT_BENCH_FLOW = {"kind": "solid-body", "omega": 400.0}


def _add_flow_options(p: argparse.ArgumentParser) -> None:
    from angvel.instrument.sim.flow import FLOW_KINDS

    g = p.add_argument_group("the simulated flow (a simulated DAQ only; module angvel.instrument.sim.flow)")
    g.add_argument("--flow", choices=FLOW_KINDS, default=None,
                   help="flow kind; on the virtual bench the default is solid-body at --flow-omega 400 "
                        "('orbits': independent draws over the scene's training ranges)")
    g.add_argument("--flow-omega", type=_positive, default=None, metavar="RAD_S",
                   help="Ω₀ of solid-body and rankine, Ω at R = D of free-vortex, rad/s (default 400)")
    g.add_argument("--flow-axis-d", type=float, default=None, metavar="PX",
                   help="distance D of the rotation axis from the probe, px (default 500)")
    g.add_argument("--flow-axis-phi", type=float, default=None, metavar="RAD",
                   help="angle φ of the rotation axis from the probe, rad (default π/4)")
    g.add_argument("--flow-axis-d-tolerance", type=float, default=None, metavar="PX",
                   help="how well the experiment knows D: half-width, px (default 0: exactly; the flow's Ω "
                        "scales with D, so this sets the floor of its interval)")
    g.add_argument("--flow-axis-phi-tolerance", type=float, default=None, metavar="RAD",
                   help="how well the experiment knows φ: half-width, rad (default 0: exactly)")
    g.add_argument("--flow-core-radius", type=_positive, default=None, metavar="PX",
                   help="rankine: radius of the solid core, px (default 600)")
    g.add_argument("--turbulence", type=float, default=None, metavar="I",
                   help="relative rms of each particle's Ω (default 0)")
    g.add_argument("--turbulence-time", type=float, default=None, metavar="S",
                   help="correlation time of the fluctuation across successive particles, s (default 0)")


def _flow_table(args: argparse.Namespace, on_virtual_bench: bool) -> dict | None:
    """The ``flow`` option of a simulated DAQ from the command line (None: keep the rig's)."""
    keys = {"flow_omega": "omega", "flow_axis_d": "axis_D", "flow_axis_phi": "axis_phi",
            "flow_axis_d_tolerance": "axis_D_tolerance", "flow_axis_phi_tolerance": "axis_phi_tolerance",
            "flow_core_radius": "core_radius", "turbulence": "turbulence", "turbulence_time": "correlation_s"}
    given = {k: getattr(args, a) for a, k in keys.items() if getattr(args, a, None) is not None}
    kind = getattr(args, "flow", None)
    if kind is None and not given:
        return dict(DEFAULT_BENCH_FLOW) if on_virtual_bench else None
    if kind is None:
        kind = DEFAULT_BENCH_FLOW["kind"]
    table: dict = {"kind": kind, **given}
    if kind != "orbits":
        table.setdefault("omega", DEFAULT_BENCH_FLOW["omega"])
    return table


def _rig(args: argparse.Namespace):
    from angvel.instrument.errors import RigConfigError
    from angvel.instrument.acquire.rig import VIRTUAL_DRIVER, load_rig, virtual_bench

    scene = getattr(args, "scene", None)
    if scene is not None and args.rig is not None:
        raise RigConfigError("--scene is for the virtual bench; a rig file names its scene in [analysis]")
    if args.rig is not None:
        rig = load_rig(args.rig)
    else:
        rig = virtual_bench(seed=args.seed, scene=scene) if scene is not None else virtual_bench(seed=args.seed)
    own_flow = False
    if scene is not None:
        from angvel.instrument.sim.scene import load_scene

        own_flow = not load_scene(scene).flow.velocity.is_orbits
    flow = _flow_table(args, args.rig is None and not own_flow) if hasattr(args, "flow") else None
    if flow is not None:
        if rig.daq.driver != VIRTUAL_DRIVER:
            raise RigConfigError(f"--flow needs a simulated DAQ (driver {VIRTUAL_DRIVER!r}); rig {rig.name!r} "
                                 f"has driver {rig.daq.driver!r}")
        rig = replace(rig, daq=replace(rig.daq, options={**rig.daq.options, "flow": flow}))
    analysis = rig.analysis
    if getattr(args, "preset", None):
        analysis = replace(analysis, preset=args.preset)
    if getattr(args, "model", None):
        from angvel.instrument.acquire.model import check_model_spec, trained_preset_of

        analysis = replace(analysis, model=check_model_spec(args.model))
        trained = trained_preset_of(analysis.model)
        if trained and not getattr(args, "preset", None):
            analysis = replace(analysis, preset=trained)  # the features the model knows
    return replace(rig, analysis=analysis)


def cmd_measure(args: argparse.Namespace) -> int:
    """``angvel measure``: the rig's DAQ from :func:`angvel.drivers.compose.build_rig`; returns
    0, or 1 if the DAQ, processing or recording failed."""
    from angvel.drivers.compose import build_rig
    from angvel.instrument.acquire.measure import run_measure

    from angvel.instrument.regress.flowcal import DEFAULT_TRANSITS, FlowCalibrationSettings

    config = _rig(args)
    n = DEFAULT_TRANSITS if args.flow_calibration_transits is None else args.flow_calibration_transits
    calibration = FlowCalibrationSettings.for_user(n) if n else None
    with build_rig(config) as rig:
        summary = run_measure(config, args.duration, driver=rig.daq, record=args.record,
                              include_flagged=args.include_flagged, flow_calibration=calibration)
    if getattr(args, "json", None) is not None:
        import json

        args.json.write_text(json.dumps(summary.to_json(), indent=2) + "\n")
    return summary.exit_status


def cmd_daemon(args: argparse.Namespace) -> int:
    """``angvel daemon``: the rig's DAQ from :func:`angvel.drivers.compose.build_rig`; returns 0
    after a clean stop, 1 after a fatal error."""
    from angvel.drivers.compose import build_rig
    from angvel.instrument.acquire.daemon import run_daemon, with_overrides

    config = with_overrides(_rig(args), rotate_mb=args.rotate_mb, rotate_minutes=args.rotate_minutes)
    with build_rig(config) as rig:
        return run_daemon(config, driver=rig.daq, record_dir=args.record_dir, status_file=args.status_file)


def analyze_recording_file(args: argparse.Namespace, path: str, out: Path, pool=None, desc: str = "analyze") -> list[str]:
    """``angvel analyze RECORDING.h5``: re-analyze the recording ``path`` with the live path's
    code and any preset, scene or model (``args``), the fits on ``pool`` (an open
    :class:`~angvel.instrument.scheduler.WorkPool`; None: in this process); writes one JSON
    line per burst to ``out`` — the same whatever the pool — and returns the summary lines
    (bursts, then Ω with a model); a progress bar named ``desc`` unless ``args.quiet``.
    Raises RecordingFormatError, ParameterError, ModelError or ModelMismatchError (the caller
    turns them into exit status 2)."""
    import json

    from angvel.instrument.acquire.model import check_model_spec, load_predictor
    from angvel.instrument.acquire.offline import analysis_plan, analyze_recording_on
    from angvel.instrument.acquire.recording import open_recording
    from angvel.instrument.cli import omega_summary, progress_bar
    from angvel.instrument.signal.features import FeatureSchema
    from angvel.instrument.signal.presets import FitPreset
    from angvel.instrument.sim.scene import load_scene

    predictor = load_predictor(check_model_spec(args.model))
    with open_recording(path) as rec:
        cfg = rec.config
        recorded_preset = FitPreset(**cfg["preset"]).name
        preset = args.preset
        trained = getattr(predictor, "trained_preset", None)
        if preset is None and trained and trained != recorded_preset:
            preset = trained  # the model only knows features of the preset it was trained on
        chosen = preset or recorded_preset
        if trained and chosen != trained:
            from angvel.instrument.regress.errors import ModelMismatchError

            raise ModelMismatchError(
                f"model {predictor.name!r} was trained on features of fitter preset {trained!r}; "
                f"--preset {chosen} gives features it has never seen (use --preset {trained}, "
                "or a model trained on that preset)"
            )
        if predictor is not None:
            scene = load_scene(args.scene) if args.scene else None
            if scene is None and cfg["scene"].get("parameters"):
                from angvel.instrument.sim.scene import scene_from_dict

                scene = scene_from_dict(cfg["scene"]["parameters"])  # the scene the run recorded
            if scene is not None:
                verdict = predictor.check_scene(scene.with_fs(rec.fs).content_hash(), scene.name, scene.with_fs(rec.fs))
                if verdict is not None and not verdict.inside:
                    print(f"warning: the recording's scene is outside model {predictor.name}'s envelope "
                          f"({'; '.join(verdict.outside)}): every estimate is flagged", file=sys.stderr)
            else:
                predictor.check_scene(cfg["scene"]["hash"], cfg["scene"]["name"])
        plan = analysis_plan(rec, preset, args.scene, seed=args.seed, predictor=predictor)
        n = accepted = 0
        reasons: dict[str, int] = {}
        omegas: list[float] = []
        flagged = 0
        schema_id = FeatureSchema.from_id(predictor.schema_id).id if predictor is not None else cfg["schema"]["id"]
        ident = predictor.identity if predictor is not None else {}
        bar = progress_bar(len(rec.signal), args.quiet, desc)
        try:
            with open(out, "w") as fh:
                for r in analyze_recording_on(rec, plan, pool, predictor=predictor, progress=bar.update if bar else None):
                    rec_json = r.to_json(rec.fs)
                    rec_json["schema"] = schema_id
                    rec_json["model"], rec_json["model_sha256"] = ident.get("name"), ident.get("sha256")
                    fh.write(json.dumps(rec_json) + "\n")
                    n += 1
                    if r.accepted:
                        accepted += 1
                    else:
                        reasons[r.reason] = reasons.get(r.reason, 0) + 1
                    if r.has_omega:
                        if r.flags:
                            flagged += 1
                        else:
                            omegas.append(float(r.omega))  # type: ignore[arg-type]
        finally:
            if bar is not None:
                bar.close()
        dur = len(rec.signal) / rec.fs
    rejected = ", ".join(f"{k}: {v}" for k, v in sorted(reasons.items())) or "none"
    pct = 100 * accepted / n if n else 0.0
    lines = [f"{n} bursts in {dur:.4g} s of recorded signal; {accepted} accepted ({pct:.1f} %), preset "
             f"{chosen}; rejected: {rejected}; wrote {out}"]
    if predictor is not None:
        lines.append(omega_summary(omegas, predictor.name, flagged))
    return lines


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``measure`` or ``daemon`` without the rest of the ``angvel`` command (same exit
    statuses: 2 for an error of the project's types)."""
    parser = argparse.ArgumentParser(prog="angvel", description="angvel live commands")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    add_subcommands(sub)
    from angvel.instrument.cli import run_command

    return run_command(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())


def free_running_daq(scene: str, seed: int = 1):
    """A context manager: a simulated serial DAQ in a child process streaming ``scene``'s flow as
    fast as the host reads (4096-sample frames; the fast device model above 250 kS/s), yielding a
    function that makes a fresh serial driver on its port — the device of a live-rate sweep
    (:mod:`angvel.instrument.acquire.livesweep`). Raises DaqError if the device does not start."""
    import contextlib

    from angvel.drivers.daq.serial_driver import SerialDaqDriver
    from angvel.drivers.daq.sim.child import SimulatedDaqProcess
    from angvel.drivers.daq.sim.core import sim_model_for_rate
    from angvel.instrument.acquire.livesweep import SWEEP_FRAME
    from angvel.instrument.sim.scene import load_scene

    @contextlib.contextmanager
    def device():
        sc = load_scene(scene)
        with SimulatedDaqProcess(sc, seed, paced=False, frame_samples=SWEEP_FRAME,
                                 daq_model=sim_model_for_rate(sc.fs)) as dev:
            yield lambda: SerialDaqDriver(dev.port)

    return device()


def live_sweeper(scene: str, trial_s: float, say=None):
    """The ``sweep(spec, preset)`` of ``angvel tradeoff --live``
    (:func:`angvel.instrument.regress.tradeoff.live_rates`): a live-rate sweep of model ``spec``
    with ``preset`` on ``scene``'s flow, on a free-running simulated DAQ and a fit pool of two
    processes made for it; returns (the highest sustained rate in S/s or None, the first rate
    tried)."""
    from angvel.instrument.acquire.livesweep import sweep_live_rate
    from angvel.instrument.acquire.worker import make_fit_pool

    def sweep(spec: str, preset: str) -> tuple[float | None, float]:
        pool = make_fit_pool(2)
        try:
            with free_running_daq(scene) as make_driver:
                best, trials = sweep_live_rate(
                    scene, spec, preset, pool, make_driver, trial_s=trial_s,
                    on_trial=None if say is None else (lambda t: say(
                        f"  {t.target_hz / 1e3:.0f} kS/s: reached {t.achieved_hz / 1e3:.0f} kS/s, "
                        f"{'sustained' if t.sustained else 'NOT sustained'}")))
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        return (None if best is None else float(best.achieved_hz)), float(trials[0].target_hz or 0.0)

    return sweep
