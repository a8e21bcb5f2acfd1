"""The device panel: SLM, DMD and DAQ, each with connect / disconnect buttons, its identity,
its state and its last error, elided where the panel is too narrow (the tooltip has it all).
The panel only shows :class:`~angvel.gui.devices.DeviceInfo`
snapshots and emits requests; the device calls run in the device thread and the engine process.
"""

from __future__ import annotations

from dataclasses import dataclass

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import QGridLayout, QLabel, QPushButton, QVBoxLayout, QWidget

from angvel.gui.devices import ABSENT, CONNECTED, CONNECTING, FAILED, RUNNING, DeviceInfo
from angvel.gui.panels.elided import ElidedLabel

_STATE_COLOUR = {CONNECTED: "#1a7f37", RUNNING: "#1a7f37", "starting": "#9a6700", CONNECTING: "#9a6700",
                 "stopping": "#9a6700", FAILED: "#cf222e", ABSENT: "#6e7781"}


@dataclass(frozen=True)
class DeviceRow:
    """The widgets of one device's row."""

    state: QLabel
    identity: ElidedLabel  #: the identity, with the detail line as its note
    error: ElidedLabel  #: hidden while there is no error
    connect: QPushButton
    disconnect: QPushButton


class DevicePanel(QWidget):
    """One row per device: its name above its state; identity (three lines), detail (one line)
    and the last error (two lines, only when there is one) in one column; connect, disconnect.

    Nothing is cut off unseen: text that does not fit ends in "…", and the row's tooltip shows
    the whole identity, detail and error, with the driver's diagnostics."""

    connectRequested = Signal(str)
    disconnectRequested = Signal(str)

    def __init__(self, names: tuple[str, ...] = ("SLM", "DMD", "DAQ"), parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.infos: dict[str, DeviceInfo] = {}
        self.rows: dict[str, DeviceRow] = {}
        grid = QGridLayout(self)
        grid.setContentsMargins(4, 4, 4, 4)
        grid.setVerticalSpacing(6)
        for col, heading in enumerate(("device", "identity / last error")):
            grid.addWidget(QLabel(f"<b>{heading}</b>"), 0, col)
        top = Qt.AlignmentFlag.AlignTop
        for i, name in enumerate(names, start=1):
            state = QLabel("—")
            ident = ElidedLabel(lines=3, wrap=True, note=True)  # the note: the detail line
            err = ElidedLabel(lines=2, wrap=True, small=True, colour="#cf222e")
            err.setVisible(False)
            cell = QVBoxLayout()
            cell.setSpacing(0)
            for w in (ident, err):
                cell.addWidget(w)
            con = QPushButton("Connect")
            dis = QPushButton("Disconnect")
            con.clicked.connect(lambda _=False, n=name: self.connectRequested.emit(n))
            dis.clicked.connect(lambda _=False, n=name: self.disconnectRequested.emit(n))
            head = QVBoxLayout()
            head.setSpacing(0)
            head.addWidget(QLabel(f"<b>{name}</b>"))
            head.addWidget(state)
            head.addStretch(1)
            grid.addLayout(head, i, 0)
            grid.addLayout(cell, i, 1)
            grid.addWidget(con, i, 2, top)
            grid.addWidget(dis, i, 3, top)
            self.rows[name] = DeviceRow(state, ident, err, con, dis)
        grid.setColumnStretch(1, 1)
        grid.setRowStretch(len(names) + 1, 1)  # spare height below the rows, not between them

    def set_info(self, info: DeviceInfo) -> None:
        """Show a device's snapshot."""
        row = self.rows.get(info.name)
        if row is None:
            return
        self.infos[info.name] = info
        colour = _STATE_COLOUR.get(info.state, "#24292f")
        row.state.setText(f"<span style='color:{colour}'><b>{info.state}</b></span>")
        row.identity.setText(info.identity or "—")
        row.identity.set_note(info.detail)
        row.error.setText(info.error)
        row.error.setVisible(bool(info.error))  # a rare event: the one re-layout is fine
        tip = "\n".join(
            [t for t in (info.identity, info.detail, info.error) if t]
            + [f"{label}: {text}" for label, text in info.diagnostics]
        )
        row.identity.set_tooltip(tip)
        row.error.set_tooltip(tip)
        busy = info.state in (CONNECTING, "starting", "stopping")
        on = info.state in (CONNECTED, RUNNING, "running", FAILED) and bool(info.identity)
        row.connect.setEnabled(info.state != ABSENT and not busy and not on)
        row.disconnect.setEnabled(info.state != ABSENT and not busy and (on or info.state == "running"))

    def state_of(self, name: str) -> str:
        """The state last shown for ``name`` ("" if none)."""
        i = self.infos.get(name)
        return i.state if i else ""

    def error_of(self, name: str) -> str:
        """The error last shown for ``name``."""
        i = self.infos.get(name)
        return i.error if i else ""
