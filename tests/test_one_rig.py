"""One rig file drives ``angvel measure --rig``, ``angvel daemon --rig`` and ``angvel validate
--rig``, each through the one rig composition (:func:`angvel.drivers.compose.build_rig`).

Two rig files of simulated devices, each run by all three commands:

* ``sim-serial``: docs/rigs/virtual-bench.toml — the live path reads the simulated serial DAQ
  over a pseudo-terminal (the real serial driver, pyserial); the validation drives the simulated
  SLM and the LightCrafter driver on the DLPC350 emulator's pyusb backend, and records the
  bench's photodetector.
* ``bench``: the same file with ``daq.driver = "bench"`` on a paced clock — one bench for
  everything: the live path's DAQ samples the photodetector of the very bench the validation
  drives (its identity says so: ``at virtual bench``, where the registry's own bench DAQ says
  ``at dark detector``).

measure and daemon run as a user runs them (subprocesses of the command); validate runs
in-process, with the composition watched, so that its rig is seen to come from ``build_rig``.
"""

from __future__ import annotations

import argparse
import json
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from angvel.instrument.acquire.rig import load_rig
from rig_helpers import wait_for_running_daemon

ROOT = Path(__file__).resolve().parents[1]
RIGS = ROOT / "docs" / "rigs"
DEADLINE_S = 90.0  # generous: a loaded 2-core machine
#: The [daq.options] table of a rig file (up to the next table or blank line).
DAQ_OPTIONS = re.compile(r"^\[daq\.options\]\n(?:[^\[\n].*\n)*", re.MULTILINE)


def _rig_file(tmp_path: Path, driver: str) -> Path:
    """docs/rigs/virtual-bench.toml without a model (quick to start); its simulated flow free-
    running (``sim-serial``), or its [daq] made the bench DAQ on a paced bench (``bench``)."""
    text = (RIGS / "virtual-bench.toml").read_text().replace('model = "default"', 'model = "none"')
    if driver == "sim-serial":
        text = re.sub(r"(?m)^paced = true\b", "paced = false", text)
    else:
        text = DAQ_OPTIONS.sub("", text).replace('driver = "sim-serial"', 'driver = "bench"\nrange_v = 5.0')
        text = re.sub(r'(?m)^clock = "free"', 'clock = "paced"', text)
    path = tmp_path / f"{driver}-rig.toml"
    path.write_text(text)
    rig = load_rig(path)
    assert rig.is_virtual and rig.daq.driver == driver and rig.analysis.model == "none"
    if driver == "bench":
        assert rig.daq.options == {} and rig.clock == "paced"
    else:
        assert rig.daq.options["paced"] is False and rig.clock == "free"
    return path


@pytest.fixture(params=["sim-serial", "bench"])
def rig_file(request, tmp_path) -> Path:
    """The rig file of simulated devices (module docstring), one per parameter."""
    return _rig_file(tmp_path, request.param)


def _live_identity_ok(driver: str, identity: str) -> bool:
    """The live path's DAQ is the one the composition makes for the rig file."""
    if driver == "bench":
        return identity.endswith("at virtual bench")  # this rig's bench, not a dark detector of its own
    return " SIM-DAQ-1 " in identity and "at serial port '/dev/pts/" in identity  # the simulated device on a pty


def test_one_rig_file_drives_measure(rig_file, tmp_path):
    from angvel.instrument.acquire.recording import open_recording

    rig = load_rig(rig_file)
    record = tmp_path / "run.h5"
    proc = subprocess.run(
        [sys.executable, "-m", "angvel.instrument.acquire.commands", "measure", "--rig", str(rig_file),
         "--duration", "1", "--record", str(record)],
        cwd=tmp_path, capture_output=True, text=True, timeout=DEADLINE_S,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert f"on virtual bench ({rig.daq.driver})" in proc.stdout
    with open_recording(record) as rec:
        daq = rec.config["daq"]
        assert daq["driver"] == rig.daq.driver and len(rec.signal) > 0
        assert _live_identity_ok(rig.daq.driver, daq["identity"]), daq


def test_one_rig_file_drives_the_daemon(rig_file, tmp_path):
    rig = load_rig(rig_file)
    status = tmp_path / "status.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "angvel.instrument.acquire.commands", "daemon", "--rig", str(rig_file),
         "--status-file", str(status)],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        st = wait_for_running_daemon(proc, status, DEADLINE_S)
        assert st["daq"]["driver"] == rig.daq.driver and _live_identity_ok(rig.daq.driver, st["daq"]["identity"]), st
    finally:
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=DEADLINE_S)
    assert proc.returncode == 0, err
    assert json.loads(status.read_text())["state"] == "stopped"


def test_one_rig_file_drives_validate(rig_file, tmp_path, monkeypatch, caplog):
    import angvel.drivers.compose as compose
    from angvel.instrument.validate.commands import add_subcommands

    built = []
    original = compose.build_rig

    def watched(config, **options):
        rig = original(config, **options)
        built.append((config.source, rig))
        return rig

    monkeypatch.setattr(compose, "build_rig", watched)
    parser = argparse.ArgumentParser(prog="angvel")
    add_subcommands(parser.add_subparsers(dest="command", required=True))
    out = tmp_path / "val"
    args = parser.parse_args(["validate", "--rig", str(rig_file), "--grid", "R=1200,phi=0,D=1250:1280:2,omega=300",
                              "--quiet", "--out", str(out)])
    with caplog.at_level("INFO", logger="angvel.drivers.compose"):
        status = args.func(args)
    report = json.loads((out / "report.json").read_text())
    assert status == 0 and report["n_runs"] == 2 and report["passed"]
    assert report["rig"]["rig"] == "virtual bench" and report["rig"]["imperfections"]["slm_bit_depth"] == 8
    assert [source for source, _ in built] == [str(rig_file)]  # the rig came from build_rig, once
    driver = load_rig(rig_file).daq.driver
    note = any("records the bench's photodetector" in r.getMessage() for r in caplog.records)
    assert note is (driver != "bench")  # only a sim-serial [daq] is not the bench's detector
    assert report["rig"]["clock"].startswith("paced" if driver == "bench" else "free")
