"""The ``angvel design`` command: a beam-design study (:mod:`angvel.instrument.design.study`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any


def cmd_design(args: argparse.Namespace) -> int:
    """Run or resume the study ``args.study`` into ``args.out`` and print its ranked table.
    Raises ParameterError / SceneError for a bad study file, budget or scheduler."""
    from angvel.instrument.design.study import budget_named, format_table, load_study, run_study, scaled_budget
    from angvel.instrument.scheduler import parse_scheduler

    scheduler = parse_scheduler(args.scheduler)
    spec = load_study(args.study)
    budget = budget_named(args.budget)
    if args.scale != 1.0:
        budget = scaled_budget(budget, args.scale)

    def say(line: str) -> None:
        if not args.quiet:
            print(line, file=sys.stderr, flush=True)

    say(f"study {spec.name!r}: {len(spec.designs)} designs on base scene {spec.base!r}, budget {budget.name}, "
        f"scheduler {scheduler}; results in {args.out}")
    result = run_study(spec, Path(args.out), budget, scheduler=scheduler, workers=args.workers, progress=say,
                       full_top=args.full_top)
    print(format_table(result))
    print(f"wrote {Path(args.out) / 'study.json'} and {Path(args.out) / 'table.md'}"
          + (f"; {len(result.reused)} design(s) from the cache" if result.reused else ""))
    return 0


def add_subcommands(sub: Any) -> None:
    """Register ``design`` on the ``angvel`` subparsers."""
    from angvel.instrument.scheduler import add_scheduler_arguments

    d = sub.add_parser("design", help="beam-design study: the information limit, R_c, ambiguity, direction, "
                                      "a model and the SLM hologram of every candidate probe, ranked",
                       description="Each design of DESIGNS.toml (a probe beam, or two multiplexed) on the study's "
                                   "common particle, flow and detector. Results are cached by content hash in "
                                   "OUT/designs/, so an interrupted or extended study resumes. See docs/design.md.")
    d.add_argument("study", metavar="DESIGNS.toml", help="the study file (designs/starter.toml is one)")
    d.add_argument("--out", required=True, help="output folder (study.json, table.md, designs.png, designs/)")
    add_scheduler_arguments(d)
    d.add_argument("--budget", default="quick", choices=["quick", "full"],
                   help="quick: the bound and a model on burst-shape features without fits (default); full: "
                        "larger sets and fitted models (angvel model build), best designs first")
    d.add_argument("--full-top", type=int, default=None, metavar="N",
                   help="with --budget full: build fitted models for the N best designs only")
    d.add_argument("--scale", type=float, default=1.0,
                   help="multiply every count of the budget (a trial run: e.g. 0.1)")
    d.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    d.set_defaults(func=cmd_design)
