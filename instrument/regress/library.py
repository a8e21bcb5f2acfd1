"""Where models are found by name: the bundled ones and the user's model directory.

The user's models live in ``ANGVEL_MODEL_DIR`` if it is set, else in the user data directory
(``platformdirs.user_data_path("angvel") / "models"``, e.g. ``~/.local/share/angvel/models`` on
Linux): ``NAME.onnx`` with its card ``NAME.json``. ``angvel model build`` writes there unless
given ``--out``; every command that takes ``--model`` accepts such a name. A bundled name wins
over a user model of the same name (the bundled models are what the docs and tests describe).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, replace
from pathlib import Path

from angvel.instrument.regress.runtime import BUNDLED, bundled_model_path

#: Environment variable that overrides the user model directory.
MODEL_DIR_ENV = "ANGVEL_MODEL_DIR"


def user_model_dir() -> Path:
    """The user's model directory (module docstring); not created here."""
    env = os.environ.get(MODEL_DIR_ENV)
    if env:
        return Path(env)
    import platformdirs

    return platformdirs.user_data_path("angvel") / "models"


def named_model_path(name: str) -> Path | None:
    """The .onnx of a bundled or user model called ``name``, or None (no such model; a name
    with a path separator or a suffix is never a model name)."""
    if name in BUNDLED:
        return bundled_model_path(name)
    if not name or "/" in name or os.sep in name or name.endswith(".onnx"):
        return None
    p = user_model_dir() / f"{name}.onnx"
    return p if p.exists() and p.with_suffix(".json").exists() else None


@dataclass(frozen=True)
class ModelEntry:
    """One model of :func:`list_models`: name, where ("bundled" or "user"), path, its card's
    scene name, envelope ranges of the orbits (D, R, omega, phi), the preset it was trained on,
    its SHA-256, and the card's own-scene metrics (avg σ/Ω 50–800, coverage) if it has them;
    ``problem`` says why a user model's card could not be read."""

    name: str
    where: str
    path: Path
    scene: str | None
    ranges: dict
    preset: str | None
    sha256: str
    avg_rel_sigma: float | None
    coverage: float | None
    problem: str | None = None


def _entry(name: str, where: str, path: Path) -> ModelEntry:
    sha = hashlib.sha256(path.read_bytes()).hexdigest()
    try:
        card = json.loads(path.with_suffix(".json").read_text())
    except (OSError, ValueError) as exc:
        return ModelEntry(name, where, path, None, {}, None, sha, None, None, problem=f"card unreadable: {exc}")
    metrics = card.get("metrics") or {}
    ranges = (card.get("envelope") or {}).get("ranges") or card.get("training_ranges") or {}
    return ModelEntry(
        name=name, where=where, path=path, scene=(card.get("scene") or {}).get("name"),
        ranges={k: ranges[k] for k in ("D", "R", "omega", "phi") if k in ranges},
        preset=((card.get("dataset") or {}).get("spec") or {}).get("preset"), sha256=sha,
        avg_rel_sigma=metrics.get("average_relative_uncertainty_50_800"), coverage=metrics.get("coverage_50_800"),
    )


def list_models() -> list[ModelEntry]:
    """The bundled models, then the user's (sorted by name; a user model shadowed by a bundled
    name is listed with a problem)."""
    out = [_entry(n, "bundled", bundled_model_path(n)) for n in BUNDLED]
    d = user_model_dir()
    if d.is_dir():
        for p in sorted(d.glob("*.onnx")):
            if not p.with_suffix(".json").exists():
                continue
            e = _entry(p.stem, "user", p)
            if p.stem in BUNDLED:
                e = replace(e, problem="shadowed by the bundled model of that name")
            out.append(e)
    return out


def format_models(entries: list[ModelEntry]) -> str:
    """The ``angvel model list`` table."""
    lines = [f"{'name':<20} {'where':<8} {'scene':<14} {'preset':<9} {'Ω range (rad/s)':<16} {'D range (px)':<14} "
             f"{'σ/Ω':>6} {'cover':>6}  sha256"]
    for e in entries:
        om = e.ranges.get("omega")
        dd = e.ranges.get("D")
        rs = f"{100 * e.avg_rel_sigma:5.1f}%" if e.avg_rel_sigma is not None else "     -"
        cv = f"{100 * e.coverage:5.1f}%" if e.coverage is not None else "     -"
        lines.append(f"{e.name:<20} {e.where:<8} {(e.scene or '?'):<14} {(e.preset or '?'):<9} "
                     f"{(f'{om[0]:g}–{om[1]:g}' if om else '?'):<16} {(f'{dd[0]:g}–{dd[1]:g}' if dd else '?'):<14} "
                     f"{rs:>6} {cv:>6}  {e.sha256[:12]}" + (f"  ({e.problem})" if e.problem else ""))
    lines.append(f"user model directory: {user_model_dir()}")
    return "\n".join(lines)
