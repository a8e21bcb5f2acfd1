"""How large are this run's tracers? A per-burst reading of the particle radius, judged per run.

A particle of radius r blurs the petal pattern it crosses (the collected power is the field
integrated over the disc, paper Eq. 1), so a burst's shape on its own time scale — the
regressor's ``shape_*`` inputs and its durations — carries r. One burst reads r poorly (to 10 %
on the paper probe, 9.6 % told the run's conditions): the blur of a 20 px disc is a small change
of a pattern 94 px wide, and the orbit's geometry and the beam's imperfections move the shape as
much. A run reads it well: its median over hundreds of bursts averages the per-burst scatter
away, and what remains is the probe's bias for the run's geometry and beam. That tells tracers
30 % off the model's size from tracers inside its envelope, which no per-estimate flag can: such
bursts look like bursts of other orbits of the model's own scene (issue 11).

**The probe** (:func:`train_radius_probe`, the ``train`` extra) is a small network — the
regressor's input transform on :data:`DURATION_INPUTS` and the ``shape_*`` inputs, then two
hidden ReLU layers of :data:`HIDDEN` and one output — fitted by least squares to ln r on a
training set whose radii span much more than any envelope (the ``paper-lab-radius-probe``
scene: log-uniform 13–31 px, every other nuisance as ``paper-lab``), so that its response at an
envelope's edges and beyond is measured, not extrapolated (a ridge regression on the inputs
and their products read one burst to 36 %, the network to 10 %). The beam's imperfections move a burst's shape as a radius does (a
pedestal fills the gaps between petals as a larger disc would; a wider waist is a smaller disc
relative to the beam), so the probe is also told the run's per-run conditions
(:data:`STATE_COLUMNS`) where the run's declared scene fixes them: each condition enters as
(its standardized value × known, known), and in training every transit appears three times —
all conditions known, none known, each known with probability ½ — so that one network reads
a run that states its beam and one that does not. It runs as ONNX (onnxruntime, as the
regressor), kept in the model card (``radius_probe.onnx_base64``) so that it travels with it.

**What it is worth**, from the fit's validation transits (a fifth of the set, by transit, never
fitted), separately for a run that states all its conditions (``known``) and one that states
none (``unknown``):

- the response curve: the median reading in each of :data:`RESPONSE_BINS` quantile bins of
  ln r (a regression shrinks towards the mean, more at the ends of its range than in the middle:
  a straight line through the curve missed the middle by 2 %);
- ``residual_sd``: one burst's scatter about that curve (ln units);
- ``bias_bound``: the largest |median residual| over cells of the orbit's geometry (D, R, |Ω|
  tertiles, 27 cells) and over the deciles of each condition (the probe reads tracers on a beam
  without pedestal 2 % small, told so) — what a run's median reading is off by, one geometry and
  one beam, however many bursts it has;
- ``spread_bound``: the largest interquartile sd (:func:`robust_sd`) of the residuals over the
  same cells — how much the readings of one run's bursts scatter when its tracers are of one
  size.

**A run** (:meth:`RadiusProbe.expected_readings`) whose declared scene fixes every condition
is read with them, otherwise with none; its bursts' median reading must lie within
[response(r_lo) − b − Z·s, response(r_hi) + b + Z·s], [r_lo, r_hi] the
model's radius envelope (the card's ``envelope.ranges.particle_radius``), b the bias bound,
s = 1.2533 · residual_sd / √n the standard error of a median of n bursts and Z =
:data:`MEDIAN_Z`. Their spread (:func:`robust_sd`) must not exceed
hypot(spread_bound, slope · σ_ln r) · (1 + Z · 1.166 / √n) (:meth:`RadiusProbe.max_spread`),
σ_ln r the sd of ln r of the model's scene's tracers (0.05 on paper-lab), slope the response
curve's over the envelope and 1.166/√n the relative standard error of an interquartile sd: the
bursts of another beam disagree about the tracers' size more than one size distribution makes
them. Every number comes from the probe's validation split, none from a test scene.
"""

from __future__ import annotations

import base64
import hashlib
import math
from typing import Any

import numpy as np

from angvel.instrument.errors import ParameterError
from angvel.instrument.regress.conditions import (
    RUN_CONDITION_NAMES,
    TRANSFORMS,
    ConditionInputs,
    RowCache,
    declared_conditions,
)

#: The regressor inputs the probe reads besides the ``shape_*`` ones. Not the peak SNR (it
#: moves with gain and noise as much as with r²) nor the fit's quality inputs (they move with
#: the noise).
SHAPE_PREFIX = "shape_"
DURATION_INPUTS = ("rect_time", "duration_10_90", "log_core_duration")
#: Hidden layer widths of the probe network.
HIDDEN = (64, 64)
#: Standard errors of the run's median reading beyond the bounds that make a run's tracers
#: unlike the model's (about 1e-9 per look, as the run check's other bounds).
MEDIAN_Z = 6.0
#: Fraction of a set's transits held out to measure the probe.
VALIDATION_FRACTION = 0.2
#: Quantile bins of the orbit's geometry (per variable) and of each condition over which the
#: bias bound is taken: a condition's edge (a pedestal near 0) is where the probe is most off.
CELL_BINS = 3
CONDITION_BINS = 10
#: Quantile bins of ln r of the probe's response curve.
RESPONSE_BINS = 16
#: Interquartile range of a normal distribution in standard deviations.
IQR_PER_SD = 1.349
#: Standard error of the interquartile sd of n normal draws, relative, times √n.
IQR_SD_RELATIVE_SE = 1.166
#: Per-run conditions of the truth table the probe may be told, and the transform of each
#: (:mod:`angvel.instrument.regress.conditions`, shared with the Ω model; never the tracer
#: radius, which is what it reads).
STATE_NAMES = RUN_CONDITION_NAMES
STATE_COLUMNS = tuple((c, TRANSFORMS[c]) for c in STATE_NAMES)


def probe_columns(feature_names: list[str] | tuple[str, ...]) -> list[int]:
    """Indices of the probe's inputs among ``feature_names``. Raises ParameterError when a
    schema has no shape inputs (the probe needs feature schema v2 or later)."""
    names = list(feature_names)
    idx = [i for i, n in enumerate(names) if n.startswith(SHAPE_PREFIX) or n in DURATION_INPUTS]
    if not any(names[i].startswith(SHAPE_PREFIX) for i in idx):
        raise ParameterError(f"a feature schema without shape inputs cannot read a radius: {names[:6]}…")
    return idx


def declared_state(scene: Any) -> dict[str, float] | None:
    """The per-run conditions (:data:`STATE_NAMES`) a run of ``scene`` (a
    :class:`~angvel.instrument.sim.scene.Scene`) states: name → value when the scene fixes
    every one of them (:func:`~angvel.instrument.regress.conditions.declared_conditions`), else
    None (the probe is then told none: its bounds are measured for those two cases)."""
    state = declared_conditions(scene)
    if not all(c in state for c in STATE_NAMES):
        return None
    return {c: state[c] for c in STATE_NAMES}


def ln_radius_spread(dist: Any) -> float:
    """The sd of ln r of a scene's per-transit tracer radius distribution (a
    :class:`~angvel.instrument.sim.nuisance.Distribution`; None: one size, 0): exact for a
    lognormal and a log-uniform, else of 20 000 draws of a fixed seed."""
    from angvel.instrument.sim.nuisance import LogNormal, LogUniform

    if dist is None or dist.is_fixed:
        return 0.0
    if isinstance(dist, LogNormal):
        return float(dist.sigma_ln)
    if isinstance(dist, LogUniform):
        return math.log(dist.high / dist.low) / math.sqrt(12.0)
    draws = np.asarray(dist.sample(np.random.default_rng(0), 20_000), dtype=np.float64)
    return float(np.std(np.log(draws[draws > 0])))


class RadiusProbe:
    """A fitted radius probe (module docstring), from a card's ``radius_probe`` table.

    Attributes as in the card: ``state_mean``/``state_std`` (the transformed conditions'
    standardization); per case ``known``/``unknown``: the response curve (``at``: ln r, r in
    px; ``curve``: the median reading there), residual_sd and bias_bound (ln units); fitted_radius
    ((low, high) px); n_validation (transits behind the numbers). Raises ParameterError for a
    malformed table or an ONNX graph that onnxruntime cannot load.
    """

    def __init__(self, table: dict) -> None:
        import onnxruntime as ort

        try:
            blob = base64.b64decode(table["onnx_base64"])
            if hashlib.sha256(blob).hexdigest() != table["onnx_sha256"]:
                raise ParameterError("the card's radius probe does not match its SHA-256")
            self.state_mean = np.asarray(table["state_mean"], dtype=np.float64)
            self.state_std = np.asarray(table["state_std"], dtype=np.float64)
            self.cases = {}
            for c in ("known", "unknown"):
                t = table[c]
                self.cases[c] = {"at": np.asarray(t["response_ln_r"], dtype=np.float64),
                                 "curve": np.asarray(t["response_reading"], dtype=np.float64),
                                 "residual_sd": float(t["residual_sd"]), "bias_bound": float(t["bias_bound"]),
                                 "spread_bound": float(t["spread_bound"])}
            self.fitted_radius = (float(table["fitted_radius"][0]), float(table["fitted_radius"][1]))
            self.n_validation = int(table["n_validation"])
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise ParameterError(f"the card's radius probe is malformed: {exc!r}") from exc
        k = len(STATE_COLUMNS)
        if self.state_mean.shape != (k,) or self.state_std.shape != (k,) or not np.all(self.state_std > 0):
            raise ParameterError(f"the card's radius probe needs {k} positive condition scales")
        self._inputs = ConditionInputs(STATE_NAMES, self.state_mean, self.state_std)
        for c, v in self.cases.items():
            at, curve = v["at"], v["curve"]
            if (at.ndim != 1 or at.shape != curve.shape or at.size < 2 or np.any(np.diff(at) <= 0)
                    or np.any(np.diff(curve) < 0) or curve[-1] <= curve[0]):
                raise ParameterError(f"the card's radius probe ({c} conditions) has no rising response curve")
            if not (v["residual_sd"] > 0 and v["bias_bound"] >= 0 and v["spread_bound"] > 0):
                raise ParameterError(f"the card's radius probe ({c} conditions) has residual sd "
                                     f"{v['residual_sd']}: it cannot read a radius")
        try:
            opts = ort.SessionOptions()
            opts.intra_op_num_threads = 1
            self._session = ort.InferenceSession(blob, opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own types for a bad graph
            raise ParameterError(f"the card's radius probe is not a loadable ONNX graph: {exc}") from exc
        self.n_features = int(self._session.get_inputs()[0].shape[1])
        self._rows = RowCache(lambda st: self.extra_inputs(st, 1))

    def extra_inputs(self, state: dict[str, float] | None, n: int) -> np.ndarray:
        """The (n, 2K) condition inputs: (standardized value × known, known) per condition of
        ``state`` (name → value; None: none known). Raises ParameterError for a state that
        lacks a condition or holds a value whose transform is not finite."""
        if state is not None:
            missing = [c for c in STATE_NAMES if c not in state]
            if missing:
                raise ParameterError(f"a stated run needs every condition, {missing} missing")
        return self._inputs.rows(state, n)

    def read(self, features: np.ndarray, state: dict[str, float] | None = None) -> np.ndarray:
        """The probe's reading (ln units, on the response line of its case) of each row of
        ``features`` (n, F), the regressor's rows, told the run's ``state``
        (:func:`declared_state`; None: nothing). Raises ParameterError for a wrong width."""
        x = np.atleast_2d(np.asarray(features, dtype=np.float64))
        if x.shape[1] != self.n_features:
            raise ParameterError(f"the radius probe reads rows of {self.n_features} features, got {x.shape}")
        extra = np.repeat(self._rows.row(state), x.shape[0], axis=0)
        return self._session.run(None, {"features": x.astype(np.float32), "extra": extra})[0].astype(np.float64)

    def response(self, radius: float, known: bool) -> float:
        """The median reading of bursts of tracers of ``radius`` px (the response curve of the
        ``known`` or unknown case, interpolated; held at its ends outside the fitted radii)."""
        c = self.cases["known" if known else "unknown"]
        return float(np.interp(math.log(radius), c["at"], c["curve"]))

    def radius_of(self, reading: float, known: bool) -> float:
        """The radius (px) whose median reading is ``reading`` (the response curve inverted; a
        reading beyond the curve's ends is carried on along its end segments)."""
        c = self.cases["known" if known else "unknown"]
        at, curve = c["at"], c["curve"]
        keep = np.concatenate([[True], np.diff(curve) > 0])  # a flat step cannot be inverted
        at, curve = at[keep], curve[keep]
        if reading < curve[0] or reading > curve[-1]:
            j = (0, 1) if reading < curve[0] else (-2, -1)
            slope = (curve[j[1]] - curve[j[0]]) / (at[j[1]] - at[j[0]])
            return math.exp(at[j[0]] + (reading - curve[j[0]]) / slope)
        return math.exp(float(np.interp(reading, curve, at)))

    def max_spread(self, radius_range: tuple[float, float], sigma_ln_r: float, known: bool, n: int) -> float:
        """The largest interquartile sd (:func:`robust_sd`) of the readings of ``n`` bursts of a
        run whose tracers lie in ``radius_range`` (px) with a spread ``sigma_ln_r`` of ln r (the
        model's scene's), read with its conditions ``known`` or not: the largest per-cell
        spread of the validation residuals and the tracers' own spread through the response's
        slope over the range, in quadrature, widened by :data:`MEDIAN_Z` standard errors of
        the estimate. Raises ParameterError for n < 1 or a negative spread."""
        if n < 1 or not (sigma_ln_r >= 0):
            raise ParameterError(f"a run's spread needs n >= 1 bursts and a tracer spread >= 0, got {n}, {sigma_ln_r}")
        c = self.cases["known" if known else "unknown"]
        lo, hi = radius_range
        slope = (self.response(hi, known) - self.response(lo, known)) / math.log(hi / lo) if hi > lo else 1.0
        expected = math.hypot(c["spread_bound"], slope * sigma_ln_r)
        return expected * (1.0 + MEDIAN_Z * IQR_SD_RELATIVE_SE / math.sqrt(n))

    def expected_readings(self, radius_range: tuple[float, float], known: bool, n: int) -> tuple[float, float]:
        """The interval of the median reading of ``n`` bursts of a run whose tracers lie in
        ``radius_range`` (px), read with its conditions ``known`` or not (module docstring).
        Raises ParameterError for n < 1 or a range that is not positive and ordered."""
        lo, hi = radius_range
        if not (0 < lo <= hi and math.isfinite(hi)):
            raise ParameterError(f"a radius range must be positive and ordered, got {radius_range!r}")
        if n < 1:
            raise ParameterError(f"a run's median needs at least one burst, got n = {n}")
        c = self.cases["known" if known else "unknown"]
        margin = c["bias_bound"] + MEDIAN_Z * 1.2533 * c["residual_sd"] / math.sqrt(n)
        return self.response(lo, known) - margin, self.response(hi, known) + margin


def _quantile_cells(c: np.ndarray, n_bins: int) -> np.ndarray:
    edges = np.quantile(c, np.arange(1, n_bins) / n_bins)
    return np.searchsorted(edges, c, side="right")


def bias_cells(D: np.ndarray, R: np.ndarray, omega: np.ndarray, state: np.ndarray) -> list[np.ndarray]:
    """The cells of the bias bound (module docstring) as boolean masks: the 27 of the D, R and
    |Ω| tertiles, and the deciles of each varying column of ``state`` (n, K) (the two values of
    a 0/1 column)."""
    geo = (_quantile_cells(D, CELL_BINS) * CELL_BINS + _quantile_cells(R, CELL_BINS)) * CELL_BINS \
        + _quantile_cells(np.abs(omega), CELL_BINS)
    cells = [geo == g for g in np.unique(geo)]
    for k in range(state.shape[1]):
        col = state[:, k]
        if np.ptp(col) > 0:
            t = _quantile_cells(col, CONDITION_BINS) if np.unique(col).size > 2 else (col > col.min()).astype(int)
            cells += [t == g for g in np.unique(t)]
    return cells


def _case_numbers(reading: np.ndarray, ln_r: np.ndarray, cells: list[np.ndarray]) -> dict[str, Any]:
    """The response curve (median reading per quantile bin of ln r, made non-decreasing), the
    residual sd about it and the bias bound over ``cells``."""
    order = np.argsort(ln_r)
    bins = np.array_split(order, RESPONSE_BINS)
    at = np.array([float(np.median(ln_r[b])) for b in bins])
    curve = np.maximum.accumulate(np.array([float(np.median(reading[b])) for b in bins]))
    resid = reading - np.interp(ln_r, at, curve)
    bias = max(abs(float(np.median(resid[m]))) for m in cells if m.sum() >= 20)
    spread = max(robust_sd(resid[m]) for m in cells if m.sum() >= 50)
    return {"response_ln_r": at.tolist(), "response_reading": curve.tolist(),
            "residual_sd": float(np.std(resid)), "bias_bound": bias, "spread_bound": spread}


def robust_sd(x: np.ndarray) -> float:
    """The interquartile range / 1.349 of ``x`` (the sd of a normal sample; a burst or two of
    another kind does not move it)."""
    q1, q3 = np.quantile(np.asarray(x, dtype=np.float64), [0.25, 0.75])
    return float((q3 - q1) / IQR_PER_SD)


def train_radius_probe(ts: Any, rng: np.random.Generator, max_epochs: int = 200, patience: int = 15,
                       log: Any = None) -> tuple[dict, dict]:
    """Fit the radius probe on a :class:`~angvel.instrument.regress.dataset.TrainingSet` ``ts``
    that stores its transits' conditions, with ``rng`` for the split, the masks and the
    network's initialisation (torch, the ``train`` extra). Returns the card's ``radius_probe``
    table and the validation report. Raises ParameterError for a set without conditions or
    radii, or with too few transits (50 per geometry cell)."""
    from angvel.instrument.regress.onnx_graph import FeatureTransform, build_probe_onnx
    from angvel.instrument.regress.train import _fit, _mlp, _torch, _weights, log_columns, split_by_burst
    from angvel.instrument.signal.features import FeatureSchema

    if ts.conditions is None:
        raise ParameterError("the training set does not store its transits' conditions (made before they were); "
                             "make it again with angvel dataset")
    r = ts.conditions["particle_radius"]
    if not np.all(np.isfinite(r) & (r > 0)):
        raise ParameterError("every transit of the set needs a positive, finite particle radius")
    schema = FeatureSchema.from_id(ts.schema)
    cols = probe_columns(schema.names)
    train, val = split_by_burst(ts.burst, VALIDATION_FRACTION, rng)
    if val.sum() < 50 * CELL_BINS ** 3:
        raise ParameterError(f"{int(val.sum())} validation rows are too few for {CELL_BINS ** 3} geometry cells of 50 or more")
    mask, eps = log_columns(schema)
    x = ts.features[:, cols]
    transform = FeatureTransform.fit(x[train], mask[cols], eps[cols])
    z = transform.apply(x)
    raw_state = np.stack([ts.conditions[c] for c in STATE_NAMES], axis=1)
    inputs = ConditionInputs.fit(STATE_NAMES, raw_state[train])
    s_mean, s_std = inputs.mean, inputs.std
    k = len(STATE_COLUMNS)

    def with_mask(rows: np.ndarray, known: np.ndarray) -> np.ndarray:
        return np.hstack([z[rows], inputs.masked(raw_state[rows], known)])

    def tripled(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        m = int(rows.sum())
        masks = [np.ones((m, k)), np.zeros((m, k)), (rng.random((m, k)) < 0.5).astype(np.float64)]
        xs = np.vstack([with_mask(rows, mk) for mk in masks])
        return xs, np.tile(np.log(r[rows]), 3)[:, None]

    xt, yt = tripled(train)
    xv, yv = tripled(val)
    torch = _torch()
    torch.manual_seed(int(rng.integers(2**31)))
    net = _mlp(torch, [len(cols) + 2 * k, *HIDDEN, 1]).double()
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    t = lambda a: torch.from_numpy(np.ascontiguousarray(a))  # noqa: E731
    history = _fit(torch, net, torch.nn.MSELoss(), opt, t(xt), t(yt), t(xv), t(yv), max_epochs, patience, 512, rng,
                   log, "radius probe")
    proto = build_probe_onnx(transform, cols, len(schema), _weights(net), "ln_radius", n_extra=2 * k)
    blob = proto.SerializeToString()
    m = int(val.sum())
    cells = bias_cells(ts.D[val], ts.R[val], ts.omega[val], raw_state[val])
    ln_r = np.log(r[val])
    with torch.no_grad():
        known = net(t(with_mask(val, np.ones((m, k))))).numpy()[:, 0]
        unknown = net(t(with_mask(val, np.zeros((m, k))))).numpy()[:, 0]
    cases = {"known": _case_numbers(known, ln_r, cells), "unknown": _case_numbers(unknown, ln_r, cells)}
    table: dict[str, Any] = {
        "onnx_base64": base64.b64encode(blob).decode(), "onnx_sha256": hashlib.sha256(blob).hexdigest(),
        "inputs": [schema.names[i] for i in cols], "conditions": list(STATE_NAMES), "hidden": list(HIDDEN),
        "state_mean": s_mean.tolist(), "state_std": s_std.tolist(), **cases,
        "fitted_radius": [float(r.min()), float(r.max())], "n_validation": int(np.unique(ts.burst[val]).size),
        "dataset_scene_hash": ts.scene_hash, "dataset_seed": ts.spec.get("seed", ts.spec.get("seeds")),
        "epochs_run": len(history),
    }
    report = {}
    for c, v in cases.items():
        at, curve = np.asarray(v["response_ln_r"]), np.asarray(v["response_reading"])
        slope = float(np.polyfit(at, curve, 1)[0])  # the curve's mean slope, for the per-burst error in r
        report[c] = {"residual_sd": v["residual_sd"], "bias_bound": v["bias_bound"], "mean_slope": slope,
                     "spread_bound": v["spread_bound"],
                     "radius_error_per_burst": v["residual_sd"] / slope}
    report.update(n_validation_rows=m, epochs_run=len(history), cells=len(cells))
    return table, report
