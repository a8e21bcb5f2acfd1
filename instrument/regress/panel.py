"""Evaluating models against mismatch: a panel of scenes that differ from a model's own.

A panel (TOML; built-in ``standard``, ``beyond`` and ``lab-runs`` — :func:`lab_runs_panel` — in
``instrument/regress/panels/``) names a
base scene and, per ``[[scene]]``, the changes that make one panel scene: ``scale`` multiplies
values and ``set`` assigns them, by dotted keys into the scene file's tables
(``detector.noise_std``, ``nuisance.pedestal``, …); ``flank_cut = f`` keeps the scene and
replaces every sample of a transit below f × its peak by noise alone (the flank test: the
same transits and noise as the scene without it, so the two rows compare estimate for
estimate). Each panel scene's held-out transits are
simulated with a fresh seed, detected with the *model's* scene's detector tuning and
parameterized in the model's schema and preset — as a live run with that model would analyse
them — and cached by (scene hash, detector scene, seed, schema, preset, parameterizations,
transits), so the next evaluation of the same panel reuses them.

Per model and panel scene, over all estimates and over the unflagged ones: the Fig. 5 average
per-bin relative spread (50–800 rad/s), the median |Ω̂ − Ω|/Ω, the bias |median (Ω̂ − Ω)/Ω|,
the ±σ_Ω coverage, and the flagged fraction. The run-level check runs over each panel scene's
bursts as over a recorded run analysed offline (:func:`run_verdict`): when it warns, every
estimate of that scene is flagged ``run unlike the model's scene`` (the table marks the row
``run check``; the per-estimate-only numbers stay in ``per_estimate``). A panel scene whose fixed parts (beam kind, l,
grid, rate) differ from the model's is *refused* by the model, which is reported as such.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Callable

import numpy as np

from angvel.instrument.errors import AngvelError, ParameterError, SceneError
from angvel.instrument.regress.errors import ModelMismatchError
from angvel.instrument.regress.conditions import declared_conditions
from angvel.instrument.regress.evaluate import agg_pyplot, estimate_bursts, fig5_metrics
from angvel.instrument.regress.runtime import OmegaModel
from angvel.instrument.signal.features import FeatureSchema
from angvel.instrument.sim.nuisance import RUN_KEYS, ConditionDrawer, NominalValues
from angvel.instrument.sim.scene import Scene, load_scene, scene_from_dict, scene_toml

BUILTIN_PANELS = ("standard", "beyond", "lab-runs")

#: How the built-in ``lab-runs`` panel was drawn (:func:`lab_runs_panel`): from this scene's
#: nuisance distributions, this many runs, with this seed.
LAB_RUNS = ("paper-lab", 12, 2026)



@dataclass(frozen=True)
class PanelScene:
    """One scene of a panel: its label, the scene, and the flank cut (a fraction of each
    transit's peak below which only noise is left; None: none)."""

    label: str
    scene: Scene
    flank_cut: float | None = None


def _apply(d: dict, key: str, value: Any, how: str, where: str) -> None:
    parts = key.split(".")
    node = d
    for p in parts[:-1]:
        if not isinstance(node.get(p, {}), dict):
            raise SceneError(f"{where}: {key!r} does not name a table entry")
        node = node.setdefault(p, {})
    leaf = parts[-1]
    if how == "scale":
        old = node.get(leaf)
        if isinstance(old, bool) or not isinstance(old, (int, float)):
            raise SceneError(f"{where}: cannot scale {key!r}: the base scene's value is {old!r}")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise SceneError(f"{where}: scale of {key!r} must be a finite number, got {value!r}")
        node[leaf] = old * value
    else:
        node[leaf] = value


def lab_runs_panel(scene: str, n_runs: int, seed: int) -> str:
    """The TOML text of a panel of ``n_runs`` lab runs of ``scene`` (a built-in name or a scene
    file): each run is one draw of the scene's per-run nuisances (noise σ, gain, offset, waist,
    imbalance, phase error, pedestal, ellipticity, pixel snapping) from its own distributions,
    seeded by ``seed``, fixed for all of the run's transits, while the per-transit ones (the
    tracer radius) and the drifts still vary as the scene says. A real run is one such draw,
    where each transit of a training set draws them all anew; and each scene of the
    ``standard`` panel keeps every nuisance but one at its ideal value, a corner of the
    envelope. (The ellipticity's axis is drawn per transit.) Raises SceneError for a scene
    without per-run nuisances and ParameterError for ``n_runs`` < 1."""
    if isinstance(n_runs, bool) or not isinstance(n_runs, int) or n_runs < 1:
        raise ParameterError(f"n_runs must be an integer >= 1, got {n_runs!r}")
    base = load_scene(scene)
    nu = base.nuisance
    if all(getattr(nu, k) is None for k in RUN_KEYS):
        raise SceneError(f"scene {base.name!r} has no per-run nuisance to draw runs from")
    det = base.detector
    drawer = ConditionDrawer(nu, NominalValues.of_scene(base))
    rng = np.random.default_rng(seed)
    lines = [f"# {n_runs} lab runs of the scene {base.name!r}: each fixes one draw (seed {seed}) of the scene's",
             "# per-run nuisances for all its transits; written by",
             f"# angvel.instrument.regress.panel.lab_runs_panel({scene!r}, {n_runs}, {seed}) — do not edit by hand.",
             f"base = {json.dumps(scene)}", ""]
    for i in range(n_runs):
        run = drawer.draw_run(rng)
        values = {
            "noise_std": run["noise_std"], "gain": run["gain"] / det.gain, "offset": run["offset"] - det.offset,
            "waist": run["waist"], "imbalance": run["imbalance"], "phase_error": run["phase_error"],
            "pedestal": run["pedestal"], "ellipticity": run["ellipticity"], "pixel_snap": float(run["pixel_snap"]),
        }
        sets = ", ".join(f'"nuisance.{k}" = {float(values[k])!r}' for k in RUN_KEYS if getattr(nu, k) is not None)
        lines += ["[[scene]]", f'name = "run {i + 1:02d}"', f"set = {{ {sets} }}", ""]
    return "\n".join(lines)


def load_panel(name_or_path: str | Path) -> list[PanelScene]:
    """The scenes of a panel: a built-in name (:data:`BUILTIN_PANELS`) or a TOML file.

    Raises SceneError naming the panel entry for an unreadable file, an unknown key, a change
    that does not apply, or a changed scene that does not validate.
    """
    if isinstance(name_or_path, str) and name_or_path in BUILTIN_PANELS:
        text = (resources.files("angvel.instrument.regress") / "panels" / f"{name_or_path}.toml").read_text()
        where, base_dir = f"panel {name_or_path!r}", None
    else:
        p = Path(name_or_path)
        try:
            text = p.read_text()
        except OSError as exc:
            raise SceneError(f"panel {str(p)!r} could not be read ({exc}); built-in panels: {', '.join(BUILTIN_PANELS)}") from exc
        where, base_dir = f"panel {str(p)!r}", p.parent
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{where} is not valid TOML: {exc}") from exc
    for key in data:
        if key not in ("base", "scene"):
            raise SceneError(f"{where}: unknown key {key!r}; allowed: base, scene")
    base_spec = data.get("base", "paper")
    if base_dir is not None and str(base_spec).endswith(".toml"):
        base_spec = str(base_dir / base_spec)
    base = load_scene(base_spec)
    entries = data.get("scene", [])
    if not isinstance(entries, list) or not entries:
        raise SceneError(f"{where} has no [[scene]] entries")
    out = []
    for i, e in enumerate(entries):
        label = e.get("name", f"scene {i}")
        w = f"{where}, scene {label!r}"
        for key in e:
            if key not in ("name", "scale", "set", "flank_cut"):
                raise SceneError(f"{w}: unknown key {key!r}; allowed: name, scale, set, flank_cut")
        cut = e.get("flank_cut")
        if cut is not None and (isinstance(cut, bool) or not isinstance(cut, (int, float)) or not 0.0 < cut < 1.0):
            raise SceneError(f"{w}: flank_cut must be a fraction of the peak in (0, 1), got {cut!r}")
        d = copy.deepcopy(base.to_dict())
        for how in ("scale", "set"):
            for key, value in (e.get(how) or {}).items():
                _apply(d, key, value, how, w)
        d["name"] = f"{base.name} [{label}]"
        try:
            out.append(PanelScene(label, scene_from_dict(d, base_dir), None if cut is None else float(cut)))
        except SceneError as exc:
            raise SceneError(f"{w}: {exc}") from exc
    return out


def panel_metrics(pred: np.ndarray, sd: np.ndarray, true: np.ndarray, flagged: np.ndarray, n_transits: int) -> dict:
    """The panel's numbers for estimates ``pred`` ± ``sd`` of bursts with true |Ω| ``true``
    (rad/s): ``all`` and ``unflagged`` (each: avg per-bin σ/Ω, median |error|/Ω, bias, coverage,
    count), the flagged fraction and the fraction of transits estimated without a flag."""

    def block(sel: np.ndarray) -> dict:
        p, s, t = pred[sel], sd[sel], true[sel]
        if p.size == 0:
            return {"n": 0, "avg_rel_sigma": None, "median_abs_rel_error": None, "bias": None, "coverage": None}
        rel = (p - t) / t
        f5 = fig5_metrics(p, s, t)
        avg = f5["average_relative_uncertainty_50_800"]
        return {
            "n": int(p.size),
            "avg_rel_sigma": None if avg is None or not math.isfinite(avg) else float(avg),
            "median_abs_rel_error": float(np.median(np.abs(rel))),
            "bias": float(abs(np.median(rel))),
            "coverage": float(np.mean(np.abs(p - t) <= s)),
        }

    ok = ~flagged
    return {
        "all": block(np.ones(pred.size, dtype=bool)),
        "unflagged": block(ok),
        "flagged_fraction": float(flagged.mean()) if flagged.size else 0.0,
        "unflagged_fraction_of_transits": float(ok.sum() / max(n_transits, 1)),
    }


def run_verdict(model: OmegaModel, ts, flags: tuple, scene: Any = None) -> tuple[str | None, float | None]:
    """The run-level check (:class:`~angvel.instrument.regress.runcheck.RunCheck`) over the
    bursts of a held-out set in the order they were simulated, as ``angvel analyze`` judges a
    recorded run: the warning, or None, and the tracer radius (px) the card's radius probe reads
    from the median of all the run's bursts (None without a probe). ``flags``: each burst's
    estimate flags; ``scene``: the run's declared scene (None: the model's own). A set made
    before the detector's noise σ was stored is judged without the noise criterion."""
    from angvel.instrument.regress.runcheck import BurstSummary, ModelExpectation, RunCheck
    from angvel.instrument.regress.runtime import FLAG_AMBIGUOUS, FLAG_UNLIKE

    expect = ModelExpectation.from_card(model.card, scene)
    if ts.noise_sigma is None:
        expect = dataclasses.replace(expect, noise_std=None)
    names = FeatureSchema.from_id(ts.schema).names
    i_snr, i_dur = names.index("peak_snr"), names.index("duration_10_90")
    ids, first = np.unique(ts.burst, return_index=True)
    readings = expect.read_radius(ts.features[first])
    check = RunCheck(expect)
    warning = None
    for k, (j, f) in enumerate(zip(first, flags)):
        w = check.add(BurstSummary(
            noise_sigma=float(ts.noise_sigma[j]) if ts.noise_sigma is not None else 0.0,
            peak_snr=float(ts.features[j, i_snr]), duration=float(ts.features[j, i_dur]),
            n_samples=int(ts.core_samples[j]), unlike=FLAG_UNLIKE in f, uncertain=FLAG_AMBIGUOUS in f,
            radius_reading=None if readings is None else float(readings[k])))
        warning = warning or w
    radius = None if readings is None else expect.radius_probe.radius_of(float(np.median(readings)),
                                                                          expect.radius_state is not None)
    return warning, radius


def evaluate_on_set(model: OmegaModel, ts, scene: Any = None) -> dict:
    """:func:`panel_metrics` of ``model`` on a held-out :class:`~angvel.instrument.regress.dataset.TrainingSet`
    of a run declaring ``scene`` (None: the model's own), with the run-level check as a run
    analysed offline gets it: when the run check warns (``run_warning``), every estimate carries
    ``run unlike the model's scene``. The metrics with the per-estimate flags alone are under
    ``per_estimate``; a model told a run's conditions is told what ``scene`` fixes
    (:func:`~angvel.instrument.regress.conditions.declared_conditions`); ``tracer_radius_read`` is the radius (px) the card's radius probe reads
    from the run's bursts (None without a probe)."""
    from angvel.instrument.regress.runtime import FLAG_RUN

    state = None if scene is None else declared_conditions(scene)
    b = estimate_bursts(model, ts, state)
    out = panel_metrics(b.pred, b.sd, b.true, b.flagged, ts.n_transits)
    out["flag_counts"] = dict(b.reasons)
    out["fit_acceptance"] = ts.acceptance
    warning, radius = run_verdict(model, ts, b.flags, scene)
    out["run_warning"] = warning
    out["tracer_radius_read"] = radius
    if warning is not None:
        per_estimate = {k: out[k] for k in ("all", "unflagged", "flagged_fraction", "unflagged_fraction_of_transits")}
        out.update(panel_metrics(b.pred, b.sd, b.true, np.ones(b.pred.size, dtype=bool), ts.n_transits))
        out["per_estimate"] = per_estimate
        out["flag_counts"][FLAG_RUN] = int(b.pred.size)
    return out


def evaluate_panel(
    models: list[OmegaModel], panel: list[PanelScene], *, seed: int, n_bursts: int, cache_dir: Path,
    scheduler: Any = None, workers: int | None = None, log: Callable[[str], None] = print,
) -> dict:
    """Every model on every panel scene (module docstring); returns the report (a plain dict:
    ``rows``, one per model × scene, each with ``model``, ``scene``, ``scene_hash`` and either
    the metrics or ``refused`` with the reason)."""
    from angvel.instrument.regress.dataset import DatasetSpec, build_dataset, load_dataset

    cache_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    for model in models:
        train = model.card.get("dataset", {}).get("spec", {})
        used = set(train.get("seeds") or [train.get("seed")])
        if seed in used:
            raise ModelMismatchError(f"--seed {seed} is a seed model {model.name!r} was trained on; use a fresh one")
        schema = FeatureSchema.from_id(model.card["schema"])
        own = scene_from_dict(model.card["scene"]["parameters"])
        own_file = cache_dir / f"model-scene-{own.content_hash()[:12]}.toml"
        own_file.write_text(scene_toml(own.to_dict()))
        for ps in panel:
            row: dict[str, Any] = {"model": model.name, "model_sha256": model.identity["sha256"],
                                   "scene": ps.label, "scene_hash": ps.scene.content_hash(),
                                   "flank_cut": ps.flank_cut}
            try:
                verdict = model.check_scene(ps.scene)
            except ModelMismatchError as exc:
                row["refused"] = str(exc)
                rows.append(row)
                log(f"{model.name} on {ps.label}: refused ({exc})")
                continue
            row["inside_envelope"] = verdict.inside
            row["outside"] = list(verdict.outside)
            h = ps.scene.content_hash()[:12]
            scene_file = cache_dir / f"scene-{h}.toml"
            scene_file.write_text(scene_toml(ps.scene.to_dict()))
            cut = "" if ps.flank_cut is None else f"_cut{ps.flank_cut:g}"
            data = cache_dir / (f"heldout2_{h}{cut}_det{own.content_hash()[:8]}_s{seed}_v{schema.version}_"
                                f"{train.get('preset', 'balanced')}_r{train.get('n_reparam', 3)}_n{n_bursts}.h5")
            spec = DatasetSpec(str(scene_file), n_bursts, seed, 250, train.get("preset", "balanced"),
                               int(train.get("n_reparam", 3)), schema.version, detector_scene=str(own_file),
                               flank_cut=ps.flank_cut)
            build_dataset(spec, data, workers=workers, scheduler=scheduler)
            try:
                row.update(evaluate_on_set(model, load_dataset(data), ps.scene))
            except AngvelError as exc:
                row["refused"] = f"could not be evaluated: {exc}"
            row["heldout"] = data.name
            rows.append(row)
            log(format_row(row))
    return {"seed": seed, "n_bursts": n_bursts, "rows": rows}


def _pct(v: float | None) -> str:
    return "   –  " if v is None else f"{100 * v:5.1f}%"


def format_row(r: dict) -> str:
    """One line of the panel table."""
    if "refused" in r:
        return f"{r['model']:>12s} {r['scene']:>22s}  refused: {r['refused'][:90]}"
    a, u = r["all"], r["unflagged"]
    return (f"{r['model']:>12s} {r['scene']:>22s} {_pct(a['avg_rel_sigma'])} {_pct(a['median_abs_rel_error'])} "
            f"{_pct(a['bias'])} {_pct(a['coverage'])} | {_pct(u['avg_rel_sigma'])} {_pct(u['median_abs_rel_error'])} "
            f"{_pct(u['bias'])} {_pct(u['coverage'])} | {_pct(r['flagged_fraction'])}"
            + (f"  tracers {r['tracer_radius_read']:4.1f} px" if r.get("tracer_radius_read") is not None else "")
            + ("  run check" if r.get("run_warning") else ""))


def format_panel(report: dict) -> str:
    """The panel table for the terminal: per model and scene, all estimates | unflagged | flagged."""
    head = (f"{'model':>12s} {'scene':>22s} {'σ/Ω':>6s} {'|err|':>6s} {'bias':>6s} {'cover':>6s} | "
            f"{'σ/Ω':>6s} {'|err|':>6s} {'bias':>6s} {'cover':>6s} | {'flagged':>7s}")
    sub = f"{'':>12s} {'':>22s} {'all estimates':^27s} | {'unflagged estimates':^27s} |"
    return "\n".join([sub, head] + [format_row(r) for r in report["rows"]])


def write_panel(report: dict, out_dir: Path) -> tuple[Path, Path | None]:
    """``panel.json`` and, with matplotlib, ``panel.png`` (unflagged σ/Ω and coverage per scene)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    pj = out_dir / "panel.json"
    pj.write_text(json.dumps(report, indent=2) + "\n")
    plt = agg_pyplot()
    if plt is None:
        return pj, None
    models = list(dict.fromkeys(r["model"] for r in report["rows"]))
    scenes = list(dict.fromkeys(r["scene"] for r in report["rows"]))
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), dpi=110)
    width = 0.8 / max(len(models), 1)
    for k, m in enumerate(models):
        rows = {r["scene"]: r for r in report["rows"] if r["model"] == m}
        xs = np.arange(len(scenes)) + (k - (len(models) - 1) / 2) * width
        for ax, key in zip(axes, ("avg_rel_sigma", "coverage")):
            vals = [rows.get(s, {}).get("unflagged", {}).get(key) for s in scenes]
            ax.bar(xs, [100 * v if v is not None else 0 for v in vals], width, label=m)
    axes[0].set_ylabel("unflagged avg per-bin σ/Ω, %")
    axes[1].set_ylabel("unflagged ±σ_Ω coverage, %")
    axes[1].axhspan(60, 76, color="0.9", zorder=0)
    for ax in axes:
        ax.set_xticks(np.arange(len(scenes)))
        ax.set_xticklabels(scenes, rotation=60, ha="right", fontsize=7)
        ax.legend(fontsize=7)
    fig.tight_layout()
    png = out_dir / "panel.png"
    fig.savefig(png)
    plt.close(fig)
    return pj, png
