"""Evaluating a model on a held-out set the way paper Fig. 5 does.

The held-out transits are binned by their true |Ω| into 25 bins of 39.5 rad/s from 50 rad/s;
per bin: count, mean and standard deviation of the predictions, mean σ_Ω and the coverage of
±σ_Ω. Summary metrics:

- average relative uncertainty: the mean over bins with centre ≤ 800 rad/s of std / centre
  (the paper's "±14 % on average"). It is None (JSON ``null``) when no such bin holds two
  bursts, and ``average_relative_uncertainty_reason`` then says so; :func:`format_average`
  words it. A bin with fewer than two bursts has only ``lo``, ``hi``, ``centre``, ``count``
  and a ``reason``; ``linear_fit_below_500`` is None when no line could be fitted. No value
  is ever NaN, so the JSON reports hold only numbers, strings and nulls;
- limit of linearity: a line is fitted to the bin means below 500 rad/s; the limit is the
  centre of the last bin, counting up from the first without a gap, whose mean lies within
  10 % of that line. It is None (JSON ``null``) when there is none, and
  ``limit_of_linearity_reason`` then says why: fewer than two bins below 500 rad/s hold two
  bursts (no line), the first bin holds fewer than two, or the first bin's mean is already
  more than 10 % off the line (not linear anywhere in 50–1037.5 rad/s);
  :func:`format_linearity` words it for the terminal;
- coverage: fraction of bursts (50–800 rad/s, and all) with |Ω̂ − Ω| ≤ σ_Ω;
- fit acceptance: fraction of transits with an accepted parameterization.

Those are rad/s at the paper's f_s = 100 kHz (:data:`FIG5_FS`). A scene sampled at another f_s
has, sample for sample, the paper's transits at f_s / 100 kHz × their Ω (the time-scale
similarity, :meth:`angvel.instrument.sim.scene.Scene.time_scaled`), so its bins, the 50–800 range
and the 500 rad/s line are scaled by :func:`fig5_scale` = f_s / 100 kHz (``paper-1ms``: 500–8000
rad/s in bins of 395 rad/s); the relative metrics keep their meaning and the report's key names
(``..._50_800``) stay, with ``fig5_scale`` beside them.
"""

from __future__ import annotations

import math

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from angvel.instrument.regress.dataset import TrainingSet
from angvel.instrument.regress.runtime import OmegaModel

BIN_LOW = 50.0
BIN_WIDTH = 39.5
N_BINS = 25
#: The sample rate of the paper's Fig. 5, Hz: its bins in rad/s are for this rate.
FIG5_FS = 100_000.0


def fig5_scale(fs: float) -> float:
    """The factor of the Fig. 5 bins for a scene sampled at ``fs`` Hz: fs / :data:`FIG5_FS`."""
    return float(fs) / FIG5_FS


def fig5_metrics(pred: np.ndarray, sd: np.ndarray, true: np.ndarray, scale: float = 1.0) -> dict:
    """The Fig. 5 bins and summary metrics of estimates ``pred`` ± ``sd`` against ``true``
    (all rad/s, one per burst): see the module docstring; ``scale``: :func:`fig5_scale` of the
    scene (1 at 100 kS/s), by which every bin edge and range is multiplied."""
    bins = []
    top, line_top, low_edge = 800.0 * scale, 500.0 * scale, BIN_LOW * scale
    edges = (BIN_LOW + BIN_WIDTH * np.arange(N_BINS + 1)) * scale
    for a, b in zip(edges[:-1], edges[1:]):
        sel = (true >= a) & (true < b)
        c = 0.5 * (a + b)
        if sel.sum() >= 2:
            bins.append({
                "lo": a, "hi": b, "centre": c, "count": int(sel.sum()),
                "mean": float(pred[sel].mean()), "std": float(pred[sel].std(ddof=1)),
                "rel_std": float(pred[sel].std(ddof=1) / c),
                # the same spread without the bin's own width of true Ω (what the CRB compares to)
                "error_rel_std": float((pred[sel] - true[sel]).std(ddof=1) / c),
                "true_rel_std": float(true[sel].std(ddof=1) / c),
                "mean_sigma": float(sd[sel].mean()),
                "coverage": float(np.mean(np.abs(pred[sel] - true[sel]) <= sd[sel])),
            })
        else:
            n = int(sel.sum())
            bins.append({"lo": a, "hi": b, "centre": c, "count": n,
                         "reason": f"{n} burst{'s' if n != 1 else ''}: 2 needed for a mean and a spread"})
    full = [b for b in bins if "mean" in b]
    in_range = [b for b in full if b["centre"] <= top]
    avg_rel = float(np.mean([b["rel_std"] for b in in_range])) if in_range else None
    avg_err = float(np.mean([b["error_rel_std"] for b in in_range])) if in_range else None
    avg_width = float(np.mean([b["true_rel_std"] for b in in_range])) if in_range else None
    avg_why = None if in_range else f"not determined: no bin with its centre at or below {top:g} rad/s holds 2 bursts or more"
    low = [b for b in full if b["centre"] < line_top]
    line = None
    limit = None
    why = None
    if len(low) >= 2:
        slope, icpt = np.polyfit([b["centre"] for b in low], [b["mean"] for b in low], 1)
        line = {"slope": float(slope), "intercept": float(icpt)}
        for b in bins:
            if "mean" not in b:
                break
            on_line = slope * b["centre"] + icpt
            if abs(b["mean"] - on_line) > 0.1 * abs(on_line):
                break
            limit = b["centre"]
        if limit is None:
            first = bins[0]
            if "mean" not in first:
                why = (f"not determined: the first bin ({first['lo']:g}–{first['hi']:g} rad/s) holds "
                       f"{first['count']} burst{'s' if first['count'] != 1 else ''}, fewer than 2")
            else:
                why = (f"not linear anywhere in {edges[0]:g}–{edges[-1]:g} rad/s: the first bin's mean "
                       f"is more than 10 % off the line fitted below {line_top:g} rad/s")
    else:
        why = (f"not determined: {len(low)} bin{'s' if len(low) != 1 else ''} below {line_top:g} rad/s "
               "with 2 bursts or more, 2 needed to fit the line")
    mid = (true >= low_edge) & (true <= top)
    return {
        **({"fig5_scale": float(scale)} if scale != 1.0 else {}),
        "average_relative_uncertainty_50_800": avg_rel,
        "average_relative_uncertainty_reason": avg_why,
        "average_relative_error_spread_50_800": avg_err,
        "average_relative_bin_width_50_800": avg_width,
        "limit_of_linearity_rad_s": limit,
        "limit_of_linearity_reason": why,
        "linear_fit_below_500": line,
        "coverage_50_800": float(np.mean(np.abs(pred[mid] - true[mid]) <= sd[mid])) if mid.any() else None,
        "coverage_all": float(np.mean(np.abs(pred - true) <= sd)) if pred.size else None,
        "median_relative_error": float(np.median(np.abs(pred - true) / true)) if pred.size else None,
        "bins": bins,
    }


@dataclass(frozen=True, eq=False)
class BurstEstimates:
    """A model's estimates of the bursts of a held-out set: ``ids`` (burst ids), ``first`` (row
    of each burst's first parameterization), ``sets`` (each burst's rows), ``pred`` ± ``sd``
    (rad/s), ``flagged``, ``true`` (|Ω|, rad/s), ``reasons`` (count per flag) and ``flags``
    (each estimate's flags)."""

    ids: np.ndarray
    first: np.ndarray
    sets: list
    pred: np.ndarray
    sd: np.ndarray
    flagged: np.ndarray
    true: np.ndarray
    reasons: dict
    flags: tuple = ()


def estimate_bursts(model: OmegaModel, ts: TrainingSet, state: dict[str, float] | None = None) -> BurstEstimates:
    """Every burst of ``ts`` estimated by ``model`` from all its parameterizations, told the
    run's stated conditions ``state`` (:func:`~angvel.instrument.regress.conditions.declared_conditions`
    of the run's scene; None: nothing)."""
    ids, first = np.unique(ts.burst, return_index=True)
    sets = [ts.features[ts.burst == i] for i in ids]
    est = model.estimate(sets, n_samples=[int(ts.core_samples[j]) for j in first], state=state)
    reasons: dict[str, int] = {}
    for e in est:
        for f in e.flags:
            reasons[f] = reasons.get(f, 0) + 1
    return BurstEstimates(
        ids=ids, first=first, sets=sets,
        pred=np.array([e.omega for e in est]), sd=np.array([e.omega_std for e in est]),
        flagged=np.array([bool(e.flags) for e in est], dtype=bool), true=np.abs(ts.omega[first]),
        reasons=reasons, flags=tuple(tuple(e.flags) for e in est),
    )


#: Cells per axis (quantiles of the orbit-centre distance D and angle φ) of the geometry check.
GEOMETRY_CELLS = 3


def geometry_response(pred: np.ndarray, true: np.ndarray, D: np.ndarray, phi: np.ndarray) -> dict | None:
    """How the mean relative error Ω̂/Ω − 1 moves with the orbit's geometry: the estimates are
    split into :data:`GEOMETRY_CELLS` × :data:`GEOMETRY_CELLS` cells by the quantiles of D (px)
    and φ (rad) (Ω is drawn independently of them, so a cell's mean differs from another's by
    the geometry alone, and by noise); ``spread_rel`` is the rms of the cell means about their
    mean, noise included — the standard systematic uncertainty of a mean of estimates from one
    geometry that the model was not told. None with fewer than 20 estimates per cell."""
    n = GEOMETRY_CELLS
    if true.size < 20 * n * n:
        return None
    e = pred / true - 1.0
    d_edges, di = quantile_bins(D, n)
    p_edges, pi = quantile_bins(phi, n)
    cells = []
    for a in range(n):
        for b in range(n):
            m = (di == a) & (pi == b)
            if m.sum() < 20:
                return None
            cells.append({"D": [float(d_edges[a]), float(d_edges[a + 1])], "phi": [float(p_edges[b]), float(p_edges[b + 1])],
                          "count": int(m.sum()), "mean_rel_error": float(e[m].mean()),
                          "sem": float(e[m].std(ddof=1) / np.sqrt(m.sum()))})
    means = np.array([c["mean_rel_error"] for c in cells])
    out = {"cells": cells, "spread_rel": float(np.sqrt(np.mean((means - means.mean()) ** 2)))}
    out["fit"] = geometry_fit(e, D, phi, np.abs(true))
    return out


def geometry_fit(e: np.ndarray, D: np.ndarray, phi: np.ndarray, omega: np.ndarray) -> dict:
    """The relative error's smooth dependence on the orbit geometry: a least-squares quadratic
    b(D, φ) = Σ cₖ mₖ(x, y) with the monomials 1, x, y, x², xy, y² of x = (D − D̄)/s_D and
    y = (φ − φ̄)/s_φ (mean and standard deviation of the estimates' D, px, and φ, rad), fitted to
    every estimate's e = Ω̂/Ω − 1. Why: a burst measures the particle's speed v = Ω·(its distance
    from the axis) at the probe, and Ω follows only with a distance the model has to assume —
    on the solid-body scene the error is (D − 500 px)/500 to a few 0.1 %, a model of the
    orbits' prior mean D. With the experiment's D and φ known, the flow's mean can be corrected
    by b(D, φ) (:mod:`angvel.instrument.regress.aggregate`).

    Returns centre, scale, coefficients, their covariance (from the residual variance),
    ``mean_rel_error`` (e's mean over the estimates, to which b is relative), the D and φ
    ranges of the estimates, and ``lack_of_fit_rel``: the rms of the residual's mean over cells
    of D, φ and the true |Ω| (``GEOMETRY_CELLS`` quantile bins of each, rad/s for Ω), beyond what
    their standard errors explain (0 when they explain it) — what the quadratic in D and φ
    misses, the way the geometry's bias changes with Ω included (a flow sits at one Ω, too)."""
    centre = [float(D.mean()), float(phi.mean())]
    scale = [float(D.std()) or 1.0, float(phi.std()) or 1.0]
    X = geometry_monomials((D - centre[0]) / scale[0], (phi - centre[1]) / scale[1])
    coef, *_ = np.linalg.lstsq(X, e, rcond=None)
    resid = e - X @ coef
    dof = max(e.size - X.shape[1], 1)
    cov = np.linalg.pinv(X.T @ X) * float(resid @ resid) / dof
    n = GEOMETRY_CELLS
    index = np.zeros(e.size, dtype=np.int64)
    for v in (D, phi, omega):
        index = index * n + quantile_bins(v, n)[1]
    excess = []
    for cell in np.unique(index):
        r = resid[index == cell]
        if r.size >= 2:
            excess.append(float(r.mean()) ** 2 - float(r.var(ddof=1)) / r.size)
    lack = math.sqrt(max(float(np.mean(excess)), 0.0)) if excess else 0.0
    return {
        "monomials": ["1", "x", "y", "x^2", "xy", "y^2"], "centre": centre, "scale": scale,
        "coefficients": [float(v) for v in coef], "covariance": [[float(v) for v in row] for row in cov],
        "mean_rel_error": float(e.mean()), "D_range": [float(D.min()), float(D.max())],
        "phi_range": [float(phi.min()), float(phi.max())], "lack_of_fit_rel": lack,
        "residual_rms_rel": float(np.sqrt(resid @ resid / e.size)),
    }


def quantile_bins(v: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(edges, bin index 0 … n − 1 of each value): ``n`` bins between the quantiles of ``v``."""
    edges = np.quantile(v, np.linspace(0.0, 1.0, n + 1))
    return edges, np.clip(np.searchsorted(edges, v, side="right") - 1, 0, n - 1)


def geometry_monomials(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The design matrix of :func:`geometry_fit` (rows: 1, x, y, x², xy, y²)."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    return np.column_stack([np.ones_like(x), x, y, x * x, x * y, y * y])


def heldout_scale(ts: TrainingSet) -> float:
    """:func:`fig5_scale` of the scene a held-out set was made on (1 when the set does not say)."""
    fs = ((ts.scene or {}).get("sampling") or {}).get("fs")
    return fig5_scale(fs) if fs else 1.0


def evaluate_model(model: OmegaModel, ts: TrainingSet, state: dict[str, float] | None = None) -> dict:
    """The Fig. 5 report of ``model`` on the held-out set ``ts`` (a plain dict): the metrics
    over every estimated burst, and under ``trusted`` the same over the estimates without a
    flag (what the instrument reports as trustworthy), with the fraction of transits they are
    and how their mean error moves with the geometry (:func:`geometry_response`);
    under ``single_parameterization`` both again from each burst's first parameterization
    alone (what a live run with one fit per burst gets). ``state``: the run's stated conditions
    (:func:`estimate_bursts`)."""
    b = estimate_bursts(model, ts, state)
    ids, first, sets, pred, sd, flagged, true, reasons = (
        b.ids, b.first, b.sets, b.pred, b.sd, b.flagged, b.true, b.reasons)
    k = heldout_scale(ts)
    ok = ~flagged
    trusted = fig5_metrics(pred[ok], sd[ok], true[ok], k)
    trusted["fraction_of_transits"] = float(ok.sum() / max(ts.n_transits, 1))
    trusted["geometry"] = geometry_response(pred[ok], true[ok], ts.D[first][ok], ts.phi[first][ok])
    # One parameterization per burst, as the live path fits with a preset of n_reparam = 1.
    one = model.estimate([f[:1] for f in sets], n_samples=[int(ts.core_samples[j]) for j in first], state=state)
    p1 = np.array([e.omega for e in one])
    s1 = np.array([e.omega_std for e in one])
    ok1 = np.array([not e.flags for e in one], dtype=bool)
    single = {key: v for key, v in fig5_metrics(p1, s1, true, k).items() if key != "bins"}
    single["trusted"] = {key: v for key, v in fig5_metrics(p1[ok1], s1[ok1], true[ok1], k).items() if key != "bins"}
    single["trusted"]["fraction_of_transits"] = float(ok1.sum() / max(ts.n_transits, 1))
    return {
        "model": model.name,
        "model_sha256": model.identity["sha256"],
        "n_transits": ts.n_transits,
        "n_bursts_estimated": int(ids.size),
        "fit_acceptance": ts.acceptance,
        **fig5_metrics(pred, sd, true, k),
        "flagged_fraction": float(flagged.mean()) if flagged.size else 0.0,
        "flag_counts": reasons,
        "trusted": trusted,
        "single_parameterization": single,
    }


def heldout_limit(ts: TrainingSet, scene, nuisances: tuple[str, ...] | None = None) -> dict:
    """The information limit (:mod:`angvel.instrument.information`) on the transits of the held-out
    set ``ts``: the Cramér–Rao bound on Ω of every estimated burst, from its true orbit and its
    detector noise σ, binned as Fig. 5 (JSON-ready: ``bins`` with ``rms_relative`` per bin,
    ``average_relative_50_800``, ``unbounded`` counts by reason). ``scene`` (a Scene) gives the
    beam, particle, detector gain and f_s; the particle radius is the scene's nominal one (the
    set does not store each transit's); nuisances: the unknowns besides the orbit (the
    module's default when None)."""
    from angvel.instrument.errors import TrajectoryError
    from angvel.instrument.information import DEFAULT_NUISANCES, InformationLimit, bin_bounds
    from angvel.instrument.sim.trajectory import ArcTrajectory

    nu = DEFAULT_NUISANCES if nuisances is None else tuple(nuisances)
    limit = InformationLimit(scene, nu)
    _, first = np.unique(ts.burst, return_index=True)
    bounds = []
    for j in first:
        sigma = None if ts.noise_sigma is None else float(ts.noise_sigma[j])
        tr = ArcTrajectory(R=float(ts.R[j]), D=float(ts.D[j]), phi=float(ts.phi[j]), omega=float(ts.omega[j]))
        try:
            bounds.append(limit.bound_of(tr, noise_std=sigma))
        except TrajectoryError:  # pragma: no cover - a held-out burst always crossed the grid
            continue
    out = bin_bounds(bounds, nu, heldout_scale(ts)).to_json()
    out["particle_radius"] = "the scene's nominal radius (the held-out set does not store each transit's)"
    return out


def attach_limit(report: dict, limit: dict) -> dict:
    """``report`` with the information limit ``limit`` (:func:`heldout_limit`) under
    ``information_limit`` and each Fig. 5 bin's ``bound_rms_relative`` beside its ``rel_std``;
    ``limit_ratio`` is the model's average relative error spread (per bin the std of Ω̂ − Ω over
    the centre: the Fig. 5 spread without the spread of the true Ω across the bin, which a
    perfect estimator shows too) over the limit's — how far the model is from what the bursts
    hold; None when either is undetermined."""
    by_lo = {b["lo"]: b for b in limit["bins"]}
    for b in report["bins"]:
        got = by_lo.get(b["lo"], {})
        if "rms_relative" in got:
            b["bound_rms_relative"] = got["rms_relative"]
    report["information_limit"] = limit
    a, L = report.get("average_relative_error_spread_50_800"), limit.get("average_relative_50_800")
    report["limit_ratio"] = (a / L) if (a is not None and L) else None
    return report


def agg_pyplot():
    """matplotlib's pyplot on the file-only Agg backend, or None where matplotlib is missing."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    return plt


def write_report(report: dict, out_dir: Path) -> tuple[Path, Path | None]:
    """Write ``report.json`` and, where matplotlib is installed, ``fig5.png``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    rj = out_dir / "report.json"
    rj.write_text(json.dumps(report, indent=2) + "\n")
    plt = agg_pyplot()
    if plt is None:
        return rj, None
    fig, ax = plt.subplots(figsize=(6, 5), dpi=120)
    full = [b for b in report["bins"] if "mean" in b]
    c = [b["centre"] for b in full]
    ax.errorbar(c, [b["mean"] for b in full], yerr=[b["std"] for b in full], fmt="o", ms=4, capsize=2, label="mean ± std per bin")
    if report["limit_of_linearity_rad_s"]:
        ax.axvline(report["limit_of_linearity_rad_s"], color="grey", lw=0.8, ls=":", label="limit of linearity")
    lim = [b for b in report["bins"] if "bound_rms_relative" in b]
    if lim:
        cc = np.array([b["centre"] for b in lim])
        half = cc * np.array([b["bound_rms_relative"] for b in lim])
        ax.fill_between(cc, cc - half, cc + half, color="tab:green", alpha=0.3, lw=0,
                        label="Ω ± information limit (CRB, rms per bin)")
    ax.set_title(f"{report['model']}: ±{_short_average(report)} ({metric_range(report)})")
    return rj, _finish_fig5(plt, fig, ax, out_dir / "fig5.png", legend_size=8, scale=report.get("fig5_scale", 1.0))


def metric_range(metrics: dict) -> str:
    """The Ω range of the average metric of a :func:`fig5_metrics` dict: ``"50–800 rad/s"``,
    scaled by its ``fig5_scale``."""
    k = float(metrics.get("fig5_scale", 1.0))
    return f"{BIN_LOW * k:g}–{800.0 * k:g} rad/s"


def _finish_fig5(plt, fig, ax, png: Path, legend_size: int, scale: float = 1.0) -> Path:
    """The identity line, axes and legend of a Fig. 5 plot (axes × ``scale``); saves it to ``png``."""
    ax.plot([0, 1100 * scale], [0, 1100 * scale], "k--", lw=0.8, label="Ω_P = Ω_A")
    ax.set_xlabel("actual Ω_A (rad/s)")
    ax.set_ylabel("predicted Ω_P (rad/s)")
    ax.set_xlim(0, 1100 * scale)
    ax.set_ylim(0, 1300 * scale)
    ax.legend(loc="upper left", fontsize=legend_size)
    fig.tight_layout()
    fig.savefig(png)
    plt.close(fig)
    return png


def format_linearity(metrics: dict) -> str:
    """The limit of linearity of a :func:`fig5_metrics` dict in words: ``"939.2 rad/s"``, or
    why there is none (its ``limit_of_linearity_reason``)."""
    limit = metrics.get("limit_of_linearity_rad_s")
    if limit is not None:
        return f"{limit:.1f} rad/s"
    return "none, " + (metrics.get("limit_of_linearity_reason") or "not determined")


def format_average(metrics: dict) -> str:
    """The average relative uncertainty of a :func:`fig5_metrics` dict in words: ``"6.3 %"``,
    or why there is none (its ``average_relative_uncertainty_reason``)."""
    avg = metrics.get("average_relative_uncertainty_50_800")
    if avg is not None:
        return f"{100 * avg:.1f} %"
    return "none, " + (metrics.get("average_relative_uncertainty_reason") or "not determined")


def _short_average(metrics: dict) -> str:
    """The average relative uncertainty for a table column or a legend: ``"6.3 %"`` or "none"."""
    avg = metrics.get("average_relative_uncertainty_50_800")
    return "none" if avg is None else f"{100 * avg:.1f} %"


def _short_linearity(metrics: dict) -> str:
    """The limit for a table column or a legend: the number, or "none"."""
    limit = metrics.get("limit_of_linearity_rad_s")
    return "none" if limit is None else f"{limit:.1f}"


def format_table(report: dict) -> str:
    """The per-bin table and the summary, for the terminal."""
    crb = "information_limit" in report
    lines = [f"{'bin (rad/s)':>16s} {'n':>5s} {'mean':>8s} {'std':>8s} {'std/Ω':>7s} {'σ̂':>8s} {'cover':>6s}"
             + (f" {'CRB σ/Ω':>8s}" if crb else "")]
    for b in report["bins"]:
        bound = (f" {100 * b['bound_rms_relative']:7.2f}%" if "bound_rms_relative" in b else f" {'—':>8s}") if crb else ""
        if "mean" in b:
            lines.append(f"{b['lo']:7.1f}–{b['hi']:7.1f} {b['count']:5d} {b['mean']:8.1f} {b['std']:8.1f} "
                         f"{100 * b['rel_std']:6.1f}% {b['mean_sigma']:8.1f} {100 * b['coverage']:5.1f}%" + bound)
        else:
            lines.append(f"{b['lo']:7.1f}–{b['hi']:7.1f} {b['count']:5d}" + (f" {'':47s}" + bound if crb else ""))
    lines.append(
        f"average relative uncertainty ({metric_range(report)}): {format_average(report)}; "
        f"limit of linearity: {format_linearity(report)}; coverage of ±σ_Ω ({metric_range(report)}): "
        f"{100 * (report['coverage_50_800'] or 0):.1f} %; fit acceptance {100 * report['fit_acceptance']:.1f} %; "
        f"flagged {100 * report['flagged_fraction']:.1f} %"
    )
    t = report.get("trusted")
    if t and t.get("bins"):
        lines.append(
            f"unflagged estimates only ({100 * t['fraction_of_transits']:.1f} % of transits): average relative "
            f"uncertainty {format_average(t)}; limit of linearity "
            f"{format_linearity(t)}; coverage ({metric_range(report)}) {100 * (t['coverage_50_800'] or 0):.1f} %"
        )
    lim = report.get("information_limit")
    if lim:
        avg = lim.get("average_relative_50_800")
        ratio = report.get("limit_ratio")
        unb = ", ".join(f"{k}: {v}" for k, v in sorted(lim.get("unbounded", {}).items())) or "none"
        lines.append(
            f"information limit (local Cramér–Rao bound, rms σ/Ω per bin, unknown per burst: orbit, arrival, "
            f"{', '.join(lim.get('nuisances', []))}): "
            + (f"{100 * avg:.2f} % on average over {metric_range(report)}" if avg is not None
               else str(lim.get("average_reason")))
            + (f"; the model's error spread (std of Ω̂ − Ω per bin / centre) "
               f"{100 * report['average_relative_error_spread_50_800']:.2f} % is {ratio:.1f}× the limit "
               f"(the Fig. 5 spread adds the bins' own width of true Ω, "
               f"{100 * report['average_relative_bin_width_50_800']:.2f} %)" if ratio is not None else "")
            + f"; bursts without a bound: {unb}"
        )
    one = report.get("single_parameterization")
    if one:
        lines.append(
            f"one parameterization per burst (as live): {format_average(one)}, "
            f"limit of linearity {format_linearity(one)}; unflagged: "
            f"{format_average(one['trusted'])}, limit of linearity "
            f"{format_linearity(one['trusted'])} ({100 * one['trusted']['fraction_of_transits']:.1f} % kept)"
        )
    return "\n".join(lines)


def format_comparison(reports: list[dict]) -> str:
    """One line per model: the summary metrics, over all estimates and over unflagged ones."""
    head = (f"{'model':>14s} {'avg rel unc':>11s} {'linear to':>9s} {'cover':>6s} {'accept':>6s}   "
            f"{'unflagged: avg rel unc':>22s} {'linear to':>9s} {'cover':>6s} {'kept':>6s}")
    lines = [head]
    for r in reports:
        t = r.get("trusted") or {}
        lines.append(
            f"{r['model']:>14s} {_short_average(r):>11s} "
            f"{_short_linearity(r):>9s} {100 * (r['coverage_50_800'] or 0):5.1f}% "
            f"{100 * r['fit_acceptance']:5.1f}%   {_short_average(t):>22s} "
            f"{_short_linearity(t):>9s} {100 * (t.get('coverage_50_800') or 0):5.1f}% "
            f"{100 * t.get('fraction_of_transits', 0):5.1f}%"
        )
    return "\n".join(lines)


def write_comparison(reports: list[dict], out_dir: Path) -> tuple[Path, Path | None]:
    """``comparison.json`` (the reports without their bins) and, with matplotlib,
    ``fig5-comparison.png``: every model's bin means ± std on one Fig. 5."""
    out_dir.mkdir(parents=True, exist_ok=True)
    cj = out_dir / "comparison.json"
    cj.write_text(json.dumps([{k: v for k, v in r.items() if k != "bins"} for r in reports], indent=2) + "\n")
    plt = agg_pyplot()
    if plt is None:
        return cj, None
    fig, ax = plt.subplots(figsize=(6, 5), dpi=120)
    scale = float(reports[0].get("fig5_scale", 1.0)) if reports else 1.0
    for k, r in enumerate(reports):
        full = [b for b in r["bins"] if "mean" in b]
        shift = (k - (len(reports) - 1) / 2) * 6.0 * scale  # side by side within a bin, so the bars do not hide each other
        ax.errorbar([b["centre"] + shift for b in full], [b["mean"] for b in full], yerr=[b["std"] for b in full],
                    fmt="o", ms=3, capsize=2,
                    label=f"{r['model']}: ±{_short_average(r)}, "
                          f"linear to {_short_linearity(r)}")
    return cj, _finish_fig5(plt, fig, ax, out_dir / "fig5-comparison.png", legend_size=7, scale=scale)
