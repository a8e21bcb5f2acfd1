"""The device panel: SLM, DMD and DAQ, each with connect / disconnect buttons, its identity,
its state and its last error. The panel only shows :class:`~angvel.gui.devices.DeviceInfo`
snapshots and emits requests; the device calls run in the device thread and the engine process.
"""

from __future__ import annotations

from PySide6.QtCore import Signal
from PySide6.QtWidgets import QGridLayout, QLabel, QPushButton, QSizePolicy, QWidget

from angvel.gui.devices import ABSENT, CONNECTED, CONNECTING, FAILED, RUNNING, DeviceInfo

_STATE_COLOUR = {CONNECTED: "#1a7f37", RUNNING: "#1a7f37", "starting": "#9a6700", CONNECTING: "#9a6700",
                 "stopping": "#9a6700", FAILED: "#cf222e", ABSENT: "#6e7781"}


class DevicePanel(QWidget):
    """One row per device: name, state, identity / detail, last error, connect, disconnect."""

    connectRequested = Signal(str)
    disconnectRequested = Signal(str)

    def __init__(self, names: tuple[str, ...] = ("SLM", "DMD", "DAQ"), parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.infos: dict[str, DeviceInfo] = {}
        self.rows: dict[str, dict[str, QWidget]] = {}
        grid = QGridLayout(self)
        grid.setContentsMargins(4, 4, 4, 4)
        for col, head in enumerate(("device", "state", "identity", "last error")):
            h = QLabel(f"<b>{head}</b>")
            grid.addWidget(h, 0, col)
        for i, name in enumerate(names, start=1):
            state = QLabel("—")
            ident = QLabel("")
            ident.setWordWrap(True)
            ident.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Preferred)
            err = QLabel("")
            err.setWordWrap(True)
            err.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Preferred)
            err.setStyleSheet("color: #cf222e")
            con = QPushButton("Connect")
            dis = QPushButton("Disconnect")
            con.clicked.connect(lambda _=False, n=name: self.connectRequested.emit(n))
            dis.clicked.connect(lambda _=False, n=name: self.disconnectRequested.emit(n))
            grid.addWidget(QLabel(f"<b>{name}</b>"), i, 0)
            grid.addWidget(state, i, 1)
            grid.addWidget(ident, i, 2)
            grid.addWidget(err, i, 3)
            grid.addWidget(con, i, 4)
            grid.addWidget(dis, i, 5)
            self.rows[name] = {"state": state, "identity": ident, "error": err, "connect": con, "disconnect": dis}
        grid.setColumnStretch(2, 3)
        grid.setColumnStretch(3, 2)

    def set_info(self, info: DeviceInfo) -> None:
        """Show a device's snapshot."""
        row = self.rows.get(info.name)
        if row is None:
            return
        self.infos[info.name] = info
        colour = _STATE_COLOUR.get(info.state, "#24292f")
        row["state"].setText(f"<span style='color:{colour}'><b>{info.state}</b></span>")
        short = info.identity if len(info.identity) <= 60 else info.identity[:59] + "…"
        ident = short + (f"<br><small>{info.detail}</small>" if info.detail else "")
        row["identity"].setText(ident or "<small>—</small>")
        row["identity"].setToolTip(info.identity)
        row["error"].setText(info.error)
        row["error"].setToolTip(info.error)
        busy = info.state in (CONNECTING, "starting", "stopping")
        on = info.state in (CONNECTED, RUNNING, "running", FAILED) and bool(info.identity)
        row["connect"].setEnabled(info.state != ABSENT and not busy and not on)
        row["disconnect"].setEnabled(info.state != ABSENT and not busy and (on or info.state == "running"))

    def state_of(self, name: str) -> str:
        """The state last shown for ``name`` ("" if none)."""
        i = self.infos.get(name)
        return i.state if i else ""

    def error_of(self, name: str) -> str:
        """The error last shown for ``name``."""
        i = self.infos.get(name)
        return i.error if i else ""
