"""``angvel daemon`` as a subprocess: SIGTERM stops it within 2 s with every rotated file
complete and exit status 0; the status file is rewritten atomically while it runs; logs
are JSON lines; a fatal error ends it with status 1 and a clear message."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np

from angvel.instrument.acquire.recording import open_recording
from angvel.instrument.sim.scene import load_scene
from angvel.instrument.sim.stream import FlowStream

DEADLINE_S = 60.0  # generous: a loaded 2-core machine
ROOT = Path(__file__).resolve().parents[1]
STATUS_KEYS = {"state", "daq", "processing", "recorder", "rates", "overruns", "lost_samples", "last_estimates",
               "last_error", "time_unix"}


def daemon(*args: str, cwd: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "angvel.instrument.acquire.commands", "daemon", *args], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def read_status(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        return None


def wait_status(path: Path, pred, proc: subprocess.Popen) -> dict:
    deadline = time.monotonic() + DEADLINE_S
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        st = read_status(path)  # a reader never sees a partial file: json must always parse
        if st is not None and pred(st):
            return st
        time.sleep(0.1)
    raise AssertionError(f"status never reached the condition; last: {read_status(path)}")


def test_sigterm_stops_the_daemon_within_2_s_with_complete_rotated_files(tmp_path):
    rec_dir, status = tmp_path / "rec", tmp_path / "status.json"
    proc = daemon("--record-dir", str(rec_dir), "--status-file", str(status), "--rotate-mb", "1", cwd=tmp_path)
    try:
        first = wait_status(status, lambda s: s["state"] == "running" and s["daq"]["samples"] > 0, proc)
        assert STATUS_KEYS <= set(first)
        st = wait_status(status, lambda s: len(s["recorder"]["files"]) >= 2 and s["processing"]["bursts"] >= 5, proc)
        assert st["time_unix"] > first["time_unix"]  # rewritten while it runs
        assert 90e3 < st["daq"]["sample_rate_hz"] < 110e3 and st["overruns"] == 0 and st["lost_samples"] == 0
        assert st["last_estimates"] and st["processing"]["acceptance"] > 0.8
    finally:
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=DEADLINE_S)
        took = time.monotonic() - t0
    assert proc.returncode == 0, err
    assert took < 2.0, f"the daemon took {took:.2f} s to stop"
    final = read_status(status)
    assert final["state"] == "stopped" and final["stop_s"] < 2.0 and final["recorder"]["state"] == "stopped"
    records = [json.loads(line) for line in err.splitlines() if line.strip()]  # every log line is JSON
    assert any(r["message"] == "received SIGTERM: stopping" for r in records)
    assert records[-1]["message"] == "daemon stopped" and records[-1]["exit_status"] == 0
    # the rotated parts: each complete, contiguous, together the device's stream bit for bit
    files = sorted(rec_dir.glob("*.h5"))
    assert [str(f) for f in files] == sorted(final["recorder"]["files"]) and len(files) >= 2
    raws, sequences, position = [], [], 0
    for k, f in enumerate(files):
        with open_recording(f) as rec:
            assert rec.complete and rec.metadata["part"] == k and rec.first_index == position
            raws.append(rec.signal.dataset[:])
            sequences += [r["sequence"] for r in rec.results]
            position += len(rec.signal)
    assert position == final["daq"]["samples"] and sequences == list(range(final["processing"]["published"]))
    flow = FlowStream(load_scene("paper").with_fs(100_000.0), np.random.default_rng(0))
    expected = flow.read(position).astype(np.float32)
    assert np.array_equal(np.concatenate(raws).view(np.uint32), expected.view(np.uint32))


def test_sigint_stops_a_daemon_without_recording(tmp_path):
    status = tmp_path / "status.json"
    proc = daemon("--status-file", str(status), "--seed", "3", cwd=tmp_path)
    try:
        wait_status(status, lambda s: s["state"] == "running" and s["daq"]["samples"] > 50_000, proc)
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=DEADLINE_S)
    assert proc.returncode == 0, err
    final = read_status(status)
    assert final["state"] == "stopped" and final["recorder"] is None
    assert "results are not recorded" in err


def test_a_fatal_error_ends_the_daemon_with_status_1_and_a_clear_message(tmp_path):
    rig = tmp_path / "rig.toml"
    rig.write_text(textwrap.dedent("""
        [daq]
        driver = "serial"
        [daq.options]
        url = "/dev/angvel-no-such-port"
    """))
    status = tmp_path / "status.json"
    proc = daemon("--rig", str(rig), "--status-file", str(status), cwd=tmp_path)
    out, err = proc.communicate(timeout=DEADLINE_S)
    assert proc.returncode == 1
    assert "angvel daemon: fatal:" in err and "/dev/angvel-no-such-port" in err and "does not exist" in err
    st = read_status(status)
    assert st["state"] == "failed" and "/dev/angvel-no-such-port" in st["last_error"]


def test_a_daq_lost_for_good_mid_run_is_fatal(tmp_path):
    """The simulated DAQ unplugs after frame 200 and never comes back: the reconnect attempts
    fail, the daemon closes its recording and exits with status 1."""
    rig = tmp_path / "rig.toml"
    rig.write_text(textwrap.dedent("""
        [daq]
        driver = "sim-serial"
        [daq.options]
        seed = 2
        [daq.options.faults]
        disconnect_after = 200
        [daq.reconnect]
        attempts = 2
        first_delay_s = 0.1
    """))
    status, rec_dir = tmp_path / "status.json", tmp_path / "rec"
    proc = daemon("--rig", str(rig), "--status-file", str(status), "--record-dir", str(rec_dir), cwd=tmp_path)
    out, err = proc.communicate(timeout=DEADLINE_S)
    assert proc.returncode == 1, err
    assert "could not be reconnected" in err and "angvel daemon: fatal:" in err
    st = read_status(status)
    assert st["state"] == "failed" and "could not be reconnected" in st["last_error"]
    # frames still in the pty when the cable is pulled never arrive: most of the 200 did
    assert st["daq"]["samples"] >= 150 * 256 and st["recorder"]["state"] == "stopped"
    (path,) = rec_dir.glob("*.h5")
    with open_recording(path) as rec:  # what was acquired is recorded and closed properly
        assert rec.complete and len(rec.signal) == st["daq"]["samples"]


def _flag_as_killed(path: Path) -> None:
    """Set the writer flags a killed SWMR writer leaves (open for writing, for SWMR writing)."""
    from angvel.instrument.acquire.runfile import _lookup3

    head = bytearray(path.read_bytes()[:48])
    head[11] |= 0x05
    head[44:48] = _lookup3(bytes(head[:44])).to_bytes(4, "little")
    with open(path, "r+b") as fh:
        fh.write(head)


def test_at_start_the_daemon_clears_the_flags_a_killed_writer_left(tmp_path):
    import h5py

    from angvel.instrument.acquire.h5layout import RunMetadata
    from angvel.instrument.acquire.repair import writer_flags
    from angvel.instrument.acquire.runfile import RunFile

    rec_dir, status = tmp_path / "rec", tmp_path / "status.json"
    rec_dir.mkdir()
    meta = RunMetadata(run_id=RunMetadata.new_id(), start_unix=time.time(), fs_hz=100_000.0, scene_name="paper",
                       scene_hash="", scene={}, preset={}, model="none", detector={"fs": 100_000.0}, schema={})
    killed, closed, other = rec_dir / "angvel_old_p000.h5", rec_dir / "angvel_done_p000.h5", rec_dir / "other.h5"
    for path in (killed, closed):
        f = RunFile(path, meta, encoding="float64")
        f.append_raw(np.arange(2000, dtype=np.float64))
        f.close("recording")
    with h5py.File(other, "w", libver="latest") as h5:
        h5["x"] = 1
    _flag_as_killed(killed)
    _flag_as_killed(other)
    proc = daemon("--record-dir", str(rec_dir), "--status-file", str(status), cwd=tmp_path)
    try:
        wait_status(status, lambda s: s["state"] == "running", proc)
    finally:
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=DEADLINE_S)
    assert proc.returncode == 0, err
    records = [json.loads(line) for line in err.splitlines() if line.strip()]
    about = [r for r in records if "_old_" in r["message"] or "_done_" in r["message"] or "other.h5" in r["message"]]
    assert len(about) == 1 and about[0]["level"] == "info", about
    assert str(killed) in about[0]["message"] and "cleared the writer flags" in about[0]["message"]
    assert "2000 flushed samples" in about[0]["message"]
    assert writer_flags(killed) == 0 and writer_flags(other) == 0x05  # not a recording: left alone
    with h5py.File(killed, "r") as h5:
        (run,) = [k for k in h5 if k.startswith("run_")]
        np.testing.assert_array_equal(h5[run]["raw"][:], np.arange(2000, dtype=np.float64))
