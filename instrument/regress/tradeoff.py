"""``angvel tradeoff``: the speed–accuracy trade of (model, fitter preset, parameterizations per
burst, ensemble members), measured on one held-out set of transits.

What is measured, per row (docs/tradeoff.md):

- ``fits_per_s_per_core``: bursts fitted *and* estimated per second on one core — the
  ``n_reparam`` parameterizations of a burst (:func:`analyze_burst` with the preset, timed in
  this process with BLAS on one thread, on the detected bursts of the held-out transits, the
  same bursts for every row) plus the burst's share of the batched regressor call (onnxruntime
  on one thread). Detection is not included (it is the same for every row);
- ``avg_rel_sigma``: the Fig. 5 average relative uncertainty (50–800 rad/s) of
  :func:`~angvel.instrument.regress.evaluate.fig5_metrics` over every estimated burst;
- ``median_abs_rel_error``: median |Ω̂ − Ω| / Ω; ``coverage``: fraction of bursts (50–800
  rad/s) with |Ω̂ − Ω| ≤ σ_Ω; ``acceptance``: fraction of transits with an accepted fit;
  ``flagged``: fraction of estimates with a flag.

A row is a *valid pair* — a model with the fitter preset it was trained on (its card's
``dataset.spec.preset``; another preset gives features the model never saw, so such a pair is
skipped with a note) — times n_reparam ∈ {1, the model's training n_reparam} times members ∈
{1, all} for an ensemble. Every row is computed on the transits of one seed (never a
training seed of a model: refused), one held-out file per (feature schema, preset); the
n_reparam = 1 rows are that file's first parameterizations (the detector's own tails), which is
what a set built with n_reparam = 1 holds. A 1-member row runs the ONNX graph with the other
members cut out (:func:`member_subset`); it keeps the ensemble's σ calibration and trust limit
(the card has no per-member ones).
"""

from __future__ import annotations

import hashlib
import json
import math
import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from angvel.instrument.errors import ParameterError
from angvel.instrument.regress.dataset import DatasetSpec, TrainingSet, build_dataset, first_parameterizations, load_dataset
from angvel.instrument.regress.errors import DatasetError, ModelMismatchError
from angvel.instrument.regress.evaluate import agg_pyplot, evaluate_model
from angvel.instrument.regress.runtime import BUNDLED, OmegaModel, resolve_model
from angvel.instrument.signal.analysis import analyze_burst
from angvel.instrument.signal.detector import Burst, DetectorSettings, detect_bursts
from angvel.instrument.signal.features import FeatureSchema
from angvel.instrument.signal.presets import PRESETS, FitPreset, get_preset
from angvel.instrument.regress.conditions import declared_conditions
from angvel.instrument.sim.scene import load_scene
from angvel.instrument.sim.simulator import Simulator
from angvel.instrument.sim.stream import FlowStream

#: The keys of every object of ``tradeoff.json``, in this order.
ROW_KEYS = ("preset", "model", "n_reparam", "members", "fits_per_s_per_core", "avg_rel_sigma",
            "median_abs_rel_error", "coverage", "acceptance", "flagged")
#: The key a ``--live`` run adds to every row, after :data:`ROW_KEYS`.
LIVE_KEY = "live_rate_hz"

#: Transits per seeded chunk of the held-out sets (as ``angvel evaluate`` makes them).
CHUNK_SIZE = 250


@dataclass(frozen=True)
class TradeoffPlan:
    """What ``angvel tradeoff`` measures. scene: built-in name or TOML of the held-out transits;
    models: model specs (:func:`resolve_model`); presets: fitter presets to pair them with;
    n_bursts: held-out transits; seed: their seed (never a training seed); repeats: timing
    passes, the fastest counts (the machine may be shared); skip_unfit: a model the scene cannot
    evaluate (other beam or grid, a training Ω range that does not cover the scene's) is skipped
    with a note instead of refused (the command's default model list, every bundled model);
    live: also sweep the live path's highest sample rate per pair, ``live_trial_s`` s per rate.
    Raises ParameterError naming a bad value."""

    scene: str = "paper"
    models: tuple[str, ...] = BUNDLED
    presets: tuple[str, ...] = tuple(PRESETS)
    n_bursts: int = 600
    seed: int = 1001
    repeats: int = 2
    skip_unfit: bool = False
    live: bool = False
    live_trial_s: float = 8.0

    def __post_init__(self) -> None:
        if not (isinstance(self.live_trial_s, (int, float)) and math.isfinite(self.live_trial_s)
                and self.live_trial_s > 0):
            raise ParameterError(f"--live-trial-seconds must be > 0 s, got {self.live_trial_s!r}")
        if not self.models:
            raise ParameterError("no --model given")
        if len(set(self.models)) != len(self.models):
            raise ParameterError(f"a --model is given twice: {list(self.models)}")
        if not self.presets:
            raise ParameterError("no --preset given")
        for p in self.presets:
            get_preset(p)
        if isinstance(self.n_bursts, bool) or not isinstance(self.n_bursts, int) or self.n_bursts < 1:
            raise ParameterError(f"--n-bursts must be an integer >= 1, got {self.n_bursts!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ParameterError(f"--seed must be an integer >= 0, got {self.seed!r}")
        if isinstance(self.repeats, bool) or not isinstance(self.repeats, int) or self.repeats < 1:
            raise ParameterError(f"repeats must be an integer >= 1, got {self.repeats!r}")


@dataclass(frozen=True)
class TradeoffRow:
    """One row of the table (the JSON keys of :data:`ROW_KEYS`; a metric that could not be
    determined is None, JSON ``null``), plus what the row was computed on: ``n_transits`` and
    ``transits_sha256`` (a digest of the held-out transits' true Ω, the same for every row of
    one run) and the per-burst times in seconds, ``fit_s`` and ``inference_s``."""

    preset: str
    model: str
    n_reparam: int
    members: int
    fits_per_s_per_core: float
    avg_rel_sigma: float | None
    median_abs_rel_error: float | None
    coverage: float | None
    acceptance: float
    flagged: float
    n_transits: int = 0
    transits_sha256: str = ""
    fit_s: float = 0.0
    inference_s: float = 0.0
    live: bool = False
    live_rate_hz: float | None = None

    def to_json(self) -> dict[str, Any]:
        """The row as ``tradeoff.json`` holds it: exactly the keys of :data:`ROW_KEYS`, and
        :data:`LIVE_KEY` after them when the run was ``--live`` (null for a row a live run does
        not use, or when no rate was sustained)."""
        out = {k: getattr(self, k) for k in ROW_KEYS}
        if self.live:
            out[LIVE_KEY] = self.live_rate_hz
        return out


@dataclass
class TradeoffResult:
    """The rows, the notes (skipped pairs and rows, warnings) and what they were measured on."""

    rows: list[TradeoffRow]
    notes: list[str] = field(default_factory=list)
    scene: str = ""
    seed: int = 0
    n_transits: int = 0
    n_timed_bursts: int = 0


@dataclass(frozen=True, eq=False)
class _Pair:
    """A model and the preset, schema and n_reparam it was trained with."""

    spec: str
    model: OmegaModel
    preset: str
    schema_version: int
    n_reparam: int


# --------------------------------------------------------------------------- model cards


def training_spec(model: OmegaModel) -> dict:
    """The training set specification of ``model``'s card (``card["dataset"]["spec"]``; {}
    when the card does not say)."""
    return dict(model.card.get("dataset", {}).get("spec", {}) or {})


def training_seeds(model: OmegaModel) -> set[int]:
    """Every seed ``model``'s training sets were made with (``seed`` and ``seeds`` of its card)."""
    spec = training_spec(model)
    seeds = set(spec.get("seeds") or [])
    if spec.get("seed") is not None:
        seeds.add(spec["seed"])
    return {int(s) for s in seeds if s is not None}


def check_seed(model: OmegaModel, seed: int) -> None:
    """Raise ModelMismatchError when ``seed`` is one ``model`` was trained on (its held-out
    transits would be training transits)."""
    used = training_seeds(model)
    if seed in used:
        raise ModelMismatchError(
            f"--seed {seed} is a seed model {model.name!r} was trained on (its training seeds: "
            f"{sorted(used)}); held-out transits need a fresh seed"
        )


def member_count(model: OmegaModel) -> int:
    """Ensemble members of ``model`` (its card's ``members``; 1 when the card has none)."""
    m = model.card.get("members")
    return int(m) if m else 1


def member_counts(model: OmegaModel) -> list[int]:
    """The member counts a trade-off evaluates: 1 and all (just [1] for a single network)."""
    return sorted({1, member_count(model)})


def reparam_counts(n_train: int) -> list[int]:
    """The parameterizations per burst a trade-off evaluates: 1 and the training ``n_train``."""
    return sorted({1, int(n_train)})


def member_subset(model: OmegaModel, n: int, workdir: Path) -> OmegaModel:
    """``model`` with only its first ``n`` ensemble members: the ONNX graph with the nodes and
    weights of members n, n+1, … removed (the members' outputs are averaged by ReduceMean over
    the stacked members, which adapts to their number); the card is copied with ``members`` =
    n. Written to ``workdir`` (as ``<name>-m<n>.onnx`` + card). σ calibration and trust limit
    stay the ensemble's. Needs the ``onnx`` package (the train extra): ImportError without it.
    Raises ParameterError for n outside 1..members."""
    import onnx

    total = member_count(model)
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= total:
        raise ParameterError(f"members must be in 1..{total} for model {model.name!r}, got {n!r}")
    proto = onnx.load(str(model.path))
    if n < total:
        dropped = tuple(f"m{k}_" for k in range(n, total))
        graph = proto.graph
        keep_nodes = [nd for nd in graph.node if not any(o.startswith(dropped) for o in nd.output)]
        for nd in keep_nodes:
            if nd.op_type == "Concat":
                kept = [i for i in nd.input if not i.startswith(dropped)]
                del nd.input[:]
                nd.input.extend(kept)
        del graph.node[:]
        graph.node.extend(keep_nodes)
        keep_inits = [t for t in graph.initializer if not t.name.startswith(dropped)]
        del graph.initializer[:]
        graph.initializer.extend(keep_inits)
        onnx.checker.check_model(proto)
    workdir.mkdir(parents=True, exist_ok=True)
    out = workdir / f"{model.path.stem}-m{n}.onnx"
    onnx.save(proto, str(out))
    card = dict(model.card)
    card["members"] = n
    card["member_subset_of"] = {"file": model.path.name, "members": total, "kept": list(range(n))}
    out.with_suffix(".json").write_text(json.dumps(card))
    return OmegaModel(out)


# --------------------------------------------------------------------------- held-out data


def heldout_path(out_dir: Path, seed: int, schema_version: int, preset: str, n_reparam: int) -> Path:
    """The held-out file of one (schema, preset, n_reparam), named as ``angvel evaluate`` does."""
    return out_dir / f"heldout_seed{seed}_v{schema_version}_{preset}_r{n_reparam}.h5"


def transits_digest(path: Path) -> tuple[int, str]:
    """(number of transits, SHA-256 of their true Ω in order) of a held-out file: two files
    of the same transits have the same digest, whatever their fitter. Raises DatasetError for a
    file without an angvel dataset."""
    import h5py

    with h5py.File(path, "r") as h5:
        if "chunks" not in h5:
            raise DatasetError(f"{str(path)!r} holds no angvel dataset")
        omegas = [h5["chunks"][name]["omega"][()] for name in sorted(h5["chunks"])]
    om = np.concatenate(omegas) if omegas else np.empty(0)
    return int(om.size), hashlib.sha256(np.ascontiguousarray(om, dtype=np.float64).tobytes()).hexdigest()


def heldout_bursts(scene_name: str, n_bursts: int, seed: int, chunk_size: int = CHUNK_SIZE) -> tuple[list[Burst], float, int, str]:
    """The detected bursts (detector's verdict ok) of the held-out transits of ``seed``, drawn
    chunk by chunk exactly as :func:`build_dataset` draws them. Returns (bursts, fs in Hz,
    number of transits, SHA-256 of their true Ω — compare with :func:`transits_digest`)."""
    scene = load_scene(scene_name)
    settings = DetectorSettings.for_scene(scene)
    sim = Simulator(scene)
    spec = DatasetSpec(scene_name, n_bursts, seed, chunk_size)
    bursts: list[Burst] = []
    omegas = []
    for k in range(spec.n_chunks):
        rng = np.random.default_rng(np.random.SeedSequence([seed, k]))
        stream_rng, _tail_rng = rng.spawn(2)
        stream = FlowStream(scene, stream_rng, n_transits=spec.chunk_transits(k), simulator=sim,
                            per_transit_runs=True, training_draws=True)
        signal = stream.read_to_end()
        bursts += [b for b in detect_bursts(signal, settings) if b.ok]
        omegas.append(np.array([t.omega for t in stream.truth], dtype=np.float64))
    om = np.concatenate(omegas)
    return bursts, float(scene.fs), int(om.size), hashlib.sha256(om.tobytes()).hexdigest()


# --------------------------------------------------------------------------- timing


def time_fitter(bursts: Sequence[Burst], fs: float, schema: FeatureSchema, preset: FitPreset, n_reparam: int,
                repeats: int = 2, tail_seed: int = 0) -> float:
    """Seconds per burst to fit ``bursts`` with ``preset`` and ``n_reparam`` parameterizations
    (:func:`analyze_burst`, the live path's call), in this process with BLAS on one thread; the
    fastest of ``repeats`` passes. Raises ParameterError for no bursts."""
    from threadpoolctl import threadpool_limits

    if not bursts:
        raise ParameterError("no detected burst to time the fitter on")
    p = replace(preset, n_reparam=int(n_reparam))
    best = math.inf
    with threadpool_limits(limits=1, user_api="blas"):
        for _ in range(repeats):
            t0 = time.perf_counter()
            for b in bursts:
                analyze_burst(b, fs, schema, p, tail_seed)
            best = min(best, time.perf_counter() - t0)
    return best / len(bursts)


def time_inference(model: OmegaModel, ts: TrainingSet, repeats: int = 2,
                   state: dict[str, float] | None = None) -> float:
    """Seconds per burst of ``model.estimate`` on every burst of ``ts`` in one batch (as the
    evaluation calls it, told the run conditions ``state``; onnxruntime on one thread), the
    fastest of ``repeats`` passes."""
    ids, first = np.unique(ts.burst, return_index=True)
    sets = [ts.features[ts.burst == i] for i in ids]
    n_samples = [int(ts.core_samples[j]) for j in first]
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        model.estimate(sets, n_samples=n_samples, state=state)
        best = min(best, time.perf_counter() - t0)
    return best / max(len(sets), 1)


# --------------------------------------------------------------------------- the table


def valid_pairs(specs: Sequence[str], models: Sequence[OmegaModel], presets: Sequence[str]) -> tuple[list[_Pair], list[str]]:
    """The (model, preset) pairs to evaluate and a note for each one skipped: a model is only
    paired with the preset its card says it was trained on."""
    pairs, notes = [], []
    for spec, model in zip(specs, models):
        train = training_spec(model)
        trained = train.get("preset")
        version = FeatureSchema.from_id(model.card["schema"]).version
        for preset in presets:
            if preset != trained:
                notes.append(f"skipped {model.name} with preset {preset}: the model was trained on preset "
                             f"{trained!r}, its features from another preset are not what it learned")
                continue
            pairs.append(_Pair(spec, model, preset, version, int(train.get("n_reparam") or 1)))
        if trained not in presets:
            notes.append(f"{model.name}: its training preset {trained!r} is not among --preset {list(presets)}, no row")
    return pairs, notes


def _check_model_for_scene(model: OmegaModel, scene_name: str, notes: list[str]) -> None:
    """Refuse a model the scene's transits cannot evaluate; note an envelope the scene leaves."""
    scene = load_scene(scene_name)
    verdict = model.check_scene(scene)  # ModelMismatchError for another beam, l, grid, fs…
    lo, hi = scene.training.omega
    mlo, mhi = model.card["training_ranges"]["omega"]
    if lo < mlo or hi > mhi:
        raise ModelMismatchError(f"model {model.name!r} was trained on Ω in [{mlo}, {mhi}] rad/s, which does not "
                                 f"cover the held-out range [{lo}, {hi}] of scene {scene_name!r}")
    if not verdict.inside:
        notes.append(f"scene {scene.name!r} is outside model {model.name!r}'s envelope ("
                     + "; ".join(verdict.outside) + "): a live run would flag every estimate")


def _row(pair: _Pair, model: OmegaModel, ts: TrainingSet, n_reparam: int, members: int, fit_s: float,
         inference_s: float, digest: tuple[int, str], state: dict[str, float] | None = None) -> TradeoffRow:
    report = evaluate_model(model, ts, state)
    return TradeoffRow(
        preset=pair.preset, model=pair.model.name, n_reparam=n_reparam, members=members,
        fits_per_s_per_core=1.0 / (fit_s + inference_s),
        avg_rel_sigma=report["average_relative_uncertainty_50_800"],
        median_abs_rel_error=report["median_relative_error"],
        coverage=report["coverage_50_800"],
        acceptance=float(report["fit_acceptance"]),
        flagged=float(report["flagged_fraction"]),
        n_transits=digest[0], transits_sha256=digest[1], fit_s=fit_s, inference_s=inference_s,
    )


def run_tradeoff(plan: TradeoffPlan, out_dir: str | Path, scheduler: Any = None, workers: int | None = None,
                 log: Callable[[str], None] | None = None,
                 live_sweep: Callable[[str, str], tuple[float | None, float]] | None = None) -> TradeoffResult:
    """Measure every row of ``plan`` (see the module docstring); held-out sets are built (or
    resumed) in ``out_dir`` with ``scheduler`` / ``workers`` (:func:`build_dataset`), the timing
    runs in this process. Raises ModelMismatchError for a training seed, a model the scene
    cannot evaluate or no valid pair; ModelError for a model that cannot be loaded;
    DatasetError when the held-out sets are not all of the same transits. With ``plan.live``,
    ``live_sweep`` measures each pair's live rate (:func:`live_rates`)."""
    if plan.live and live_sweep is None:
        raise ParameterError("a --live trade-off needs a live sweep (angvel tradeoff --live composes one)")
    say = log or (lambda s: None)
    out = Path(out_dir)
    models = []
    for spec in plan.models:
        model = resolve_model(spec)
        if model is None:
            raise ModelMismatchError("--model none has no estimates to trade off")
        check_seed(model, plan.seed)
        models.append(model)
    names = [m.name for m in models]
    if len(set(names)) != len(names):
        raise ModelMismatchError(f"two --model options have the same name: {names}")
    pairs, notes = valid_pairs(plan.models, models, plan.presets)
    fit = []
    for pair in pairs:
        try:
            _check_model_for_scene(pair.model, plan.scene, notes)
        except ModelMismatchError as exc:
            if not plan.skip_unfit:
                raise
            notes.append(f"skipped {pair.model.name}: {exc}")
            continue
        fit.append(pair)
    pairs = fit
    if not pairs:
        raise ModelMismatchError("no valid (model, preset) pair: " + "; ".join(notes))
    for pair in pairs:
        if pair.n_reparam > 1 and not pair.model.card.get("reparam_average", False):
            notes.append(f"{pair.model.name} estimates from a burst's first parameterization only (its card: "
                         f"reparam_average false): its n_reparam {pair.n_reparam} rows pay for fits it does not use")
    out.mkdir(parents=True, exist_ok=True)
    # one held-out file per (schema, preset), with the largest n_reparam a row needs
    sets: dict[tuple[int, str], tuple[TrainingSet, tuple[int, str]]] = {}
    for pair in pairs:
        key = (pair.schema_version, pair.preset)
        r_max = max(p.n_reparam for p in pairs if (p.schema_version, p.preset) == key)
        if key in sets:
            continue
        path = heldout_path(out, plan.seed, pair.schema_version, pair.preset, r_max)
        say(f"held-out set {path.name}: {plan.n_bursts} transits of {plan.scene!r}, seed {plan.seed}")
        build_dataset(DatasetSpec(plan.scene, plan.n_bursts, plan.seed, CHUNK_SIZE, pair.preset, r_max,
                                  pair.schema_version), path, workers=workers, scheduler=scheduler)
        sets[key] = (load_dataset(path), transits_digest(path))
    digests = {d for _, d in sets.values()}
    if len(digests) != 1:
        raise DatasetError(f"the held-out sets are not of the same transits: {sorted(digests)}")
    digest = digests.pop()
    say("drawing the held-out transits again to time the fitter on their bursts")
    bursts, fs, n_tr, sha = heldout_bursts(plan.scene, plan.n_bursts, plan.seed)
    if (n_tr, sha) != digest:
        raise DatasetError("the bursts drawn for timing are not those of the held-out transits")
    tail_seed = DetectorSettings.for_scene(load_scene(plan.scene)).tail_seed
    fit_times: dict[tuple[int, str, int], float] = {}
    rows: list[TradeoffRow] = []
    stated = declared_conditions(load_scene(plan.scene))  # what a run of the scene tells a model
    with tempfile.TemporaryDirectory(prefix="angvel-tradeoff-") as tmp:
        for pair in pairs:
            ts_full, _ = sets[(pair.schema_version, pair.preset)]
            schema = FeatureSchema.from_id(pair.model.card["schema"])
            for n_rep in reparam_counts(pair.n_reparam):
                ts = first_parameterizations(ts_full, n_rep)
                tkey = (pair.schema_version, pair.preset, n_rep)
                if tkey not in fit_times:
                    say(f"timing preset {pair.preset} (schema v{pair.schema_version}, n_reparam {n_rep}) "
                        f"on {len(bursts)} bursts")
                    fit_times[tkey] = time_fitter(bursts, fs, schema, PRESETS[pair.preset], n_rep,
                                                  plan.repeats, tail_seed)
                for members in member_counts(pair.model):
                    if members == member_count(pair.model):
                        variant = pair.model
                    else:
                        try:
                            variant = member_subset(pair.model, members, Path(tmp))
                        except ImportError:
                            notes.append(f"{pair.model.name}: no {members}-member row, cutting members out of "
                                         "the ONNX graph needs the onnx package (the train extra)")
                            continue
                    t_inf = time_inference(variant, ts, plan.repeats, stated)
                    rows.append(_row(pair, variant, ts, n_rep, members, fit_times[tkey], t_inf, digest, stated))
                    say(f"{pair.model.name}/{pair.preset} n_reparam {n_rep} members {members} done")
    if plan.live:
        assert live_sweep is not None  # checked on entry
        rows = live_rates(plan, pairs, rows, notes, say, live_sweep)
    return TradeoffResult(rows, notes, plan.scene, plan.seed, digest[0], len(bursts))


def live_rates(plan: TradeoffPlan, pairs: Sequence[_Pair], rows: list[TradeoffRow], notes: list[str],
               say: Callable[[str], None], sweep: Callable[[str, str], tuple[float | None, float]]) -> list[TradeoffRow]:
    """The rows with ``live_rate_hz`` from ``sweep(model spec, preset)`` — (the highest sustained
    sample rate in S/s or None, the first rate tried; the command-line layer gives a free-running
    sweep of the live path, :func:`angvel.instrument.acquire.commands.live_sweeper`) — on the row
    a live run uses (:func:`live_row`), null on the others."""
    out = [replace(r, live=True) for r in rows]
    for pair in pairs:
        mine = [r.to_json() for r in out if r.model == pair.model.name and r.preset == pair.preset]
        target = live_row(mine, pair.preset, pair.model.name)
        if target is None:
            continue
        say(f"live sweep of {pair.model.name}/{pair.preset} on {plan.scene!r}, {plan.live_trial_s:g} s per rate")
        best, first = sweep(pair.spec, pair.preset)
        if best is None:
            notes.append(f"{pair.model.name}/{pair.preset}: no live rate sustained (the first, {first / 1e3:.0f} kS/s, was not)")
        for i, r in enumerate(out):
            if (r.model, r.preset, r.n_reparam, r.members) == (target["model"], target["preset"],
                                                               target["n_reparam"], target["members"]):
                out[i] = replace(r, live_rate_hz=best)
    return out


def pareto_front(points: Sequence[tuple[float | None, float | None]]) -> list[bool]:
    """For points (throughput x, higher is better; uncertainty y, lower is better), whether each
    is on the Pareto front: no other point has x ≥ and y ≤ with one of them strict. A point with
    a None (or non-finite) coordinate is never on the front."""
    def ok(p: tuple[float | None, float | None]) -> bool:
        return p[0] is not None and p[1] is not None and math.isfinite(p[0]) and math.isfinite(p[1])

    front = []
    for i, p in enumerate(points):
        if not ok(p):
            front.append(False)
            continue
        x, y = p
        dominated = any(
            ok(q) and q[0] >= x and q[1] <= y and (q[0] > x or q[1] < y)  # type: ignore[operator]
            for j, q in enumerate(points) if j != i
        )
        front.append(not dominated)
    return front


def _pct(v: float | None) -> str:
    return "—" if v is None else f"{100 * v:.1f} %"


def format_table(rows: Sequence[TradeoffRow]) -> str:
    """The table for the terminal (and docs/tradeoff.md); ``*`` marks the Pareto front."""
    front = pareto_front([(r.fits_per_s_per_core, r.avg_rel_sigma) for r in rows])
    live = any(r.live for r in rows)
    head = (f"{'preset':9s} {'model':12s} {'n_reparam':>9s} {'members':>7s} {'fits/s/core':>11s} "
            f"{'avg σ/Ω':>8s} {'med |err|/Ω':>11s} {'coverage':>8s} {'accept':>7s} {'flagged':>7s} "
            + (f"{'live kS/s':>9s} " if live else "") + "pareto")
    lines = [head, "-" * len(head)]
    for r, f in zip(rows, front):
        rate = "—" if r.live_rate_hz is None else f"{r.live_rate_hz / 1e3:.0f}"
        lines.append(f"{r.preset:9s} {r.model:12s} {r.n_reparam:9d} {r.members:7d} {r.fits_per_s_per_core:11.0f} "
                     f"{_pct(r.avg_rel_sigma):>8s} {_pct(r.median_abs_rel_error):>11s} {_pct(r.coverage):>8s} "
                     f"{_pct(r.acceptance):>7s} {_pct(r.flagged):>7s} " + (f"{rate:>9s} " if live else "")
                     + ("*" if f else ""))
    return "\n".join(lines)


def write_json(rows: Sequence[TradeoffRow], out_dir: Path) -> Path:
    """``out_dir/tradeoff.json``: a list of the rows, each with exactly :data:`ROW_KEYS`."""
    path = Path(out_dir) / "tradeoff.json"
    path.write_text(json.dumps([r.to_json() for r in rows], indent=2) + "\n")
    return path


def write_figure(rows: Sequence[TradeoffRow], out_dir: Path) -> Path | None:
    """``out_dir/tradeoff.png``: avg σ/Ω against fits/s/core (log), the Pareto front joined and
    ringed; None where matplotlib is missing. Rows without an avg σ/Ω are left out."""
    plt = agg_pyplot()
    if plt is None:
        return None
    front = pareto_front([(r.fits_per_s_per_core, r.avg_rel_sigma) for r in rows])
    fig, ax = plt.subplots(figsize=(7, 5), dpi=120)
    shown = [(r, f) for r, f in zip(rows, front) if r.avg_rel_sigma is not None]
    for r, _ in shown:
        ax.plot(r.fits_per_s_per_core, 100 * r.avg_rel_sigma, "o", ms=6)  # type: ignore[operator]
        ax.annotate(f"{r.model}/{r.preset} r{r.n_reparam} m{r.members}",
                    (r.fits_per_s_per_core, 100 * r.avg_rel_sigma), fontsize=7,  # type: ignore[operator]
                    xytext=(4, 4), textcoords="offset points")
    on = sorted((r for r, f in shown if f), key=lambda r: r.fits_per_s_per_core)
    if on:
        ax.plot([r.fits_per_s_per_core for r in on], [100 * r.avg_rel_sigma for r in on],  # type: ignore[operator]
                "k--", lw=0.8, marker="o", ms=12, mfc="none", label="Pareto front")
        ax.legend(loc="upper right", fontsize=8)
    ax.set_xscale("log")
    ax.set_xlabel("bursts fitted and estimated per second, one core (log)")
    ax.set_ylabel("avg σ/Ω, 50–800 rad/s (%)")
    ax.set_title("speed–accuracy trade-off (same held-out transits)")
    ax.grid(True, which="both", lw=0.3)
    fig.tight_layout()
    png = Path(out_dir) / "tradeoff.png"
    fig.savefig(png)
    plt.close(fig)
    return png


# --------------------------------------------------------------------------- reading a table


def bundled_tradeoff_path() -> Path:
    """The table measured for the bundled models (``tradeoff_bundled.json`` beside this module;
    the command that made it is in docs/tradeoff.md)."""
    from importlib import resources

    return Path(str(resources.files("angvel.instrument.regress") / "tradeoff_bundled.json"))


def load_tradeoff(path: str | Path | None = None) -> list[dict[str, Any]]:
    """The rows of a ``tradeoff.json`` (default: :func:`bundled_tradeoff_path`). Raises
    ParameterError naming the file when it is missing, not JSON, or not a list of objects with
    the keys of :data:`ROW_KEYS`."""
    p = Path(path) if path is not None else bundled_tradeoff_path()
    try:
        rows = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ParameterError(f"trade-off table {str(p)!r} cannot be read: {exc}") from exc
    if not isinstance(rows, list) or not all(isinstance(r, dict) and set(ROW_KEYS) <= set(r) for r in rows):
        raise ParameterError(f"trade-off table {str(p)!r} is not a list of rows with the keys {list(ROW_KEYS)}")
    return rows


def live_row(rows: Sequence[dict[str, Any]], preset: str, model: str) -> dict[str, Any] | None:
    """The row of ``rows`` a live run of ``model`` with ``preset`` gets: that pair, the
    preset's own n_reparam (what the live fitter does) — else the pair's smallest — and all the
    model's members (the most of the pair's rows). None when the table has no row of the pair."""
    pair = [r for r in rows if r["preset"] == preset and r["model"] == model]
    if not pair:
        return None
    want = PRESETS[preset].n_reparam if preset in PRESETS else 1
    same = [r for r in pair if r["n_reparam"] == want] or [r for r in pair if r["n_reparam"] == min(q["n_reparam"] for q in pair)]
    return max(same, key=lambda r: r["members"])
