"""HDF5 recordings: the layout round-trips; a file written by a process killed with SIGKILL
opens and holds the DAQ's stream bit for bit up to the last flush (and can be read live
while it is written); a write error (the file-size limit, like a full disk) stops the
recorder cleanly while processing goes on, and nothing flushed before is lost."""

from __future__ import annotations

import math
import os
import re
import resource
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from angvel.instrument.acquire.errors import RecorderError, RecordingFormatError, RecordingInUseError
from angvel.instrument.acquire.h5layout import RunMetadata
from angvel.instrument.acquire.recording import analyze_recording, open_recording
from angvel.instrument.acquire.runfile import RunFile
from angvel.instrument.acquire.results import LiveResult, skipped
from angvel.instrument.signal.analysis import analyze_signal
from angvel.instrument.signal.features import FeatureSchema
from angvel.instrument.signal.presets import get_preset
from angvel.instrument.sim.scene import load_scene
from angvel.instrument.sim.stream import FlowStream

DEADLINE_S = 60.0  # generous: a loaded 2-core machine
ROOT = Path(__file__).resolve().parents[1]


def same(a, b) -> bool:
    """Records equal, NaN equal to NaN."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def device_stream(seed: int, n: int) -> np.ndarray:
    """What the simulated serial DAQ (paper scene, 100 kS/s, F32 frames) sends: its flow,
    rounded to float32."""
    flow = FlowStream(load_scene("paper").with_fs(100_000.0), np.random.default_rng(seed))
    return flow.read(n).astype(np.float32)


def meta(fs: float = 100_000.0) -> RunMetadata:
    scene = load_scene("paper")
    return RunMetadata(
        run_id=RunMetadata.new_id(), start_unix=time.time(), fs_hz=fs, scene_name="paper",
        scene_hash=scene.content_hash(), scene=scene.to_dict(), preset=get_preset("fast").as_dict(), model="none",
        detector={"fs": fs}, schema=FeatureSchema(8).as_dict(), daq={"driver": "test"}, rig={"name": "test"},
        versions={"angvel": "test"},
    )


pytestmark = pytest.mark.usefixtures("no_leaked_threads")


def test_the_layout_round_trips(tmp_path, paper_detector_settings):
    fs = 100_000.0
    x = device_stream(3, 120_000).astype(np.float64)
    x[1000:1100] = np.nan  # a lost range, as the ring stores it
    results = list(analyze_signal(x, paper_detector_settings, FeatureSchema(8), get_preset("fast")))
    assert len(results) >= 5
    live = [LiveResult(i, r, omega=100.0 + i, omega_std=5.0, R=400.0, flags=2, latency_s=0.01 * i)
            for i, r in enumerate(results)]
    live[1] = skipped(1, results[1].burst, "skipped: overload")
    path = tmp_path / "run.h5"
    f = RunFile(path, meta(fs), encoding="float32")
    f.append_raw(x[:50_000])
    f.append_lost(1000, 1100, "daq", "lost by the DAQ: test")
    f.flush()
    f.append_raw(x[50_000:])
    f.append_results(live, fs)
    f.close("stopped", complete=True)
    with open_recording(path) as rec:
        signal_, fs_, metadata, recorded = rec
        assert fs_ == fs and len(signal_) == x.size and rec.complete
        assert np.array_equal(signal_[:], x, equal_nan=True)
        assert signal_.units == "V" and signal_.first_index == 0
        assert rec.lost == [{"start": 1000, "stop": 1100, "kind": "daq", "reason": "lost by the DAQ: test"}]
        assert metadata["scene"] == "paper" and metadata["preset"] == "fast" and metadata["config"]["model"] == "none"
        assert metadata["version_angvel"] == "test" and rec.progress["state"] == "stopped"
        assert len(recorded) == len(live)
        for a, b in zip(live, recorded):
            assert same(a.to_json(fs), b)
        assert recorded[1]["status"] == "skipped" and recorded[1]["reason"] == "skipped: overload"
        assert recorded[1]["omega"] is None and recorded[0]["omega"] == 100.0


def test_samples_that_are_not_float32_are_refused_by_a_float32_file(tmp_path):
    f = RunFile(tmp_path / "a.h5", meta(), encoding="float32")
    with pytest.raises(RecorderError, match="not float32"):
        f.append_raw(np.array([0.1]))
    f.close("failed")
    g = RunFile(tmp_path / "b.h5", meta(), encoding="float64")
    g.append_raw(np.array([0.1]))
    g.close("stopped", complete=True)
    with open_recording(tmp_path / "b.h5") as rec:
        assert rec.signal[:][0] == 0.1


def test_an_existing_file_is_never_overwritten(tmp_path):
    p = tmp_path / "x.h5"
    p.write_bytes(b"precious")
    with pytest.raises(RecorderError, match="the file exists"):
        RunFile(p, meta())
    assert p.read_bytes() == b"precious"


def test_not_a_recording_is_refused(tmp_path):
    with pytest.raises(RecordingFormatError, match="does not exist"):
        open_recording(tmp_path / "none.h5")
    (tmp_path / "t.txt").write_text("hello")
    with pytest.raises(RecordingFormatError):
        open_recording(tmp_path / "t.txt")
    with h5py.File(tmp_path / "other.h5", "w") as fh:
        fh["x"] = 1
    with pytest.raises(RecordingFormatError, match="not an angvel recording"):
        open_recording(tmp_path / "other.h5")


WRITER = r"""
import sys
from pathlib import Path
from angvel.drivers.compose import build_rig
from angvel.instrument.acquire.recorder import RecordingSettings
from angvel.instrument.acquire.rig import virtual_bench
from angvel.instrument.acquire.session import LiveSession

path, seed = Path(sys.argv[1]), int(sys.argv[2])
rig = virtual_bench(seed=seed, paced=False, frame_samples=1024, model="none")
s = LiveSession(rig, driver=build_rig(rig).daq, record=RecordingSettings(path=path, flush_interval_s=0.25), throttle_hz=300_000.0)
s.start()
last = 0
while True:
    s.wait(0.05)
    n = s.recorder.flushed_index
    if n != last:
        print("flushed", n, flush=True)
        last = n
"""


class LineReader:
    """Collects a child's stdout lines in a thread (so waits can have timeouts)."""

    def __init__(self, stream) -> None:
        self.lines: list[str] = []
        self.cond = threading.Condition()
        self.thread = threading.Thread(target=self._run, args=(stream,), daemon=True)
        self.thread.start()

    def _run(self, stream) -> None:
        for line in stream:
            with self.cond:
                self.lines.append(line.rstrip("\n"))
                self.cond.notify_all()

    def wait_for(self, pred, timeout: float) -> bool:
        with self.cond:
            return self.cond.wait_for(lambda: pred(self.lines), timeout)


def test_a_recording_survives_sigkill_bit_for_bit_up_to_the_last_flush(tmp_path):
    seed = 21
    path = tmp_path / "killed.h5"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path), str(seed)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        reader = LineReader(proc.stdout)
        assert reader.wait_for(lambda ls: len(ls) >= 2, DEADLINE_S), "the writer never flushed"
        # a reader watches the file while it is written (SWMR)
        with open_recording(path) as live:
            n1 = len(live.signal)
            assert not live.complete and n1 > 0
        assert reader.wait_for(lambda ls: len(ls) >= 5, DEADLINE_S)
        with open_recording(path) as live:
            assert len(live.signal) > n1
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(DEADLINE_S)
        # the fit processes notice their parent died and exit: then nothing holds the pipe
        reader.thread.join(DEADLINE_S)
        orphans = reader.thread.is_alive()
        if not orphans:
            proc.stdout.close()
    assert not orphans, "processes of the killed writer are still alive"
    flushed = max(int(line.split()[1]) for line in reader.lines)
    with open_recording(path) as rec:
        assert not rec.complete
        n = len(rec.signal)
        assert n >= flushed
        raw = rec.signal.dataset[:n]
        assert raw.dtype == np.float32
        expected = device_stream(seed, n)
        assert np.array_equal(raw.view(np.uint32), expected.view(np.uint32))
        # and it can be re-analyzed as it is
        results = list(analyze_recording(rec))
        assert len(results) >= 0.5 * len(rec.results)


LIMITED = r"""
import sys
from pathlib import Path
from angvel.drivers.compose import build_rig
from angvel.instrument.acquire.measure import run_measure
from angvel.instrument.acquire.recorder import RecordingSettings
from angvel.instrument.acquire.rig import virtual_bench
from angvel.instrument.acquire.session import LiveSession

path = Path(sys.argv[1])
rig = virtual_bench(seed=4, paced=False, frame_samples=1024, model="none")
session = LiveSession(rig, driver=build_rig(rig).daq, record=RecordingSettings(path=path, flush_interval_s=0.2, min_free_bytes=0),
                      throttle_hz=500_000.0)
summary = run_measure(rig, 4.0, session=session)
sys.exit(summary.exit_status)
"""

FILE_LIMIT = 3 << 20


def _limit_file_size() -> None:
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (FILE_LIMIT, FILE_LIMIT))


def test_a_write_error_stops_the_recorder_cleanly_and_processing_goes_on(tmp_path):
    """RLIMIT_FSIZE makes every write past 3 MiB fail with EFBIG — what a full disk does to
    a writer — in a real measurement run in a child process."""
    path = tmp_path / "full.h5"
    proc = subprocess.run([sys.executable, "-c", LIMITED, str(path)], cwd=ROOT, capture_output=True, text=True,
                          timeout=120, preexec_fn=_limit_file_size)
    out, err = proc.stdout, proc.stderr
    assert proc.returncode == 1, out + err
    assert "recording FAILED" in out and "File too large" in out
    assert "recorder stopped" in err and "processing goes on" in err
    bursts = int(re.search(r"^bursts (\d+)", out, re.M).group(1))
    samples = int(re.search(r"on virtual bench \(sim-serial\): (\d+) samples", out).group(1))
    assert samples >= 1_500_000
    with open_recording(path) as rec:
        n = len(rec.signal)
        assert 0 < n < samples and len(rec.results) < bursts  # processing went on without it
        assert rec.progress["state"] in ("recording", "failed") and not rec.complete
        raw = rec.signal.dataset[:n]
        assert np.array_equal(raw.view(np.uint32), device_stream(4, n).view(np.uint32))
        assert os.path.getsize(path) <= FILE_LIMIT


def test_the_superblock_checksum_matches_what_hdf5_writes(tmp_path):
    """The guard patches the superblock's flags and re-checksums it: its lookup3 must be the
    one the HDF5 library writes (checked on files written by the library's own driver)."""
    from angvel.instrument.acquire.runfile import _lookup3

    for k, n in enumerate((1, 1000, 123_457)):
        p = tmp_path / f"lib{k}.h5"
        with h5py.File(p, "w", libver="latest") as fh:
            fh["x"] = np.arange(n)
        head = p.read_bytes()[:48]
        assert head[8] == 3 and head[9] == 8  # superblock v3, 8-byte offsets
        assert _lookup3(head[:44]) == int.from_bytes(head[44:48], "little")


KILLED_WRITER = r"""
import sys, time
import numpy as np
from angvel.instrument.acquire.h5layout import RunMetadata
from angvel.instrument.acquire.runfile import RunFile

path, n_flushes = sys.argv[1], int(sys.argv[2])
meta = RunMetadata(run_id=RunMetadata.new_id(), start_unix=time.time(), fs_hz=100_000.0, scene_name="paper",
                   scene_hash="", scene={}, preset={}, model="none", detector={"fs": 100_000.0}, schema={})
f = RunFile(path, meta, encoding="float64")
for k in range(n_flushes):
    f.append_raw(np.arange(k * 1000, (k + 1) * 1000, dtype=np.float64))
    f.flush()
print("flushed", f.n_raw, flush=True)
f.append_raw(np.full(500, -1.0))  # appended, never flushed
time.sleep(600)
"""


def killed_recording(path: Path, n_flushes: int = 3, before_kill=None) -> int:
    """Write ``path`` in a child that flushes 1000 · n_flushes samples (0, 1, 2, …), appends
    more without flushing and is killed with SIGKILL; ``before_kill(pid)`` runs while it is
    alive. Returns the number of samples flushed."""
    proc = subprocess.Popen([sys.executable, "-c", KILLED_WRITER, str(path), str(n_flushes)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        reader = LineReader(proc.stdout)
        assert reader.wait_for(lambda ls: ls, DEADLINE_S), proc.stderr.read() if proc.poll() is not None else "no flush"
        if before_kill is not None:
            before_kill(proc.pid)
    finally:
        proc.kill()
        proc.wait(DEADLINE_S)
        reader.thread.join(DEADLINE_S)
        proc.stdout.close()
        proc.stderr.close()
    return int(reader.lines[0].split()[1])


def test_a_killed_writers_file_is_refused_by_plain_readers_until_repaired(tmp_path, capsys):
    from angvel.instrument.acquire.repair import repair_recording, writer_flags
    from angvel.instrument.cli import main

    path = tmp_path / "killed.h5"

    def while_alive(pid: int) -> None:
        with pytest.raises(RecordingInUseError, match=rf"is open in process {pid}\b"):
            repair_recording(path)

    flushed = killed_recording(path, 3, while_alive)
    assert flushed == 3000 and writer_flags(path) == 0x05
    with pytest.raises(OSError, match="already open for write"):
        h5py.File(path, "r")
    with open_recording(path) as rec:  # the SWMR reader opens it as it is
        assert not rec.complete and len(rec.signal) == flushed
    assert main(["recording", "repair", str(path)]) == 0
    out = capsys.readouterr().out
    assert "cleared the writer flags (0x05)" in out and "3000 flushed samples" in out
    assert writer_flags(path) == 0
    with h5py.File(path, "r") as h5:  # a plain reader, as h5dump and HDFView
        (run,) = [k for k in h5 if k.startswith("run_")]
        raw = h5[run]["raw"][:flushed]
        assert int(h5[run]["progress"][0]["raw_samples"]) == flushed
    np.testing.assert_array_equal(raw, np.arange(flushed, dtype=np.float64))
    with open_recording(path) as rec:
        assert np.array_equal(rec.signal[:], np.arange(flushed, dtype=np.float64))
    again = repair_recording(path)  # nothing left to do, nothing changed
    assert not again.repaired and "nothing to clear" in again.describe()


def test_repair_refuses_what_it_cannot_repair(tmp_path, capsys):
    from angvel.instrument.acquire.repair import repair_recording
    from angvel.instrument.cli import main

    with pytest.raises(RecordingFormatError, match="does not exist"):
        repair_recording(tmp_path / "none.h5")
    (tmp_path / "t.h5").write_text("hello")
    with pytest.raises(RecordingFormatError, match="'.*t.h5' is not an HDF5 file"):
        repair_recording(tmp_path / "t.h5")
    assert main(["recording", "repair", str(tmp_path / "t.h5")]) == 2
    assert "is not an HDF5 file" in capsys.readouterr().err
    # an open file (a writer that is alive) is left alone
    with h5py.File(tmp_path / "open.h5", "w", libver="latest") as h5:
        h5.flush()
        with pytest.raises(RecordingInUseError, match="is open in this process"):
            repair_recording(tmp_path / "open.h5")


def test_a_file_a_killed_plain_writer_left_names_the_repair_command(tmp_path):
    """A writer that was not in SWMR mode leaves only "open for writing": neither reader opens
    it, and the error says how to clear it."""
    from angvel.instrument.acquire.repair import repair_recording, writer_flags
    from angvel.instrument.acquire.runfile import _lookup3

    path = tmp_path / "plain.h5"
    with h5py.File(path, "w", libver="latest") as h5:
        h5["x"] = np.arange(5)
    head = bytearray(path.read_bytes()[:48])
    head[11] |= 0x01  # what the writer's open set, and its kill left
    head[44:48] = _lookup3(bytes(head[:44])).to_bytes(4, "little")
    with open(path, "r+b") as fh:
        fh.write(head)
    assert writer_flags(path) == 0x01
    with pytest.raises(RecordingFormatError, match=r"its writer did not close it: .*`angvel recording repair .*plain.h5`"):
        open_recording(path)
    result = repair_recording(path)
    assert result.repaired and result.raw_samples is None  # HDF5, but not an angvel recording
    with h5py.File(path, "r") as h5:
        assert list(h5["x"][()]) == [0, 1, 2, 3, 4]
