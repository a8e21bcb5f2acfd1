"""The ``angvel dataset``, ``angvel train`` and ``angvel evaluate`` commands."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

from angvel.instrument.errors import ParameterError
from angvel.instrument.regress.onnx_graph import LOG_VARIANCE_RANGE


def cmd_dataset(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from angvel.instrument.regress.dataset import DatasetSpec, build_dataset, load_dataset
    from angvel.instrument.scheduler import parse_scheduler

    scheduler = parse_scheduler(args.scheduler)  # a bad value fails before anything is simulated
    spec = DatasetSpec(args.scene, args.n_bursts, args.seed, args.chunk_size, args.preset, args.reparam,
                       args.schema_version, detector_scene=args.detector_scene)
    bar = tqdm(total=spec.n_bursts, unit="burst", desc="dataset", file=sys.stderr, disable=args.quiet)
    last = [0]

    def progress(done: int, seconds: float) -> None:
        bar.update(done - last[0])
        last[0] = done

    build_dataset(spec, args.out, workers=args.workers, scheduler=scheduler, progress=progress)
    bar.close()
    ts = load_dataset(args.out)
    reasons: dict[str, int] = {}
    for s in ts.status:
        if s:
            reasons[s] = reasons.get(s, 0) + 1
    print(
        f"{ts.n_transits} transits, {ts.features.shape[0]} parameterizations, fit acceptance "
        f"{100 * ts.acceptance:.1f} %; rejected: {reasons or 'none'}; wrote {args.out}"
    )
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    import onnx

    from angvel.instrument.regress.card import make_card, write_card
    from angvel.instrument.regress.dataset import combine_training_sets, first_parameterizations, load_dataset
    from angvel.instrument.regress.train import train_model

    sets = [load_dataset(p) for p in args.dataset]
    if args.parameterizations is not None:
        sets = [first_parameterizations(ts, args.parameterizations) for ts in sets]
    ts = combine_training_sets(sets, args.dataset)
    res = train_model(ts, args.arch, seed=args.seed, max_epochs=args.max_epochs, patience=args.patience,
                      members=args.members, hidden=args.hidden, batch=args.batch,
                      lr_schedule=args.lr_schedule, conditions=args.conditions,
                      log_variance_range=tuple(args.log_variance_range),
                      log=None if args.quiet else lambda s: print(s, file=sys.stderr))
    out = Path(args.out)
    command = "angvel " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    card = make_card(args.name or out.stem, ts, res.card, command, args.dataset)
    onnx.save(res.onnx_model, out)
    write_card(card, out)
    print(f"trained {args.arch} on {ts.features.shape[0]} parameterizations in {res.card['train_seconds']:.0f} s; wrote {out} and its card")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    """``angvel evaluate``: every ``--model`` on the same held-out transits (one seed; each
    model gets them parameterized in its own feature schema). One model: ``report.json`` and
    ``fig5.png`` in ``--out``; several: one folder per model plus ``comparison.json`` and
    ``fig5-comparison.png``. Raises ModelMismatchError for a model that cannot be evaluated
    here (another scene, a training seed, a training range that does not cover the scene's)."""
    from angvel.instrument.regress.conditions import declared_conditions
    from angvel.instrument.regress.card import write_card
    from angvel.instrument.regress.dataset import DatasetSpec, build_dataset, load_dataset
    from angvel.instrument.regress.errors import ModelMismatchError
    from angvel.instrument.regress.evaluate import (attach_limit, evaluate_model, format_comparison, format_table,
                                                    heldout_limit, write_comparison, write_report)
    from angvel.instrument.regress.runtime import resolve_model
    from angvel.instrument.scheduler import parse_scheduler
    from angvel.instrument.signal.features import FeatureSchema
    from angvel.instrument.sim.scene import load_scene

    scheduler = parse_scheduler(args.scheduler)
    if args.panel:
        return _evaluate_panel(args, scheduler)
    scene = load_scene(args.scene)
    specs = args.model or ["default"]
    models = []
    for spec in specs:
        model = resolve_model(spec)
        if model is None:
            raise ModelMismatchError("--model none cannot be evaluated")
        schema = FeatureSchema.from_id(model.card["schema"])
        # the envelope rule, as a live run applies it: fixed parts must match (else refused),
        # a scene outside the envelope is evaluated but said so
        verdict = model.check_scene(scene)
        if not verdict.inside:
            print(f"warning: scene {scene.name!r} is outside model {model.name!r}'s envelope ("
                  + "; ".join(verdict.outside) + "): a live run would flag every estimate", file=sys.stderr)
        train_spec = model.card.get("dataset", {}).get("spec", {})
        used = set(train_spec.get("seeds") or [train_spec.get("seed")])
        if args.seed in used:
            raise ModelMismatchError(f"--seed {args.seed} is a seed model {model.name!r} was trained on; use a fresh one")
        lo, hi = scene.training.omega
        mlo, mhi = model.card["training_ranges"]["omega"]
        if lo < mlo or hi > mhi:
            raise ModelMismatchError(
                f"model {model.name!r} was trained on Ω in [{mlo}, {mhi}] rad/s, which does not cover the "
                f"evaluation range [{lo}, {hi}]"
            )
        models.append((model, schema, train_spec))
    names = [m.name for m, _, _ in models]
    if len(set(names)) != len(names):
        raise ModelMismatchError(f"two --model options have the same name: {names}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    reports = []
    for model, schema, train in models:
        # the same transits for every model (the seed); each model's own schema and preset
        data = out / f"heldout_seed{args.seed}_v{schema.version}_{train['preset']}_r{train['n_reparam']}.h5"
        build_dataset(DatasetSpec(args.scene, args.n_bursts, args.seed, 250, train["preset"], train["n_reparam"],
                                  schema.version), data, workers=args.workers, scheduler=scheduler)
        heldout = load_dataset(data)
        report = evaluate_model(model, heldout, declared_conditions(scene))
        if not args.no_limit:
            attach_limit(report, heldout_limit(heldout, scene))
        report["heldout"] = {"file": data.name, "seed": args.seed, "n_bursts": args.n_bursts}
        where = out if len(models) == 1 else out / model.name
        rj, png = write_report(report, where)
        print(format_table(report))
        print(f"wrote {rj}" + (f" and {png}" if png else " (no figure: matplotlib is not installed)"))
        if args.update_card:
            model.card["metrics"] = {k: v for k, v in report.items() if k != "bins"}
            write_card(model.card, model.path)
            print(f"updated the metrics in {model.path.with_suffix('.json')}")
        reports.append(report)
    if len(reports) > 1:
        cj, cpng = write_comparison(reports, out)
        print(format_comparison(reports))
        print(f"wrote {cj}" + (f" and {cpng}" if cpng else ""))
    return 0


def _evaluate_panel(args: argparse.Namespace, scheduler) -> int:
    """``angvel evaluate --panel P``: every ``--model`` on every scene of the panel."""
    from angvel.instrument.regress.card import write_card
    from angvel.instrument.regress.errors import ModelMismatchError
    from angvel.instrument.regress.panel import evaluate_panel, format_panel, load_panel, write_panel
    from angvel.instrument.regress.runtime import resolve_model

    panel = load_panel(args.panel)
    models = []
    for spec in args.model or ["default"]:
        model = resolve_model(spec)
        if model is None:
            raise ModelMismatchError("--model none cannot be evaluated")
        models.append(model)
    out = Path(args.out)
    cache = Path(args.cache) if args.cache else out / "heldout"
    report = evaluate_panel(models, panel, seed=args.seed, n_bursts=args.n_bursts, cache_dir=cache,
                            scheduler=scheduler, workers=args.workers, log=lambda s: None)
    report["panel"] = args.panel
    print(format_panel(report))
    pj, png = write_panel(report, out)
    print(f"wrote {pj}" + (f" and {png}" if png else ""))
    if args.update_card:
        for model in models:
            model.card.setdefault("panels", {})[str(args.panel)] = [
                {k: v for k, v in r.items() if k not in ("model",)} for r in report["rows"] if r["model"] == model.name
            ]
            write_card(model.card, model.path)
            print(f"stored the panel in {model.path.with_suffix('.json')}")
    return 0


def cmd_model_build(args: argparse.Namespace) -> int:
    """``angvel model build``: dataset → training → evaluation → card for one scene
    (:mod:`angvel.instrument.regress.build`), with progress bars and the time left."""
    from tqdm import tqdm

    from angvel.instrument.regress.aggregate import ResponseCalibration
    from angvel.instrument.regress.build import BuildPlan, build_model
    from angvel.instrument.regress.library import user_model_dir
    from angvel.instrument.scheduler import parse_scheduler
    from angvel.instrument.sim.scene import load_scene

    scheduler = parse_scheduler(args.scheduler)
    scene = load_scene(args.scene)
    out = Path(args.out) if args.out else user_model_dir() / f"{args.name or scene.name}.onnx"
    plan = BuildPlan(args.scene, out, n_bursts=args.n_bursts, eval_bursts=args.eval_bursts, seed=args.seed,
                     preset=args.preset, members=args.members, hidden=args.hidden, max_epochs=args.max_epochs,
                     patience=args.patience, log_variance_range=tuple(args.log_variance_range), name=args.name)
    bars: dict[str, tqdm] = {}

    def progress(stage: str, done: int, total: int) -> None:
        if args.quiet:
            return
        bar = bars.get(stage)
        if bar is None:
            unit = "epoch" if stage == "training" else "transit"
            bar = bars[stage] = tqdm(total=total, desc=stage, unit=unit, file=sys.stderr)
        bar.update(done - bar.n)

    path = build_model(plan, scheduler=scheduler, workers=args.workers, progress=progress,
                       log=None if args.quiet else (lambda s: tqdm.write(s, file=sys.stderr)))
    for bar in bars.values():
        bar.close()
    card = json.loads(path.with_suffix(".json").read_text())
    m = card["metrics"]
    t = m.get("trusted") or {}
    cal = ResponseCalibration.from_card(card)
    print(f"model {plan.model_name}: {path}")
    print(f"  held-out ({m['heldout']['n_bursts']} transits of {scene.name!r}): avg σ/Ω (50–800) "
          f"{100 * (m.get('average_relative_uncertainty_50_800') or float('nan')):.1f} % "
          f"(unflagged {100 * (t.get('average_relative_uncertainty_50_800') or float('nan')):.1f} %), "
          f"coverage {100 * (m.get('coverage_50_800') or float('nan')):.1f} %, "
          f"median |error| {100 * (m.get('median_relative_error') or float('nan')):.1f} %, "
          f"flagged {100 * (m.get('flagged_fraction') or 0):.1f} %")
    if cal is not None:
        print(f"  response calibrated over {cal.omega_range[0]:g}–{cal.omega_range[1]:g} rad/s ({cal.source})")
    print(f"  use it: angvel measure --model {path if args.out else plan.model_name} …")
    return 0


def cmd_model_timescale(args: argparse.Namespace) -> int:
    """``angvel model timescale``: the source model rescaled to the target scene's sample rate
    (:func:`angvel.instrument.regress.timescale.time_scaled_model`), then how to evaluate it."""
    from angvel.instrument.regress.library import user_model_dir
    from angvel.instrument.regress.runtime import resolve_model
    from angvel.instrument.regress.timescale import time_scaled_model
    from angvel.instrument.sim.scene import load_scene

    src = resolve_model(args.model)
    if src is None:
        raise ParameterError("--model none has nothing to rescale: name a model")
    scene = load_scene(args.scene)
    name = args.name or (Path(args.out).stem if args.out else scene.name)
    out = Path(args.out) if args.out else user_model_dir() / f"{name}.onnx"
    command = f"angvel model timescale --model {args.model} --scene {args.scene} --out {out}" + (
        f" --name {args.name}" if args.name else "")
    path = time_scaled_model(src.path, scene, out, name=name, command=command)
    card = json.loads(path.with_suffix(".json").read_text())
    d = card["derived_from"]
    lo, hi = card["training_ranges"]["omega"]
    print(f"model {name}: {path}")
    print(f"  {d['name']} ({d['scene']}) × {d['time_scale']:g} in time: scene {scene.name!r} at {scene.fs:g} Hz, "
          f"Ω {lo:g}–{hi:g} rad/s; checked against the source on 256 feature vectors")
    print(f"  its card has no metrics yet: angvel evaluate --model {path} --scene {args.scene} --seed N "
          "--out DIR --update-card")
    return 0


def cmd_model_probe(args: argparse.Namespace) -> int:
    """``angvel model probe``: fit the radius probe of a model's run check on a training set
    whose particle radii span beyond the model's envelope, and store it in the model's card
    (:mod:`angvel.instrument.regress.radiusprobe`; 'train' extra). Raises ModelMismatchError
    for a set of another schema, preset or probe, and ParameterError for a set whose radii do
    not reach beyond the model's envelope on both sides."""
    import numpy as np

    from angvel.instrument.regress.card import write_card
    from angvel.instrument.regress.dataset import combine_training_sets, load_dataset
    from angvel.instrument.regress.envelope import card_envelope, check_scene_against_card
    from angvel.instrument.regress.errors import ModelMismatchError
    from angvel.instrument.regress.radiusprobe import train_radius_probe
    from angvel.instrument.regress.runtime import resolve_model
    from angvel.instrument.sim.scene import load_scene, scene_from_dict

    model = resolve_model(args.model)
    if model is None:
        raise ParameterError("--model none has no card to add a probe to: name a model")
    ts = combine_training_sets([load_dataset(p) for p in args.dataset], args.dataset)
    card = model.card
    if ts.schema != card["schema"]:
        raise ModelMismatchError(f"the set has feature schema {ts.schema!r}, model {model.name!r} {card['schema']!r}")
    want = card.get("dataset", {}).get("spec", {}).get("preset")
    if want is not None and ts.spec.get("preset") != want:
        raise ModelMismatchError(f"the set was fitted with preset {ts.spec.get('preset')!r}, model {model.name!r} with {want!r}")
    check_scene_against_card(card, scene_from_dict(ts.scene))  # the same probe, grid and rate
    detector = load_scene(ts.spec["detector_scene"]) if ts.spec.get("detector_scene") else scene_from_dict(ts.scene)
    if detector.content_hash() != card["scene"].get("hash"):
        raise ModelMismatchError(
            f"the set's bursts were detected with scene {detector.name!r}'s tuning, model {model.name!r} detects with "
            f"{card['scene'].get('name')!r}'s: make the set with --detector-scene {card['scene'].get('name')}")
    env = card_envelope(card)["ranges"].get("particle_radius")
    if env is None:
        raise ParameterError(f"model {model.name!r} has no envelope of particle radii to judge runs against")
    r = ts.conditions["particle_radius"] if ts.conditions is not None else None
    if r is None or not (np.nanmin(r) < 0.9 * env[0] and np.nanmax(r) > 1.1 * env[1]):
        span = "none stored" if r is None else f"{np.nanmin(r):.3g}–{np.nanmax(r):.3g} px"
        raise ParameterError(f"the set's particle radii ({span}) must reach 10 % beyond the model's envelope "
                             f"{env[0]:.3g}–{env[1]:.3g} px on both sides (a scene like paper-lab-radius-probe)")
    table, report = train_radius_probe(ts, np.random.default_rng(args.seed), log=None if args.quiet else print)
    table["command"] = (f"angvel model probe --model {args.model} --seed {args.seed} "
                        + " ".join(f"--dataset {Path(p).name}" for p in args.dataset))
    card["radius_probe"] = table
    card_path = write_card(card, model.path)
    print(f"radius probe of {model.name}: {card_path}")
    for case, told in (("known", "told the run's conditions"), ("unknown", "not told them")):
        c = report[case]
        print(f"  {told}: one burst reads r to {100 * c['radius_error_per_burst']:.1f} %, a run's median is off "
              f"by at most {100 * c['bias_bound'] / c['mean_slope']:.1f} %")
    print(f"  {report['n_validation_rows']} validation bursts, {report['epochs_run']} epochs")
    return 0


def cmd_model_list(args: argparse.Namespace) -> int:
    """``angvel model list``: the bundled and the user's models."""
    from angvel.instrument.regress.library import format_models, list_models

    print(format_models(list_models()))
    return 0


def add_subcommands(sub, float_type) -> None:
    """Register dataset, train, evaluate and model (build, list) on the ``angvel`` subparsers."""
    from angvel.instrument.scheduler import add_scheduler_arguments
    from angvel.instrument.signal.presets import PRESETS

    d = sub.add_parser("dataset", help="simulate and parameterize a training set (paper Sec. 4.2)")
    d.add_argument("--scene", default="paper")
    d.add_argument("--n-bursts", type=int, required=True, help="number of simulated transits")
    d.add_argument("--seed", type=int, required=True)
    d.add_argument("--out", required=True, help="output .h5 (resumed if it exists with the same options)")
    add_scheduler_arguments(d)
    d.add_argument("--preset", default="balanced", choices=list(PRESETS))
    d.add_argument("--reparam", type=int, default=3, help="parameterizations per burst with different tails (paper: 3)")
    d.add_argument("--chunk-size", type=int, default=250, help="transits per seeded chunk")
    d.add_argument("--schema-version", type=int, default=1, choices=[1, 2, 3, 4],
                   help="feature schema: 1 = the paper's 29 numbers, 2 = those plus the burst shape, "
                        "3 = inputs on the burst's own scale, fixed K = 2|l|, 4 = v3 without the Gaussian slots (docs/signal.md)")
    d.add_argument("--detector-scene", default=None, metavar="SCENE",
                   help="detect the bursts with this scene's detector tuning instead of --scene's: a set "
                        "for a model's radius probe is detected as that model's live runs are")
    d.add_argument("--quiet", action="store_true")
    d.set_defaults(func=cmd_dataset)

    t = sub.add_parser("train", help="train an Ω regressor and export it to ONNX ('train' extra)")
    t.add_argument("dataset", nargs="+", help="training set(s) .h5 from `angvel dataset` (several: made with different seeds)")
    t.add_argument("--arch", choices=["paper", "default"], required=True)
    t.add_argument("--out", required=True, help="output .onnx (the model card is written beside it)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--max-epochs", type=int, default=200)
    t.add_argument("--patience", type=int, default=10)
    t.add_argument("--members", type=int, default=5, help="ensemble members (default arch)")
    t.add_argument("--hidden", type=int, default=128, help="units per hidden layer (default arch; 3 layers)")
    t.add_argument("--batch", type=int, default=None, help="mini-batch size (default: 256 paper, 512 default)")
    t.add_argument("--lr-schedule", choices=["plateau", "cosine"], default="plateau",
                   help="default arch: halve the step when validation stalls (plateau) or lower it along a "
                        "cosine over --max-epochs (cosine)")
    t.add_argument("--parameterizations", type=int, default=None, metavar="N",
                   help="train on the first N parameterizations of each burst only (sets made with more "
                        "are cut to N, so sets of --reparam 3 and 1 combine; default: all)")
    t.add_argument("--conditions", action="store_true",
                   help="default arch: tell the network each transit's per-run conditions (noise, gain, offset, "
                        "beam imperfections, pixel snap; the sets must store them), so that a run's scene that "
                        "fixes them gives estimates for that run rather than for the mixture of all runs")
    t.add_argument("--log-variance-range", type=float, nargs=2, default=list(LOG_VARIANCE_RANGE),
                   metavar=("LOW", "HIGH"),
                   help="default arch: the bounds on the network's ln σ² of ln Ω (default %(default)s: σ of ln Ω "
                        "from 0.4 %% up; -6 6 rebuilds the models trained before, whose σ could not fall below 5 %%)")
    t.add_argument("--name", default=None)
    t.add_argument("--quiet", action="store_true")
    t.set_defaults(func=cmd_train, command_line="angvel train …")

    e = sub.add_parser("evaluate", help="reproduce paper Fig. 5 on a fresh held-out set")
    e.add_argument("--model", action="append", default=None,
                   help="default | paper-ideal | paper-mlp | FILE.onnx; repeat to compare models on the same held-out set")
    e.add_argument("--scene", default="paper")
    e.add_argument("--n-bursts", type=int, default=3000)
    e.add_argument("--seed", type=int, required=True, help="a seed never used for training")
    e.add_argument("--out", required=True, help="output folder (report.json, fig5.png, the held-out set)")
    add_scheduler_arguments(e)
    e.add_argument("--update-card", action="store_true", help="store the metrics in the model card")
    e.add_argument("--no-limit", action="store_true",
                   help="skip the information limit (the Cramér–Rao bound on Ω of every held-out burst, "
                        "printed beside the model's spread per bin)")
    e.add_argument("--panel", default=None,
                   help="evaluate on a panel of scenes that differ from the model's own: standard, beyond, "
                        "lab-runs (12 runs, each one draw of paper-lab's per-run nuisances), "
                        "or a panel TOML file (instrument/regress/panel.py); --scene is then ignored")
    e.add_argument("--cache", default=None,
                   help="folder of cached held-out sets for --panel (default: OUT/heldout)")
    e.set_defaults(func=cmd_evaluate)

    mp = sub.add_parser("model", help="models for a scene: build one, list them")
    msub = mp.add_subparsers(dest="model_command", required=True)
    b = msub.add_parser("build", help="dataset → training → evaluation → card for one scene ('train' extra)")
    b.add_argument("--scene", required=True, help="built-in scene name or scene .toml (its training ranges or flow)")
    b.add_argument("--out", default=None,
                   help="output .onnx (default: NAME.onnx in the user model directory; angvel model list)")
    b.add_argument("--name", default=None, help="the model's name (default: the output's stem, else the scene's name)")
    b.add_argument("--n-bursts", type=int, default=20_000, help="training transits (default 20000)")
    b.add_argument("--eval-bursts", type=int, default=2000, help="held-out transits (default 2000)")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--preset", default="fast", choices=list(PRESETS), help="fitter preset (default fast, the live one)")
    b.add_argument("--members", type=int, default=1, help="ensemble members (default 1)")
    b.add_argument("--hidden", type=int, default=256, help="units per hidden layer (default 256)")
    b.add_argument("--max-epochs", type=int, default=60)
    b.add_argument("--patience", type=int, default=8)
    b.add_argument("--log-variance-range", type=float, nargs=2, default=list(LOG_VARIANCE_RANGE),
                   metavar=("LOW", "HIGH"), help="the network's bounds on ln σ² of ln Ω (as angvel train's)")
    add_scheduler_arguments(b)
    b.add_argument("--quiet", action="store_true")
    b.set_defaults(func=cmd_model_build)
    ts = msub.add_parser(
        "timescale", help="a model for the same scene at another sample rate, exactly, by the time-scale "
                          "similarity of a transit ('train' extra; instrument/regress/timescale.py)")
    ts.add_argument("--model", required=True, help="the source model: a bundled name, a user model's name or FILE.onnx")
    ts.add_argument("--scene", required=True,
                    help="the target scene: the source's scene time-scaled (fs, Ω, arrival rate × s; e.g. paper-1ms)")
    ts.add_argument("--out", default=None,
                    help="output .onnx (default: NAME.onnx in the user model directory; angvel model list)")
    ts.add_argument("--name", default=None, help="the model's name (default: the output's stem, else the scene's name)")
    ts.set_defaults(func=cmd_model_timescale)
    pr = msub.add_parser(
        "probe", help="fit the run check's radius probe on a set whose tracer sizes span beyond the model's "
                      "envelope and store it in the model's card ('train' extra; instrument/regress/radiusprobe.py)")
    pr.add_argument("--model", required=True, help="a bundled name, a user model's name or FILE.onnx (its card is rewritten)")
    pr.add_argument("--dataset", action="append", required=True,
                    help="training set .h5 of the model's probe with wide tracer sizes (repeat for several seeds)")
    pr.add_argument("--seed", type=int, default=0, help="seed of the validation split and the network's start")
    pr.add_argument("--quiet", action="store_true")
    pr.set_defaults(func=cmd_model_probe)
    ls = msub.add_parser("list", help="the bundled and the user's models: scenes, ranges, presets, hashes")
    ls.set_defaults(func=cmd_model_list)


def cmd_tradeoff(args: argparse.Namespace) -> int:
    """``angvel tradeoff``: measure, print the table and the notes, write tradeoff.json and
    tradeoff.png in ``--out`` (:mod:`angvel.instrument.regress.tradeoff`); with ``--live`` also
    each pair's live rate, by a sweep of the live path that this command-line layer composes
    (:func:`angvel.instrument.acquire.commands.live_sweeper`)."""
    from angvel.instrument.regress.tradeoff import (BUNDLED, PRESETS, TradeoffPlan, format_table, run_tradeoff,
                                                    write_figure, write_json)
    from angvel.instrument.scheduler import parse_scheduler

    scheduler = parse_scheduler(args.scheduler)
    plan = TradeoffPlan(scene=args.scene, models=tuple(args.model or BUNDLED), presets=tuple(args.preset or PRESETS),
                        n_bursts=args.n_bursts, seed=args.seed, skip_unfit=not args.model, live=args.live,
                        live_trial_s=args.live_trial_seconds)
    out = Path(args.out)
    say = (lambda s: None) if args.quiet else (lambda s: print(s, file=sys.stderr))
    sweep = None
    if plan.live:
        from angvel.instrument.acquire.commands import live_sweeper

        sweep = live_sweeper(plan.scene, plan.live_trial_s, say)
    res = run_tradeoff(plan, out, scheduler=scheduler, workers=args.workers, log=say, live_sweep=sweep)
    print(f"{res.n_transits} held-out transits of scene {res.scene!r} (seed {res.seed}); the fitter timed on "
          f"their {res.n_timed_bursts} detected bursts in one process, one thread")
    print(format_table(res.rows))
    for note in res.notes:
        print(f"note: {note}")
    js = write_json(res.rows, out)
    png = write_figure(res.rows, out)
    print(f"wrote {js}" + (f" and {png}" if png else " (no figure: matplotlib is not installed)"))
    return 0


def add_tradeoff_subcommand(sub) -> None:
    """Register ``tradeoff`` on the ``angvel`` subparsers."""
    from angvel.instrument.regress.tradeoff import BUNDLED, PRESETS
    from angvel.instrument.scheduler import add_scheduler_arguments

    t = sub.add_parser("tradeoff", help="speed–accuracy table of models × fitter presets on the same held-out transits",
                       description="Every valid (model, preset) pair × parameterizations per burst (1, the model's "
                                   "training number) × ensemble members (1, all) on the same held-out transits: "
                                   "fits/s/core, avg σ/Ω, median |error|/Ω, coverage, acceptance, flagged. "
                                   "See docs/tradeoff.md.")
    t.add_argument("--scene", default="paper", help="scene of the held-out transits (default: paper)")
    t.add_argument("--model", action="append", default=None,
                   help=f"{' | '.join(BUNDLED)} | a model name | FILE.onnx; repeat (default: every bundled model "
                        "the scene can evaluate; the others are skipped with a note)")
    t.add_argument("--preset", action="append", default=None, choices=list(PRESETS),
                   help="fitter preset to pair with the models; repeat (default: all)")
    t.add_argument("--n-bursts", type=int, default=600, help="held-out transits (default 600)")
    t.add_argument("--seed", type=int, default=1001, help="seed of the held-out transits, never a training seed (default 1001)")
    add_scheduler_arguments(t)
    t.add_argument("--out", required=True, help="output folder (tradeoff.json, tradeoff.png, the held-out sets)")
    t.add_argument("--live", action="store_true",
                   help="also the highest sample rate the whole live path keeps up with on this machine, per pair "
                        "(a free-running sweep: recorded, detected, fitted, estimated; minutes per pair)")
    t.add_argument("--live-trial-seconds", type=float, default=8.0, metavar="S",
                   help="seconds per rate of the --live sweep (default 8)")
    t.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    t.set_defaults(func=cmd_tradeoff)
