"""Training sets, training, ONNX export and the runtime (paper Sec. 4.2)."""

from __future__ import annotations

import json
import re
import shutil

import h5py
import numpy as np
import pytest

from angvel.instrument.errors import ParameterError
from angvel.instrument.regress.card import make_card, write_card
from angvel.instrument.regress.dataset import DatasetSpec, build_dataset, load_dataset
from angvel.instrument.regress.errors import DatasetError, ModelError, ModelMismatchError
from angvel.instrument.regress.runtime import OmegaModel
from angvel.instrument.signal.features import FeatureSchema

SPEC = DatasetSpec("paper", 48, seed=5, chunk_size=12, preset="fast", n_reparam=2)


@pytest.fixture(scope="module")
def small_set(tmp_path_factory):
    path = tmp_path_factory.mktemp("ds") / "train.h5"
    build_dataset(SPEC, path, workers=1)
    return path


def _contents(path):
    out = {}
    with h5py.File(path, "r") as h5:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                out[name] = obj[()]
        h5.visititems(visit)
        out["attrs"] = dict(h5.attrs)
    return out


def _same(a, b):
    assert a.keys() == b.keys()
    for k in a:
        if k == "attrs":
            assert a[k] == b[k]
        else:
            np.testing.assert_array_equal(a[k], b[k])


def test_dataset_does_not_depend_on_worker_count(small_set, tmp_path):
    two = tmp_path / "two.h5"
    build_dataset(SPEC, two, workers=2)
    _same(_contents(small_set), _contents(two))
    ts = load_dataset(two)
    assert ts.n_transits == 48 and ts.features.shape[1] == 29
    assert ts.acceptance >= 0.8
    assert set(np.unique(ts.reparam)) <= {0, 1}


def test_a_set_stores_each_transits_simulated_conditions(small_set, tmp_path):
    """The truth table's conditions travel with a set (the radius probe is fitted on them) and
    survive cutting and combining; a set made before they were stored loads without them."""
    from angvel.instrument.regress.dataset import combine_training_sets, first_parameterizations
    from angvel.instrument.sim.stream import CONDITION_COLUMNS

    ts = load_dataset(small_set)
    assert set(ts.conditions) == set(CONDITION_COLUMNS)
    assert all(v.shape == (ts.features.shape[0],) for v in ts.conditions.values())
    np.testing.assert_array_equal(ts.conditions["particle_radius"], 20.0)  # the paper scene varies nothing
    np.testing.assert_array_equal(ts.conditions["noise_std"], 2.0)
    cut = first_parameterizations(ts, 1)
    assert cut.conditions["waist"].shape == (cut.features.shape[0],)
    lab = tmp_path / "lab.h5"
    build_dataset(DatasetSpec("paper-lab", 12, seed=7, chunk_size=12, preset="fast", n_reparam=1, schema_version=4), lab,
                  workers=1)
    lt = load_dataset(lab)
    r = lt.conditions["particle_radius"]
    assert np.unique(r).size == np.unique(lt.burst).size and np.all((r > 15.0) & (r < 25.0))  # one tracer each
    old = tmp_path / "old.h5"
    shutil.copy(small_set, old)
    with h5py.File(old, "a") as h5:  # as a set made before the conditions were stored
        for g in h5["chunks"].values():
            del g["conditions"]
    assert load_dataset(old).conditions is None
    from dataclasses import replace

    other = load_dataset(old)
    assert combine_training_sets([ts, replace(other, spec={**other.spec, "seed": 99})]).conditions is None


def test_dataset_resumes_after_an_interruption(small_set, tmp_path):
    part = tmp_path / "part.h5"
    shutil.copy(small_set, part)
    with h5py.File(part, "a") as h5:  # as if the run died after two chunks
        del h5["chunks/00002"]
        h5["chunks/00003"].attrs["complete"] = False
    with pytest.raises(DatasetError, match="incomplete"):
        load_dataset(part)
    build_dataset(SPEC, part, workers=1)
    _same(_contents(small_set), _contents(part))


def test_dataset_on_a_dask_local_cluster(small_set, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            out = tmp_path / "dask.h5"
            build_dataset(SPEC, out, scheduler=client)
    _same(_contents(small_set), _contents(out))


def test_dataset_refuses_a_file_of_another_spec(small_set, tmp_path):
    other = tmp_path / "o.h5"
    shutil.copy(small_set, other)
    with pytest.raises(DatasetError, match="another specification"):
        build_dataset(DatasetSpec("paper", 48, seed=6, chunk_size=12, preset="fast", n_reparam=2), other, workers=1)


def test_bad_training_sets(tmp_path):
    with pytest.raises(DatasetError, match="does not exist"):
        load_dataset(tmp_path / "nope.h5")
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5")
    with pytest.raises(DatasetError, match="not a readable HDF5"):
        load_dataset(junk)
    empty = tmp_path / "empty.h5"
    with h5py.File(empty, "w"):
        pass
    with pytest.raises(DatasetError, match="no angvel dataset"):
        load_dataset(empty)
    with pytest.raises(DatasetError, match="n_bursts"):
        DatasetSpec("paper", 0, 1)


@pytest.mark.parametrize("arch", ["paper", "default"])
def test_tiny_training_run_exports_and_matches_torch(small_set, tmp_path, arch):
    pytest.importorskip("torch")
    import onnx

    from angvel.instrument.regress.train import train_model

    ts = load_dataset(small_set)
    res = train_model(ts, arch, seed=1, max_epochs=3, patience=2, members=2, hidden=16)
    if arch == "paper":
        assert res.card["trainable_weights"] == 6210
    path = tmp_path / f"{arch}.onnx"
    onnx.save(res.onnx_model, path)
    card = make_card(arch, ts, res.card, "test", str(small_set))
    write_card(card, path)
    i_snr = card["feature_names"].index("peak_snr")
    assert card["feature_support"]["peak_snr"] == [ts.features[:, i_snr].min(), ts.features[:, i_snr].max()]
    assert "uncertain_by_snr" not in res.card  # ~10 validation bursts: too few for two bins of 10
    model = OmegaModel(path)
    om, sd, r = model.predict_rows(ts.features)
    t_om, t_sd, t_r = res.torch_predict(ts.features)
    np.testing.assert_allclose(om, t_om, rtol=1e-5, atol=1e-5 * np.abs(t_om).max())
    np.testing.assert_allclose(r, t_r, rtol=1e-5, atol=1e-5 * np.abs(t_r).max())
    if arch == "default":
        np.testing.assert_allclose(sd, t_sd, rtol=1e-4, atol=1e-5 * np.abs(t_sd).max())
    assert np.all(sd >= 0)
    est = model.estimate([ts.features[:3], ts.features[3:4]], n_samples=[100, 100])
    assert len(est) == 2 and all(np.isfinite(e.omega) and e.omega_std >= 0 for e in est)
    if arch == "default":
        # the trust limit: ~10 % of validation bursts lie above it, and those estimates are flagged
        from angvel.instrument.regress.evaluate import evaluate_model
        from angvel.instrument.regress.runtime import FLAG_AMBIGUOUS

        limit = res.card["trust_relative_sigma"]
        assert limit > 0 and res.card["trust_quantile"] == 0.9
        ids = np.unique(ts.burst)
        est = model.estimate([ts.features[ts.burst == i] for i in ids])
        above = [e.omega_std > limit * e.omega for e in est]
        assert any(above) and [FLAG_AMBIGUOUS in e.flags for e in est] == above
        report = evaluate_model(model, ts)
        t = report["trusted"]
        assert report["flag_counts"][FLAG_AMBIGUOUS] == sum(above)
        assert t["fraction_of_transits"] == pytest.approx(sum(not e.flags for e in est) / ts.n_transits)
        assert sum(b["count"] for b in t["bins"]) <= sum(b["count"] for b in report["bins"])


def test_model_refusals(small_set, tmp_path):
    pytest.importorskip("torch")
    import onnx

    from angvel.instrument.regress.train import train_model

    ts = load_dataset(small_set)
    res = train_model(ts, "paper", seed=1, max_epochs=1, patience=1)
    path = tmp_path / "m.onnx"
    onnx.save(res.onnx_model, path)
    write_card(make_card("m", ts, res.card, "test", str(small_set)), path)
    model = OmegaModel(path)
    model.check_compatible(ts.schema, ts.scene_hash, "paper")
    with pytest.raises(ModelMismatchError, match="scene"):
        model.check_compatible(ts.schema, "0" * 64, "other")
    with pytest.raises(ModelMismatchError, match="schema"):
        model.check_compatible(FeatureSchema(3).id, ts.scene_hash, "paper")
    with pytest.raises(ParameterError, match="NaN"):
        bad = ts.features[:2].copy()
        bad[1, 4] = np.nan
        model.predict_rows(bad)
    # a truncated model file and a missing card
    trunc = tmp_path / "t.onnx"
    trunc.write_bytes(path.read_bytes()[:200])
    shutil.copy(path.with_suffix(".json"), trunc.with_suffix(".json"))
    with pytest.raises(ModelError, match="corrupt or truncated"):
        OmegaModel(trunc)
    lone = tmp_path / "lone.onnx"
    shutil.copy(path, lone)
    with pytest.raises(ModelError, match="card"):
        OmegaModel(lone)
    with pytest.raises(ModelError, match="does not exist"):
        OmegaModel(tmp_path / "missing.onnx")


def test_the_cosine_schedule_ends_on_its_smallest_step_and_the_card_says_so(small_set):
    pytest.importorskip("torch")
    from angvel.instrument.regress.train import LR_END, LR_START, train_model

    ts = load_dataset(small_set)
    res = train_model(ts, "default", seed=1, max_epochs=4, patience=10, members=1, hidden=16, lr_schedule="cosine")
    lrs = [h["lr"] for h in res.history]
    assert len(lrs) == 4 and lrs[0] == pytest.approx(LR_START)
    assert all(a > b for a, b in zip(lrs, lrs[1:]))  # falls every epoch, whatever validation does
    assert res.history[-1]["lr"] == pytest.approx(LR_END, rel=1e-6)
    assert res.card["lr_schedule"] == "cosine"
    with pytest.raises(DatasetError, match="'linear'"):
        train_model(ts, "default", max_epochs=1, lr_schedule="linear")


def test_training_writes_the_rate_of_uncertain_estimates_by_peak_snr(tmp_path):
    """The run check's table (instrument/regress/runcheck.py): per bin of ln(peak SNR), equally
    filled by the validation bursts, the rate above the trust limit; over all bins it is the
    overall 1 − trust_quantile."""
    pytest.importorskip("torch")
    from dataclasses import replace as dc_replace

    from angvel.instrument.regress.train import train_model

    path = tmp_path / "v4.h5"
    build_dataset(dc_replace(SPEC, n_bursts=240, chunk_size=60, n_reparam=1, schema_version=4), path, workers=1)
    res = train_model(load_dataset(path), "default", seed=1, max_epochs=2, patience=2, members=1, hidden=16)
    t = res.card["uncertain_by_snr"]
    n = np.array(t["n"])
    assert 2 <= n.size <= 10 and len(t["inner_edges"]) == n.size - 1 and n.min() >= 10
    assert np.all(np.diff(t["inner_edges"]) > 0)
    k = np.array(t["rate"]) * (n + 1) - 0.5  # back to counts
    np.testing.assert_allclose(k, np.round(k), atol=1e-9)
    assert k.sum() / n.sum() == pytest.approx(1 - res.card["trust_quantile"], abs=1.5 / n.sum())


def test_training_refuses_an_empty_set(small_set):
    pytest.importorskip("torch")
    from angvel.instrument.regress.train import train_model

    ts = load_dataset(small_set)
    ts.features = ts.features[:3]
    with pytest.raises(DatasetError, match="at least 10"):
        train_model(ts, "paper")


def test_training_sets_of_different_seeds_combine(small_set, tmp_path):
    from dataclasses import replace as dc_replace

    from angvel.instrument.regress.dataset import combine_training_sets

    other = tmp_path / "seed6.h5"
    build_dataset(dc_replace(SPEC, n_bursts=24, seed=6), other, workers=1)
    a, b = load_dataset(small_set), load_dataset(other)
    both = combine_training_sets([a, b], ["train.h5", "seed6.h5"])
    assert both.features.shape[0] == a.features.shape[0] + b.features.shape[0]
    assert both.n_transits == 72 and both.spec["n_bursts"] == 72 and both.spec["seeds"] == [5, 6]
    # bursts stay distinct: no burst id of the second set collides with one of the first
    assert not set(both.burst[a.features.shape[0]:]) & set(a.burst)
    assert both.spec["preset"] == "fast" and both.schema == a.schema
    with pytest.raises(DatasetError, match="share a seed"):
        combine_training_sets([a, a])
    with pytest.raises(DatasetError, match=r"training set 'x.h5' has fitter preset 'balanced', 'train.h5' has 'fast'"):
        combine_training_sets([a, dc_replace(b, spec={**b.spec, "preset": "balanced"})], ["train.h5", "x.h5"])


def test_sets_of_different_parameterizations_combine_once_cut(small_set, tmp_path):
    """A set cut to its first parameterizations (tests/test_tradeoff.py: the cut is what a set
    made with fewer holds) combines with a set made with that many."""
    from dataclasses import replace as dc_replace

    from angvel.instrument.regress.dataset import combine_training_sets, first_parameterizations

    two = load_dataset(small_set)
    assert two.reparam.max() == 1  # the fixture has 2 per burst
    other = tmp_path / "r1_seed7.h5"
    build_dataset(dc_replace(SPEC, n_reparam=1, seed=7), other, workers=1)
    one = load_dataset(other)
    with pytest.raises(DatasetError, match="parameterizations per burst"):
        combine_training_sets([two, one], ["train.h5", "r1_seed7.h5"])
    cut = first_parameterizations(two, 1)
    assert cut.spec["n_reparam"] == 1 and set(cut.reparam) == {0} and cut.n_transits == two.n_transits
    both = combine_training_sets([cut, one], ["train.h5", "r1_seed7.h5"])
    assert both.spec["n_reparam"] == 1 and both.spec["seeds"] == [5, 7]
    assert both.features.shape[0] == cut.features.shape[0] + one.features.shape[0]
    assert first_parameterizations(two, 2) is two  # asking for as many as there are changes nothing
    for bad in (0, -1, 1.5, True):
        with pytest.raises(DatasetError, match=re.escape(repr(bad))):
            first_parameterizations(two, bad)


def test_evaluate_compares_models_on_the_same_heldout_transits(small_set, tmp_path, capsys):
    pytest.importorskip("torch")
    import onnx

    from angvel.instrument.cli import main as angvel
    from angvel.instrument.regress.train import train_model

    ts = load_dataset(small_set)
    paths = []
    for arch in ("paper", "default"):
        res = train_model(ts, arch, seed=2, max_epochs=2, patience=1, members=2, hidden=16)
        path = tmp_path / f"tiny-{arch}.onnx"
        onnx.save(res.onnx_model, path)
        write_card(make_card(f"tiny-{arch}", ts, res.card, "test", str(small_set)), path)
        paths.append(str(path))
    out = tmp_path / "eval"
    assert angvel(["evaluate", "--model", paths[0], "--model", paths[1], "--n-bursts", "24", "--seed", "77",
                   "--workers", "1", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "tiny-paper" in printed and "tiny-default" in printed and "unflagged" in printed
    comparison = json.loads((out / "comparison.json").read_text())
    assert [r["model"] for r in comparison] == ["tiny-paper", "tiny-default"]
    assert {r["heldout"]["file"] for r in comparison} == {"heldout_seed77_v1_fast_r2.h5"}  # one set, both models
    assert (out / "fig5-comparison.png").exists() and (out / "tiny-default" / "report.json").exists()
    # a training seed is refused, naming the model
    assert angvel(["evaluate", "--model", paths[1], "--seed", "5", "--out", str(out)]) == 2
    assert "is a seed model 'tiny-default' was trained on" in capsys.readouterr().err


def test_the_fig5_spread_of_a_perfect_estimator_is_the_bins_own_width():
    """Fig. 5's per-bin spread is the std of the predictions in a bin of true Ω: a perfect
    estimator shows the spread of the true Ω across the 39.5 rad/s bin (39.5/√12 / centre), and
    its error spread is 0; an estimator off by a constant 5 % per burst adds it in quadrature."""
    from angvel.instrument.regress.evaluate import fig5_metrics

    true = np.random.default_rng(3).uniform(50.0, 1037.5, 20000)
    m = fig5_metrics(true, np.full_like(true, 10.0), true)
    assert m["average_relative_error_spread_50_800"] == 0.0
    centres = 50.0 + 39.5 * (np.arange(25) + 0.5)
    width = np.mean(39.5 / np.sqrt(12) / centres[centres <= 800])
    assert m["average_relative_bin_width_50_800"] == pytest.approx(width, rel=0.03)
    assert m["average_relative_uncertainty_50_800"] == pytest.approx(m["average_relative_bin_width_50_800"])
    noisy = true * (1 + 0.05 * np.random.default_rng(4).standard_normal(true.size))
    n = fig5_metrics(noisy, np.full_like(true, 10.0), true)
    assert n["average_relative_error_spread_50_800"] == pytest.approx(0.05, rel=0.05)
    assert n["average_relative_uncertainty_50_800"] > n["average_relative_error_spread_50_800"]


def test_no_limit_of_linearity_is_said_in_words_and_stays_null_in_json(tmp_path):
    from angvel.instrument.regress.evaluate import fig5_metrics, format_comparison, format_table, write_report

    true = np.linspace(50.0, 1037.0, 2000)
    sd = np.full_like(true, 10.0)
    assert fig5_metrics(true, sd, true)["limit_of_linearity_reason"] is None
    off = true.copy()
    off[true < 89.5] *= 5.0  # the first bin is far off the line: linear nowhere
    cases = {
        "not linear anywhere in 50–1037.5 rad/s": (off, sd, true),
        "the first bin (50–89.5 rad/s) holds 0 bursts": (true[true > 95], sd[true > 95], true[true > 95]),
        "1 bin below 500 rad/s with 2 bursts or more, 2 needed": (true[true > 460], sd[true > 460], true[true > 460]),
    }
    for words, (p, s, t) in cases.items():
        m = fig5_metrics(p, s, t)
        assert m["limit_of_linearity_rad_s"] is None and words in m["limit_of_linearity_reason"]
        report = {"model": "m", **m, "fit_acceptance": 1.0, "flagged_fraction": 0.0,
                  "trusted": {**m, "fraction_of_transits": 1.0}}
        text = format_table(report)
        assert "None" not in text and f"limit of linearity: none, {m['limit_of_linearity_reason']};" in text
        assert "None" not in format_comparison([report])
        rj, _ = write_report(report, tmp_path / words[:8])
        stored = json.loads(rj.read_text())
        assert stored["limit_of_linearity_rad_s"] is None and words in stored["limit_of_linearity_reason"]
