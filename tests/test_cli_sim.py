"""The ``angvel`` command: simulate, scene, version, errors."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from angvel.instrument import __version__
from angvel.instrument.cli import main
from angvel.instrument.sim.stream import read_truth_csv


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert __version__ in capsys.readouterr().out


def test_help_explains_units(capsys):
    with pytest.raises(SystemExit):
        main(["simulate", "burst", "--help"])
    out = capsys.readouterr().out
    assert "rad/s" in out and "px" in out and "Hz" in out


def test_simulate_burst_writes_float64_samples(tmp_path, capsys):
    out = tmp_path / "burst.npy"
    rc = main(["simulate", "burst", "--scene", "paper", "--R", "400", "--D", "340.3", "--phi", "-0.178",
               "--omega", "250", "--noise-std", "0", "--out", str(out)])
    assert rc == 0
    x = np.load(out)
    assert x.dtype == np.float64 and x.ndim == 1 and x.size == 734
    assert "734 samples" in capsys.readouterr().out


def test_simulate_burst_seed_is_reproducible(tmp_path):
    args = ["simulate", "burst", "--R", "400", "--D", "340.3", "--phi", "-0.178", "--omega", "250", "--seed", "5"]
    main(args + ["--out", str(tmp_path / "a.npy")])
    main(args + ["--out", str(tmp_path / "b.npy")])
    np.testing.assert_array_equal(np.load(tmp_path / "a.npy"), np.load(tmp_path / "b.npy"))


def test_simulate_stream_writes_signal_truth_and_metadata(tmp_path):
    out = tmp_path / "stream.npy"
    assert main(["simulate", "stream", "--scene", "paper", "--n-bursts", "8", "--seed", "3", "--out", str(out)]) == 0
    sig = np.load(out)
    truth = read_truth_csv(tmp_path / "stream.truth.csv")
    meta = json.loads((tmp_path / "stream.json").read_text())
    assert len(truth) == 8 and meta["n_transits"] == 8 and meta["n_samples"] == sig.size
    assert meta["fs_hz"] == 100_000.0 and len(meta["scene_hash"]) == 64
    assert truth[-1].stop <= sig.size


@pytest.mark.parametrize(
    "args,match",
    [
        (["--R", "-400"], "R must be > 0"),
        (["--omega", "0"], "omega must be non-zero"),
        (["--fs", "-5"], "fs must be"),
        (["--scene", "nope"], "unknown scene"),
        (["--noise-std", "-1"], "noise-std"),
    ],
)
def test_bad_arguments_exit_2_naming_the_value(tmp_path, capsys, args, match):
    base = {"--R": "400", "--D": "340.3", "--phi": "-0.178", "--omega": "250"}
    for k, v in zip(args[::2], args[1::2]):
        base[k] = v
    argv = ["simulate", "burst", "--out", str(tmp_path / "x.npy")]
    for k, v in base.items():
        argv += [k, v]
    assert main(argv) == 2
    assert match in capsys.readouterr().err


def test_nan_argument_is_refused(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "burst", "--R", "nan", "--D", "1", "--phi", "0", "--omega", "1", "--out", "x.npy"])
    assert exc.value.code == 2
    assert "finite" in capsys.readouterr().err


def test_scene_list_and_show(capsys):
    assert main(["scene", "list"]) == 0
    assert "paper" in capsys.readouterr().out
    assert main(["scene", "show", "paper"]) == 0
    out = capsys.readouterr().out
    assert '"w0": 93.84' in out and "content hash" in out


def test_console_script_runs():
    res = subprocess.run([sys.executable, "-m", "angvel.instrument.cli", "--version"], capture_output=True, text=True)
    assert res.returncode == 0 and __version__ in res.stdout
