"""The live-rate sweep (instrument/acquire/livesweep.py) and ``angvel tradeoff --live``: the
bisection finds the highest sustained rate, a real short sweep runs the whole live path through
the serial driver on a simulated DAQ in a child process, and the trade-off table puts the rate on
the row a live run uses and null on the others."""

from __future__ import annotations

import pytest

from angvel.instrument.acquire.livesweep import BISECTIONS, LiveTrial, bisect_sustained, sweep_live_rate
from angvel.instrument.errors import ParameterError

pytestmark = pytest.mark.usefixtures("no_leaked_threads_or_processes")


def fake_trial(rate: float, limit: float) -> LiveTrial:
    ok = rate <= limit
    return LiveTrial(rate, rate if ok else 0.8 * limit, rate / 5000.0, 0 if ok else 7, 0, 0, 0.01, 0.05, ok)


@pytest.mark.parametrize("limit, expect", [(700e3, 700e3), (1.0e6, 1.0e6), (4.9e6, 4.8e6), (150e3, None)])
def test_the_sweep_climbs_then_bisects_to_the_highest_sustained_rate(limit, expect):
    tried = []

    def run(rate):
        tried.append(rate)
        return fake_trial(rate, limit)

    rates = (200e3, 400e3, 600e3, 800e3, 1.2e6, 1.6e6, 2.4e6, 3.2e6, 4.8e6)
    best = bisect_sustained(run, rates)
    if expect is None:
        assert best is None and tried == [200e3]
        return
    assert best is not None and best.sustained
    ok = [r for r in tried if r <= limit]
    assert best.target_hz == max(ok)
    if limit < rates[-1]:
        # two bisections between the last sustained and the first failed rate
        assert len(tried) == rates.index(min(r for r in rates if r > limit)) + 1 + BISECTIONS
        assert abs(best.target_hz - expect) <= 0.25 * (min(r for r in rates if r > limit) - max(r for r in rates if r <= limit))
    else:
        assert tried == list(rates)


def test_a_short_real_sweep_runs_the_live_path(pool):
    """Two 1-s trials at 100 and 150 kS/s on the paper scene: whatever this machine sustains,
    each trial reports what it reached and the best is a sustained one."""
    from angvel.instrument.acquire.commands import free_running_daq

    seen = []
    with free_running_daq("paper") as make_driver:
        best, trials = sweep_live_rate("paper", "default", "fast", pool, make_driver, trial_s=1.0,
                                       rates=(100e3, 150e3), on_trial=seen.append)
    assert trials == seen and 1 <= len(trials) <= 2 + BISECTIONS
    for t in trials:
        assert t.achieved_hz > 0 and t.skipped >= 0 and t.lost >= 0
        assert t.sustained == (t.skipped == 0 and t.lost == 0 and t.overruns == 0)
    if best is not None:
        assert best.sustained and best in trials


@pytest.mark.parametrize("kw", [dict(trial_s=0.0), dict(rates=()), dict(rates=(100e3, -1.0))])
def test_bad_sweep_arguments_are_refused(pool, kw):
    with pytest.raises(ParameterError):
        sweep_live_rate("paper", "default", "fast", pool, lambda: None, **kw)


def test_tradeoff_live_puts_the_rate_on_the_row_a_live_run_uses():
    from angvel.instrument.regress import tradeoff as tr

    class Pair:  # what live_rates reads of a valid pair
        def __init__(self, name, preset):
            self.model = type("M", (), {"name": name})()
            self.preset, self.spec = preset, name

    def row(model, preset, n_rep, members):
        return tr.TradeoffRow(preset, model, n_rep, members, 100.0, 0.1, 0.05, 0.7, 1.0, 0.1)

    rows = [row("default", "fast", 1, 1), row("default", "fast", 3, 1), row("paper-mlp", "balanced", 1, 1)]
    rates = {("default", "fast"): 1.3e6, ("paper-mlp", "balanced"): None}

    def sweep(model, preset):
        return rates[(model, preset)], 200e3

    notes: list[str] = []
    plan = tr.TradeoffPlan(models=("default", "paper-mlp"), live=True)
    out = tr.live_rates(plan, [Pair("default", "fast"), Pair("paper-mlp", "balanced")], rows, notes, lambda s: None,
                        sweep)
    js = [r.to_json() for r in out]
    assert all(list(j) == [*tr.ROW_KEYS, tr.LIVE_KEY] for j in js)
    # fast's own n_reparam is 1: that row gets the rate, the n_reparam 3 row null
    assert [j[tr.LIVE_KEY] for j in js] == [1.3e6, None, None]
    assert any("paper-mlp/balanced: no live rate sustained" in n for n in notes)
    assert tr.LIVE_KEY not in rows[0].to_json()  # without --live the table is as before
    assert "live kS/s" in tr.format_table(out) and "live kS/s" not in tr.format_table(rows)


def test_a_live_trade_off_without_a_sweep_is_refused(tmp_path):
    from angvel.instrument.regress.tradeoff import TradeoffPlan, run_tradeoff

    with pytest.raises(ParameterError, match="live sweep"):
        run_tradeoff(TradeoffPlan(live=True), tmp_path)


def test_a_bad_live_trial_length_is_refused():
    from angvel.instrument.regress.tradeoff import TradeoffPlan

    with pytest.raises(ParameterError, match="live-trial-seconds"):
        TradeoffPlan(live=True, live_trial_s=0.0)
