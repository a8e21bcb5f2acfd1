"""Build the ONNX graph of an Ω regressor from plain arrays (no torch needed).

The graph maps raw features to estimates by itself: input ``features`` (float32, [N, F]);
inside, the feature transform of :class:`FeatureTransform` (log of the time-like and SNR
columns, then standardization), one or more MLP members, and the combination of members;
outputs ``omega`` (rad/s), ``omega_std`` (rad/s) and ``R`` (px), each [N].

Two heads are supported:
- ``"mse"`` (the paper's network): each member outputs (Ω̂, R̂) in scaled units; outputs are
  un-scaled; ``omega_std`` is 0 here and supplied by the model card's calibration table.
- ``"gaussian"``: each member outputs (μ, r, R̂) with μ = the mean of ln Ω and ln σ² bounded to a
  range [a, b] by c + h tanh(r/h) (c = (a + b)/2, h = (b − a)/2; :func:`bounded_log_variance`); members are
  combined as a mixture in ln Ω (μ̄ = mean μ_i, var = mean σ_i² + mean (μ_i − μ̄)²; the legacy
  range's graphs compute it as mean(σ_i² + μ_i²) − μ̄², as they were saved), then
  Ω = exp(μ̄) and σ_Ω = Ω · sqrt(var) · calibration (a scalar fitted on validation data).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


LEGACY_LOG_VARIANCE_RANGE = (-6.0, 6.0)
"""The ln σ² range of the models trained before the range was a card entry (a card without
``log_variance_range`` has it): σ of ln Ω ≥ e⁻³ ≈ 5 %, which held clean, bright bursts' σ_Ω above
their error (paper-lab validation: the fifth of bursts nearest that floor covered 80 %)."""

LOG_VARIANCE_RANGE = (-11.0, 3.0)
"""The ln σ² range of a model trained today: σ of ln Ω from e^-5.5 ≈ 0.4 % (below the ≈ 1 %
information bound of a paper-scene burst, so the floor never decides σ_Ω) to e^1.5 ≈ 4.5."""


def log_variance_bounds(log_variance_range: tuple[float, float]) -> tuple[float, float]:
    """(centre c, half-width h) of a ln σ² range (low, high). Raises ValueError for a range
    whose low end is not below its high end."""
    lo, hi = (float(v) for v in log_variance_range)
    if not lo < hi:
        raise ValueError(f"log_variance_range must be (low, high) with low < high, got {tuple(log_variance_range)!r}")
    return 0.5 * (lo + hi), 0.5 * (hi - lo)


def is_legacy_log_variance(log_variance_range: tuple[float, float]) -> bool:
    """Whether a range is :data:`LEGACY_LOG_VARIANCE_RANGE` (whose graphs keep their old nodes)."""
    return tuple(float(v) for v in log_variance_range) == LEGACY_LOG_VARIANCE_RANGE


def bounded_log_variance(raw, log_variance_range: tuple[float, float] = LEGACY_LOG_VARIANCE_RANGE, tanh=np.tanh):
    """ln σ² of the network's raw second output: c + h·tanh(raw/h) with c, h the range's
    centre and half-width (:func:`log_variance_bounds`) — bounded like a clamp, but the gradient
    never dies. ``tanh`` is numpy's or torch's, so training and the numpy checks use the graph's
    formula. Raises ValueError for a range whose low end is not below its high end."""
    c, h = log_variance_bounds(log_variance_range)
    return c + h * tanh(raw / h)


@dataclass(frozen=True)
class FeatureTransform:
    """Per-column transform: y = ln(max(x, 0) + eps) where log_mask, else x; z = (y − mean) / std."""

    log_mask: np.ndarray
    eps: np.ndarray
    mean: np.ndarray
    std: np.ndarray

    def apply(self, x: np.ndarray) -> np.ndarray:
        """The same transform in numpy (float64), for training."""
        y = np.where(self.log_mask, np.log(np.maximum(x, 0.0) + self.eps), x)
        return (y - self.mean) / self.std

    @classmethod
    def from_card(cls, tr: dict) -> "FeatureTransform":
        """The transform of a model card's ``transform`` table (``log_mask``, ``eps``, ``mean``,
        ``std``). Raises KeyError, TypeError or ValueError for a malformed one."""
        return cls(np.asarray(tr["log_mask"], dtype=bool), np.asarray(tr["eps"], dtype=np.float64),
                   np.asarray(tr["mean"], dtype=np.float64), np.asarray(tr["std"], dtype=np.float64))

    @classmethod
    def fit(cls, x: np.ndarray, log_mask: np.ndarray, eps: np.ndarray) -> "FeatureTransform":
        """Standardization statistics from training features ``x`` (constant columns get std 1)."""
        y = np.where(log_mask, np.log(np.maximum(x, 0.0) + eps), x)
        mean = y.mean(axis=0)
        std = y.std(axis=0)
        std = np.where(std > 1e-12, std, 1.0)
        return cls(log_mask.astype(bool), eps.astype(np.float64), mean, std)

    def as_dict(self) -> dict:
        return {k: getattr(self, k).tolist() for k in ("log_mask", "eps", "mean", "std")}


@dataclass(frozen=True)
class MLPWeights:
    """Dense layers (W: (in, out), b: (out,)) with ReLU between them, none after the last."""

    layers: list[tuple[np.ndarray, np.ndarray]]


def build_onnx(
    transform: FeatureTransform,
    members: list[MLPWeights],
    head: str,
    omega_scale: float,
    r_scale: float,
    std_calibration: float = 1.0,
    metadata: dict[str, str] | None = None,
    n_extra: int = 0,
    log_variance_range: tuple[float, float] = LEGACY_LOG_VARIANCE_RANGE,
):
    """The ONNX ModelProto of the regressor (see the module docstring).

    log_variance_range: the "gaussian" head's bounds on ln σ² of ln Ω (:func:`bounded_log_variance`);
    the legacy (−6, 6) builds the graph those models were saved with, node for node.

    omega_scale, r_scale: the "mse" head predicts Ω/omega_scale and R/r_scale; the "gaussian"
    head predicts R/r_scale in its third output. With ``n_extra`` > 0 the graph has a second
    input ``extra`` (float32, [N, n_extra], already scaled: the run's stated conditions,
    :mod:`angvel.instrument.regress.conditions`) appended to the transformed features before
    the members.
    """
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    f32 = np.float32
    n_feat = transform.mean.size
    inits: list = []
    nodes: list = []

    def const(name: str, value) -> str:
        inits.append(numpy_helper.from_array(np.asarray(value, dtype=f32), name))
        return name

    _transform_nodes(const, nodes, transform, "features", "z")
    inputs, src = _inputs_and_extra(nodes, n_feat, n_extra, "z")
    outs = []
    for m, mw in enumerate(members):
        h = _mlp_nodes(const, nodes, mw, src, f"m{m}_")
        nodes.append(helper.make_node("Unsqueeze", [h, const("ax0", np.array([0], dtype=np.int64)) if m == 0 else "ax0"], [f"m{m}_out"]))
        outs.append(f"m{m}_out")
    # int64 axes initializer must not be float32
    inits = [i for i in inits if i.name != "ax0"] + [numpy_helper.from_array(np.array([0], dtype=np.int64), "ax0")]
    nodes.append(helper.make_node("Concat", outs, ["stack"], axis=0))  # [M, N, K]
    const("axis_last", np.array([0], dtype=np.int64))
    inits = [i for i in inits if i.name != "axis_last"]

    def col(idx: int, name: str) -> str:
        nodes.append(helper.make_node("Gather", ["stack", const(f"idx{idx}", np.array(idx, dtype=np.int64))], [name], axis=2))
        return name

    # Gather indices must be integers
    def fix_int_inits() -> None:
        for i, t in enumerate(inits):
            if t.name.startswith("idx"):
                inits[i] = numpy_helper.from_array(np.array(int(numpy_helper.to_array(t)), dtype=np.int64), t.name)

    if head == "mse":
        om = col(0, "om_s")
        rr = col(1, "r_s")
        nodes += [
            helper.make_node("ReduceMean", [om, "ax0"], ["om_mean"], keepdims=0),
            helper.make_node("ReduceMean", [rr, "ax0"], ["r_mean"], keepdims=0),
            helper.make_node("Mul", ["om_mean", const("om_scale", omega_scale)], ["omega"]),
            helper.make_node("Mul", ["r_mean", const("r_scale", r_scale)], ["R"]),
            helper.make_node("Mul", ["omega", const("zero", 0.0)], ["omega_std"]),
        ]
    elif head == "gaussian":
        mu = col(0, "mu")
        lv = col(1, "logvar")
        rr = col(2, "r_s")
        centre, half = log_variance_bounds(log_variance_range)
        legacy = is_legacy_log_variance(log_variance_range)
        if legacy:
            nodes += [
                helper.make_node("Mul", [lv, const("inv_six", 1.0 / 6.0)], ["lv_s"]),
                helper.make_node("Tanh", ["lv_s"], ["lv_t"]),
                helper.make_node("Mul", ["lv_t", const("six", 6.0)], ["lv_b"]),
            ]
        else:
            nodes += [
                helper.make_node("Mul", [lv, const("lv_inv_half", 1.0 / half)], ["lv_s"]),
                helper.make_node("Tanh", ["lv_s"], ["lv_t"]),
                helper.make_node("Mul", ["lv_t", const("lv_half", half)], ["lv_h"]),
                helper.make_node("Add", ["lv_h", const("lv_centre", centre)], ["lv_b"]),
            ]
        nodes += [
            helper.make_node("Exp", ["lv_b"], ["var_i"]),
            helper.make_node("ReduceMean", [mu, "ax0"], ["mu_bar"], keepdims=0),
        ]
        if legacy:
            nodes += [
                helper.make_node("Mul", [mu, mu], ["mu2"]),
                helper.make_node("Add", ["var_i", "mu2"], ["second"]),
                helper.make_node("ReduceMean", ["second", "ax0"], ["second_bar"], keepdims=0),
                helper.make_node("Mul", ["mu_bar", "mu_bar"], ["mu_bar2"]),
                helper.make_node("Sub", ["second_bar", "mu_bar2"], ["var_raw"]),
                helper.make_node("Relu", ["var_raw"], ["var"]),
            ]
        else:
            # mean σᵢ² + mean (μᵢ − μ̄)²: the same mixture variance, but E[μ²] − μ̄² in float32
            # loses σ² ≲ 1e-4 against μ² ≈ 45 (ln 800²) — several % of a 1 % σ
            nodes += [
                helper.make_node("ReduceMean", ["var_i", "ax0"], ["var_within"], keepdims=0),
                helper.make_node("Sub", [mu, "mu_bar"], ["mu_dev"]),
                helper.make_node("Mul", ["mu_dev", "mu_dev"], ["mu_dev2"]),
                helper.make_node("ReduceMean", ["mu_dev2", "ax0"], ["var_between"], keepdims=0),
                helper.make_node("Add", ["var_within", "var_between"], ["var"]),
            ]
        nodes += [
            helper.make_node("Sqrt", ["var"], ["sd_log"]),
            helper.make_node("Exp", ["mu_bar"], ["omega"]),
            helper.make_node("Mul", ["omega", "sd_log"], ["om_sd_raw"]),
            helper.make_node("Mul", ["om_sd_raw", const("calib", std_calibration)], ["omega_std"]),
            helper.make_node("ReduceMean", [rr, "ax0"], ["r_mean"], keepdims=0),
            helper.make_node("Mul", ["r_mean", const("r_scale", r_scale)], ["R"]),
        ]
    else:
        raise ValueError(f"unknown head {head!r}")
    fix_int_inits()
    graph = helper.make_graph(
        nodes,
        "angvel_omega_regressor",
        inputs,
        [helper.make_tensor_value_info(n, TensorProto.FLOAT, ["N"]) for n in ("omega", "omega_std", "R")],
        initializer=inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)], producer_name="angvel")
    model.ir_version = 9
    for k, v in (metadata or {}).items():
        entry = model.metadata_props.add()
        entry.key, entry.value = k, v
    onnx.checker.check_model(model)
    return model


def _transform_nodes(const, nodes: list, transform: FeatureTransform, src: str, dst: str) -> None:
    """Nodes of :class:`FeatureTransform` from tensor ``src`` to ``dst`` (const(name, value)
    adds a float32 initializer and returns its name)."""
    from onnx import helper

    f32 = np.float32
    const("log_mask", transform.log_mask.astype(f32))
    const("lin_mask", (~transform.log_mask).astype(f32))
    const("eps", transform.eps)
    const("mean", transform.mean)
    const("inv_std", 1.0 / transform.std)
    nodes += [
        helper.make_node("Relu", [src], ["x_pos"]),
        helper.make_node("Add", ["x_pos", "eps"], ["x_eps"]),
        helper.make_node("Log", ["x_eps"], ["x_log"]),
        helper.make_node("Mul", ["x_log", "log_mask"], ["x_log_m"]),
        helper.make_node("Mul", [src, "lin_mask"], ["x_lin_m"]),
        helper.make_node("Add", ["x_log_m", "x_lin_m"], ["x_t"]),
        helper.make_node("Sub", ["x_t", "mean"], ["x_c"]),
        helper.make_node("Mul", ["x_c", "inv_std"], [dst]),
    ]


def _inputs_and_extra(nodes: list, n_features: int, n_extra: int, z: str) -> tuple[list, str]:
    """The graph's inputs — ``features`` [N, n_features] and, with ``n_extra`` > 0, ``extra``
    [N, n_extra] — and the tensor the members read: the transformed features ``z``, with the
    extra inputs appended to them when there are any."""
    from onnx import TensorProto, helper

    inputs = [helper.make_tensor_value_info("features", TensorProto.FLOAT, ["N", n_features])]
    if not n_extra:
        return inputs, z
    inputs.append(helper.make_tensor_value_info("extra", TensorProto.FLOAT, ["N", int(n_extra)]))
    nodes.append(helper.make_node("Concat", [z, "extra"], [z + "_all"], axis=1))
    return inputs, z + "_all"


def _mlp_nodes(const, nodes: list, mw: MLPWeights, src: str, prefix: str) -> str:
    """Nodes of one MLP (ReLU between its dense layers) from tensor ``src``; returns the name of
    its output tensor."""
    from onnx import helper

    h = src
    for j, (W, b) in enumerate(mw.layers):
        wn, bn = const(f"{prefix}W{j}", W), const(f"{prefix}b{j}", b)
        mm, ad = f"{prefix}mm{j}", f"{prefix}h{j}"
        nodes += [helper.make_node("MatMul", [h, wn], [mm]), helper.make_node("Add", [mm, bn], [ad])]
        if j < len(mw.layers) - 1:
            nodes.append(helper.make_node("Relu", [ad], [ad + "_r"]))
            h = ad + "_r"
        else:
            h = ad
    return h


def build_probe_onnx(transform: FeatureTransform, columns: list[int], n_features: int, member: MLPWeights,
                     output: str, n_extra: int = 0):
    """The ONNX ModelProto of a one-output probe of a burst (e.g. the particle radius,
    :mod:`angvel.instrument.regress.radiusprobe`): input ``features`` (float32, [N,
    ``n_features``], the regressor's whole row), of which ``columns`` are taken and transformed
    by ``transform`` (fitted on those columns); with ``n_extra`` > 0 a second input ``extra``
    (float32, [N, n_extra], already scaled) is appended to them; the result is fed to
    ``member`` (one output); output ``output`` ([N]). Raises ParameterError for a column
    outside the row or a member whose width does not match."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    from angvel.instrument.errors import ParameterError

    cols = [int(c) for c in columns]
    if not cols or min(cols) < 0 or max(cols) >= n_features:
        raise ParameterError(f"probe columns {cols[:5]}… must lie in 0…{n_features - 1}")
    width = len(cols) + int(n_extra)
    if member.layers[0][0].shape[0] != width or member.layers[-1][0].shape[1] != 1:
        raise ParameterError(f"a probe of {width} inputs needs an MLP of {width} inputs and one output, "
                             f"got {member.layers[0][0].shape[0]} and {member.layers[-1][0].shape[1]}")
    inits: list = []
    nodes: list = []

    def const(name: str, value) -> str:
        inits.append(numpy_helper.from_array(np.asarray(value, dtype=np.float32), name))
        return name

    inits.append(numpy_helper.from_array(np.array(cols, dtype=np.int64), "columns"))
    nodes.append(helper.make_node("Gather", ["features", "columns"], ["x_in"], axis=1))
    _transform_nodes(const, nodes, transform, "x_in", "z")
    inputs, src = _inputs_and_extra(nodes, n_features, n_extra, "z")
    h = _mlp_nodes(const, nodes, member, src, "p_")
    inits.append(numpy_helper.from_array(np.array([1], dtype=np.int64), "ax1"))
    nodes.append(helper.make_node("Squeeze", [h, "ax1"], [output]))
    graph = helper.make_graph(
        nodes, "angvel_burst_probe", inputs,
        [helper.make_tensor_value_info(output, TensorProto.FLOAT, ["N"])], initializer=inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)], producer_name="angvel")
    model.ir_version = 9
    onnx.checker.check_model(model)
    return model
