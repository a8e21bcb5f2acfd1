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

#: How long each flow is measured (s, paced). The radius probe judges an l = 3 beam by the spread
#: of its readings, 0.14 of ln r against at most 0.128 for the model's tracers at the run check's
#: full window of 500 bursts — 30 s of this flow, so that the verdict does not rest on the first
#: few hundred bursts. It is caught on this flow, whose orbits span the model's whole prior; on
#: flows about one axis (solid body, free vortex) the spread is 0.09, and an l = 3 beam is caught
#: only when the run states its flow, by the bursts' shapes against the simulated flow's.
DURATION_S = {"l = 3": 30}


def measure_changed_bench(tmp_path, label: str, duration_s: float, stated_flow: bool = False,
                          cache_home=None) -> tuple[list[str], dict]:
    """``angvel measure`` of the simulated DAQ showing the beyond panel's ``label`` scene (under a
    solid-body flow at 400 rad/s, stated, with ``stated_flow``) while the rig declares the
    paper scene and the default model: the run-check warning lines and the JSON summary."""
    import os

    scene_file = tmp_path / "flow.toml"
    scene_file.write_text(scene_toml(BEYOND[label].to_dict()))
    rig = tmp_path / "rig.toml"
    flow = '[daq.options.flow]\nkind = "solid-body"\nomega = 400.0\n' if stated_flow else ""
    rig.write_text(
        '[rig]\nname = "changed bench"\n[daq]\ndriver = "sim-serial"\nrate_hz = 100000.0\n'
        f'[daq.options]\nscene = "{scene_file}"\nseed = 11\npaced = true\n{flow}'
        '[analysis]\nscene = "paper"\npreset = "fast"\nmodel = "default"\n'
    )
    out = tmp_path / "summary.json"
    args = ["--flow-calibration-transits", "300"] if stated_flow else []
    env = None if cache_home is None else {**os.environ, "XDG_CACHE_HOME": str(cache_home)}
    proc = subprocess.run(
        [sys.executable, "-m", "angvel.instrument.acquire.commands", "measure", "--rig", str(rig),
         "--duration", str(duration_s), *args, "--json", str(out)],
        cwd=tmp_path, capture_output=True, text=True, timeout=300, env=env,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    warned = [ln for ln in proc.stderr.splitlines() if "does not look like the scene" in ln]
    assert len(warned) == 1, f"{label}: {proc.stderr[-3000:]}"
    return warned, json.loads(out.read_text())


@pytest.mark.slow
@pytest.mark.parametrize("label", list(BEYOND))
def test_measure_warns_once_on_a_flow_beyond_the_default_models_envelope(tmp_path, label):
    warned, summary = measure_changed_bench(tmp_path, label, DURATION_S.get(label, 8))
    assert "train a model for this scene" in warned[0]
    assert summary["model"] == "default" and len(summary["model_sha256"]) == 64
    tracers = summary["tracer_radius_px"]  # the bench's 20 px tracers scaled by the flow's change
    if label == "radius -30%":
        assert tracers < 17.6
    elif label == "radius +30%":
        assert tracers > 22.7


@pytest.mark.slow
def test_a_stated_flow_does_not_hide_a_run_beyond_the_envelope(tmp_path, shared_flow_cache_home):
    """A solid-body flow measured with noise × 6 while the rig declares the paper scene: the
    stated flow is simulated as declared (the analysis scene with the flow's axis and Ω, not
    the simulated DAQ's noise), so the run check expects the declared flow's share of uncertain
    estimates — and still warns about this run. (The flow's first point is test_measure_flow's,
    from the shared cache.)"""
    _, summary = measure_changed_bench(tmp_path, "noise x6", 8, stated_flow=True, cache_home=shared_flow_cache_home)
    first = summary["flow"]["simulation"]["points"][0]
    # the point is the declared scene's (paper noise): the same as simulating it here
    from angvel.instrument.regress.flowcal import FlowSimulation
    from angvel.instrument.regress.runtime import resolve_model
    from angvel.instrument.sim.scene import load_scene

    paper = load_scene("paper")
    own = FlowSimulation(resolve_model("default"), paper.with_flow({"kind": "solid-body", "omega": 400.0}), paper,
                         "fast", n_transits=300, workers=1).point(400.0)
    assert first["omega"] == 400.0 and first["n_transits"] == 300
    assert (first["n_estimates"], first["mean_estimate"], first["uncertain_fraction"]) == (
        own.n_estimates, pytest.approx(own.mean, rel=1e-12), pytest.approx(own.uncertain_fraction))


@pytest.mark.slow
def test_an_l3_beam_on_a_flow_about_one_axis_is_warned_about(tmp_path, shared_flow_cache_home):
    """The l = 3 beam of the beyond panel under a solid-body flow at 400 rad/s, the rig declaring
    the paper scene and stating the flow: its bursts read as tracers inside the envelope (16.9 px,
    spread 0.09 of ln r), but they are not shaped as the stated flow's, simulated through the
    declared scene (the mean of a shape input 0.9 of its spread off): the run check warns by
    name. 12 s: about 200 bursts, past the 100 the shape comparison waits for."""
    warned, summary = measure_changed_bench(tmp_path, "l = 3", 12, stated_flow=True, cache_home=shared_flow_cache_home)
    assert "not shaped as the stated flow's" in warned[0] and "train a model for this scene" in warned[0]
    assert summary["run_warning"] and "not shaped as the stated flow's" in summary["run_warning"]
