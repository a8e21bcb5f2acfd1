"""Honesty beyond the envelope (issue 11): a flow the bundled ``default`` model was not trained
for — noise × 6, tracers 30 % smaller or larger, an l = 3 beam — measured while the rig
declares the model's own paper scene, as a lab would that does not know its experiment changed.
``angvel measure`` must warn once, in words, and flag the run's estimates; what the numbers of
the panel are is in ``angvel evaluate --panel beyond`` (models/README.md)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from angvel.instrument.regress.panel import load_panel
from angvel.instrument.sim.scene import scene_toml

BEYOND = {p.label: p.scene for p in load_panel("beyond")}

#: Flows the paper-lab default does not recognise as beyond its envelope (issue 11, open): their
#: bursts look like bursts of other orbits of its own scene — neither the feature distance nor
#: the run check's criteria see them — so the run is not warned about and the panel's unflagged
#: coverage is 41 % (radius −30 %) and 53 % (radius +30 %) with 14 % flagged (models/README.md).
NOT_RECOGNISED = ("radius -30%", "radius +30%", "l = 3")


def _case(label):
    if label in NOT_RECOGNISED:
        return pytest.param(label, marks=pytest.mark.xfail(strict=True, reason=(
            "issue 11 open: the default model does not recognise this flow as beyond its envelope")))
    return label


@pytest.mark.slow
@pytest.mark.parametrize("label", [_case(label) for label in BEYOND])
def test_measure_warns_once_on_a_flow_beyond_the_default_models_envelope(tmp_path, label):
    scene_file = tmp_path / "flow.toml"
    scene_file.write_text(scene_toml(BEYOND[label].to_dict()))
    rig = tmp_path / "rig.toml"
    rig.write_text(
        '[rig]\nname = "changed bench"\n[daq]\ndriver = "sim-serial"\nrate_hz = 100000.0\n'
        f'[daq.options]\nscene = "{scene_file}"\nseed = 11\npaced = true\n'
        '[analysis]\nscene = "paper"\npreset = "fast"\nmodel = "default"\n'
    )
    out = tmp_path / "summary.json"
    proc = subprocess.run(
        [sys.executable, "-m", "angvel.instrument.acquire.commands", "measure", "--rig", str(rig),
         "--duration", "8", "--json", str(out)],
        cwd=tmp_path, capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    warned = [ln for ln in proc.stderr.splitlines() if "does not look like the scene" in ln]
    assert len(warned) == 1, f"{label}: {proc.stderr[-3000:]}"
    assert "train a model for this scene" in warned[0]
    summary = json.loads(out.read_text())
    assert summary["model"] == "default" and len(summary["model_sha256"]) == 64
