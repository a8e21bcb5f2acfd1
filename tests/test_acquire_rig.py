"""Rig configuration: a valid file loads; malformed files, unknown keys, unknown drivers and
bad values are refused with errors that name the key."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from angvel.drivers.daq.sim.core import FaultPlan
from angvel.drivers.daq.sim.pty import SimSerialDaqDriver
from angvel.instrument.acquire.commands import main as commands_main
from angvel.instrument.acquire.errors import RigConfigError
from angvel.drivers.compose import build_rig
from angvel.instrument.acquire.rig import load_rig, rig_from_dict, virtual_bench
from angvel.instrument.errors import AngvelError

VALID = """
[rig]
name = "bench A"
description = "two LG beams, photodiode on the serial DAQ"

[daq]
driver = "sim-serial"
rate_hz = 100000
range_v = 5.0
channel = 1

[daq.options]
seed = 7
paced = false
frame_samples = 1024

[daq.options.faults]
drop = [3, 9]
stall_before = { "5" = 0.2 }

[daq.reconnect]
attempts = 3

[analysis]
scene = "paper"
preset = "balanced"
model = "none"
tail_seed = 4

[processing]
fit_workers = 1
max_queued_bursts = 16
ring_seconds = 5

[recording]
directory = "rec"
flush_interval_s = 0.5
rotate_mb = 512
rotate_minutes = 30
min_free_mb = 10
fsync = false
"""


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "rig.toml"
    p.write_text(textwrap.dedent(text))
    return p


def test_a_valid_rig_file_loads_completely(tmp_path):
    rig = load_rig(write(tmp_path, VALID))
    assert rig.name == "bench A" and rig.source.endswith("rig.toml")
    d = rig.daq
    assert (d.driver, d.rate_hz, d.range_v, d.channel, d.reconnect_attempts) == ("sim-serial", 100000.0, 5.0, 1, 3)
    assert d.options["seed"] == 7 and d.options["paced"] is False and d.options["frame_samples"] == 1024
    assert d.options["faults"] == FaultPlan(drop=frozenset({3, 9}), stall_before={5: 0.2})
    assert (rig.analysis.preset, rig.analysis.tail_seed) == ("balanced", 4)
    assert (rig.processing.fit_workers, rig.processing.max_queued_bursts, rig.processing.ring_seconds) == (1, 16, 5.0)
    r = rig.recording
    assert r.directory == str(tmp_path / "rec")  # relative to the rig file
    assert (r.flush_interval_s, r.rotate_mb, r.rotate_minutes, r.min_free_mb, r.fsync) == (0.5, 512.0, 30.0, 10.0, False)
    driver = build_rig(rig).daq
    assert isinstance(driver, SimSerialDaqDriver)
    assert rig.to_dict()["daq"]["options"]["faults"]["drop"] == [3, 9]


def test_an_empty_file_is_the_virtual_bench(tmp_path):
    rig = load_rig(write(tmp_path, ""))
    assert rig.daq.driver == "sim-serial" and rig.analysis.scene == "paper" and rig.analysis.model == "default" and rig.analysis.preset == "fast"
    vb = virtual_bench(seed=3)
    assert vb.simulated and vb.daq.options["seed"] == 3 and vb.daq.options["paced"] is True
    assert isinstance(build_rig(vb).daq, SimSerialDaqDriver)


@pytest.mark.parametrize(
    "text, key, detail",
    [
        ("[daq]\ndriver = 'labjack'\n", "daq.driver", "unknown DAQ driver 'labjack'; known: bench, nidaqmx, serial, sim-serial, usb-bulk"),
        ("[daq]\ndrivr = 'serial'\n", "'daq.drivr'", "unknown key"),
        ("[daq]\nrate_hz = 'fast'\n", "daq.rate_hz", "must be a number"),
        ("[daq]\nrate_hz = -5\n", "daq.rate_hz", "must be > 0"),
        ("[daq]\nchannel = 1.5\n", "daq.channel", "must be an integer"),
        ("[daq]\ndriver = 'serial'\n", "daq.options.url", "is required by DAQ driver 'serial'"),
        ("[daq]\ndriver = 'serial'\n[daq.options]\nurl = '/dev/x'\nbaud = 9600\n", "daq.options.baud",
         "has no option 'baud'"),
        ("[daq.options]\nseed = 'seven'\n", "daq.options.seed", "must be an integer"),
        ("[daq.options]\npaced = 1\n", "daq.options.paced", "must be true or false"),
        ("[daq.options.faults]\ndrop = [-1]\n", "daq.options.faults.drop", "frame numbers >= 0"),
        ("[daq.options.faults]\nexplode = true\n", "'daq.options.faults.explode'", "unknown key"),
        ("[daq.reconnect]\nattempts = 0\n", "daq.reconnect.attempts", "must be >= 1"),
        ("[analysis]\npreset = 'turbo'\n", "analysis.preset", "unknown fitter preset 'turbo'"),
        ("[analysis]\nmodel = 'big.onnx'\n", "analysis.model", "unknown model 'big.onnx'; available: none"),
        ("[analysis]\nscene = 'mars'\n", "analysis.scene", "unknown scene 'mars'"),
        ("[processing]\nfit_workers = 0\n", "processing.fit_workers", "must be >= 1"),
        ("[recording]\nflush_interval_s = 0\n", "recording.flush_interval_s", "must be > 0"),
        ("[recording]\nfsync = 'yes'\n", "recording.fsync", "must be true or false"),
        ("[slm]\nmodel = 'x'\n", "slm.kind", "is required"),
        ("[bench]\nx = 1\n", "[bench]", "unknown section"),
        ("daq = 3\n", "daq", "must be a table"),
    ],
)
def test_bad_rig_files_name_the_key(tmp_path, text, key, detail):
    with pytest.raises(RigConfigError) as err:
        load_rig(write(tmp_path, text))
    msg = str(err.value)
    assert key in msg and detail in msg and "rig.toml" in msg


def test_malformed_toml_names_the_file_and_line(tmp_path):
    with pytest.raises(RigConfigError, match=r"rig\.toml.*not valid TOML.*line 2"):
        load_rig(write(tmp_path, "[daq]\ndriver = \n"))


def test_a_missing_rig_file_is_a_clear_error(tmp_path):
    with pytest.raises(RigConfigError, match="cannot be read"):
        load_rig(tmp_path / "nope.toml")


def test_rig_errors_are_project_errors():
    with pytest.raises(AngvelError):
        rig_from_dict({"daq": {"driver": 3}})


def test_the_commands_report_a_bad_rig_and_exit_2(tmp_path, capsys):
    rig = write(tmp_path, "[daq]\ndriver = 'labjack'\n")
    assert commands_main(["measure", "--rig", str(rig), "--duration", "1"]) == 2
    err = capsys.readouterr().err
    assert "daq.driver" in err and "labjack" in err
    assert commands_main(["daemon", "--rig", str(rig)]) == 2
