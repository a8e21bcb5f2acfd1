"""Training the Ω regressor (the ``train`` extra: PyTorch, CPU build).

Two architectures:

- ``paper`` — the paper's network exactly (Sec. 4.2): 29 → 64 → 64 → 2 with ReLU, outputs Ω and
  R, mean-squared error, RMSprop, early stopping on a 20 % validation split; every input scaled
  to [0, 100] by its range in the training set; 6,210 trainable weights (asserted). Targets are
  scaled by the training ranges (Ω/Ω_max, R/R_max) and un-scaled inside the exported graph.
  The paper gives no uncertainty per estimate: σ_Ω comes from a calibration table of the
  validation residuals' spread against the predicted Ω, stored in the model card.
- ``default`` — a deep ensemble of 5 MLPs (29 → 128 → 128 → 128 → 3, ReLU) predicting the mean
  and log-variance of ln Ω (bounded to a range the card records, ``log_variance_range``) and R,
  trained by Gaussian negative log-likelihood (+ 0.1 × MSE on R);
  time-like and SNR inputs enter as logarithms; members are combined as a mixture; σ_Ω is scaled
  by one factor fitted on the validation split so that ±σ_Ω covers 68.3 % there. At inference the
  estimates of a burst's re-parameterizations are averaged (the paper's suggestion).

Validation splits are by burst, so parameterizations of one burst never straddle the split.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from angvel.instrument.regress.conditions import (
    MASK_MIXTURE,
    OMEGA_CONDITION_NAMES,
    ConditionInputs,
    training_masks,
)
from angvel.instrument.regress.dataset import TrainingSet
from angvel.instrument.regress.errors import DatasetError
from angvel.instrument.regress.envelope import feature_density
from angvel.instrument.regress.onnx_graph import (
    LOG_VARIANCE_RANGE,
    FeatureTransform,
    MLPWeights,
    bounded_log_variance,
    build_onnx,
    is_legacy_log_variance,
    log_variance_bounds,
)
from angvel.instrument.regress.runcheck import SNR_BINS, uncertain_by_noise_table, uncertain_rate_table
from angvel.instrument.signal.features import FeatureSchema

ARCHS = ("paper", "default")
PAPER_TRAINABLE_WEIGHTS = 6210
#: How the ``default`` network's step size changes over training: ``plateau`` halves it when the
#: validation loss stalls (the recipe of the bundled ``paper-ideal``); ``cosine`` lowers it along
#: half a cosine from :data:`LR_START` to :data:`LR_END` over ``max_epochs``, so that the last
#: epochs take small steps whatever the validation loss does. A noisy validation loss can keep
#: ``plateau`` at a large step: then the network's output offset in ln Ω wanders by a few % from
#: epoch to epoch and the chosen epoch keeps one (``models/README.md``).
LR_SCHEDULES = ("plateau", "cosine")
LR_START = 2e-3
LR_END = 2e-5


#: Fraction of validation bursts whose σ_Ω/Ω lies below the trust limit of a ``default`` model.
TRUST_QUANTILE = 0.9


def _torch():
    try:
        import torch
    except ImportError as exc:
        raise DatasetError(
            "training needs the 'train' extra (PyTorch CPU): pip install 'angvel[train]' "
            "(it pins torch==2.13.0)"
        ) from exc
    return torch


def log_columns(schema: FeatureSchema) -> tuple[np.ndarray, np.ndarray]:
    """(mask, eps) of the columns that enter the default network as logarithms: the times
    (s; eps 10 µs) and the peak SNR (eps 1)."""
    mask = np.zeros(len(schema), bool)
    eps = np.ones(len(schema))
    for i, (name, unit) in enumerate(schema.fields):
        if unit.startswith("s "):
            mask[i], eps[i] = True, 1e-5
        elif unit == "s":
            mask[i], eps[i] = True, 1e-5
        elif name == "peak_snr":
            mask[i], eps[i] = True, 1.0
    return mask, eps


def split_by_burst(burst: np.ndarray, fraction: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Boolean masks (train, validation) with ``fraction`` of the bursts in validation."""
    ids = np.unique(burst)
    val_ids = rng.choice(ids, size=max(1, int(round(fraction * ids.size))), replace=False)
    val = np.isin(burst, val_ids)
    return ~val, val


@dataclass
class TrainResult:
    """A trained model: the ONNX proto, the card fields it adds, the training history, and
    ``torch_predict(features) -> (Ω, σ_Ω-before-card-calibration-table, R)`` computed by the
    trained torch networks themselves (to check the export)."""

    onnx_model: object
    card: dict
    history: list[dict]
    torch_predict: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None


def _mlp(torch, sizes: list[int]):
    layers = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        layers += [torch.nn.Linear(a, b), torch.nn.ReLU()]
    return torch.nn.Sequential(*layers[:-1])


def _weights(seq) -> MLPWeights:
    lin = [m for m in seq if hasattr(m, "weight")]
    return MLPWeights([(m.weight.detach().cpu().numpy().T.astype(np.float64), m.bias.detach().cpu().numpy().astype(np.float64)) for m in lin])


def _fit(torch, model, loss_fn, opt, xt, yt, xv, yv, max_epochs, patience, batch, rng, log, tag,
         after_epoch=None, clip=None, augment=None):
    best, best_state, bad = math.inf, None, 0
    n = xt.shape[0]
    history = []
    g = torch.Generator().manual_seed(int(rng.integers(2**31)))
    for epoch in range(max_epochs):
        model.train()
        perm = torch.randperm(n, generator=g)
        total = 0.0
        for a in range(0, n, batch):
            idx = perm[a : a + batch]
            opt.zero_grad()
            xb = xt[idx] if augment is None else augment(xt[idx], g)
            loss = loss_fn(model(xb), yt[idx])
            loss.backward()
            if clip is not None:  # the Gaussian NLL has rare huge gradients (tiny σ, large miss)
                torch.nn.utils.clip_grad_norm_(model.parameters(), clip)
            opt.step()
            total += float(loss.detach()) * idx.numel()
        model.eval()
        with torch.no_grad():
            v = float(loss_fn(model(xv), yv))
        lr = opt.param_groups[0]["lr"]
        history.append({"member": tag, "epoch": epoch, "train_loss": total / n, "val_loss": v, "lr": lr})
        if log:
            log(f"{tag} epoch {epoch:3d}  train {total / n:.5f}  val {v:.5f}  lr {lr:.2g}")
        if after_epoch is not None:  # the step schedule, told the epoch's validation loss
            after_epoch(v)
        if best_state is None or v < best - 1e-6 * abs(best):
            best, bad = v, 0
            best_state = {k: t.clone() for k, t in model.state_dict().items()}
        else:
            bad += 1
            if bad >= patience:
                break
    model.load_state_dict(best_state)
    return history


def aggregate_by_burst(burst: np.ndarray, omega: np.ndarray, omega_std: np.ndarray, average: bool):
    """Per-burst estimates: the geometric mean of Ω and mean relative σ over the burst's
    parameterizations (average=True), or only its first parameterization. Returns
    (burst ids, Ω, σ_Ω, row index of the first parameterization)."""
    order = np.argsort(burst, kind="stable")
    b = burst[order]
    ids, first = np.unique(b, return_index=True)
    if not average:
        rows = order[first]
        return ids, omega[rows], omega_std[rows], rows
    counts = np.diff(np.append(first, b.size))
    log_om = np.add.reduceat(np.log(np.maximum(omega[order], 1e-9)), first) / counts
    rel = np.add.reduceat(omega_std[order] / np.maximum(omega[order], 1e-9), first) / counts
    om = np.exp(log_om)
    return ids, om, om * rel, order[first]


def train_model(
    ts: TrainingSet,
    arch: str,
    seed: int = 0,
    max_epochs: int = 200,
    patience: int = 10,
    members: int = 5,
    hidden: int = 128,
    batch: int | None = None,
    log: Callable[[str], None] | None = None,
    lr_schedule: str = "plateau",
    conditions: bool = False,
    log_variance_range: tuple[float, float] = LOG_VARIANCE_RANGE,
) -> TrainResult:
    """Train ``arch`` ("paper" or "default") on a training set; returns the exportable model.
    ``lr_schedule`` (one of :data:`LR_SCHEDULES`) sets how the ``default`` network's step size
    falls; the ``paper`` network keeps RMSprop's fixed step. With ``conditions`` the ``default``
    network is also told each transit's per-run conditions and tracer radius
    (:mod:`angvel.instrument.regress.conditions`): two inputs per condition, the mask of which
    are told drawn afresh for every mini-batch (all, none, or each with probability ½), so
    that a run may state all, none or some of them (the ONNX graph's second input ``extra``).
    ``log_variance_range`` bounds the ``default`` network's ln σ² of ln Ω
    (:func:`~angvel.instrument.regress.onnx_graph.bounded_log_variance`; the card records it):
    the legacy (−6, 6) rebuilds the models trained before it was a choice.

    Raises DatasetError for an unknown architecture or schedule, a log-variance range whose low
    end is not below its high end, an empty set, ``conditions``
    with the paper network or with a set that does not store its transits' conditions, or
    missing torch.
    """
    if arch not in ARCHS:
        raise DatasetError(f"unknown --arch {arch!r}; choose one of {ARCHS}")
    if lr_schedule not in LR_SCHEDULES:
        raise DatasetError(f"unknown --lr-schedule {lr_schedule!r}; choose one of {LR_SCHEDULES}")
    try:
        log_variance_bounds(log_variance_range)
    except ValueError as exc:
        raise DatasetError(f"--log-variance-range: {exc}") from exc
    if conditions and arch != "default":
        raise DatasetError("the paper network cannot be told a run's conditions (only --arch default)")
    if conditions and ts.conditions is None:
        raise DatasetError("the training set does not store its transits' conditions (made before they were); "
                           "make it again with angvel dataset to train a model told them")
    torch = _torch()
    torch.manual_seed(seed)
    torch.set_num_threads(max(1, torch.get_num_threads()))
    rng = np.random.default_rng(seed)
    x = ts.features
    if x.shape[0] < 10:
        raise DatasetError(f"training set has only {x.shape[0]} parameterizations; need at least 10")
    schema = FeatureSchema.from_id(ts.schema)
    om_max = float(ts.spec.get("omega_max", 0.0)) or float(np.max(np.abs(ts.omega)))
    r_max = float(np.max(ts.R))
    tr, va = split_by_burst(ts.burst, 0.2, rng)
    t0 = time.perf_counter()
    history: list[dict] = []
    target_om = np.abs(ts.omega)
    if arch == "paper":
        lo, hi = x[tr].min(axis=0), x[tr].max(axis=0)
        span = np.where(hi - lo > 0, hi - lo, 1.0)
        transform = FeatureTransform(np.zeros(x.shape[1], bool), np.ones(x.shape[1]), lo, span / 100.0)
        z = transform.apply(x)
        y = np.stack([target_om / om_max, ts.R / r_max], axis=1)
        net = _mlp(torch, [x.shape[1], 64, 64, 2])
        n_weights = sum(p.numel() for p in net.parameters() if p.requires_grad)
        if x.shape[1] == 29 and n_weights != PAPER_TRAINABLE_WEIGHTS:
            raise AssertionError(f"paper network has {n_weights} trainable weights, not {PAPER_TRAINABLE_WEIGHTS}")
        xt, yt = torch.tensor(z[tr], dtype=torch.float32), torch.tensor(y[tr], dtype=torch.float32)
        xv, yv = torch.tensor(z[va], dtype=torch.float32), torch.tensor(y[va], dtype=torch.float32)
        opt = torch.optim.RMSprop(net.parameters(), lr=1e-3)
        history += _fit(torch, net, torch.nn.functional.mse_loss, opt, xt, yt, xv, yv, max_epochs, patience, batch or 256, rng, log, "paper")
        mw = [_weights(net)]
        model = build_onnx(transform, mw, "mse", om_max, r_max)

        def torch_predict(feats: np.ndarray, net=net, transform=transform):
            with torch.no_grad():
                out = net(torch.tensor(transform.apply(feats), dtype=torch.float32)).double().numpy()
            return out[:, 0] * om_max, np.zeros(len(out)), out[:, 1] * r_max

        with torch.no_grad():
            pv = net(xv).numpy()
        om_val = pv[:, 0] * om_max
        # σ_Ω(Ω̂): the spread of validation residuals in bins of the predicted Ω (equal counts).
        n_bins = int(np.clip(om_val.size // 50, 1, 20))
        edges = np.quantile(om_val, np.linspace(0, 1, n_bins + 1))
        centres, spreads = [], []
        for a, b in zip(edges[:-1], edges[1:]):
            sel = (om_val >= a) & (om_val <= b)
            centres.append(float(np.median(om_val[sel])))
            spreads.append(float(np.std(om_val[sel] - target_om[va][sel])))
        card = {
            "architecture": "paper",
            "head": "mse",
            "trainable_weights": int(n_weights),
            "omega_std_table": {"omega_pred": centres, "omega_std": spreads},
            "reparam_average": False,
        }
    else:
        mask, eps = log_columns(schema)
        transform = FeatureTransform.fit(x[tr], mask, eps)
        z = transform.apply(x)
        y = np.stack([np.log(target_om), ts.R / r_max], axis=1)
        cond = None
        augment = None
        n_extra = 0
        if conditions:
            raw_state = np.stack([ts.conditions[c] for c in OMEGA_CONDITION_NAMES], axis=1)
            cond = ConditionInputs.fit(OMEGA_CONDITION_NAMES, raw_state[tr])
            n_extra = cond.width
            k = n_extra // 2
            # the training rows carry every condition's standardized value and a mask slot;
            # each mini-batch is told a fresh mask (MASK_MIXTURE); validation one fixed draw
            zt = np.hstack([z[tr], cond.standardized(raw_state[tr]), np.zeros((int(tr.sum()), k))])
            zv = np.hstack([z[va], cond.masked(raw_state[va], training_masks(int(va.sum()), k, rng))])
            n_feat = z.shape[1]
            p_all, p_none = MASK_MIXTURE[0], MASK_MIXTURE[1]

            def augment(xb, gen, n_feat=n_feat, k=k, p_all=p_all, p_none=p_none):
                m = xb.shape[0]
                u = torch.rand(m, 1, generator=gen, dtype=xb.dtype)
                half = (torch.rand(m, k, generator=gen, dtype=xb.dtype) < 0.5).to(xb.dtype)
                known = torch.where(u < p_all, torch.ones_like(half),
                                    torch.where(u < p_all + p_none, torch.zeros_like(half), half))
                xb = xb.clone()
                xb[:, n_feat:n_feat + k] *= known
                xb[:, n_feat + k:] = known
                return xb
        else:
            zt, zv = z[tr], z[va]
        xt, yt = torch.tensor(zt, dtype=torch.float32), torch.tensor(y[tr], dtype=torch.float32)
        xv, yv = torch.tensor(zv, dtype=torch.float32), torch.tensor(y[va], dtype=torch.float32)

        def nll(out, target):
            mu, logvar = out[:, 0], bounded_log_variance(out[:, 1], log_variance_range, torch.tanh)
            g = 0.5 * (logvar + (target[:, 0] - mu) ** 2 / torch.exp(logvar))
            return g.mean() + 0.1 * torch.nn.functional.mse_loss(out[:, 2], target[:, 1])

        mw = []
        nets = []
        for m in range(members):
            torch.manual_seed(seed * 1000 + m)
            net = _mlp(torch, [x.shape[1] + n_extra, hidden, hidden, hidden, 3])
            opt = torch.optim.AdamW(net.parameters(), lr=LR_START, weight_decay=1e-4)
            if lr_schedule == "plateau":
                # halve the step when validation stalls: the early-stopping patience then spans
                # several rates, so training ends on a fine step rather than on a noisy plateau
                plateau = torch.optim.lr_scheduler.ReduceLROnPlateau(opt, factor=0.5, patience=max(1, patience // 3),
                                                                     min_lr=LR_END)
                after_epoch = plateau.step
            else:
                cosine = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, max_epochs - 1), eta_min=LR_END)
                after_epoch = lambda _v, c=cosine: c.step()  # noqa: E731 - falls whatever validation does
            history += _fit(torch, net, nll, opt, xt, yt, xv, yv, max_epochs, patience, batch or 512, rng, log,
                            f"member{m}", after_epoch=after_epoch, clip=5.0, augment=augment)
            mw.append(_weights(net))
            nets.append(net)
        raw = build_onnx(transform, mw, "gaussian", om_max, r_max, 1.0, n_extra=n_extra,
                         log_variance_range=log_variance_range)
        vb = ts.burst[va]
        if cond is None:
            om_v, sd_v, _ = run_onnx(raw, x[va])
        else:  # σ_Ω is calibrated over the validation rows as told in training (zv's masks)
            om_v, sd_v, _ = run_onnx(raw, x[va], zv[:, z.shape[1]:])
        ids, om_b, sd_b, rows = aggregate_by_burst(vb, om_v, sd_v, average=True)
        true_b = target_om[va][rows]
        ratio = np.abs(om_b - true_b) / np.maximum(sd_b, 1e-12)
        calib = float(np.quantile(ratio, 0.6827))  # so that ±σ covers 68.3 % of validation bursts
        model = build_onnx(transform, mw, "gaussian", om_max, r_max, calib, n_extra=n_extra,
                           log_variance_range=log_variance_range)
        told: dict = {}
        if cond is not None:
            # what the calibrated model gives told everything and told nothing; the trust limit
            # is a run's that states nothing, and the run check's rates by peak SNR are kept for
            # both (told a noisy beam, the model is less sure of more bursts than told nothing)
            nv, k = int(va.sum()), n_extra // 2
            rel_told = None
            for case, known in (("all", np.ones((nv, k))), ("none", np.zeros((nv, k)))):
                o, sd, _ = run_onnx(model, x[va], cond.masked(raw_state[va], known))
                _, o_b, s_b, _ = aggregate_by_burst(vb, o, sd, average=True)
                told[case] = {"coverage": float(np.mean(np.abs(o_b - true_b) <= s_b)),
                              "median_relative_sigma": float(np.median(s_b / np.maximum(o_b, 1e-12))),
                              "median_abs_relative_error": float(np.median(np.abs(o_b - true_b) / true_b))}
                if case == "none":
                    om_b, sd_b = o_b, s_b / calib
                else:
                    rel_told = s_b / np.maximum(o_b, 1e-12)
        # Trust limit on σ_Ω/Ω: the least certain tenth of validation bursts are the nearly
        # ambiguous ones (paper Fig. 6); their estimates are flagged rather than reported.
        rel_sigma_b = calib * sd_b / np.maximum(om_b, 1e-12)
        trust_limit = float(np.quantile(rel_sigma_b, TRUST_QUANTILE))
        # the rate of uncertain estimates by peak SNR, which the run check expects of a run
        # with that run's brightness and noise (instrument/regress/runcheck.py)
        # (a split too small for two bins of 10 keeps the single rate)
        snr_b = x[va, schema.names.index("peak_snr")][rows] if "peak_snr" in schema.names else None
        n_bins = 0 if snr_b is None else min(SNR_BINS, snr_b.size // 10)
        by_snr = None if n_bins < 2 else uncertain_rate_table(snr_b, rel_sigma_b > trust_limit, n_bins)
        if cond is not None and by_snr is not None:
            noise_b = ts.conditions["noise_std"][va][rows]
            told["uncertain_by_snr_told"] = uncertain_by_noise_table(snr_b, noise_b, rel_told > trust_limit,
                                                                     by_snr["inner_edges"])

        def torch_predict(feats: np.ndarray, extra: np.ndarray | None = None, nets=nets, transform=transform,
                          calib=calib, n_extra=n_extra):
            z_n = transform.apply(feats)
            if n_extra:
                z_n = np.hstack([z_n, np.zeros((len(z_n), n_extra)) if extra is None else extra])
            with torch.no_grad():
                z_t = torch.tensor(z_n, dtype=torch.float32)
                outs = torch.stack([n(z_t) for n in nets])  # [M, N, 3]
                mu_bar = outs[:, :, 0].mean(0)
                logvar = bounded_log_variance(outs[:, :, 1], log_variance_range, torch.tanh)
                if is_legacy_log_variance(log_variance_range):  # as the legacy graph computes it
                    var = (torch.exp(logvar) + outs[:, :, 0] ** 2).mean(0) - mu_bar**2
                else:
                    var = torch.exp(logvar).mean(0) + ((outs[:, :, 0] - mu_bar) ** 2).mean(0)
                om = torch.exp(mu_bar)
                sd = om * torch.sqrt(torch.clamp(var, min=0.0)) * calib
                r = outs[:, :, 2].mean(0) * r_max
            return om.double().numpy(), sd.double().numpy(), r.double().numpy()

        card = {
            "architecture": "default",
            "head": "gaussian",
            "members": members,
            "hidden": [hidden] * 3,
            "trainable_weights": int(members * sum(W.size + b.size for l in mw[:1] for W, b in l.layers)),
            "std_calibration": calib,
            "log_variance_range": [float(v) for v in log_variance_range],
            "trust_relative_sigma": trust_limit,
            "trust_quantile": TRUST_QUANTILE,
            **({"uncertain_by_snr": by_snr} if by_snr is not None else {}),
            "reparam_average": True,
            "lr_schedule": lr_schedule,
            **({"conditions": {**cond.to_card(), "validation": {c: told[c] for c in ("all", "none")},
                               **({"uncertain_by_snr_told": told["uncertain_by_snr_told"]}
                                  if "uncertain_by_snr_told" in told else {})}}
               if cond is not None else {}),
        }
    # Where the training features lie (in the network's input transform), so that a burst unlike
    # them is flagged; the threshold is a quantile of the validation split's distances.
    density = feature_density(transform.apply(x[tr]), transform.apply(x[va]))
    card.update(
        {
            "feature_density": density.to_card(),
            "train_seconds": time.perf_counter() - t0,
            "batch_size": batch or (256 if arch == "paper" else 512),
            "max_epochs": max_epochs,
            "patience": patience,
            "epochs_run": len(history),
            "n_train_rows": int(tr.sum()),
            "n_val_rows": int(va.sum()),
            "omega_scale": om_max,
            "r_scale": r_max,
            "transform": transform.as_dict(),
        }
    )
    return TrainResult(model, card, history, torch_predict)


def run_onnx(model, features: np.ndarray, extra: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run an ONNX proto in onnxruntime: (Ω, σ_Ω, R) as float64 arrays; ``extra`` is the
    second input of a model told the run's conditions."""
    import onnxruntime as ort

    sess = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    feeds = {"features": np.asarray(features, dtype=np.float32)}
    if extra is not None:
        feeds["extra"] = np.asarray(extra, dtype=np.float32)
    om, sd, r = sess.run(None, feeds)
    return om.astype(np.float64), sd.astype(np.float64), r.astype(np.float64)
