"""A beam-design study: which probe measures Ω best (paper Sec. 7's open question).

A study file (TOML) names a **base** scene — the common particle, detector, sampling, grid
and orbit ranges — and a list of **designs**, each a probe beam (any ``[beam]`` table of a
scene file: petals over l, p, w0 and relative phase, a ring, LDV fringes, unequal-weight LG
superpositions, pseudo-random phase patterns) or two of them multiplexed
(:class:`~angvel.instrument.sim.multiplex.MultiplexedPair`: ``alternate`` — the SLM switches
between bursts; ``within_burst`` — a DMD in the probe path switches at kHz rates)::

    [study]
    name = "starter"
    base = "paper"
    seed = 2027

    [[design]]
    name = "petal-l4"
    beam = { kind = "petal", l = 4, w0 = 93.84 }

    [[design]]
    name = "petal-l4+ring"
    multiplex = { mode = "within_burst", pattern_rate_hz = 4000.0 }
    beams = [ { kind = "petal", l = 4, w0 = 93.84 }, { kind = "ring", l = 4, w0 = 93.84 } ]

Every design gets the base scene with its own beam and orbit ranges that assume no symmetry
of the probe: φ over the full turn and both senses of rotation (the paper's φ sector and one
sense rest on the petals' symmetry, which other probes do not have). Per design
(:func:`run_design`):

1. the **information limit** (:mod:`angvel.instrument.information`): the Fig. 5 average of the
   rms Cramér–Rao bound on σ_Ω/Ω over orbits drawn from the ranges;
2. **R_c** (Sec. 6.1), the **near-ambiguous fraction** (Fig. 6) and whether the probe can
   **tell cw from ccw** (:mod:`angvel.instrument.design.geometry`);
3. the **quick model** (:mod:`angvel.instrument.design.quick`): σ/Ω from burst-shape features
   without fits, and its direction accuracy;
4. the **hologram** on the project's SLM model and its diffraction efficiency η (Sec. 6.3;
   :func:`~angvel.instrument.optics.probe_holograms.probe_efficiency`);
5. with ``--budget full``, a **fitted model** (``angvel model build`` on the design's scene),
   for the designs in rank order.

Each design's result is cached in ``OUT/designs/NAME-KEY/result.json`` by a content hash of
everything it depends on (the design, the base scene's content hash, the budget, the seed and
:data:`STUDY_VERSION`), so an interrupted or extended study resumes. Every draw comes from a
generator seeded by (seed, design key), and each design runs with one BLAS/OpenMP thread, so
a design's result does not depend on where it ran: processes, a LocalCluster or a remote one.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from angvel.instrument.errors import ParameterError

#: Bump when what a design's result means changes: older cached results are then recomputed.
STUDY_VERSION = 1


@dataclass(frozen=True)
class Budget:
    """How much each design gets. limit_transits: orbits for the information limit;
    rc_points: common points for R_c; ambiguity_test, ambiguity_library: bursts compared for
    near-twins; train, heldout: bursts for the quick model; full_bursts, full_eval: transits of
    the fitted model's training and held-out sets (``full`` only, else 0)."""

    name: str
    limit_transits: int
    rc_points: int
    ambiguity_test: int
    ambiguity_library: int
    train: int
    heldout: int
    full_bursts: int = 0
    full_eval: int = 0


#: The budgets ``--budget`` names. ``quick`` ranks ~10 designs on 2 cores in well under 30 min.
BUDGETS = {
    "quick": Budget("quick", limit_transits=500, rc_points=16, ambiguity_test=300, ambiguity_library=2000,
                    train=12000, heldout=2000),
    # the same measurements as quick (so a full study resumes a quick one from its cache) plus
    # a fitted model per design, best first
    "full": Budget("full", limit_transits=500, rc_points=16, ambiguity_test=300, ambiguity_library=2000,
                   train=12000, heldout=2000, full_bursts=20_000, full_eval=2000),
}


@dataclass(frozen=True)
class Design:
    """One candidate probe. name: unique, used for files; beams: one ``[beam]`` table, or two
    for a multiplexed pair; multiplex: the pair's table (``mode`` and its timing, see
    :class:`~angvel.instrument.sim.multiplex.MultiplexedPair`) or None; description: free text."""

    name: str
    beams: tuple
    multiplex: dict | None = None
    description: str = ""

    def to_dict(self) -> dict:
        """As the study file's ``[[design]]`` table."""
        d: dict = {"name": self.name, "description": self.description}
        if self.multiplex is None:
            d["beam"] = dict(self.beams[0])
        else:
            d["beams"] = [dict(b) for b in self.beams]
            d["multiplex"] = dict(self.multiplex)
        return d


@dataclass(frozen=True)
class StudySpec:
    """A study: name, base (a built-in scene name or a scene file), seed, designs."""

    name: str
    base: str
    seed: int
    designs: tuple[Design, ...]
    source: str = ""


_DESIGN_KEYS = {"name", "description", "beam", "beams", "multiplex"}


def load_study(path: str | Path) -> StudySpec:
    """Read a study file (module docstring). A relative ``base`` scene file is resolved beside
    the study file. Raises ParameterError naming the file and the bad key or value."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ParameterError(f"study file {str(p)!r} could not be read: {exc}") from exc
    study = data.get("study")
    if not isinstance(study, dict):
        raise ParameterError(f"study file {str(p)!r} needs a [study] table with name, base and seed")
    unknown = set(study) - {"name", "base", "seed"}
    if unknown:
        raise ParameterError(f"study file {str(p)!r}: unknown [study] key(s) {sorted(unknown)}")
    base = str(study.get("base", "paper"))
    if base.endswith(".toml") and not Path(base).is_absolute():
        base = str((p.parent / base).resolve())
    seed = study.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ParameterError(f"study file {str(p)!r}: [study] seed must be an integer >= 0, got {seed!r}")
    designs = []
    for i, t in enumerate(data.get("design", [])):
        where = f"{p.name}: design[{i}]"
        if not isinstance(t, dict):
            raise ParameterError(f"{where} must be a table")
        bad = set(t) - _DESIGN_KEYS
        if bad:
            raise ParameterError(f"{where}: unknown key(s) {sorted(bad)}; allowed: {sorted(_DESIGN_KEYS)}")
        name = t.get("name")
        if not isinstance(name, str) or not name or any(c in name for c in "/\\ "):
            raise ParameterError(f"{where}: name must be a non-empty string without '/', '\\' or spaces, got {name!r}")
        if ("beam" in t) == ("beams" in t):
            raise ParameterError(f"{where} ({name}): give either beam (one probe) or beams (a multiplexed pair)")
        if "beam" in t:
            if "multiplex" in t:
                raise ParameterError(f"{where} ({name}): multiplex needs beams = [two beams]")
            beams = (dict(t["beam"]),)
            mux = None
        else:
            beams = tuple(dict(b) for b in t["beams"])
            if len(beams) != 2 or "multiplex" not in t:
                raise ParameterError(f"{where} ({name}): a multiplexed design needs beams = [two beams] and a "
                                     "multiplex table")
            mux = dict(t["multiplex"])
        designs.append(Design(name, beams, mux, str(t.get("description", ""))))
    if not designs:
        raise ParameterError(f"study file {str(p)!r} has no [[design]]")
    names = [d.name for d in designs]
    if len(set(names)) != len(names):
        raise ParameterError(f"study file {str(p)!r}: design names repeat: {sorted(n for n in set(names) if names.count(n) > 1)}")
    return StudySpec(str(study.get("name", p.stem)), base, seed, tuple(designs), str(p))


# --- a design's scenes and sources --------------------------------------------------------------


def design_scenes(design: Design, base_dict: dict) -> list:
    """The design's scene(s): the base scene (as a dict, :meth:`Scene.to_dict`) with each of the
    design's beams, φ over the full turn and both senses of rotation. Raises SceneError for a
    bad beam table."""
    from angvel.instrument.sim.scene import scene_from_dict

    out = []
    for k, beam in enumerate(design.beams):
        d = json.loads(json.dumps(base_dict))
        d["name"] = design.name if len(design.beams) == 1 else f"{design.name}[{k}]"
        d["description"] = design.description
        d["beam"] = dict(beam)
        d["training"]["phi"] = [0.0, 2 * math.pi]
        d["training"]["direction"] = "both"
        d.pop("nuisance", None)  # a design is compared at the base's nominal conditions
        out.append(scene_from_dict(d))
    return out


class WithinBurstSource:
    """The noiseless burst of a probe whose two patterns alternate within the burst (a DMD at
    f_p): each sample takes the collected power of the pattern lit at its time, zero in a dark
    gap. The pattern clock starts when the particle enters the grid (the DAQ is triggered by the
    DMD, so the clock's phase is known; a fixed phase keeps the comparison deterministic).
    scene: the first pattern's scene (for f_s, grid, particle, detector)."""

    def __init__(self, scenes: list, pair) -> None:
        from angvel.instrument.sim.simulator import Simulator

        self.scene = scenes[0]
        self.pair = pair
        self._sims = [Simulator(s) for s in scenes]

    def pattern_of(self, n: int) -> np.ndarray:
        """Which pattern (0, 1, or −1 dark) each of n samples from the grid entry is under."""
        return self.pair.pattern_at(np.arange(n, dtype=np.float64) / self.scene.fs)

    def clean_power(self, trajectory):
        """(GridPass, power px²) of the multiplexed transit (class docstring)."""
        gp, a = self._sims[0].clean_power(trajectory)
        _, b = self._sims[1].clean_power(trajectory)
        which = self.pattern_of(a.size)
        return gp, np.where(which == 0, a, np.where(which == 1, b, 0.0))


def _mux_bound(limits: list, source: WithinBurstSource, trajectory):
    """The Cramér–Rao bound of a within-burst multiplexed transit: each sample's mean and
    Jacobian from the pattern lit at its time (a dark sample carries no signal)."""
    p = limits[0].model.parameters_of(trajectory)
    parts = [lim.model.mean_and_jacobian(p, lim.parameters) for lim in limits]
    which = source.pattern_of(p.n_samples)
    off = limits[0].scene.detector.offset + p.offset
    mu = np.where(which == 0, parts[0][0], np.where(which == 1, parts[1][0], off))
    J = np.where((which == 0)[:, None], parts[0][1], np.where((which == 1)[:, None], parts[1][1], 0.0))
    if "offset" in limits[0].parameters:  # a dark sample still reads the offset
        J[which == -1, limits[0].parameters.index("offset")] = 1.0
    P = np.where(which == 0, parts[0][2], np.where(which == 1, parts[1][2], 0.0))
    peak = max(lim.model.field_peak() for lim in limits)
    return limits[0].bound_of_signal(p, mu, J, P, peak)


# --- one design ---------------------------------------------------------------------------------


def design_key(design: Design, base_hash: str, budget: Budget, seed: int) -> str:
    """The content hash (hex, 64) a design's cached result is filed under: of the design, the
    base scene's content hash, the budget's measurement counts (not its name nor its fitted-model
    sizes: a full study reuses a quick one's measurements), the seed and :data:`STUDY_VERSION`."""
    counts = {k: v for k, v in asdict(budget).items() if k not in ("name", "full_bursts", "full_eval")}
    blob = json.dumps({"design": design.to_dict(), "base": base_hash, "budget": counts, "seed": seed,
                       "version": STUDY_VERSION}, sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()


def _simulate_bursts(source, scene, orbits, rng: np.random.Generator, pattern: np.ndarray | None):
    """The quick model's bursts of ``orbits`` through ``source`` (one per orbit, or per orbit the
    source of its pattern), with the detector's noise drawn from ``rng``."""
    from angvel.instrument.design.quick import BurstSet, burst_features, core_span
    from angvel.instrument.errors import TrajectoryError

    feats, om, pat, ncore = [], [], [], []
    for k, tr in enumerate(orbits.trajectories()):
        src = source if pattern is None else source[int(pattern[k])]
        try:
            _, power = src.clean_power(tr)
        except TrajectoryError:
            continue
        span = core_span(power)
        if span is None:
            continue
        a, b = span
        det = src.scene.detector
        sig = det.apply(power[a:b], src.scene.fs, rng)
        feats.append(burst_features(sig, src.scene.fs, det.offset))
        om.append(tr.omega)
        pat.append(0 if pattern is None else int(pattern[k]))
        ncore.append(b - a)
    return BurstSet(np.array(feats), np.array(om), np.array(pat, dtype=np.int64), np.array(ncore))


#: A stricter twin level than Sec. 6.1's 0.98, reported beside it: at 0.98 Eq. 2 already calls
#: most bursts of the paper scene twins of a burst of another |Ω| (the R–Ω trade of Sec. 6.1).
STRICT_TWIN = 0.995


def _with_strict(amb: dict) -> dict:
    """``amb`` (:meth:`Ambiguity.to_json`) with ``fraction_strict``: the fraction of test bursts
    whose best twin correlates at :data:`STRICT_TWIN` or more (from the per-test maxima)."""
    best = [c for c in amb["max_correlation"] if c is not None]
    n = amb["n_test"]  # the usable test orbits
    amb["strict_threshold"] = STRICT_TWIN
    amb["fraction_strict"] = (sum(c >= STRICT_TWIN for c in best) / n) if n > 0 else None
    return amb


def run_design(design: Design, base_dict: dict, budget: Budget, seed: int, key: str) -> dict:
    """Every measurement of one design (module docstring) as a JSON-ready dict. Deterministic in
    its arguments. Raises SceneError / ParameterError for a bad design."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):
        return _run_design(design, base_dict, budget, seed, key)


def _run_design(design: Design, base_dict: dict, budget: Budget, seed: int, key: str) -> dict:
    import time

    from angvel.instrument.design import geometry
    from angvel.instrument.design.quick import fit_and_evaluate
    from angvel.instrument.information import InformationLimit, bin_bounds
    from angvel.instrument.errors import TrajectoryError
    from angvel.instrument.sim.multiplex import MultiplexedPair
    from angvel.instrument.sim.sampler import sample_orbits
    from angvel.instrument.sim.simulator import Simulator

    t0 = time.perf_counter()
    times: dict[str, float] = {}

    def lap(what: str) -> None:
        nonlocal t0
        now = time.perf_counter()
        times[what] = round(now - t0, 2)
        t0 = now

    scenes = design_scenes(design, base_dict)
    rng = np.random.default_rng([seed, int(key[:12], 16)])
    r_limit, r_rc, r_test, r_lib, r_train, r_held, r_noise, r_pattern = rng.spawn(8)
    pair = None
    if design.multiplex is not None:
        t = dict(design.multiplex)
        pair = MultiplexedPair(scenes[0].beam, scenes[1].beam, **t)
    mode = None if pair is None else pair.mode
    sims = [Simulator(s) for s in scenes]
    limits = [InformationLimit(s) for s in scenes]
    result: dict[str, Any] = {"name": design.name, "key": key, "design": design.to_dict(),
                              "multiplex": None if pair is None else pair.describe(), "budget": budget.name}

    # 1. the information limit
    main = scenes[0]
    orbits = sample_orbits(main, budget.limit_transits, r_limit)
    which = r_pattern.integers(0, 2, size=len(orbits)) if mode == "alternate" else None
    mux_source = WithinBurstSource(scenes, pair) if mode == "within_burst" else None
    bounds = []
    for k, tr in enumerate(orbits.trajectories()):
        try:
            if mux_source is not None:
                bounds.append(_mux_bound(limits, mux_source, tr))
            else:
                bounds.append(limits[0 if which is None else int(which[k])].bound_of(tr))
        except TrajectoryError:
            continue
    result["information_limit"] = bin_bounds(bounds, limits[0].parameters[5:]).to_json()
    lap("information_limit")

    # 2. geometry: R_c, near-ambiguous bursts, direction
    sources = [mux_source] if mux_source is not None else sims
    result["critical_radius"] = [geometry.critical_radius(src, r_rc.spawn(1)[0], n_points=budget.rc_points).to_json()
                                 for src in sources]
    test = sample_orbits(main, budget.ambiguity_test, r_test)
    library = sample_orbits(main, budget.ambiguity_library, r_lib)
    result["ambiguity"] = [_with_strict(geometry.ambiguity_fraction(src, test, library).to_json()) for src in sources]
    result["direction_symmetry"] = [geometry.direction_symmetry(s.beam, s.grid).to_json() for s in scenes]
    lap("geometry")

    # 3. the quick model
    tr_orbits = sample_orbits(main, budget.train, r_train)
    he_orbits = sample_orbits(main, budget.heldout, r_held)
    if mode == "alternate":
        p_tr = r_pattern.integers(0, 2, size=len(tr_orbits))
        p_he = r_pattern.integers(0, 2, size=len(he_orbits))
        train = _simulate_bursts(sims, main, tr_orbits, r_noise, p_tr)
        held = _simulate_bursts(sims, main, he_orbits, r_noise, p_he)
    else:
        src = mux_source if mux_source is not None else sims[0]
        train = _simulate_bursts(src, main, tr_orbits, r_noise, None)
        held = _simulate_bursts(src, main, he_orbits, r_noise, None)
    result["quick_model"] = fit_and_evaluate(train, held, seed, n_patterns=2 if mode == "alternate" else 1).to_json()
    lap("quick_model")

    # 4. the hologram on the SLM
    result["hologram"] = [_hologram(s.beam, mode) for s in scenes]
    lap("hologram")
    if pair is not None:
        tau = float(np.median(train.n_core)) / main.fs if len(train) else 0.0
        share = pair.burst_share(tau) if tau > 0 and (mode == "alternate" or tau >= pair.revisit_s) else None
        result["multiplex_share"] = None if share is None else asdict(share)
        result["median_burst_s"] = tau
    result["seconds"] = times
    return result


def _hologram(beam, mode: str | None) -> dict:
    """The beam's hologram on the project's SLM model (the virtual bench's) and its η; a reason
    instead when the SLM cannot make it."""
    from angvel.instrument.optics.errors import OpticsError
    from angvel.instrument.optics.probe_holograms import probe_efficiency
    from angvel.instrument.optics.slm_models import slm_model

    out: dict = {"slm_model": SLM_MODEL}
    if mode == "within_burst":
        out["note"] = ("within a burst the patterns come from a DMD in the probe path (the SLM settles in "
                       "0.15–0.3 s); η here is the SLM hologram of the pattern, not the DMD's")
    from angvel.instrument.optics.probe_holograms import ProbeOptics
    from angvel.instrument.sim.beams import RandomPhaseBeam

    # a speckle field's spectrum is broad: on the SDE1024 (0.8π stroke, no direct display) its
    # carrier must be finer than the 8 px that suits an LG beam
    optics = ProbeOptics(carrier_period_px=5.0) if isinstance(beam, RandomPhaseBeam) else ProbeOptics()
    out["carrier_period_px"] = optics.carrier_period_px
    try:
        out.update(probe_efficiency(beam, slm_model(SLM_MODEL), optics).describe())
    except OpticsError as exc:
        out["efficiency"] = None
        out["reason"] = str(exc)
    return out


#: The SLM the study's holograms are designed for (the virtual bench's panel).
SLM_MODEL = "SDE1024"


# --- the study ----------------------------------------------------------------------------------


@dataclass
class StudyResult:
    """A finished study: spec, budget, per-design results in the study file's order, the rank
    order (design names, best first) and where its files are."""

    spec: StudySpec
    budget: Budget
    results: list
    ranking: list
    out: Path
    reused: list = field(default_factory=list)


def rank_key(r: dict, by_fitted: bool = False) -> tuple:
    """How designs rank: the quick model's Fig. 5 average σ/Ω — the one every design has — then the
    information limit; with ``by_fitted`` (every design has a fitted model), the fitted model's
    first. Undetermined values rank last."""
    big = math.inf

    def v(x: float | None) -> float:
        return big if x is None else x

    quick = v(r["quick_model"]["average_relative_50_800"])
    limit = v(r["information_limit"]["average_relative_50_800"])
    if by_fitted:
        return (v((r.get("fitted_model") or {}).get("average_relative_50_800")), quick, limit)
    return (quick, limit)


def run_study(spec: StudySpec, out: Path, budget: Budget, scheduler=None, workers: int | None = None,
              progress: Callable[[str], None] | None = None, full_top: int | None = None) -> StudyResult:
    """Run (or resume) every design of ``spec`` on ``scheduler`` (:mod:`angvel.instrument.scheduler`)
    and write ``OUT/study.json``, ``OUT/table.md`` and, with matplotlib, ``OUT/designs.png``.
    With a full budget, fitted models are then built for the designs in rank order (``full_top``:
    only that many). progress(line): one line per finished design. Raises ParameterError /
    SceneError for a bad study, and the scheduler's errors."""
    from angvel.instrument.scheduler import open_pool
    from angvel.instrument.sim.scene import load_scene

    say = progress or (lambda _s: None)
    base = load_scene(spec.base)
    base_dict = base.to_dict()
    base_hash = base.content_hash()
    out = Path(out)
    (out / "designs").mkdir(parents=True, exist_ok=True)
    keys = {d.name: design_key(d, base_hash, budget, spec.seed) for d in spec.designs}
    for d in spec.designs:
        design_scenes(d, base_dict)  # a bad beam fails here, before any work is spread out
    done: dict[str, dict] = {}
    reused = []
    todo = []
    for d in spec.designs:
        cached = _cached(out, d.name, keys[d.name])
        if cached is not None:
            done[d.name] = cached
            reused.append(d.name)
            say(f"{d.name}: cached ({_summary(cached)})")
        else:
            todo.append(d)
    if todo:
        with open_pool(scheduler, workers) as pool:
            args = [(d, base_dict, budget, spec.seed, keys[d.name]) for d in todo]
            for r in pool.map_unordered(run_design, args):
                _store(out, r)
                done[r["name"]] = r
                say(f"{r['name']}: {_summary(r)}")
    results = [done[d.name] for d in spec.designs]
    if budget.full_bursts:
        order = sorted(results, key=rank_key)
        for r in order[: full_top if full_top is not None else len(order)]:
            d = next(x for x in spec.designs if x.name == r["name"])
            fitted = r.get("fitted_model") or {}
            if fitted.get("n_bursts") != budget.full_bursts or fitted.get("n_eval") != budget.full_eval:
                r["fitted_model"] = _fitted_model(d, base_dict, budget, spec.seed, _dir(out, d.name, r["key"]),
                                                  scheduler, workers, say)
                _store(out, r)
    every_fitted = all((r.get("fitted_model") or {}).get("average_relative_50_800") is not None for r in results)
    ranking = [r["name"] for r in sorted(results, key=lambda r: rank_key(r, every_fitted))]
    result = StudyResult(spec, budget, results, ranking, out, reused)
    write_study(result)
    return result


def _dir(out: Path, name: str, key: str) -> Path:
    return out / "designs" / f"{name}-{key[:12]}"


def _cached(out: Path, name: str, key: str) -> dict | None:
    f = _dir(out, name, key) / "result.json"
    if not f.exists():
        return None
    try:
        r = json.loads(f.read_text())
    except json.JSONDecodeError:
        return None  # a result cut short by a stop: computed again
    return r if r.get("key") == key else None


def _store(out: Path, r: dict) -> None:
    d = _dir(out, r["name"], r["key"])
    d.mkdir(parents=True, exist_ok=True)
    tmp = d / "result.json.part"
    tmp.write_text(json.dumps(r, indent=2) + "\n")
    tmp.replace(d / "result.json")  # whole or absent: a resumed study never reads half a result


def _fitted_model(design: Design, base_dict: dict, budget: Budget, seed: int, where: Path, scheduler, workers,
                  say: Callable[[str], None]) -> dict:
    """``angvel model build`` on the design's scene (single probes; a multiplexed pair has no
    one scene a fitted model could be built on — said so)."""
    from angvel.instrument.regress.build import BuildPlan, build_model
    from angvel.instrument.sim.scene import scene_toml

    if design.multiplex is not None:
        return {"average_relative_50_800": None, "n_bursts": budget.full_bursts, "n_eval": budget.full_eval,
                "reason": "not built: the fitted pipeline takes one probe per scene (a multiplexed pair needs "
                          "a feature schema of its own)"}
    scene = design_scenes(design, base_dict)[0]
    where = where / "model"
    where.mkdir(parents=True, exist_ok=True)
    toml = where / "scene.toml"
    toml.write_text(scene_toml(scene.to_dict()))
    say(f"{design.name}: building the fitted model ({budget.full_bursts} transits) in {where}")
    path = build_model(BuildPlan(scene=str(toml), out=where / "model.onnx", n_bursts=budget.full_bursts,
                                 eval_bursts=budget.full_eval, seed=seed), scheduler=scheduler, workers=workers)
    card = json.loads(path.with_suffix(".json").read_text())
    # the card's metrics: the build's own held-out evaluation (seed + its offset, never trained on)
    m = card.get("metrics", {})
    t = m.get("trusted", {})
    return {"model": str(path), "n_bursts": budget.full_bursts, "n_eval": budget.full_eval,
            "average_relative_50_800": m.get("average_relative_uncertainty_50_800"),
            "trusted_average_relative_50_800": t.get("average_relative_uncertainty_50_800"),
            "trusted_fraction": t.get("fraction_of_transits")}


def _pct(v: float | None, digits: int = 1) -> str:
    return "—" if v is None else f"{100 * v:.{digits}f} %"


def _summary(r: dict) -> str:
    return (f"limit {_pct(r['information_limit']['average_relative_50_800'], 2)}, quick model "
            f"{_pct(r['quick_model']['average_relative_50_800'])}")


def _rc(r: dict) -> str:
    vals = [c.get("median") for c in r["critical_radius"]]
    return " / ".join("—" if v is None else f"{v:.0f}" for v in vals)


def _amb(r: dict) -> str:
    return " / ".join(f"{_pct(a.get('fraction'), 0)}, {_pct(a.get('fraction_strict'), 0)}" for a in r["ambiguity"])


def _direction(r: dict) -> str:
    sym = [s.get("distinguishable") for s in r["direction_symmetry"]]
    acc = r["quick_model"].get("direction_accuracy")
    tell = "yes" if any(sym) else "no"
    return f"{tell} ({_pct(acc, 0)})"


def _eta(r: dict) -> str:
    vals = [h.get("efficiency") for h in r["hologram"]]
    return " / ".join("—" if v is None else f"{100 * v:.1f} %" for v in vals)


def format_table(result: StudyResult) -> str:
    """The ranked table (Markdown): one row per design, best first."""
    by = {r["name"]: r for r in result.results}
    lines = ["| rank | design | limit σ/Ω (CRB rms, median) | quick model σ/Ω | model / limit | fitted model σ/Ω | R_c (px) | "
             "near-ambiguous (R_xy ≥ 0.98, ≥ 0.995) | tells cw/ccw (accuracy) | η on SLM |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for i, name in enumerate(result.ranking, 1):
        r = by[name]
        lim = r["information_limit"]["average_relative_50_800"]
        q = r["quick_model"]["average_relative_50_800"]
        ratio = f"{q / lim:.1f}×" if (q is not None and lim) else "—"
        fitted = (r.get("fitted_model") or {}).get("average_relative_50_800")
        med = r["information_limit"].get("median_relative_50_800")
        lines.append(f"| {i} | {name} | {_pct(lim, 2)}, {_pct(med, 2)} | {_pct(q)} | {ratio} | {_pct(fitted)} | {_rc(r)} | "
                     f"{_amb(r)} | {_direction(r)} | {_eta(r)} |")
    return "\n".join(lines)


def write_study(result: StudyResult) -> tuple[Path, Path, Path | None]:
    """``study.json`` (spec, budget, ranking, every design's result), ``table.md`` and, with
    matplotlib, ``designs.png`` (each design's limit and quick model σ/Ω per Ω bin)."""
    out = result.out
    sj = out / "study.json"
    sj.write_text(json.dumps({"study": result.spec.name, "base": result.spec.base, "seed": result.spec.seed,
                              "budget": asdict(result.budget), "ranking": result.ranking,
                              "designs": result.results}, indent=2) + "\n")
    tm = out / "table.md"
    tm.write_text(format_table(result) + "\n")
    from angvel.instrument.regress.evaluate import agg_pyplot

    plt = agg_pyplot()
    if plt is None:
        return sj, tm, None
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), dpi=110, sharey=True)
    colours = plt.get_cmap("tab20").colors  # 20 distinct colours: a study of >10 designs stays readable
    for k, r in enumerate(result.results):
        lim = [b for b in r["information_limit"]["bins"] if "rms_relative" in b]
        line = axes[0].plot([b["centre"] for b in lim], [100 * b["rms_relative"] for b in lim], marker="o", ms=2,
                            label=r["name"], color=colours[(2 * k) % 20 + (k // 10) % 2],
                            ls="-" if k < 20 else "--")[0]
        q = [b for b in r["quick_model"]["bins"] if "rel_std" in b]
        axes[1].plot([b["centre"] for b in q], [100 * b["rel_std"] for b in q], "-o", ms=2, color=line.get_color(),
                     label=r["name"])
    axes[0].set_title("information limit: rms CRB σ_Ω/Ω per bin")
    axes[1].set_title("quick model: std/Ω per bin")
    for ax in axes:
        ax.set_xlabel("Ω (rad/s)")
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("%")
    axes[1].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    png = out / "designs.png"
    fig.savefig(png)
    plt.close(fig)
    return sj, tm, png


def budget_named(name: str) -> Budget:
    """The budget called ``name`` (:data:`BUDGETS`). Raises ParameterError naming it otherwise."""
    if name not in BUDGETS:
        raise ParameterError(f"--budget must be one of {sorted(BUDGETS)}, got {name!r}")
    return BUDGETS[name]


def scaled_budget(budget: Budget, factor: float) -> Budget:
    """``budget`` with every count multiplied by ``factor`` (at least 1 each; 20 training and 10
    held-out bursts) — for tests and trial runs. Raises ParameterError for factor ≤ 0."""
    if not (math.isfinite(factor) and factor > 0):
        raise ParameterError(f"budget scale must be > 0, got {factor!r}")

    def n(v: int, low: int = 1) -> int:
        return 0 if v == 0 else max(low, int(round(v * factor)))

    return replace(budget, name=f"{budget.name}×{factor:g}" if factor != 1 else budget.name,
                   limit_transits=n(budget.limit_transits), rc_points=n(budget.rc_points),
                   ambiguity_test=n(budget.ambiguity_test, 2), ambiguity_library=n(budget.ambiguity_library, 2),
                   train=n(budget.train, 40), heldout=n(budget.heldout, 10),
                   full_bursts=n(budget.full_bursts, 40), full_eval=n(budget.full_eval, 10))
