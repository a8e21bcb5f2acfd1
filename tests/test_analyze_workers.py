"""``angvel analyze --workers N --scheduler ... [--out-dir DIR]``: the fits of a signal or a
recording spread over a work pool give byte for byte the output of one worker, in the same
order (issue 14); several inputs at once; bad values are refused, naming them.

The inputs are short (some 40 bursts each). A fit does not depend on what lies in the
process's memory (fitter.MINPACK_PAD; tests/test_signal_fitter.py fits bursts on which it once
did), so no input is exempt; benchmarks/bench_analyze_workers.py compares a 10-minute recording."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from angvel.instrument.acquire.offline import analysis_plan, analyze_recording_on, record_simulated_stream
from angvel.instrument.acquire.recording import analyze_recording, open_recording
from angvel.instrument.cli import main
from angvel.instrument.scheduler import SchedulerSpec, WorkPool, open_pool
from angvel.instrument.signal.analysis import analyze_signal
from angvel.instrument.signal.batch import analyze_blocks, signal_blocks
from angvel.instrument.signal.features import FeatureSchema
from angvel.instrument.signal.presets import get_preset


@pytest.fixture(scope="module")
def stream(tmp_path_factory) -> Path:
    """A 2.4 s paper-scene stream (.npy with its sidecar .json), some 40 bursts."""
    sig = tmp_path_factory.mktemp("stream") / "s.npy"
    assert main(["simulate", "stream", "--n-bursts", "40", "--seed", "11", "--out", str(sig)]) == 0
    return sig


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    """A 2 s recording of the paper scene's flow that is a later part of a run (its first sample
    is run index 1 000 003): its bursts are fitted with run indices."""
    path = tmp_path_factory.mktemp("rec") / "run.h5"
    return record_simulated_stream(path, 200_000, seed=8, preset="fast", model="none", first_index=1_000_003)


def analyze(*argv: str) -> int:
    return main(["analyze", "--quiet", *argv])


def test_a_signal_gives_the_same_lines_and_summary_on_two_worker_processes(stream, tmp_path, capsys):
    outs = {}
    for w in ("1", "2"):
        out = tmp_path / f"w{w}.jsonl"
        assert analyze(str(stream), "--out", str(out), "--workers", w) == 0
        outs[w] = (out.read_bytes(), capsys.readouterr().out.replace(str(out), "OUT"))
    assert outs["1"] == outs["2"]
    lines = outs["1"][0].decode().splitlines()
    assert len(lines) >= 35 and sum(json.loads(l)["omega"] is not None for l in lines) >= 30
    assert "model default:" in outs["1"][1]


def test_extra_parameterizations_are_the_same_on_two_workers(tmp_path, capsys):
    """accurate: 3 parameterizations per burst, the extra tails seeded by the burst."""
    sig = tmp_path / "few.npy"
    assert main(["simulate", "stream", "--n-bursts", "4", "--seed", "12", "--out", str(sig)]) == 0
    a, b = tmp_path / "a.jsonl", tmp_path / "b.jsonl"
    assert analyze(str(sig), "--preset", "accurate", "--model", "none", "--out", str(a)) == 0
    assert analyze(str(sig), "--preset", "accurate", "--model", "none", "--out", str(b), "--workers", "2") == 0
    assert a.read_bytes() == b.read_bytes()
    recs = [json.loads(l) for l in a.read_text().splitlines()]
    assert sum(len(r.get("features_reparam", [])) == 2 for r in recs) >= 3


class ReversedPool(WorkPool):
    """A pool whose tasks complete in the reverse of the order they were given (run here)."""

    def __init__(self) -> None:
        super().__init__(SchedulerSpec("processes"), executor=object(), n_workers=4)
        self.calls = 0

    def map_unordered(self, fn, arg_tuples, in_flight=None):
        tasks = list(arg_tuples)
        self.calls += len(tasks)
        return iter([fn(*a) for a in tasks][::-1])


def test_results_come_in_burst_order_whatever_order_the_fits_complete(paper_detector_settings):
    from angvel.instrument.sim.scene import load_scene
    from angvel.instrument.sim.stream import FlowStream

    x = FlowStream(load_scene("paper"), np.random.default_rng(2)).read(250_000)
    schema, preset = FeatureSchema(8), replace(get_preset("fast"), n_reparam=3)  # tails drawn per burst
    sequential = list(analyze_signal(x, paper_detector_settings, schema, preset, chunk=50_000))
    pool, seen = ReversedPool(), []
    got = [r.to_json(1e5) for r in analyze_blocks(signal_blocks(x, 50_000), paper_detector_settings, schema, preset,
                                                  pool, progress=seen.append, task_bursts=1, blocks_ahead=2)]
    assert len(sequential) >= 40
    assert pool.calls == sum(r.burst.ok for r in sequential)  # one task per burst to fit: each fitted alone
    assert got == [r.to_json(1e5) for r in sequential]
    assert sum(seen) == x.size and all(n > 0 for n in seen)


def test_a_recording_gives_the_same_lines_on_two_workers_and_as_analyze_recording(recording, tmp_path, capsys):
    outs = {}
    for w in ("1", "2"):
        out = tmp_path / f"w{w}.jsonl"
        assert analyze(str(recording), "--model", "none", "--out", str(out), "--workers", w) == 0
        outs[w] = out.read_bytes()
    assert outs["1"] == outs["2"]
    lines = [json.loads(l) for l in outs["1"].decode().splitlines()]
    assert len(lines) >= 25 and all(r["start"] >= 1_000_003 for r in lines)
    # the library's own re-analysis (recording.analyze_recording) gives the same results
    with open_recording(recording) as rec:
        library = [r.to_json(rec.fs) for r in analyze_recording(rec)]
        assert [{k: v for k, v in r.items() if k not in ("schema", "model", "model_sha256")} for r in lines] == library
        # with extra parameterizations, seeded by the bursts' run indices
        preset = replace(get_preset("fast"), n_reparam=3)
        library = [r.to_json(rec.fs) for r in analyze_recording(rec, preset)]
        with open_pool("processes", 2) as pool:
            pooled = [r.to_json(rec.fs) for r in analyze_recording_on(rec, analysis_plan(rec, preset), pool)]
    assert pooled == library and sum(len(r.get("features_reparam", [])) == 2 for r in pooled) >= 20


def test_several_inputs_write_one_file_each_into_out_dir(stream, recording, tmp_path, capsys):
    single = {}
    for inp in (stream, recording):
        out = tmp_path / f"single-{inp.stem}.jsonl"
        assert analyze(str(inp), "--out", str(out)) == 0
        single[inp.stem] = out.read_bytes()
    capsys.readouterr()
    out_dir = tmp_path / "new" / "dir"
    assert analyze(str(stream), str(recording), "--out-dir", str(out_dir), "--workers", "2") == 0
    printed = capsys.readouterr().out.splitlines()
    assert sorted(p.name for p in out_dir.iterdir()) == ["run.jsonl", "s.jsonl"]
    assert (out_dir / "s.jsonl").read_bytes() == single["s"]
    assert (out_dir / "run.jsonl").read_bytes() == single["run"]
    assert len(printed) == 2
    assert printed[0].startswith(f"{stream}: ") and "bursts in" in printed[0] and "model default:" in printed[0]
    assert printed[1].startswith(f"{recording}: ") and "of recorded signal" in printed[1]


def test_inputs_that_would_write_one_file_or_out_for_several_are_refused(stream, tmp_path, capsys):
    other = tmp_path / "other"
    other.mkdir()
    twin = other / "s.npy"
    twin.write_bytes(stream.read_bytes())
    twin.with_suffix(".json").write_bytes(stream.with_suffix(".json").read_bytes())
    assert analyze(str(stream), str(twin), "--out-dir", str(tmp_path / "o")) == 2
    err = capsys.readouterr().err
    assert f"inputs {str(stream)!r} and {str(twin)!r} would both write" in err
    assert not (tmp_path / "o").exists()
    assert analyze(str(stream), str(twin), "--out", str(tmp_path / "x.jsonl"), "--fs", "1e5") == 2
    assert "names one output, but 2 inputs were given: use --out-dir" in capsys.readouterr().err
    assert analyze(str(stream)) == 2
    assert "give --out FILE.jsonl (one input) or --out-dir DIR" in capsys.readouterr().err
    assert analyze(str(tmp_path / "gone.h5"), "--out", str(tmp_path / "x.jsonl")) == 2
    assert "gone.h5' does not exist" in capsys.readouterr().err
    bare = tmp_path / "bare.npy"  # no sidecar: the second input has no sample rate
    bare.write_bytes(stream.read_bytes())
    assert analyze(str(stream), str(bare), "--out-dir", str(tmp_path / "p")) == 2
    assert f"--fs is required for {str(bare)!r}" in capsys.readouterr().err
    assert not (tmp_path / "p").exists()  # refused before the first input was analyzed


@pytest.mark.parametrize(
    "extra,message",
    [
        (["--workers", "0"], "--workers must be >= 1, got 0"),
        (["--workers", "-3"], "--workers must be >= 1, got -3"),
        (["--scheduler", "threads"], "--scheduler 'threads' is not one of"),
        (["--scheduler", "localhost:8786"], "did you mean 'tcp://localhost:8786'?"),
    ],
)
def test_bad_workers_or_scheduler_are_refused_naming_the_value(stream, tmp_path, capsys, extra, message):
    out = tmp_path / "r.jsonl"
    assert analyze(str(stream), "--out", str(out), *extra) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()  # refused before anything was analyzed


def test_workers_with_a_scheduler_address_are_refused(stream, tmp_path, capsys):
    pytest.importorskip("distributed")
    out = tmp_path / "r.jsonl"
    assert analyze(str(stream), "--out", str(out), "--scheduler", "tcp://127.0.0.1:8786", "--workers", "2") == 2
    assert "--workers 2 does not apply to --scheduler 'tcp://127.0.0.1:8786'" in capsys.readouterr().err
    assert not out.exists()


def test_workers_choose_the_pool(stream):
    from concurrent.futures import ProcessPoolExecutor

    from angvel.instrument.cli import _analyze_pool, build_parser

    def pool_of(*extra: str):
        return _analyze_pool(build_parser().parse_args(["analyze", str(stream), "--out", "x.jsonl", *extra]))

    with pool_of() as pool:  # the default: one worker, this process
        assert pool.executor is None and pool.n_workers == 1
    with pool_of("--workers", "2") as pool:
        assert isinstance(pool.executor, ProcessPoolExecutor) and pool.n_workers == 2


@pytest.mark.slow  # a LocalCluster starts in 5-20 s on 2 busy cores
def test_dask_local_cluster_gives_the_same_output(stream, recording, tmp_path, capsys):
    pytest.importorskip("distributed")
    want = {}
    for inp in (stream, recording):
        out = tmp_path / f"one-{inp.stem}.jsonl"
        assert analyze(str(inp), "--out", str(out)) == 0
        want[inp.stem] = out.read_bytes()
    out_dir = tmp_path / "dask"
    assert analyze(str(stream), str(recording), "--out-dir", str(out_dir), "--scheduler", "local", "--workers", "2") == 0
    assert (out_dir / "s.jsonl").read_bytes() == want["s"]
    assert (out_dir / "run.jsonl").read_bytes() == want["run"]
