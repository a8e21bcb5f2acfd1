"""``angvel model build``: a model for one scene, in one command — "model only what a scene
requires".

Stages, each cached in a work folder beside the model (``NAME.build/``), so that an interrupted
build resumes where it stopped and a finished one is not redone:

1. the training set (:func:`~angvel.instrument.regress.dataset.build_dataset`, seeded chunks:
   resumes chunk by chunk) — drawn from the scene's own training ranges, or from its flow for a
   ``training.orbits = "flow"`` scene;
2. training (:func:`~angvel.instrument.regress.train.train_model`, the ``train`` extra). Not
   resumable inside: an interrupted training starts again from its first epoch, with the same
   seed and so (on one machine and thread count) the same weights;
3. evaluation on held-out transits of the same scene drawn with another seed (the Fig. 5
   report, :func:`~angvel.instrument.regress.evaluate.evaluate_model`), stored in the card's
   ``metrics`` — which also gives the response calibration a flow's Ω is corrected with
   (:mod:`angvel.instrument.regress.aggregate`);
4. the model and its card at ``out`` (the card records the build's plan and stage times).

Progress goes to ``log`` (the command shows bars with the time left: tqdm).
"""

from __future__ import annotations

import hashlib
import json
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

from angvel.instrument.regress.errors import DatasetError
from angvel.instrument.regress.onnx_graph import LOG_VARIANCE_RANGE, log_variance_bounds
from angvel.instrument.sim.scene import load_scene

#: Seed offset of the held-out evaluation set (never a training seed).
EVAL_SEED_OFFSET = 1_000_003


@dataclass(frozen=True)
class BuildPlan:
    """What ``angvel model build`` makes. scene: built-in name or TOML path; out: the .onnx to
    write; n_bursts: training transits; eval_bursts: held-out transits; seed: the training
    set's and the network's seed (the held-out set uses seed + :data:`EVAL_SEED_OFFSET`);
    preset, n_reparam, schema_version: the features (the live default preset, 3
    parameterizations, schema 4); arch, members, hidden, batch, max_epochs, patience: the
    network (:func:`~angvel.instrument.regress.train.train_model`), log_variance_range its
    bounds on ln σ² of ln Ω; name: the model's name (default: the file's stem). Raises
    DatasetError for a value out of range."""

    scene: str
    out: Path
    n_bursts: int = 20_000
    eval_bursts: int = 2000
    seed: int = 0
    preset: str = "fast"
    n_reparam: int = 3
    schema_version: int = 4
    arch: str = "default"
    members: int = 1
    hidden: int = 256
    batch: int = 1024
    max_epochs: int = 60
    patience: int = 8
    log_variance_range: tuple[float, float] = LOG_VARIANCE_RANGE
    name: str | None = None

    def __post_init__(self) -> None:
        for key in ("n_bursts", "eval_bursts", "members", "hidden", "batch", "max_epochs", "patience", "n_reparam"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise DatasetError(f"model build: {key} must be an integer >= 1, got {v!r}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise DatasetError(f"model build: seed must be an integer >= 0, got {self.seed!r}")
        try:
            log_variance_bounds(self.log_variance_range)
        except ValueError as exc:
            raise DatasetError(f"model build: --log-variance-range: {exc}") from exc
        if Path(self.out).suffix != ".onnx":
            raise DatasetError(f"model build: --out must name an .onnx file, got {str(self.out)!r}")

    @property
    def model_name(self) -> str:
        """The model's name: ``name``, else the output file's stem."""
        return self.name or Path(self.out).stem

    @property
    def work_dir(self) -> Path:
        """Where the stages keep their files: ``NAME.build/`` beside the model."""
        out = Path(self.out)
        return out.with_name(out.stem + ".build")

    def training_key(self, scene_hash: str) -> str:
        """A digest of what the trained network depends on, the scene by its content hash (a
        finished training with the same key is reused)."""
        d = asdict(self)
        d.pop("out")
        d.pop("eval_bursts")
        d["scene_hash"] = scene_hash
        return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()


def build_model(plan: BuildPlan, scheduler=None, workers: int | None = None,
                progress: Callable[[str, int, int], None] | None = None,
                log: Callable[[str], None] | None = None) -> Path:
    """Run the stages of ``plan`` (module docstring); returns the written model's path.

    scheduler, workers: where the simulation runs (:mod:`angvel.instrument.scheduler`);
    progress(stage, done, total): after each chunk of the sets (stage "dataset" or "held-out"),
    and after each epoch ("training", epochs run, max_epochs); log: one line per step. Raises
    DatasetError for a bad plan or a cached file made otherwise, and the stages' own errors
    (ModelError without the ``train`` extra)."""
    import onnx

    from angvel.instrument.regress.card import make_card, write_card
    from angvel.instrument.regress.dataset import DatasetSpec, build_dataset, load_dataset
    from angvel.instrument.regress.evaluate import evaluate_model
    from angvel.instrument.regress.runtime import OmegaModel
    from angvel.instrument.regress.train import train_model

    say = log or (lambda _s: None)
    scene = load_scene(plan.scene)  # a bad scene fails before anything is made
    work = plan.work_dir
    work.mkdir(parents=True, exist_ok=True)
    times: dict[str, float] = {}

    def sets(stage: str, spec: DatasetSpec, path: Path) -> None:
        t0 = time.perf_counter()
        build_dataset(spec, path, workers=workers, scheduler=scheduler,
                      progress=None if progress is None else (lambda done, _s: progress(stage, done, spec.n_bursts)))
        times[stage] = time.perf_counter() - t0

    train_path = work / "train.h5"
    say(f"1/4 training set: {plan.n_bursts} transits of scene {scene.name!r} ({train_path})")
    sets("dataset", DatasetSpec(plan.scene, plan.n_bursts, plan.seed, 250, plan.preset, plan.n_reparam,
                                plan.schema_version), train_path)
    ts = load_dataset(train_path)

    trained = work / "trained.onnx"
    key = plan.training_key(scene.content_hash())
    key_file = work / "trained.key"
    if trained.exists() and trained.with_suffix(".json").exists() and key_file.exists() \
            and key_file.read_text().strip() == key:
        say(f"2/4 training: done before ({trained}), reused")
        card = json.loads(trained.with_suffix(".json").read_text())
    else:
        say(f"2/4 training: {plan.arch}, {plan.members} member(s) × 3 × {plan.hidden}, "
            f"≤ {plan.max_epochs} epochs on {ts.features.shape[0]} parameterizations")
        epochs = [0]

        def on_log(line: str) -> None:
            if " epoch " in f" {line} ":  # train_model logs "<member> epoch N  train … val …"
                epochs[0] += 1
                if progress is not None:
                    progress("training", min(epochs[0], plan.max_epochs * plan.members),
                             plan.max_epochs * plan.members)
            say("   " + line)

        t0 = time.perf_counter()
        res = train_model(ts, plan.arch, seed=plan.seed, max_epochs=plan.max_epochs, patience=plan.patience,
                          members=plan.members, hidden=plan.hidden, batch=plan.batch,
                          log_variance_range=tuple(plan.log_variance_range), log=on_log)
        times["training"] = time.perf_counter() - t0
        command = (f"angvel model build --scene {plan.scene} --out {plan.out} --n-bursts {plan.n_bursts} "
                   f"--seed {plan.seed}"
                   + ("" if tuple(plan.log_variance_range) == LOG_VARIANCE_RANGE
                      else " --log-variance-range {:g} {:g}".format(*plan.log_variance_range)))
        card = make_card(plan.model_name, ts, res.card, command, str(train_path))
        onnx.save(res.onnx_model, trained)
        write_card(card, trained)
        key_file.write_text(key + "\n")

    eval_seed = plan.seed + EVAL_SEED_OFFSET
    held = work / f"heldout_s{eval_seed}_n{plan.eval_bursts}.h5"
    say(f"3/4 evaluation: {plan.eval_bursts} held-out transits (seed {eval_seed})")
    sets("held-out", DatasetSpec(plan.scene, plan.eval_bursts, eval_seed, 250, plan.preset, plan.n_reparam,
                                 plan.schema_version), held)
    t0 = time.perf_counter()
    report = evaluate_model(OmegaModel(trained), load_dataset(held))
    times["evaluation"] = time.perf_counter() - t0
    report["heldout"] = {"file": held.name, "seed": eval_seed, "n_bursts": plan.eval_bursts}
    card["metrics"] = {k: v for k, v in report.items() if k != "bins"}
    card["build"] = {"plan": {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(plan).items()},
                     "stage_seconds": times}

    out = Path(plan.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(trained, out)
    write_card(card, out)
    say(f"4/4 wrote {out} and its card")
    return out

