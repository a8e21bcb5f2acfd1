"""The lab window's statistics panel shows the flow's Ω over its window: calibrated with the
run's model's card, with its interval and the χ² verdict (pytest-qt, offscreen)."""

from __future__ import annotations

import os
from types import SimpleNamespace

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

import numpy as np
import pytest

pytest.importorskip("PySide6")
pytest.importorskip("pyqtgraph")

from angvel.gui.panels.stats import StatsPanel, flow_text  # noqa: E402
from angvel.instrument.regress.aggregate import FlowAggregate  # noqa: E402


def results(omega, sigma, flags=0, fs=100_000.0):
    return tuple(SimpleNamespace(has_omega=True, flags=flags, omega=float(o), omega_std=float(s),
                                 burst=SimpleNamespace(start=int(k * fs / 20)))
                 for k, (o, s) in enumerate(zip(omega, sigma)))


def test_the_flow_row_is_the_calibrated_mean_of_the_window(qtbot):
    panel = StatsPanel()
    qtbot.addWidget(panel)
    panel.reset(100_000.0, model="default")
    panel.count.setValue(1000)
    assert panel.calibration is not None
    rng = np.random.default_rng(0)
    # the estimates a flow at 400 rad/s gives through the card's response (its bias), ±10 %
    x = rng.normal(panel.calibration.expected(400.0), 40.0, 300)
    panel.add_results(results(x, np.full(300, 40.0)))
    panel.add_results(results([5000.0], [1.0], flags=4))  # a flagged estimate stays out
    assert panel.render()
    f = panel.window_flow()
    agg = FlowAggregate()
    agg.extend(x, np.full(300, 40.0))
    want = agg.result(panel.calibration)
    assert f.n == 300 and f.omega == pytest.approx(want.omega) and f.calibrated
    assert abs(f.omega - 400.0) < 3 * 40.0 / np.sqrt(300)  # the calibrated mean, within 3 standard errors
    assert panel.flow.text() == flow_text(f) and "calibrated" in panel.flow.text()
    # the window: the last 50 estimates only
    panel.count.setValue(50)
    assert panel.window_flow().n == 50


def test_without_a_model_the_flow_row_says_not_calibrated(qtbot):
    panel = StatsPanel()
    qtbot.addWidget(panel)
    panel.reset(100_000.0, model="none")
    panel.add_results(results([400.0, 410.0, 390.0], [40.0, 40.0, 40.0]))
    panel.render()
    assert "not calibrated" in panel.flow.text()
    assert flow_text(None) == "—"
