"""The one ``--scheduler`` vocabulary (processes | local | tcp://host:port) and its pools."""

from __future__ import annotations

import builtins

import h5py
import numpy as np
import pytest

from angvel.instrument.cli import main
from angvel.instrument.errors import AngvelError
from angvel.instrument.regress.dataset import DatasetSpec, build_dataset
from angvel.instrument.scheduler import SchedulerError, SchedulerSpec, open_pool, parse_scheduler

TINY = DatasetSpec("paper", 24, seed=3, chunk_size=8, preset="fast", n_reparam=1)


def _square(x: int) -> int:
    return x * x


@pytest.mark.parametrize(
    "text, spec",
    [
        (None, SchedulerSpec("processes")),
        ("processes", SchedulerSpec("processes")),
        ("local", SchedulerSpec("local")),
        (" local ", SchedulerSpec("local")),
        ("tcp://127.0.0.1:8786", SchedulerSpec("address", "tcp://127.0.0.1:8786")),
        ("tcp://cluster-head.lab.example:8786", SchedulerSpec("address", "tcp://cluster-head.lab.example:8786")),
        ("tls://head:443", SchedulerSpec("address", "tls://head:443")),
        ("tcp://[::1]:8786", SchedulerSpec("address", "tcp://[::1]:8786")),
    ],
)
def test_each_form_parses(text, spec):
    got = parse_scheduler(text)
    assert got == spec
    assert got.uses_dask == (spec.kind != "processes")


@pytest.mark.parametrize(
    "text, hint",
    [
        ("dask", "is not one of"),
        ("Processes", "is not one of"),
        ("", "is not one of"),
        ("localhost:8786", "did you mean 'tcp://localhost:8786'"),
        ("http://head:8786", "tcp://host:port or tls://host:port"),
        ("tcp://head", "tcp://host:port or tls://host:port"),
        ("tcp://head:port", "tcp://host:port or tls://host:port"),
        ("tcp://head:70000", "port 70000 is not in 1..65535"),
    ],
)
def test_bad_values_name_the_value(text, hint):
    with pytest.raises(SchedulerError, match="'processes'|port") as info:
        parse_scheduler(text)
    assert repr(text) in str(info.value) and hint in str(info.value)
    assert isinstance(info.value, AngvelError)


def test_processes_pool_and_workers():
    with open_pool("processes", workers=2) as pool:
        assert pool.n_workers == 2
        assert sorted(pool.map_unordered(_square, [(k,) for k in range(7)], in_flight=3)) == [k * k for k in range(7)]
    with open_pool(None, workers=1) as pool:  # in this process, in order
        assert pool.executor is None
        assert list(pool.map_unordered(_square, [(3,), (4,)])) == [9, 16]
    with pytest.raises(SchedulerError, match="--workers must be >= 1, got 0"):
        with open_pool("processes", workers=0):
            pass


def test_an_address_refuses_workers():
    pytest.importorskip("distributed")
    with pytest.raises(SchedulerError, match="--workers 3 does not apply"):
        with open_pool("tcp://127.0.0.1:8786", workers=3):
            pass


def test_dask_missing_names_the_dist_extra(monkeypatch):
    real_import = builtins.__import__

    def no_dask(name, *args, **kwargs):
        if name == "distributed" or name.startswith("distributed."):
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_dask)
    with pytest.raises(SchedulerError, match=r"--scheduler 'local' needs Dask.*angvel\[dist\].*'dist' extra"):
        with open_pool("local"):
            pass


def test_cli_rejects_a_bad_scheduler_before_writing(tmp_path, capsys):
    out = tmp_path / "d.h5"
    assert main(["dataset", "--n-bursts", "8", "--seed", "1", "--out", str(out), "--scheduler", "bogus", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "--scheduler 'bogus' is not one of" in err and "Traceback" not in err
    assert not out.exists()


def _arrays(path):
    out = {}
    with h5py.File(path, "r") as h5:
        h5.visititems(lambda name, obj: out.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset) else None)
        out["attrs"] = dict(h5.attrs)
    return out


@pytest.mark.slow
def test_a_dataset_is_the_same_on_processes_and_on_a_local_cluster(tmp_path):
    pytest.importorskip("distributed")
    a, b = tmp_path / "processes.h5", tmp_path / "local.h5"
    build_dataset(TINY, a, workers=2, scheduler="processes")
    build_dataset(TINY, b, workers=2, scheduler="local")
    x, y = _arrays(a), _arrays(b)
    assert x.keys() == y.keys() and len([k for k in x if k.endswith("/features")]) == TINY.n_chunks
    for k in x:
        if k == "attrs":
            assert x[k] == y[k]
        else:
            np.testing.assert_array_equal(x[k], y[k], err_msg=k)
    assert x["chunks/00000/features"].shape[0] > 0
