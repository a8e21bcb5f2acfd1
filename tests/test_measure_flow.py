"""``angvel measure`` on a flow (issue: measure a flow, not a cloud of random orbits): the
virtual bench's default solid-body flow, every flow kind's truth in the JSON summary, the flow's
Ω with its interval, χ² and the estimates a ±1 % mean needs, and bad flow options refused."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from angvel.instrument.cli import main as angvel

DEADLINE_S = 180.0  # generous: a loaded 2-core machine


def measure(tmp_path: Path, cache_home: Path, *args: str) -> tuple[dict, str]:
    """``angvel measure`` for 6 s with ``args``; the simulated flow points are kept in
    ``cache_home`` (the session's shared one: the same points are simulated once)."""
    out = tmp_path / "s.json"
    proc = subprocess.run([sys.executable, "-m", "angvel.instrument.acquire.commands", "measure", "--duration", "6",
                           "--json", str(out), *args], cwd=tmp_path, capture_output=True, text=True,
                          timeout=DEADLINE_S, env={**os.environ, "XDG_CACHE_HOME": str(cache_home)})
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return json.loads(out.read_text()), proc.stdout


@pytest.mark.slow
def test_the_virtual_bench_measures_a_solid_body_flow_by_default(tmp_path, shared_flow_cache_home):
    s, text = measure(tmp_path, shared_flow_cache_home, "--include-flagged", "--flow-calibration-transits", "300")
    f = s["flow"]
    assert f["kind"] == "solid-body" and f["truth_omega"] == 400.0 and f["include_flagged"] is True
    assert f["n_estimates"] > 20 and f["calibrated"] is True and f["particle_mean_truth"] == pytest.approx(400.0)
    low, high = f["omega_ci95"]
    assert low < f["omega"] < high and f["half_width_rel"] == pytest.approx((high - low) / 2 / f["omega"])
    assert abs(f["error_rel"]) < 0.1  # loose: a few seconds of a generic model
    assert f["n_for_1pct"] > 0 and f["chi2"] is not None and f["dof"] == f["n_estimates"] - 1
    assert "flow Ω:" in text and "true Ω at the probe 400.0 rad/s" in text
    # the stated flow is simulated through the model (its first point before the run) and
    # calibrates the flow's Ω; the run check expects that flow's share of uncertain estimates
    assert f["calibrated_by"] == "simulation" and "calibrated by simulating the stated flow" in text
    assert f["geometry_note"].startswith("the stated solid-body flow simulated at 400, ")
    points = f["simulation"]["points"]
    assert len(points) >= 2 and points[0]["omega"] == 400.0 and all(p["n_transits"] == 300 for p in points)
    assert s["run_warning"] is None
    # the bench's tracers are 20 px: the radius probe reads them inside the model's envelope
    assert 17.6 < s["tracer_radius_px"] < 22.7 and "tracers read from the bursts' shapes" in text
    # which flags the flagged estimates carry, by name, in the JSON and on one printed line
    from angvel.instrument.acquire.results import FLAG_BITS

    counts = s["flag_counts"]
    assert set(counts) <= set(FLAG_BITS) and sum(counts.values()) >= s["flagged"]
    if s["flagged"]:
        assert counts and "  flagged: " in text


@pytest.mark.slow
def test_without_the_simulation_the_card_calibrates_the_flow(tmp_path, shared_flow_cache_home):
    """--flow-calibration-transits 0: the card's response and its geometry fit at the stated axis."""
    s, _ = measure(tmp_path, shared_flow_cache_home, "--include-flagged", "--flow-calibration-transits", "0")
    f = s["flow"]
    assert f["calibrated_by"] == "card" and f["simulation"] is None
    assert f["geometry_note"].startswith("geometry D = 500 ± 0 px") and "corrected" in f["geometry_note"]


@pytest.mark.slow
@pytest.mark.parametrize("kind, factor", [("free-vortex", 1.2226), ("rankine", 0.9761)])
def test_each_flow_kind_reports_its_truth_at_the_probe(tmp_path, shared_flow_cache_home, kind, factor):
    s, _ = measure(tmp_path, shared_flow_cache_home, "--flow", kind, "--flow-omega", "300", "--include-flagged", "--flow-calibration-transits", "300")
    f = s["flow"]
    assert f["kind"] == kind and f["truth_omega"] == 300.0 and f["calibrated_by"] == "simulation"
    assert f["particle_mean_factor"] == pytest.approx(factor, abs=1e-3)
    assert f["n_estimates"] > 0 and f["particle_mean_truth"] is not None
    # the simulated calibration measures Ω at the probe, Ω(D), not the crossing particles' mean
    # (22 % above it for the free vortex): a few seconds of a generic model, so loosely
    assert abs(f["error_rel"]) < 0.1
    assert f["simulation"]["statistic"] == "every estimate, carried to the probe by the flow's law"
    # the flow's statistic is each estimate carried to the probe through its R̂, so a free
    # vortex's particles (Ω spans ~4× across the probe) scatter less there than as estimated
    assert f["skipped_estimates"] == 0
    if kind == "free-vortex":
        assert f["omega_std"] / f["omega_mean"] < 0.7 * s["omega"]["std"] / s["omega"]["mean"]


@pytest.mark.parametrize("args, message", [
    (["--flow", "solid-body", "--flow-omega", "-3"], "--flow-omega"),
    (["--flow", "spiral"], "--flow"),
    (["--flow-calibration-transits", "-1"], "--flow-calibration-transits"),
])
def test_bad_flow_options_are_refused_by_the_parser(args, message, capsys):
    with pytest.raises(SystemExit):
        angvel(["measure", *args])
    assert message in capsys.readouterr().err


def test_a_flow_needs_a_simulated_daq(tmp_path, capsys):
    rig = tmp_path / "serial.toml"
    rig.write_text('[rig]\nname = "serial"\n[daq]\ndriver = "serial"\n[daq.options]\nurl = "/dev/null"\n')
    assert angvel(["measure", "--rig", str(rig), "--flow", "solid-body", "--duration", "1"]) != 0
    assert "--flow needs a simulated DAQ" in capsys.readouterr().err


def test_a_bad_flow_in_a_rig_file_names_the_key(tmp_path, capsys):
    rig = tmp_path / "bench.toml"
    rig.write_text('[rig]\nname = "bench"\n[daq]\ndriver = "sim-serial"\n[daq.options.flow]\nkind = "solid-body"\nomega = 0\n')
    assert angvel(["measure", "--rig", str(rig), "--duration", "1"]) != 0
    assert "flow.omega" in capsys.readouterr().err


def test_the_axis_tolerances_reach_the_simulated_flow():
    from angvel.instrument.acquire.commands import _flow_table
    from angvel.instrument.cli import build_parser

    args = build_parser().parse_args(["measure", "--flow-axis-d-tolerance", "12", "--flow-axis-phi-tolerance", "0.02"])
    table = _flow_table(args, on_virtual_bench=True)
    assert table["axis_D_tolerance"] == 12.0 and table["axis_phi_tolerance"] == 0.02
    assert table["kind"] == "solid-body" and table["omega"] == 400.0
