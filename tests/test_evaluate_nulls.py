"""The Fig. 5 report holds no NaN: a metric that does not exist (no bin up to 800 rad/s with two
bursts, no line below 500 rad/s, a bin with fewer than two bursts) is JSON ``null`` with a
reason, and the terminal tables say it in words."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from angvel.instrument.regress.evaluate import (
    fig5_metrics,
    format_average,
    format_comparison,
    format_table,
    write_comparison,
    write_report,
)


def no_nan(text: str) -> object:
    """Parse JSON, refusing NaN and ±Infinity."""
    def refuse(token: str) -> object:
        raise AssertionError(f"{token} in the JSON")

    return json.loads(text, parse_constant=refuse)


def walk(value: object):
    """Every scalar of a nested dict/list."""
    if isinstance(value, dict):
        for v in value.values():
            yield from walk(v)
    elif isinstance(value, list):
        for v in value:
            yield from walk(v)
    else:
        yield value


def report_of(m: dict) -> dict:
    return {"model": "m", "model_sha256": "0" * 64, **m, "fit_acceptance": 1.0, "flagged_fraction": 1.0,
            "trusted": {**m, "fraction_of_transits": 0.0},
            "single_parameterization": {**{k: v for k, v in m.items() if k != "bins"},
                                        "trusted": {**{k: v for k, v in m.items() if k != "bins"},
                                                    "fraction_of_transits": 0.0}}}


EMPTY = np.empty(0)
FAST_ONLY = np.linspace(820.0, 1030.0, 50)  # every estimate above 800 rad/s


@pytest.mark.parametrize(
    "pred,true,avg_words,line_words",
    [
        (EMPTY, EMPTY, "no bin with its centre at or below 800 rad/s", "0 bins below 500 rad/s"),
        (FAST_ONLY, FAST_ONLY, "no bin with its centre at or below 800 rad/s", "0 bins below 500 rad/s"),
    ],
    ids=["every-estimate-flagged", "only-above-800"],
)
def test_empty_bins_give_null_with_a_reason_never_nan(tmp_path, pred, true, avg_words, line_words):
    m = fig5_metrics(pred, np.full_like(pred, 10.0), true)
    assert m["average_relative_uncertainty_50_800"] is None and avg_words in m["average_relative_uncertainty_reason"]
    assert m["linear_fit_below_500"] is None and line_words in m["limit_of_linearity_reason"]
    assert m["limit_of_linearity_rad_s"] is None
    assert not [v for v in walk(m) if isinstance(v, float) and not math.isfinite(v)]
    sparse = [b for b in m["bins"] if "mean" not in b]
    assert sparse and all(b["count"] < 2 and "2 needed" in b["reason"] for b in sparse)
    report = report_of(m)
    rj, _ = write_report(report, tmp_path / "one")
    stored = no_nan(rj.read_text())
    assert stored["average_relative_uncertainty_50_800"] is None
    assert avg_words in stored["average_relative_uncertainty_reason"]
    assert stored["trusted"]["average_relative_uncertainty_50_800"] is None
    assert stored["linear_fit_below_500"] is None
    cj, _ = write_comparison([report, report], tmp_path / "two")
    no_nan(cj.read_text())
    for text in (format_table(report), format_comparison([report])):
        assert "nan" not in text.lower() and "None" not in text
    assert f"average relative uncertainty (50–800 rad/s): none, {m['average_relative_uncertainty_reason']};" in format_table(report)


def test_a_full_report_keeps_its_numbers():
    true = np.linspace(50.0, 1037.0, 2000)
    m = fig5_metrics(true * 1.01, np.full_like(true, 10.0), true)
    assert m["average_relative_uncertainty_reason"] is None and m["average_relative_uncertainty_50_800"] > 0
    assert m["linear_fit_below_500"]["slope"] == pytest.approx(1.01, rel=1e-3)
    assert all("reason" not in b for b in m["bins"])
    assert format_average(m) == f"{100 * m['average_relative_uncertainty_50_800']:.1f} %"
    no_nan(json.dumps(m))
