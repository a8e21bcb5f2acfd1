"""Re-analyzing a recording with its fits spread over a work pool (``angvel analyze RUN.h5
--workers N --scheduler ...``).

:func:`analysis_plan` resolves what a re-analysis uses — the detector settings, fitter preset
and feature schema, from the recording and the caller's choices — and is the one place those
rules live (:func:`angvel.instrument.acquire.recording.analyze_recording` is this module's
plan run with no pool); :func:`analyze_recording_on`
streams the recorded samples through the shared fan-out
(:func:`angvel.instrument.signal.batch.analyze_blocks`: detection here, fits on the pool,
results in burst order) and attaches the predictor's estimates in batches, as the live path
and ``analyze_recording`` do, so its results equal ``analyze_recording``'s whatever the pool
(tests/test_analyze_workers.py checks it record by record: :mod:`angvel.instrument.signal.batch`).

:func:`record_simulated_stream` writes a recording of a scene's simulated flow as the virtual
bench's DAQ would record it (F32 samples, the scene's detector settings), without running the
live path: input for ``angvel analyze`` at any length (benchmarks/bench_analyze_workers.py).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from angvel.instrument.acquire.h5layout import detector_settings_from_dict
from angvel.instrument.acquire.recording import Recording, _shift
from angvel.instrument.acquire.results import LiveResult, OmegaPredictor, attach_estimates
from angvel.instrument.errors import ParameterError
from angvel.instrument.scheduler import WorkPool
from angvel.instrument.signal.batch import analyze_blocks
from angvel.instrument.signal.detector import DetectorSettings
from angvel.instrument.signal.features import FeatureSchema
from angvel.instrument.signal.presets import FitPreset, get_preset


@dataclass(frozen=True)
class AnalysisPlan:
    """What a re-analysis of a recording runs: settings (the detector's, at the recording's
    rate, with the tail seed), preset (the fitter's) and schema (the features')."""

    settings: DetectorSettings
    preset: FitPreset
    schema: FeatureSchema


def analysis_plan(
    rec: Recording,
    preset: str | FitPreset | None = None,
    scene: Any = None,
    *,
    seed: int | None = None,
    predictor: OmegaPredictor | None = None,
    schema_version: int | None = None,
) -> AnalysisPlan:
    """The detector settings, preset and schema of re-analyzing ``rec``, with the arguments
    and defaults of :func:`~angvel.instrument.acquire.recording.analyze_recording`: preset (a
    name or object; default the recorded one), scene (a name, path or Scene to re-tune the
    detector for; default the recorded detector settings), seed (tail seed; default the
    recorded one), predictor (its ``schema_id`` chooses the features), schema_version. The
    DAQ's recorded input range becomes the saturation level, as live. Raises ParameterError
    for a bad preset or scene, or a predictor that wants features this recording cannot give.
    """
    cfg = rec.config
    fs = rec.fs
    if preset is None:
        fit_preset = FitPreset(**cfg["preset"])
    elif isinstance(preset, FitPreset):
        fit_preset = preset
    else:
        fit_preset = get_preset(str(preset))
    recorded_schema = FeatureSchema.from_id(cfg["schema"]["id"])
    if scene is None:
        settings = detector_settings_from_dict(cfg["detector"])
        schema = recorded_schema
    else:
        from angvel.instrument.sim.scene import Scene, load_scene

        sc = scene if isinstance(scene, Scene) else load_scene(scene)
        tail = int(cfg["detector"].get("tail_seed", 0))
        settings = DetectorSettings.for_scene(sc, fs=fs, tail_seed=tail)
        schema = FeatureSchema(slots=sc.fit_slots, version=recorded_schema.version)
    wanted = getattr(predictor, "schema_id", None)
    if schema_version is None and wanted:
        schema_version = FeatureSchema.from_id(wanted).version
    if schema_version is not None and schema_version != schema.version:
        schema = FeatureSchema(slots=schema.slots, version=int(schema_version))
    if wanted and FeatureSchema.from_id(wanted).id != schema.id:
        raise ParameterError(f"the predictor wants features {wanted!r}; this recording gives {schema.id!r}")
    if settings.saturation_v is None:
        # the DAQ's input range (recordings carry it): clipped bursts are rejected offline too
        daq = cfg.get("daq") or {}
        range_v = daq.get("range_v")
        if isinstance(range_v, (int, float)) and range_v > 0 and not daq.get("float32_samples", False):
            settings = replace(settings, saturation_v=float(range_v))
    if seed is not None:
        settings = replace(settings, tail_seed=int(seed))
    if not math.isclose(settings.fs, fs, rel_tol=1e-12):
        settings = replace(settings, fs=fs)
    return AnalysisPlan(settings, fit_preset, schema)


def analyze_recording_on(
    rec: Recording,
    plan: AnalysisPlan,
    pool: WorkPool | None = None,
    *,
    predictor: OmegaPredictor | None = None,
    chunk: int = 1 << 18,
    progress: Callable[[int], None] | None = None,
    predict_batch: int = 256,
) -> Iterator[LiveResult]:
    """Re-analyze the open recording ``rec`` by ``plan`` (:func:`analysis_plan`) with the fits
    on ``pool`` (an open :class:`~angvel.instrument.scheduler.WorkPool`; None: in this
    process). Yields :class:`LiveResult` in burst order, numbered 0, 1, ..., with run sample
    indices (a later file of a rotated run starts its detector afresh at its first sample);
    ``predictor``'s estimates are attached ``predict_batch`` results at a time; ``progress``
    is called with the samples of each ``chunk`` read once its bursts are yielded. The same
    results, in the same order, for every pool. Raises ParameterError for a bad chunk or
    predict_batch; OSError (h5py's) if the samples cannot be read; PredictorError if the predictor breaks its contract."""
    if chunk < 1:
        raise ParameterError(f"chunk must be >= 1 sample, got {chunk}")
    if predict_batch < 1:
        raise ParameterError(f"predict_batch must be >= 1, got {predict_batch}")
    offset = rec.first_index
    n = len(rec.signal)
    blocks = (rec.signal.read(a, a + chunk) for a in range(0, n, chunk))
    results = analyze_blocks(blocks, plan.settings, plan.schema, plan.preset, pool,
                             transform=(lambda b: _shift(b, offset)) if offset else None, progress=progress)
    pending: list[LiveResult] = []
    for sequence, res in enumerate(results):
        pending.append(LiveResult(sequence, res))
        if len(pending) >= predict_batch:
            yield from attach_estimates(pending, predictor)
            pending = []
    if pending:
        yield from attach_estimates(pending, predictor)


def record_simulated_stream(
    path: str | Path,
    n_samples: int,
    *,
    scene: Any = "paper",
    seed: int = 0,
    preset: str = "fast",
    model: str = "default",
    first_index: int = 0,
    block: int = 1 << 20,
    progress: Callable[[int], None] | None = None,
) -> Path:
    """Write a new recording ``path`` of ``n_samples`` samples of ``scene``'s simulated flow
    (:class:`~angvel.instrument.sim.stream.FlowStream` seeded by ``seed``, rounded to float32
    as the simulated DAQ's F32 frames are), written ``block`` samples at a time (never all held).

    The run's configuration is what the virtual bench records: the scene (a name, path or Scene)
    at its own rate, detector settings for it (tail seed 0), the fitter ``preset``, the model
    name ``model`` with the feature schema of its card (``angvel.features.v1`` for ``none``);
    no live results. first_index: run index of the first sample (a later part of a rotated
    run). progress: called with the samples of each block written. Returns the path. Raises
    ParameterError for n_samples < 0, block < 1 or a bad scene/preset/model, RecorderError if
    the file exists or cannot be written."""
    from angvel.instrument.acquire.h5layout import RunMetadata, detector_settings_to_dict, software_versions
    from angvel.instrument.acquire.model import check_model_spec, model_card_of
    from angvel.instrument.acquire.runfile import RunFile
    from angvel.instrument.sim.scene import Scene, load_scene
    from angvel.instrument.sim.stream import FlowStream

    if n_samples < 0:
        raise ParameterError(f"n_samples must be >= 0, got {n_samples}")
    if block < 1:
        raise ParameterError(f"block must be >= 1 sample, got {block}")
    sc = scene if isinstance(scene, Scene) else load_scene(scene)
    fit_preset = get_preset(preset)
    spec = check_model_spec(model)
    card = model_card_of(spec)
    schema = FeatureSchema.from_id(card["schema"]) if card else FeatureSchema(slots=sc.fit_slots, version=1)
    settings = DetectorSettings.for_scene(sc)
    meta = RunMetadata(
        run_id=RunMetadata.new_id(), start_unix=time.time(), fs_hz=sc.fs, scene_name=sc.name,
        scene_hash=sc.content_hash(), scene=sc.to_dict(), preset=fit_preset.as_dict(), model=spec,
        detector=detector_settings_to_dict(settings), schema=schema.as_dict(),
        daq={"driver": "simulated flow (record_simulated_stream)", "rate_hz": sc.fs, "float32_samples": True},
        rig={"name": "simulated stream"}, versions=software_versions(),
    )
    stream = FlowStream(sc, np.random.default_rng(seed))
    f = RunFile(path, meta, first_index=first_index, encoding="float32", slots=schema.slots,
                n_features=len(schema), n_reparam=max(0, fit_preset.n_reparam - 1), fsync=False)
    try:
        for a in range(0, n_samples, block):
            x = stream.read(min(block, n_samples - a)).astype(np.float32)
            f.append_raw(x)
            if progress is not None:
                progress(x.size)
        f.close("stopped", complete=True)
    except BaseException:
        if not f.closed:
            f.close("failed", error="record_simulated_stream stopped")
        raise
    return Path(path)
