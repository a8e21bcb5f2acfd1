"""``angvel validate`` and ``angvel hologram``: argparse wiring (instrument/cli.py calls
:func:`add_subcommands`).

    angvel validate [--bench virtual | --rig RIG.toml] --grid paper --out DIR
    angvel hologram --l 4 --w0 1000 --slm SDE1024 --out holo.png

``validate`` exits 0 when the mean correlation reaches the threshold, 1 when it does not
(report.json and figure.png are written either way), 2 on bad input.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from angvel.instrument.checks import finite_float_arg  # noqa: E402

_float = finite_float_arg


def cmd_validate(args: argparse.Namespace) -> int:
    """Run the validation on the virtual bench or a rig file (its devices from
    :func:`angvel.drivers.compose.build_rig`); write the report."""
    from angvel.drivers.compose import build_rig
    from angvel.instrument.acquire.rig import virtual_bench
    from angvel.instrument.errors import ParameterError
    from angvel.instrument.sim.scene import load_scene
    from angvel.instrument.validate.grid import parse_grid
    from angvel.instrument.validate.report import write_report
    from angvel.instrument.validate.rig import (
        AcquisitionSettings,
        check_validation_rig,
        default_frame_rate_hz,
        load_rig,
        validation_range_v,
    )
    from angvel.instrument.validate.run import (
        HologramDesign,
        ValidationSettings,
        plan_runs,
        run_validation,
    )
    from angvel.drivers.dmd.video import hold_video

    bench_options = {"--imperfections": args.imperfections, "--seed": args.seed, "--paced": args.paced or None}
    if args.rig is not None:
        given = [k for k, v in bench_options.items() if v is not None]
        if given:
            raise ParameterError(f"{given[0]} sets up the virtual bench without --rig; with --rig {args.rig} "
                                 "the rig file's [rig] section says it (rig.imperfections, rig.seed, rig.clock)")
        config = load_rig(args.rig)
        check_validation_rig(config)  # before the grid: a rig without a DMD is the first thing to fix
    else:
        config = virtual_bench(imperfections=args.imperfections or "default", seed=args.seed or 0,
                               clock="paced" if args.paced else "free")
    frame_rate = args.frame_rate if args.frame_rate is not None else default_frame_rate_hz(config)
    daq_rate = args.daq_rate if args.daq_rate is not None else config.daq.rate_hz
    settings = ValidationSettings(
        frame_rate_hz=frame_rate,
        acquisition=AcquisitionSettings(rate_hz=daq_rate, range_v=validation_range_v(config),
                                        dark_s=max(0.1, 3.0 / frame_rate)),
        hologram=HologramDesign(l=args.hologram_l),
        threshold=args.threshold,
    )
    scene = load_scene(args.scene) if args.scene is not None else config.analysis.load_scene()
    grid = parse_grid(args.grid)
    plan_runs(grid, scene, settings, make_video=hold_video)  # every input error before a device is opened

    def progress(i: int, n: int, run: Any) -> None:
        if not args.quiet:
            p = run.point
            print(f"  run {i + 1:3d}/{n}: D = {p.D:7.2f} px, Ω = {p.omega:6.1f} rad/s, "
                  f"{run.n_frames:4d} frames, R_xy = {run.correlation:.4f}", file=sys.stderr)

    with build_rig(config) as rig:
        result = run_validation(rig.open_validation(), grid, scene, settings, progress)
    report, figure = write_report(result, args.out)
    print(f"{len(result.runs)} runs on the {config.name} rig ({result.elapsed_s:.1f} s): mean R_xy = "
          f"{result.mean:.4f} ± {result.std:.4f} (min {result.correlations.min():.4f}); threshold "
          f"{result.threshold:g}: {'PASS' if result.passed else 'FAIL'}")
    print(f"wrote {report} and {figure}")
    return 0 if result.passed else 1


def cmd_hologram(args: argparse.Namespace) -> int:
    """Compute a ±l petal hologram and write it as a PNG of the panel's size."""
    from angvel.instrument.optics.commands import hologram_command

    h = hologram_command(
        args.l, args.w0, args.slm, args.out,
        input_waist=args.input_waist, relative_phase=args.relative_phase,
        carrier_period=args.carrier_period, carrier_angle_deg=args.carrier_angle,
        encoding=args.encoding, two_pi_gray=args.two_pi_gray,
    )
    print(f"{h.model.name} hologram, l = ±{abs(args.l)}, w0 = {args.w0:g} µm: gray {int(h.gray.min())}..{int(h.gray.max())}, "
          f"predicted first-order efficiency {h.predicted_efficiency:.3f}; wrote {args.out} "
          f"({h.model.width} x {h.model.height} px)")
    return 0


def add_subcommands(subparsers: Any) -> None:
    """Add ``validate`` and ``hologram`` to the ``angvel`` sub-parsers."""
    from angvel.instrument.optics.encoding import ENCODING_NAMES

    v = subparsers.add_parser(
        "validate",
        help="DMD validation of the simulated bursts (paper Sec. 3): runs, Eq. 2, report",
        description="For each (D, Ω) of the grid: render the disc video, upload it to the DMD, play it, "
        "acquire, low-pass and average the middle of each frame, simulate the same trajectory and "
        "compare with Eq. 2. Writes DIR/report.json and DIR/figure.png; exit 0 = pass, 1 = fail.",
    )
    where = v.add_mutually_exclusive_group()
    where.add_argument("--bench", choices=["virtual"], default="virtual",
                       help="the simulated bench (default)")
    where.add_argument("--rig", default=None, metavar="RIG.toml", help="a rig file (see docs/validation.md)")
    v.add_argument("--grid", default="paper",
                   help="'paper' (R = 1200 px, φ = 0, 10 D in 1150..1305 px x 7 Ω in 223..655 rad/s) or "
                        "'R=1200,phi=0,D=lo:hi:n,omega=lo:hi:n'")
    v.add_argument("--out", required=True, metavar="DIR", help="output folder")
    v.add_argument("--scene", default=None,
                   help="scene the simulation assumes (default: the rig's [analysis] scene; paper on the virtual bench)")
    v.add_argument("--imperfections", choices=["default", "none"], default=None,
                   help="virtual bench (no --rig): documented default imperfections, or none; a rig file says rig.imperfections")
    v.add_argument("--hologram-l", type=int, default=None, metavar="L",
                   help="show a hologram of this l instead of the scene's (a deliberately wrong beam)")
    v.add_argument("--frame-rate", type=_float, default=None, metavar="HZ",
                   help="DMD frames per second (default 60 on the virtual bench, 20 on a rig of simulated devices, "
                        "0.225 on a lab rig as in the paper)")
    v.add_argument("--daq-rate", type=_float, default=None, metavar="HZ",
                   help="DAQ sample rate (default: the rig's daq.rate_hz, 100 kHz on the virtual bench)")
    v.add_argument("--threshold", type=_float, default=0.90, help="pass threshold on the mean correlation (0.90)")
    v.add_argument("--seed", type=int, default=None, help="virtual bench (no --rig): seed of the bench's noise (0)")
    v.add_argument("--paced", action="store_true", help="virtual bench (no --rig) in real time instead of simulated time")
    v.add_argument("--quiet", action="store_true", help="no per-run lines")
    v.set_defaults(func=cmd_validate)

    h = subparsers.add_parser("hologram", help="compute a ±l petal hologram for an SLM and write it as a PNG")
    h.add_argument("--l", type=int, required=True, help="azimuthal index l (2|l| petals)")
    h.add_argument("--w0", type=_float, required=True, metavar="UM", help="target waist at the SLM, µm")
    h.add_argument("--slm", default="SDE1024", help="SLM model (default SDE1024)")
    h.add_argument("--out", required=True, help="output .png")
    h.add_argument("--input-waist", type=_float, default=None, metavar="UM", help="input Gaussian waist, µm (2.5 w0)")
    h.add_argument("--relative-phase", type=_float, default=0.0, metavar="RAD", help="α, rad (petals at (α/2 + kπ)/l)")
    h.add_argument("--carrier-period", type=_float, default=8.0, metavar="PX", help="carrier period, SLM px (8)")
    h.add_argument("--carrier-angle", type=_float, default=0.0, metavar="DEG", help="carrier direction, degrees")
    h.add_argument("--encoding", default="bessel-j1", choices=list(ENCODING_NAMES), help="amplitude encoding")
    h.add_argument("--two-pi-gray", type=_float, default=None, metavar="G", help="gray level of a 2π delay")
    h.set_defaults(func=cmd_hologram)
