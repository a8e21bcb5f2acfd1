"""The ``angvel`` command.

Subcommands are thin: they parse, validate, call the library and print a summary. Every
error the library raises on bad input (an :class:`AngvelError`) ends the command with a
one-line message and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

from angvel.instrument import __version__
from angvel.instrument.errors import AngvelError, ParameterError

#: File suffixes ``angvel analyze`` reads as HDF5 recordings (others: .npy signals).
RECORDING_SUFFIXES = (".h5", ".hdf5")

UNITS_HELP = """\
units and conventions:
  lengths      px of the simulation (DMD) grid; the paper's pitch is 7.637 µm/px
  angles       rad, counter-clockwise from +x (x right, y up, origin on the beam axis)
  Ω (omega)    rad/s; positive = counter-clockwise orbit
  time         s; sample rates in Hz
  signals      V at the detector output; the simulator's collected power is in
               px² × relative intensity (beam peak = 1), scaled by the scene's detector gain
"""


from angvel.instrument.checks import finite_float_arg  # noqa: E402

_float = finite_float_arg


def _sparkline(values: np.ndarray, width: int = 64) -> str:
    """A one-line picture of a burst for the terminal."""
    if values.size == 0:
        return ""
    bars = " ▁▂▃▄▅▆▇█"
    edges = np.linspace(0, values.size, min(width, values.size) + 1).astype(int)
    cols = np.array([values[a:b].max() for a, b in zip(edges[:-1], edges[1:])])
    lo, hi = float(values.min()), float(values.max())
    if hi <= lo:
        return bars[1] * cols.size
    idx = np.clip(((cols - lo) / (hi - lo) * (len(bars) - 1)).round().astype(int), 0, len(bars) - 1)
    return "".join(bars[i] for i in idx)


def _rng(seed: int | None) -> np.random.Generator:
    return np.random.default_rng(seed)


def _scene_with_overrides(args: argparse.Namespace):
    from angvel.instrument.sim.scene import load_scene

    scene = load_scene(args.scene)
    if getattr(args, "fs", None) is not None:
        scene = scene.with_fs(args.fs)
    if getattr(args, "noise_std", None) is not None:
        if args.noise_std < 0:
            raise ParameterError(f"--noise-std must be >= 0, got {args.noise_std}")
        scene = scene.with_detector(noise_std=args.noise_std)
    if getattr(args, "pixel_snap", False):
        from dataclasses import replace

        scene = replace(scene, pixel_snap=True)
    return scene


def cmd_simulate_burst(args: argparse.Namespace) -> int:
    from angvel.instrument.sim.simulator import Simulator
    from angvel.instrument.sim.trajectory import ArcTrajectory

    scene = _scene_with_overrides(args)
    trajectory = ArcTrajectory(R=args.R, D=args.D, phi=args.phi, omega=args.omega)
    transit = Simulator(scene).transit(trajectory, rng=_rng(args.seed))
    out = Path(args.out)
    np.save(out, transit.signal.astype(np.float64))
    noise = scene.detector.noise_std
    print(f"scene {scene.name}: {scene.beam.describe()}, r = {scene.particle.radius:g} px, fs = {scene.fs:g} Hz")
    print(
        f"orbit R = {args.R:g} px, centre (D, φ) = ({args.D:g} px, {args.phi:g} rad), "
        f"Ω = {args.omega:g} rad/s ({'ccw' if args.omega > 0 else 'cw'}), speed {trajectory.speed:.4g} px/s"
    )
    full = " (orbit never leaves the grid: one revolution)" if transit.grid_pass.full_orbit else ""
    print(
        f"transit: {transit.n_samples} samples, {transit.duration * 1e3:.4g} ms on the grid{full}; "
        f"peak collected power {transit.peak:.4g} px²"
        + (f", peak SNR {transit.peak * scene.detector.gain / noise:.3g} (noise std {noise:g} V)" if noise > 0 else ", noise-free")
    )
    if transit.empty:
        print(f"warning: {transit.reason}")
    print(f"  {_sparkline(transit.signal)}")
    print(f"wrote {out} (float64, {transit.n_samples} samples, V)")
    return 0


def cmd_simulate_stream(args: argparse.Namespace) -> int:
    from angvel.instrument.sim.stream import FlowStream, write_truth_csv

    if args.n_bursts < 0:
        raise ParameterError(f"--n-bursts must be >= 0, got {args.n_bursts}")
    scene = _scene_with_overrides(args)
    stream = FlowStream(scene, _rng(args.seed), n_transits=args.n_bursts, rate_hz=args.rate)
    signal = stream.read_to_end()
    out = Path(args.out)
    stem = out.name[:-4] if out.name.endswith(".npy") else out.name
    truth_path = out.with_name(stem + ".truth.csv")
    meta_path = out.with_name(stem + ".json")
    np.save(out, signal)
    write_truth_csv(stream.truth, truth_path)
    meta = {
        "angvel_version": __version__,
        "scene": scene.name,
        "scene_hash": scene.content_hash(),
        "scene_parameters": scene.to_dict(),
        "fs_hz": scene.fs,
        "seed": args.seed,
        "n_transits": len(stream.truth),
        "n_samples": int(signal.size),
        "rate_hz": stream.rate_hz,
        "mean_transit_s": stream.mean_transit_s,
        "min_gap_s": stream.min_gap_s,
        "units": "V",
        "truth_file": truth_path.name,
    }
    meta_path.write_text(json.dumps(meta, indent=2) + "\n")
    dur = signal.size / scene.fs
    print(
        f"stream: {len(stream.truth)} transits in {signal.size} samples ({dur:.4g} s at {scene.fs:g} Hz), "
        f"mean transit {stream.mean_transit_s * 1e3:.3g} ms, min gap {stream.min_gap_s * 1e3:.3g} ms"
    )
    print(f"wrote {out}, {truth_path}, {meta_path}")
    return 0


def _load_signal(path: str) -> np.ndarray:
    """The samples of a .npy signal file, memory-mapped (read block by block, never all held).
    Raises ParameterError naming the file if it is missing, not .npy or unreadable."""
    p = Path(path)
    if not p.exists():
        raise ParameterError(f"input {path!r} does not exist")
    if p.suffix != ".npy":
        raise ParameterError(f"input {path!r}: expected a .npy signal or an .h5 recording")
    try:
        return np.load(p, mmap_mode="r", allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise ParameterError(f"input {path!r} could not be read as .npy: {exc}") from exc


def _sidecar_fs(path: str) -> float | None:
    p = Path(path)
    meta = p.with_name(p.name[:-4] + ".json") if p.name.endswith(".npy") else None
    if meta is not None and meta.exists():
        try:
            return float(json.loads(meta.read_text())["fs_hz"])
        except (KeyError, ValueError, TypeError, json.JSONDecodeError):
            return None
    return None


#: A progress bar is shown (unless --quiet) for an input of at least this many samples (10 s at
#: 100 kS/s); a shorter one is analyzed in about a second.
PROGRESS_MIN_SAMPLES = 1_000_000


def progress_bar(total: int, quiet: bool, desc: str = "analyze"):
    """A tqdm bar over ``total`` samples on stderr, or None when ``quiet`` or the input is shorter
    than :data:`PROGRESS_MIN_SAMPLES`; ``bar.update(n)`` counts n more samples analyzed."""
    if quiet or total < PROGRESS_MIN_SAMPLES:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="S", unit_scale=True, desc=desc, file=sys.stderr)


def _analyze_outputs(args: argparse.Namespace) -> list[tuple[str, Path]]:
    """(input, output file) of every input of ``angvel analyze``: ``--out`` for a single input,
    else ``--out-dir DIR`` with ``DIR/<input's stem>.jsonl``. Raises ParameterError for a
    missing or doubled choice, ``--out`` with several inputs, an input that is missing, not a
    .npy signal or an .h5 recording, a signal without a sample rate (``--fs`` or a sidecar),
    ``--fs`` with a recording, or two inputs that would write the same output file."""
    inputs = list(args.inputs)
    if args.out is not None and args.out_dir is not None:
        raise ParameterError(f"give --out {args.out!r} or --out-dir {args.out_dir!r}, not both")
    if args.out is None and args.out_dir is None:
        raise ParameterError("give --out FILE.jsonl (one input) or --out-dir DIR (one DIR/<input>.jsonl per input)")
    for name in inputs:
        if Path(name).suffix not in (".npy", *RECORDING_SUFFIXES):
            raise ParameterError(f"input {name!r}: expected a .npy signal or an .h5 recording")
        if not Path(name).exists():
            raise ParameterError(f"input {name!r} does not exist")
        if args.fs is not None and Path(name).suffix in RECORDING_SUFFIXES:
            raise ParameterError(f"--fs does not apply to the recording {name!r} (it records its rate)")
        if args.fs is None and Path(name).suffix == ".npy" and _sidecar_fs(name) is None:
            raise ParameterError(f"--fs is required for {name!r} (no sidecar .json with fs_hz)")
    if args.out is not None:
        if len(inputs) > 1:
            raise ParameterError(f"--out {args.out!r} names one output, but {len(inputs)} inputs were given: use --out-dir DIR")
        return [(inputs[0], Path(args.out))]
    out_dir = Path(args.out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ParameterError(f"--out-dir {args.out_dir!r} is not a directory")
    outputs: dict[Path, str] = {}
    for name in inputs:
        out = out_dir / (Path(name).stem + ".jsonl")
        if out in outputs:
            raise ParameterError(f"inputs {outputs[out]!r} and {name!r} would both write {str(out)!r}")
        outputs[out] = name
    out_dir.mkdir(parents=True, exist_ok=True)
    return [(name, out) for out, name in outputs.items()]


def _analyze_scheduler(args: argparse.Namespace):
    """(scheduler spec, workers) of ``angvel analyze``: ``--scheduler`` parsed, ``--workers``
    (default 1 with ``processes``: everything in this process; None — all cores — with
    ``local``). Raises SchedulerError (a ParameterError) naming a bad ``--scheduler`` or
    ``--workers`` value."""
    from angvel.instrument.scheduler import SchedulerError, parse_scheduler

    spec = parse_scheduler(args.scheduler)
    workers = args.workers
    if workers is not None and workers < 1:
        raise SchedulerError(f"--workers must be >= 1, got {workers}")
    if workers is None and spec.kind == "processes":
        workers = 1
    return spec, workers


def _analyze_pool(args: argparse.Namespace):
    """The work pool of ``angvel analyze``: :func:`angvel.instrument.scheduler.open_pool` (a
    context manager) on :func:`_analyze_scheduler`'s choice. Raises SchedulerError for a bad
    value, a missing ``dist`` extra, ``--workers`` with an address or an address that does
    not answer."""
    from angvel.instrument.scheduler import open_pool

    return open_pool(*_analyze_scheduler(args))


def cmd_analyze(args: argparse.Namespace) -> int:
    """``angvel analyze INPUT... (--out FILE | --out-dir DIR)``: detect, fit and parameterize
    (and with a model, estimate Ω for) every burst of each input — a .npy signal or an .h5
    recording — with the fits on ``--workers`` / ``--scheduler``'s pool; the output of each
    input is the same, byte for byte, whatever the pool (:mod:`angvel.instrument.signal.batch`). Prints a
    summary per input (one line each with ``--out-dir``). Returns 0. Raises ParameterError
    (SchedulerError, RecordingFormatError, ModelError, ModelMismatchError) for bad arguments
    or inputs; ``cli.main`` turns them into exit status 2."""
    _analyze_scheduler(args)  # every argument is checked before anything is written or started
    jobs = _analyze_outputs(args)
    many = args.out_dir is not None
    settings_cache: dict = {}
    with _analyze_pool(args) as pool:
        for name, out in jobs:
            desc = Path(name).name if many else "analyze"
            if Path(name).suffix in RECORDING_SUFFIXES:
                from angvel.instrument.acquire.commands import analyze_recording_file

                lines = analyze_recording_file(args, name, out, pool, desc)
            else:
                lines = _analyze_signal_file(args, name, out, pool, desc, settings_cache)
            if many:
                print(f"{name}: " + "; ".join(lines), flush=True)
            else:
                for line in lines:
                    print(line)
    return 0


def _analyze_signal_file(args: argparse.Namespace, name: str, out: Path, pool, desc: str,
                         settings_cache: dict) -> list[str]:
    """Analyze the .npy signal ``name`` into ``out`` (one JSON line per burst) with the fits on
    ``pool``; returns the summary lines (bursts, then Ω with a model). settings_cache: detector
    settings already derived in this command, by (scene hash, fs, tail seed)."""
    from angvel.instrument.signal.analysis import AnalysisSummary, analyze_signal, check_signal
    from angvel.instrument.signal.detector import DetectorSettings
    from angvel.instrument.signal.features import FeatureSchema
    from angvel.instrument.signal.presets import get_preset
    from angvel.instrument.sim.scene import load_scene

    signal = _load_signal(name)
    fs = args.fs if args.fs is not None else _sidecar_fs(name)
    if fs is None:
        raise ParameterError(f"--fs is required for {name!r} (no sidecar .json with fs_hz)")
    signal, fs = check_signal(signal, fs)
    preset = get_preset(args.preset or "balanced")
    scene = load_scene(args.scene or "paper")
    key = (scene.content_hash(), fs, args.seed or 0)
    if key not in settings_cache:
        settings_cache[key] = DetectorSettings.for_scene(scene, fs=fs, tail_seed=args.seed or 0)
    settings = settings_cache[key]
    from angvel.instrument.regress.runtime import resolve_model

    model = resolve_model(args.model)
    ident = model.identity if model is not None else {}  # every record names the model and its hash
    version = FeatureSchema.from_id(model.card["schema"]).version if model is not None else 1
    schema = FeatureSchema(slots=scene.fit_slots, version=version)
    judge = None
    stated = None  # the run conditions --scene states, for a model told them
    if model is not None:
        from angvel.instrument.regress.conditions import declared_conditions
        from angvel.instrument.regress.runcheck import RunJudge

        stated = declared_conditions(scene) if model.conditions is not None else None

        judge = RunJudge(model, scene.with_fs(fs), schema.names)  # fixed parts (probe, rate) must match
        if model.card["schema"] != schema.id:
            model.check_compatible(schema.id, scene.with_fs(fs).content_hash(), scene.name)  # names the schema
        if judge.scene_warning():
            print(f"warning: model {model.name}: {judge.scene_warning()}", file=sys.stderr)
        trained = model.card.get("dataset", {}).get("spec", {}).get("preset")
        if args.preset is None:
            preset = get_preset(trained or "balanced")
        elif trained and trained != preset.name:
            from angvel.instrument.regress.errors import ModelMismatchError

            raise ModelMismatchError(
                f"model {model.name!r} was trained on features of fitter preset {trained!r}; "
                f"--preset {preset.name} gives features it has never seen (use --preset {trained}, "
                "or a model trained on that preset)"
            )
    summary = AnalysisSummary()
    omegas: list[float] = []
    # records wait here until the run check has judged the run's first bursts, so that a run
    # unlike the model's scene has every estimate flagged, the first ones included
    held: list[tuple[dict, object]] = []
    bar = progress_bar(signal.size, args.quiet, desc)

    def flush(batch: list, fh, final: bool = False) -> None:
        accepted = [r for r in batch if r.accepted]
        estimates = {}
        if model is not None and accepted:
            sets = [np.vstack([r.features, *r.reparam_features]) for r in accepted]
            n = [r.burst.core_stop - r.burst.core_start for r in accepted]
            estimates = dict(zip(map(id, accepted), model.estimate(sets, n, state=stated)))
        for r in batch:
            rec = r.to_json(fs)
            rec["schema"] = schema.id
            rec["model"], rec["model_sha256"] = ident.get("name"), ident.get("sha256")
            e = estimates.get(id(r))
            if judge is not None and e is not None:
                e, warning = judge.judge(r, e)
                if warning:
                    print(f"warning: model {model.name}: {warning}", file=sys.stderr)
            if model is not None:
                rec.update(e.to_json() if e else {"omega": None, "omega_std": None, "R": None, "flags": []})
            held.append((rec, e))
        if judge is None or judge.check.seen >= judge.check.min_bursts or final:
            release(fh)
        summary.add(batch)
        batch.clear()

    def release(fh) -> None:
        from angvel.instrument.regress.runtime import FLAG_RUN

        for rec, e in held:
            if e is not None and judge is not None and judge.warned and FLAG_RUN not in rec["flags"]:
                rec["flags"] = [*rec["flags"], FLAG_RUN]
            if e is not None and not rec["flags"]:
                omegas.append(e.omega)
            fh.write(json.dumps(rec) + "\n")
        held.clear()

    try:
        with open(out, "w") as fh:
            batch: list = []
            for res in analyze_signal(signal, settings, schema, preset, progress=bar.update if bar else None, pool=pool):
                batch.append(res)
                if len(batch) >= 256:
                    flush(batch, fh)
            flush(batch, fh, final=True)
    finally:
        if bar is not None:
            bar.close()
    rejected = ", ".join(f"{k}: {v}" for k, v in sorted((summary.reasons or {}).items())) or "none"
    lines = [
        f"{summary.n_bursts} bursts in {signal.size / fs:.4g} s of signal; {summary.n_accepted} accepted "
        f"({100 * summary.acceptance:.1f} %), preset {preset.name}; rejected: {rejected}; wrote {out}"
    ]
    if model is not None:
        lines.append(omega_summary(omegas, model.name))
    return lines


def omega_summary(omegas: list[float], name: str, flagged: int | None = None) -> str:
    """Mean Ω with its 95 % Student-t confidence interval (paper Sec. 5) over the unflagged
    estimates ``omegas`` (rad/s) of model ``name``; ``flagged``: how many were left out."""
    from angvel.instrument.acquire.measure import student_t_interval

    left = f" ({flagged} flagged)" if flagged is not None else ""
    ci = student_t_interval(np.asarray(omegas, dtype=np.float64)) if omegas else None
    if ci is None:
        return f"model {name}: no unflagged Ω estimate{left}"
    if ci.low is None:
        return f"model {name}: 1 unflagged estimate, Ω = {ci.mean:.1f} rad/s{left}"
    return (f"model {name}: {ci.n} unflagged estimates{left}, mean Ω = {ci.mean:.1f} rad/s, "
            f"{100 * ci.confidence:.0f} % Student-t CI [{ci.low:.1f}, {ci.high:.1f}], spread {ci.std:.1f} rad/s")


#: Entry-point group of packages that add sub-commands (the GUI: ``angvel.gui.commands``), so that
#: ``instrument`` never imports them (DESIGN.md: dependencies point one way).
COMMAND_PLUGINS = "angvel.commands"


def add_plugin_commands(subparsers: argparse._SubParsersAction) -> None:
    """Add the sub-commands of every installed ``angvel.commands`` entry point (a function
    of the sub-parsers). A plugin that fails to load is left out with a warning on stderr."""
    from importlib.metadata import entry_points

    for ep in entry_points(group=COMMAND_PLUGINS):
        try:
            ep.load()(subparsers)
        except Exception as exc:  # a broken plugin must not take the core commands down
            print(f"angvel: warning: command plugin {ep.name!r} ({ep.value}) failed to load: {exc}", file=sys.stderr)


def cmd_scene_list(args: argparse.Namespace) -> int:
    from angvel.instrument.sim.scene import builtin_scene_names, load_scene

    for name in builtin_scene_names():
        print(f"{name:12s} {load_scene(name).description}")
    return 0


def cmd_scene_show(args: argparse.Namespace) -> int:
    from angvel.instrument.sim.scene import load_scene

    scene = load_scene(args.scene)
    print(json.dumps(scene.to_dict(), indent=2))
    print(f"content hash: {scene.content_hash()}")
    return 0


def cmd_scene_from_image(args: argparse.Namespace) -> int:
    from angvel.instrument.sim.from_image import analyze_beam_image, load_beam_image, scene_from_image
    from angvel.instrument.sim.scene import load_scene

    image = load_beam_image(args.image)
    dark = load_beam_image(args.dark) if args.dark else None
    grid_pitch = load_scene(args.template).grid.pixel_pitch_um
    report = analyze_beam_image(
        image, args.camera_pitch_um, dark=dark, magnification=args.magnification,
        grid_pitch_um=grid_pitch, expected_l=args.l,
    )
    print(report.summary())
    out = scene_from_image(report, args.out, template=args.template)
    print(f"wrote {out} and {out.with_name(out.stem + '.beam.npy')}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``angvel`` command."""
    parser = argparse.ArgumentParser(
        prog="angvel",
        description="Angular velocimetry with structured light: simulate, detect, fit and estimate Ω.",
        epilog=UNITS_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"angvel {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    sim = sub.add_parser(
        "simulate", help="simulate bursts and streams (paper Sec. 2)", epilog=UNITS_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    simsub = sim.add_subparsers(dest="what", metavar="WHAT", required=True)

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--scene", default="paper", help="built-in scene name or scene .toml file (default: paper)")
        p.add_argument("--noise-std", type=_float, default=None, metavar="V",
                       help="white-noise std at the detector, V (default: the scene's)")
        p.add_argument("--fs", type=_float, default=None, metavar="HZ", help="sample rate, Hz (default: the scene's)")
        p.add_argument("--seed", type=int, default=None, help="seed of the random generator (noise, orbits)")
        p.add_argument("--pixel-snap", action="store_true",
                       help="round the particle centre to whole pixels, as a DMD video does")

    burst = simsub.add_parser(
        "burst", help="one transit on a circular orbit", epilog=UNITS_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    common(burst)
    burst.add_argument("--R", type=_float, required=True, metavar="PX", help="orbit radius, px")
    burst.add_argument("--D", type=_float, required=True, metavar="PX", help="orbit centre distance from the beam axis, px")
    burst.add_argument("--phi", type=_float, required=True, metavar="RAD", help="orbit centre angle, rad")
    burst.add_argument("--omega", type=_float, required=True, metavar="RAD/S",
                       help="angular velocity, rad/s (> 0 counter-clockwise)")
    burst.add_argument("--out", required=True, help="output .npy (float64 samples, V)")
    burst.set_defaults(func=cmd_simulate_burst)

    stream = simsub.add_parser(
        "stream", help="a continuous signal with a flow of particles, and its truth table",
        epilog=UNITS_HELP + "\noutputs: OUT (.npy signal, V), OUT.truth.csv (one row per transit; "
        "see docs/formats.md), OUT.json (metadata)\n",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    common(stream)
    stream.add_argument("--n-bursts", type=int, required=True, help="number of transits")
    stream.add_argument("--rate", type=_float, default=None, metavar="HZ",
                        help="mean particle arrival rate, 1/s (default: the scene's flow.rate_hz)")
    stream.add_argument("--out", required=True, help="output .npy")
    stream.set_defaults(func=cmd_simulate_stream)

    from angvel.instrument.signal.presets import PRESETS, describe_presets

    analyze = sub.add_parser(
        "analyze", help="detect, fit and parameterize the bursts of a recorded signal (paper Sec. 4.1)",
        epilog=UNITS_HELP + "\nfitter presets (speed vs accuracy):\n" + describe_presets() + "\n"
        "\noutput: one JSON line per detected burst: start/stop (sample indices, tails included), "
        "core_start/core_stop,\n  accepted, reason, n_gaussians, r2, fit parameters (V, s), features "
        "(schema angvel.features.v1)\n",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    analyze.add_argument("inputs", nargs="+", metavar="INPUT",
                         help="1-D .npy signal (V), or an .h5 recording of `angvel measure`/`daemon`; several with --out-dir")
    analyze.add_argument("--fs", type=_float, default=None, metavar="HZ",
                         help="sample rate, Hz (default: fs_hz of a sidecar INPUT.json, as `simulate stream` writes)")
    analyze.add_argument("--preset", default=None, choices=list(PRESETS),
                         help="fitter preset (default: the model's training preset; balanced with --model none)")
    analyze.add_argument("--scene", default=None,
                         help="scene the detector is tuned to (default: paper; for a recording, its recorded settings)")
    analyze.add_argument("--model", default="default",
                         help="Ω regressor: default | paper-ideal | paper-mlp | FILE.onnx | none (stop after the fit)")
    analyze.add_argument("--seed", type=int, default=None,
                         help="seed of the random tails (default 0; for a recording, the recorded one)")
    analyze.add_argument("--workers", type=int, default=None, metavar="N",
                         help="processes that fit the bursts (N >= 1; default 1 with --scheduler processes: all "
                              "in this process; all cores with local); the same bursts, order and results for every N")
    analyze.add_argument("--scheduler", default="processes", metavar="SCHEDULER",
                         help="where the fits run: processes (local worker processes, default) | local (a Dask "
                              "LocalCluster) | tcp://host:port (a Dask scheduler); Dask needs the 'dist' extra")
    analyze.add_argument("--quiet", action="store_true", help="no progress bar")
    out_group = analyze.add_mutually_exclusive_group()
    out_group.add_argument("--out", default=None, metavar="FILE", help="output .jsonl of a single INPUT")
    out_group.add_argument("--out-dir", default=None, metavar="DIR",
                           help="write DIR/<input stem>.jsonl for every INPUT (created if missing) and print one "
                                "summary line per input")
    analyze.set_defaults(func=cmd_analyze)

    from angvel.instrument.acquire.commands import add_subcommands as add_acquire
    from angvel.instrument.design.commands import add_subcommands as add_design
    from angvel.instrument.regress.commands import add_subcommands as add_regress
    from angvel.instrument.regress.commands import add_tradeoff_subcommand as add_tradeoff
    from angvel.instrument.validate.commands import add_subcommands as add_validate

    add_acquire(sub)
    add_regress(sub, _float)
    add_tradeoff(sub)
    add_design(sub)
    add_validate(sub)
    add_plugin_commands(sub)

    scene = sub.add_parser("scene", help="list or show scenes")
    scenesub = scene.add_subparsers(dest="what", metavar="WHAT", required=True)
    sl = scenesub.add_parser("list", help="list the built-in scenes")
    sl.set_defaults(func=cmd_scene_list)
    ss = scenesub.add_parser("show", help="print a scene's parameters and hash")
    ss.add_argument("scene", help="built-in scene name or .toml file")
    ss.set_defaults(func=cmd_scene_show)
    fi = scenesub.add_parser(
        "from-image", help="a scene from a camera image of the probe beam (the beam the lab really has)",
        description="Analyse a camera image of the petal probe (dark frame and background subtracted, centre, "
        "scale and orientation found, l detected from the petals and checked, the image judged usable) and write "
        "a scene: the template scene with this beam. See docs/simulator.md.",
    )
    fi.add_argument("image", help="camera image: .npy array or PNG/TIFF")
    fi.add_argument("--camera-pitch-um", type=_float, required=True, help="camera pixel pitch, µm")
    fi.add_argument("--magnification", type=_float, default=1.0, help="of the imaging onto the camera (default 1)")
    fi.add_argument("--dark", default=None, help="dark frame (same shape), subtracted first")
    fi.add_argument("--template", default="paper", help="scene whose particle, sampling, detector and ranges are kept")
    fi.add_argument("--l", type=int, default=None, help="the l the beam should have (a different one is an error)")
    fi.add_argument("--out", required=True, help="scene file to write (.toml); the beam image goes beside it")
    fi.set_defaults(func=cmd_scene_from_image)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``angvel`` console script; returns the exit status."""
    return run_command(build_parser().parse_args(argv))


def run_command(args: argparse.Namespace) -> int:
    """Run a parsed subcommand; an error of the project's types (or an OSError) becomes a
    one-line message on stderr and exit status 2."""
    try:
        return int(args.func(args))
    except (AngvelError, OSError) as exc:
        print(f"angvel: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
