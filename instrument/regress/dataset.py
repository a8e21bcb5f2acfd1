"""Training sets: simulated transits through the same detector and fitter as live data.

A set of N transits is split in chunks of ``chunk_size``; chunk k draws everything from a
generator seeded by SeedSequence([seed, k]), so the content does not depend on how many
workers computed it, on which scheduler (local processes, a Dask LocalCluster or a Dask
scheduler: :mod:`angvel.instrument.scheduler`), or in which order. Each chunk is a
scene's flow (:class:`FlowStream` with ``training_draws``: orbits over the training ranges, or a
``training.orbits = "flow"`` scene's flow with its axis and Ω drawn over them) run through
:func:`detect_bursts`; every detected burst
is parameterized up to ``n_reparam`` times with different random tails (the paper's
augmentation, Sec. 4.2). The HDF5 file holds one group per chunk, written when the chunk is
complete, so an interrupted run resumes where it stopped.

Layout of ``train.h5``::

    /                 attrs: spec (JSON), schema, scene_hash, angvel_version
    /chunks/00012/    attrs: complete
        features      (m, 29) float64   one row per accepted parameterization
        transit       (m,) int64        transit index within the chunk
        reparam       (m,) int64        0 = the detector's own tails
        omega, R, D, phi   (n,) float64 truth per transit (rad/s, px, px, rad)
        status        (n,) str          "" (≥ 1 accepted parameterization) or why not
        core_samples  (n,) int64        samples in the detected burst core (0 if none)
        noise_sigma   (n,) float64      the detector's noise σ for the burst, V (0 if none;
                                        absent in sets made before it existed)
"""

from __future__ import annotations

import functools
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from angvel.instrument import __version__
from angvel.instrument.regress.errors import DatasetError
from angvel.instrument.scheduler import SchedulerSpec, open_pool, parse_scheduler
from angvel.instrument.signal.analysis import analyze_burst, parameterize
from angvel.instrument.signal.detector import DetectorSettings, detect_bursts
from angvel.instrument.signal.features import FeatureSchema
from angvel.instrument.signal.presets import get_preset
from angvel.instrument.sim.scene import Scene, load_scene
from angvel.instrument.sim.simulator import Simulator
from angvel.instrument.sim.stream import CONDITION_COLUMNS, FlowStream


@dataclass(frozen=True)
class DatasetSpec:
    """What a training set is made of. scene: built-in name or TOML path; n_bursts: transits;
    seed: master seed; chunk_size: transits per chunk; preset: fitter preset; n_reparam:
    parameterizations per burst (paper: up to 3); schema_version: feature schema (1, 2 or 3);
    detector_scene: the scene whose burst-detector tuning is used (default: ``scene``'s own) —
    a held-out set of a changed scene is detected as a model's live run would detect it;
    flank_cut: the samples of each transit's power below this fraction of its peak are zeroed
    (:class:`FlowStream`'s ``flank_cut``; None: the flanks stay) — held-out sets of the flank test;
    measured_flow: draw the transits as a measurement of the scene's flow does (its own axis and
    Ω, :class:`FlowStream` without ``training_draws``) instead of as a training set — the
    simulated measurements of a stated flow (:mod:`angvel.instrument.regress.flowcal`)."""

    scene: str
    n_bursts: int
    seed: int
    chunk_size: int = 250
    preset: str = "balanced"
    n_reparam: int = 3
    schema_version: int = 1
    detector_scene: str | None = None
    flank_cut: float | None = None
    measured_flow: bool = False

    def __post_init__(self) -> None:
        if self.n_bursts < 1:
            raise DatasetError(f"n_bursts must be >= 1, got {self.n_bursts}")
        if self.chunk_size < 1:
            raise DatasetError(f"chunk_size must be >= 1, got {self.chunk_size}")
        if not 1 <= self.n_reparam <= 10:
            raise DatasetError(f"n_reparam must be in 1..10, got {self.n_reparam}")
        get_preset(self.preset)

    @property
    def n_chunks(self) -> int:
        return math.ceil(self.n_bursts / self.chunk_size)

    def chunk_transits(self, k: int) -> int:
        return min(self.chunk_size, self.n_bursts - k * self.chunk_size)


@dataclass
class ChunkResult:
    """One chunk's rows and truth (see the module docstring for the fields)."""

    index: int
    features: np.ndarray
    transit: np.ndarray
    reparam: np.ndarray
    omega: np.ndarray
    R: np.ndarray
    D: np.ndarray
    phi: np.ndarray
    status: list[str]
    core_samples: np.ndarray
    seconds: float = 0.0
    noise_sigma: np.ndarray | None = None
    conditions: dict[str, np.ndarray] | None = None


@functools.lru_cache(maxsize=2)
def _simulator(scene: Scene) -> Simulator:
    """One simulator per scene in each worker process, so that its blurred field and field
    bank (:mod:`angvel.instrument.sim.fieldbank`) are built once, not once per chunk. A cache
    only: a chunk's content does not depend on which chunks its process computed before."""
    return Simulator(scene)


def simulate_chunk(scene: Scene, settings: DetectorSettings, spec: DatasetSpec, k: int) -> ChunkResult:
    """Simulate, detect and parameterize chunk ``k`` of ``spec`` (pure function of its inputs).

    BLAS runs on one thread here: a multi-threaded BLAS sums in an order that depends on how it
    splits the work, and a fit that ends on another iterate moved r² by ~3e-9 (1 row in ~900),
    so a set was not the same bit for bit from one run to the next (the fits' other dependence,
    on what lies in the heap, is gone with :data:`angvel.instrument.signal.fitter.MINPACK_PAD`).
    The chunks themselves run in parallel, so nothing is lost."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        return _simulate_chunk(scene, settings, spec, k)


def _simulate_chunk(scene: Scene, settings: DetectorSettings, spec: DatasetSpec, k: int) -> ChunkResult:
    t0 = time.perf_counter()
    rng = np.random.default_rng(np.random.SeedSequence([spec.seed, k]))
    stream_rng, tail_rng = rng.spawn(2)
    n = spec.chunk_transits(k)
    # every transit draws the scene's per-run nuisances anew, so a set covers the envelope
    stream = FlowStream(scene, stream_rng, n_transits=n, simulator=_simulator(scene), per_transit_runs=True,
                        flank_cut=spec.flank_cut, training_draws=not spec.measured_flow)
    signal = stream.read_to_end()
    bursts = detect_bursts(signal, settings)
    schema = FeatureSchema(scene.fit_slots, spec.schema_version)
    preset = get_preset(spec.preset)
    truth = stream.truth
    starts = np.array([t.start for t in truth])
    # Which transit does each burst core overlap most?
    owners: dict[int, list[int]] = {}
    for i, b in enumerate(bursts):
        lo = max(0, int(np.searchsorted(starts, b.core_start, side="right")) - 1)
        best, best_overlap = None, 0
        for j in range(lo, min(lo + 3, n)):
            ov = min(b.core_stop, truth[j].stop) - max(b.core_start, truth[j].start)
            if ov > best_overlap:
                best, best_overlap = j, ov
        if best is not None:
            owners.setdefault(best, []).append(i)
    rows, tr_idx, rp_idx = [], [], []
    status = []
    core = np.zeros(n, dtype=np.int64)
    noise = np.zeros(n)
    for j in range(n):
        idx = owners.get(j, [])
        if not idx:
            status.append("not detected")
            continue
        if len(idx) > 1:
            status.append("split by the detector")
            continue
        b = bursts[idx[0]]
        core[j] = b.core_stop - b.core_start
        noise[j] = b.noise_sigma
        others = [t for t in truth if b.core_start < t.stop and b.core_stop > t.start and t.index != j]
        if others:
            status.append("merged with another transit")
            continue
        if not b.ok:
            status.append(b.reason)
            continue
        first = analyze_burst(b, scene.fs, schema, preset, settings.tail_seed)
        got = 0
        if first.accepted:
            rows.append(first.features)
            tr_idx.append(j)
            rp_idx.append(0)
            got += 1
        reason = first.reason
        for r in range(1, spec.n_reparam):
            _, _, samples = b.with_tails(tail_rng)
            _, feats = parameterize(samples, b, scene.fs, schema, preset)  # the schema's fit (v3: K = 2|l|)
            if feats is not None:
                rows.append(feats)
                tr_idx.append(j)
                rp_idx.append(r)
                got += 1
        status.append("" if got else reason or "no accepted parameterization")
    width = len(schema)
    return ChunkResult(
        index=k,
        features=np.array(rows, dtype=np.float64).reshape(-1, width),
        transit=np.array(tr_idx, dtype=np.int64),
        reparam=np.array(rp_idx, dtype=np.int64),
        omega=np.array([t.omega for t in truth]),
        R=np.array([t.R for t in truth]),
        D=np.array([t.D for t in truth]),
        phi=np.array([t.phi for t in truth]),
        status=status,
        core_samples=core,
        seconds=time.perf_counter() - t0,
        noise_sigma=noise,
        conditions=_conditions(truth),
    )


def _conditions(truth: list) -> dict[str, np.ndarray]:
    """Each transit's simulated conditions (:data:`~angvel.instrument.sim.stream.CONDITION_COLUMNS`:
    particle radius, noise σ, gain, waist, …) as float64 columns, NaN where a value is None."""
    return {c: np.array([np.nan if getattr(t, c) is None else float(getattr(t, c)) for t in truth])
            for c in CONDITION_COLUMNS}


def _spec_json(spec: DatasetSpec, scene: Scene) -> str:
    d = asdict(spec)
    if d["detector_scene"] is None:
        del d["detector_scene"]  # files made before the key existed resume as before
    if d["flank_cut"] is None:
        del d["flank_cut"]
    if not d["measured_flow"]:
        del d["measured_flow"]
    return json.dumps({"spec": d, "scene_hash": scene.content_hash()}, sort_keys=True)


def _completed_chunks(h5, spec_json: str) -> set[int]:
    stored = h5.attrs.get("spec")
    if stored is not None and stored != spec_json:
        raise DatasetError(
            f"{h5.filename} was made with another specification ({stored}); "
            "use a new --out or the same options to resume"
        )
    done = set()
    if "chunks" in h5:
        for name, grp in h5["chunks"].items():
            if grp.attrs.get("complete", False):
                done.add(int(name))
    return done


def _write_chunk(h5, res: ChunkResult) -> None:
    import h5py

    grp_name = f"chunks/{res.index:05d}"
    if grp_name in h5:
        del h5[grp_name]  # an incomplete group from an interrupted run
    g = h5.create_group(grp_name)
    for name in ("features", "transit", "reparam", "omega", "R", "D", "phi", "core_samples", "noise_sigma"):
        if getattr(res, name) is not None:
            g.create_dataset(name, data=getattr(res, name))
    for name, col in (res.conditions or {}).items():
        g.create_dataset(f"conditions/{name}", data=col)
    g.create_dataset("status", data=np.array(res.status, dtype=object), dtype=h5py.string_dtype())
    g.attrs["complete"] = True
    h5.flush()


def build_dataset(
    spec: DatasetSpec,
    out: str | os.PathLike,
    workers: int | None = None,
    scheduler: str | SchedulerSpec | Any | None = None,
    progress: Callable[[int, float], None] | None = None,
) -> Path:
    """Create (or resume) the training set ``out`` for ``spec``.

    scheduler: where the chunks are computed, in the ``--scheduler`` vocabulary of
    :mod:`angvel.instrument.scheduler` (``"processes"``, the default; ``"local"``, a Dask
    LocalCluster; a Dask scheduler address ``tcp://host:8786``), a parsed SchedulerSpec, or
    an open ``distributed.Client``. workers: processes for ``processes`` and ``local``
    (default: all cores; 1 with ``processes``, or a single chunk left to do, runs in this
    process). The file's content is the same whichever scheduler and how many workers compute
    it (each chunk is seeded on its own). progress(transits_done, seconds) is called after
    each chunk. Raises DatasetError for a file made with another specification and
    SchedulerError for a scheduler that cannot be used.
    """
    import h5py

    if isinstance(scheduler, str) or scheduler is None:
        scheduler = parse_scheduler(scheduler)  # bad values fail before any file is touched
    scene = load_scene(spec.scene)
    settings = DetectorSettings.for_scene(load_scene(spec.detector_scene) if spec.detector_scene else scene)
    out = Path(out)
    spec_json = _spec_json(spec, scene)
    with h5py.File(out, "a") as h5:
        done = _completed_chunks(h5, spec_json)
        h5.attrs["spec"] = spec_json
        h5.attrs["schema"] = FeatureSchema(scene.fit_slots, spec.schema_version).id
        h5.attrs["scene_hash"] = scene.content_hash()
        h5.attrs["scene"] = json.dumps(scene.to_dict())
        h5.attrs["angvel_version"] = __version__
        todo = [k for k in range(spec.n_chunks) if k not in done]
        t0 = time.perf_counter()
        n_done = sum(spec.chunk_transits(k) for k in done)
        if progress is not None:
            progress(n_done, 0.0)
        if not todo:
            return out
        if isinstance(scheduler, SchedulerSpec) and scheduler.kind == "processes" and len(todo) == 1:
            workers = 1  # no pool for a single chunk
        with open_pool(scheduler, workers) as pool:
            for res in pool.map_unordered(simulate_chunk, [(scene, settings, spec, k) for k in todo]):
                _write_chunk(h5, res)
                n_done += spec.chunk_transits(res.index)
                if progress is not None:
                    progress(n_done, time.perf_counter() - t0)
    return out


@dataclass
class TrainingSet:
    """A training set loaded in memory: one row per accepted parameterization.

    features (m, F); omega, R, D, phi: truth of the row's transit; burst: a global transit
    id (chunk · chunk_size + transit); reparam: parameterization number; core_samples:
    samples in the row's burst core; noise_sigma: the detector's noise σ of the row's burst (V;
    None for a set made before it was stored); conditions: the row's transit's simulated
    conditions by name (particle_radius px, noise_std V, gain, offset V, waist, imbalance,
    phase_error rad, ellipticity, ellipticity_angle rad, pedestal, pixel_snap as 0/1; the truth
    table's columns, NaN where the scene does not set one), or None for a set made before they
    were stored; status: per
    transit; schema: feature schema id; spec: the DatasetSpec as a dict; scene_hash.
    """

    features: np.ndarray
    omega: np.ndarray
    R: np.ndarray
    D: np.ndarray
    phi: np.ndarray
    burst: np.ndarray
    reparam: np.ndarray
    core_samples: np.ndarray
    status: list[str] = field(repr=False)
    schema: str = ""
    spec: dict = field(default_factory=dict)
    scene_hash: str = ""
    scene: dict = field(default_factory=dict)
    noise_sigma: np.ndarray | None = None
    conditions: dict[str, np.ndarray] | None = None

    @property
    def n_transits(self) -> int:
        return len(self.status)

    @property
    def acceptance(self) -> float:
        """Fraction of transits with at least one accepted parameterization."""
        return sum(1 for s in self.status if s == "") / max(self.n_transits, 1)


def load_dataset(path: str | os.PathLike) -> TrainingSet:
    """Read a training set written by :func:`build_dataset`.

    Raises DatasetError naming the file if it is missing, not HDF5, incomplete or empty.
    """
    import h5py

    path = Path(path)
    if not path.exists():
        raise DatasetError(f"training set {str(path)!r} does not exist")
    try:
        h5 = h5py.File(path, "r")
    except OSError as exc:
        raise DatasetError(f"training set {str(path)!r} is not a readable HDF5 file: {exc}") from exc
    with h5:
        if "spec" not in h5.attrs or "chunks" not in h5:
            raise DatasetError(f"training set {str(path)!r} has no angvel dataset in it")
        meta = json.loads(h5.attrs["spec"])
        spec = meta["spec"]
        n_chunks = math.ceil(spec["n_bursts"] / spec["chunk_size"])
        cols: dict[str, list] = {
            k: [] for k in ("features", "omega", "R", "D", "phi", "burst", "reparam", "core_samples")
        }
        status: list[str] = []
        noise: list[np.ndarray] | None = []
        conds: dict[str, list[np.ndarray]] | None = {c: [] for c in CONDITION_COLUMNS}
        missing = []
        for k in range(n_chunks):
            name = f"{k:05d}"
            g = h5["chunks"].get(name)
            if g is None or not g.attrs.get("complete", False):
                missing.append(k)
                continue
            t = g["transit"][()]
            cols["features"].append(g["features"][()])
            for key in ("omega", "R", "D", "phi", "core_samples"):
                cols[key].append(g[key][()][t])
            cols["burst"].append(k * spec["chunk_size"] + t)
            cols["reparam"].append(g["reparam"][()])
            if noise is not None:
                noise = noise + [g["noise_sigma"][()][t]] if "noise_sigma" in g else None
            if conds is not None:
                if "conditions" in g:
                    for c in conds:
                        conds[c].append(g["conditions"][c][()][t])
                else:
                    conds = None  # a set made before the conditions were stored
            status += [s.decode() if isinstance(s, bytes) else str(s) for s in g["status"][()]]
        if missing:
            raise DatasetError(
                f"training set {str(path)!r} is incomplete: chunks {missing[:5]}{'…' if len(missing) > 5 else ''} "
                "missing (resume it with the same angvel dataset command)"
            )
        feats = np.concatenate(cols["features"]) if cols["features"] else np.empty((0, 0))
        if feats.shape[0] == 0:
            raise DatasetError(f"training set {str(path)!r} holds no accepted parameterization")
        return TrainingSet(
            features=feats,
            omega=np.concatenate(cols["omega"]),
            R=np.concatenate(cols["R"]),
            D=np.concatenate(cols["D"]),
            phi=np.concatenate(cols["phi"]),
            burst=np.concatenate(cols["burst"]),
            reparam=np.concatenate(cols["reparam"]),
            core_samples=np.concatenate(cols["core_samples"]),
            status=status,
            schema=str(h5.attrs["schema"]),
            spec=spec,
            scene_hash=str(h5.attrs["scene_hash"]),
            scene=json.loads(h5.attrs["scene"]),
            noise_sigma=np.concatenate(noise) if noise else None,
            conditions={c: np.concatenate(v) for c, v in conds.items()} if conds else None,
        )


def first_parameterizations(ts: TrainingSet, n: int) -> TrainingSet:
    """``ts`` with only the first ``n`` parameterizations of each burst (rows with reparam < n);
    its ``spec`` then says ``n_reparam`` = min(n, the set's). Parameterization 0 is the live
    path's fit (the detector's own tails), so cutting a set to ``n = 1`` gives the rows a set
    made with ``--reparam 1`` and the same seed has. Why cut: a v4 input is an integral over the
    burst's core, which the random tails do not move, so a burst's parameterizations differ only
    in ``r2``, ``max_error`` and ``peak_snr`` (by < 0.25 of their spread) — near-copies that cost
    training time and add no transits. A transit left without a row becomes a rejected transit
    (status ``"first parameterization rejected"``, or ``"first n parameterizations rejected"``).
    Raises DatasetError for an n that is not an integer >= 1."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise DatasetError(f"the number of parameterizations to keep must be an integer >= 1, got {n!r}")
    have = int(ts.spec.get("n_reparam", 1))
    if n >= have:
        return ts
    keep = ts.reparam < n
    status = list(ts.status)
    # a burst id is its transit's place in the status list (chunks hold chunk_size transits)
    for b in np.setdiff1d(ts.burst, ts.burst[keep]):
        status[int(b)] = "first parameterization rejected" if n == 1 else f"first {n} parameterizations rejected"
    spec = dict(ts.spec, n_reparam=n)
    return replace(
        ts, features=ts.features[keep], omega=ts.omega[keep], R=ts.R[keep], D=ts.D[keep], phi=ts.phi[keep],
        burst=ts.burst[keep], reparam=ts.reparam[keep], core_samples=ts.core_samples[keep], status=status,
        spec=spec, noise_sigma=None if ts.noise_sigma is None else ts.noise_sigma[keep],
        conditions=None if ts.conditions is None else {c: v[keep] for c, v in ts.conditions.items()})


def combine_training_sets(sets: Sequence[TrainingSet], names: Sequence[str] | None = None) -> TrainingSet:
    """One training set from several made with different seeds (more data without rebuilding).

    The sets must share the feature schema, the scene (hash), the fitter preset and the
    number of parameterizations per burst; transit ids are renumbered so that bursts stay
    distinct (the validation split is by burst). The combined ``spec`` keeps the shared
    fields, sums ``n_bursts`` and lists every part's seed under ``seeds`` (so ``angvel
    evaluate`` refuses all of them). Raises DatasetError naming the first mismatching set.
    """
    if not sets:
        raise DatasetError("no training set given")
    labels = list(names) if names is not None else [f"set {k}" for k in range(len(sets))]
    first = sets[0]
    if len(sets) == 1:
        return first
    for label, ts in zip(labels[1:], sets[1:]):
        for what, a, b in (
            ("feature schema", first.schema, ts.schema),
            ("scene", first.scene_hash, ts.scene_hash),
            ("fitter preset", first.spec.get("preset"), ts.spec.get("preset")),
            ("parameterizations per burst", first.spec.get("n_reparam"), ts.spec.get("n_reparam")),
        ):
            if a != b:
                raise DatasetError(f"training set {label!r} has {what} {b!r}, {labels[0]!r} has {a!r}")
    seeds = [s.spec.get("seed") for s in sets]
    if len(set(seeds)) != len(seeds):
        raise DatasetError(f"training sets share a seed ({seeds}): the same transits would be used twice")
    offset = 0
    bursts = []
    for ts in sets:
        bursts.append(ts.burst + offset)
        offset += int(ts.spec.get("n_bursts", ts.n_transits))
    spec = {k: v for k, v in first.spec.items() if k not in ("seed", "n_bursts")}
    spec.update(n_bursts=offset, seeds=seeds, seed=None)
    cat = lambda attr: np.concatenate([getattr(s, attr) for s in sets])  # noqa: E731
    return TrainingSet(
        features=cat("features"),
        omega=cat("omega"),
        R=cat("R"),
        D=cat("D"),
        phi=cat("phi"),
        burst=np.concatenate(bursts),
        reparam=cat("reparam"),
        core_samples=cat("core_samples"),
        status=[s for ts in sets for s in ts.status],
        schema=first.schema,
        spec=spec,
        scene_hash=first.scene_hash,
        scene=first.scene,
        noise_sigma=cat("noise_sigma") if all(s.noise_sigma is not None for s in sets) else None,
        conditions=({c: np.concatenate([s.conditions[c] for s in sets]) for c in first.conditions}
                    if all(s.conditions is not None for s in sets) else None),
    )
