"""The elided label of the lab window's panels, and the device panel and burst title built on
it (offscreen): text is wrapped or ends in "…", never cut off unseen, and its height never
depends on the text."""

from __future__ import annotations

import os

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

import pytest

pytest.importorskip("PySide6")

from angvel.gui.devices import CONNECTED, FAILED, DeviceInfo  # noqa: E402
from angvel.gui.panels.devices import DevicePanel  # noqa: E402
from angvel.gui.panels.elided import NBSP, ElidedLabel  # noqa: E402
from angvel.instrument.errors import ParameterError  # noqa: E402

LONG = "DLP LightCrafter 4500 (DLPC350) at USB VID 0x0451 PID 0x6401, firmware angvel simulated DLPC350"


def test_short_text_is_shown_whole_without_a_tooltip(qtbot):
    label = ElidedLabel("SIM-DAQ-1", lines=2, wrap=True)
    qtbot.addWidget(label)
    label.resize(400, label.sizeHint().height())
    assert label.shown_lines() == ["SIM-DAQ-1"] and not label.is_elided() and label.toolTip() == ""


def test_long_text_wraps_then_ends_in_an_ellipsis_with_the_whole_text_as_tooltip(qtbot):
    label = ElidedLabel(LONG, lines=2, wrap=True)
    qtbot.addWidget(label)
    height = label.sizeHint().height()
    label.resize(label.fontMetrics().horizontalAdvance(LONG) // 3, height)
    lines = label.shown_lines()
    assert len(lines) == 2 and lines[-1].endswith("…") and label.is_elided()
    assert LONG.startswith(lines[0])  # wrapped at a space, the first line whole
    assert label.toolTip() == LONG
    label.resize(label.fontMetrics().horizontalAdvance(LONG) + 10, height)  # wide enough
    assert label.shown_lines() == [LONG] and label.toolTip() == ""
    label.setText("x")
    assert label.sizeHint().height() == height  # the height never follows the text


def test_non_breaking_spaces_keep_a_value_on_one_line(qtbot):
    label = ElidedLabel(f"K{NBSP}={NBSP}8, Ω{NBSP}={NBSP}801{NBSP}±{NBSP}25", lines=3, wrap=True)
    qtbot.addWidget(label)
    label.resize(label.fontMetrics().horizontalAdvance("Ω = 801 ± 25") + 2, label.sizeHint().height())
    assert label.shown_lines() == ["K = 8,", "Ω = 801 ± 25"]
    assert label.text() == "K = 8, Ω = 801 ± 25"


def test_an_own_tooltip_is_shown_always(qtbot):
    label = ElidedLabel("short")
    qtbot.addWidget(label)
    label.resize(300, label.sizeHint().height())
    label.set_tooltip("short\nfirmware: 1.0")
    assert label.toolTip() == "short\nfirmware: 1.0"


def test_a_note_sits_right_under_the_text_and_needs_its_room(qtbot):
    label = ElidedLabel("SIM-DAQ-1", lines=3, wrap=True, note=True)
    qtbot.addWidget(label)
    plain = ElidedLabel("SIM-DAQ-1", lines=3, wrap=True)
    assert label.sizeHint().height() > plain.sizeHint().height()  # the note's line is reserved
    label.resize(400, label.sizeHint().height())
    label.set_note("100.0 kS/s of 100; lost 0")
    assert label.shown_lines() == ["SIM-DAQ-1", "100.0 kS/s of 100; lost 0"] and label.toolTip() == ""
    with pytest.raises(ParameterError, match="note=True"):
        plain.set_note("x")


def test_device_panel_shows_error_and_diagnostics_only_when_there_are_some(qtbot):
    panel = DevicePanel()
    qtbot.addWidget(panel)
    panel.resize(560, panel.sizeHint().height())
    panel.show()
    diag = (("display mode", "pattern"), ("hardware status", "healthy"))
    panel.set_info(DeviceInfo("DMD", CONNECTED, LONG, "", "912×1140 mirrors; playing", diag))
    row = panel.rows["DMD"]
    assert row.error.isHidden()
    assert row.identity.toolTip() == f"{LONG}\n912×1140 mirrors; playing\ndisplay mode: pattern\nhardware status: healthy"
    panel.set_info(DeviceInfo("DMD", FAILED, LONG, "DmdDisconnectedError: the device is gone"))
    assert not row.error.isHidden() and row.error.text() == "DmdDisconnectedError: the device is gone"
    assert panel.error_of("DMD").startswith("DmdDisconnectedError")
