"""Page 1: optics and devices — the scene the simulation assumes, the beam l shown on the SLM,
and connecting the rig (the virtual bench or a rig file) with each device's identity.

Connecting runs on the device thread; an absent device is a line in the table with its error,
and Next stays disabled until a rig that can run is connected and the scene is loaded.
"""

from __future__ import annotations

from PySide6.QtWidgets import (
    QComboBox,
    QFormLayout,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QLineEdit,
    QPushButton,
    QSpinBox,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWizardPage,
)

from angvel.instrument.sim.scene import load_scene
from angvel.instrument.validate.rig import RigConfig

from angvel.gui.wizard.jobs import JobResult
from angvel.gui.wizard.state import WizardState
from angvel.gui.wizard.widgets import MessageLabel


class SetupPage(QWizardPage):
    """Scene, hologram l and the rig's devices (module docstring)."""

    def __init__(self, state: WizardState) -> None:
        super().__init__()
        self.state = state
        self.setTitle("1 · Optics and devices")
        self.setSubTitle("The scene the simulation assumes, the petal beam the SLM shows, and the rig.")
        self._connecting = False

        self.scene_edit = QLineEdit("paper")
        self.scene_edit.setToolTip("a built-in scene name or a scene .toml file")
        self.scene_info = QLabel("loading…")
        self.scene_info.setWordWrap(True)
        self.hologram_l = QSpinBox()
        self.hologram_l.setRange(0, 20)
        self.hologram_l.setSpecialValueText("the scene's l")  # shown at the minimum, 0
        self.hologram_l.setToolTip("l of the hologram on the SLM; another l than the scene's is a deliberately wrong beam")
        self.imperfections = QComboBox()
        self.imperfections.addItems(["default", "none"])
        self.seed = QSpinBox()
        self.seed.setRange(0, 2**31 - 1)
        virtual = state.given_config is None
        for w in (self.imperfections, self.seed):
            w.setEnabled(virtual)
        if not virtual:
            self.imperfections.setCurrentText(state.config.imperfections)
            self.seed.setValue(state.config.seed)

        form = QFormLayout()
        form.addRow("Scene", self.scene_edit)
        form.addRow("", self.scene_info)
        form.addRow("Hologram l", self.hologram_l)
        rig_text = "virtual bench (simulated SLM → DLPC350 emulator → photodetector → DAQ)" \
            if state.config.is_virtual else "hardware rig"
        if not virtual:
            rig_text += f", from the rig configuration {state.config.name!r}"
        screens = [f"{what} on screen {d.screen!r}" for what, d in (("SLM", state.config.slm),
                                                                    ("video port", state.config.display))
                   if d is not None and d.kind == "qt"]
        if screens:
            rig_text += f"; {' and '.join(screens)} (Qt windows, driven from the GUI thread)"
        form.addRow("Rig", QLabel(rig_text))
        form.addRow("Bench imperfections", self.imperfections)
        form.addRow("Bench noise seed", self.seed)

        self.connect_button = QPushButton("Connect")
        self.disconnect_button = QPushButton("Disconnect")
        self.disconnect_button.setEnabled(False)
        buttons = QHBoxLayout()
        buttons.addWidget(self.connect_button)
        buttons.addWidget(self.disconnect_button)
        buttons.addStretch(1)

        self.devices = QTableWidget(3, 2)
        self.devices.setHorizontalHeaderLabels(["device", "identity / error"])
        self.devices.verticalHeader().setVisible(False)
        self.devices.horizontalHeader().setSectionResizeMode(1, QHeaderView.ResizeMode.Stretch)
        self.devices.setEditTriggers(QTableWidget.EditTrigger.NoEditTriggers)
        self.devices.setWordWrap(True)
        for row, role in enumerate(("SLM", "DMD", "DAQ")):
            self.devices.setItem(row, 0, QTableWidgetItem(role))
            self.devices.setItem(row, 1, QTableWidgetItem("not connected"))
        self.message = MessageLabel()

        layout = QVBoxLayout(self)
        layout.addLayout(form)
        layout.addLayout(buttons)
        layout.addWidget(self.devices, 1)
        layout.addWidget(self.message)

        self.scene_edit.editingFinished.connect(self.load_scene)
        self.hologram_l.valueChanged.connect(self._hologram_changed)
        self.connect_button.clicked.connect(self.connect_devices)
        self.disconnect_button.clicked.connect(self.disconnect_devices)
        state.compute.signals.done.connect(self._job_done)
        state.device.signals.done.connect(self._job_done)
        self._loaded_name = ""
        self.load_scene()

    # -- Qt -------------------------------------------------------------------------------------

    def isComplete(self) -> bool:  # noqa: N802 (Qt's name)
        """Next needs the scene and a rig that can run."""
        return self.state.scene is not None and self.state.rig is not None

    # -- actions ---------------------------------------------------------------------------------

    def load_scene(self) -> None:
        """Load the scene named in the field (compute thread)."""
        name = self.scene_edit.text().strip()
        if name == self._loaded_name and self.state.scene is not None:
            return
        self._loaded_name = name
        self.state.scene = None
        self.scene_info.setText("loading…")
        self.completeChanged.emit()
        self.state.compute.submit("scene", lambda report: load_scene(name))

    def connect_devices(self) -> None:
        """Build the rig and read the identities (device thread)."""
        if self._connecting or self.state.connection is not None:
            return
        config = self.state.config
        if self.state.given_config is None:
            config = RigConfig.virtual(imperfections=self.imperfections.currentText(), seed=self.seed.value())
            self.state.config = config
        self._connecting = True
        self._set_editable(False)
        self.connect_button.setEnabled(False)
        self.message.info("connecting…")
        self.state.device.submit("connect", lambda report: self.state.connect(config))

    def disconnect_devices(self) -> None:
        """Close the rig (device thread); a new Connect makes a fresh one."""
        self.state.close_devices()
        self.state.set_connection(None)
        for row in range(3):
            self.devices.item(row, 1).setText("not connected")
        self.connect_button.setEnabled(True)
        self.disconnect_button.setEnabled(False)
        self._set_editable(True)
        self.message.info("disconnected")
        self.completeChanged.emit()

    # -- results -----------------------------------------------------------------------------------

    def _set_editable(self, on: bool) -> None:
        virtual = self.state.given_config is None
        self.imperfections.setEnabled(on and virtual)
        self.seed.setEnabled(on and virtual)

    def _hologram_changed(self, value: int) -> None:
        self.state.hologram_l = None if value == 0 else value

    def _job_done(self, result: JobResult) -> None:
        if result.tag == "scene":
            self._scene_loaded(result)
        elif result.tag == "connect":
            self._connected(result)

    def _scene_loaded(self, result: JobResult) -> None:
        if not result.ok:
            self.scene_info.setText("—")
            self.message.error(f"scene {self._loaded_name!r}: {result.error}")
            self._loaded_name = ""
            self.completeChanged.emit()
            return
        scene = result.value
        self.state.scene = scene
        b, p = scene.beam, scene.particle
        l = getattr(b, "l", None)
        beam = f"{type(b).__name__} l = ±{abs(l)}, w0 = {getattr(b, 'w0', float('nan')):g} px" if l is not None \
            else type(b).__name__
        self.scene_info.setText(
            f"{beam}; disc radius {p.radius:g} px; grid {scene.grid.width} × {scene.grid.height} px "
            f"({scene.grid.pixel_pitch_um:g} µm/px); fs = {scene.fs / 1e3:g} kHz"
        )
        if not self.message.is_error or "scene" in self.message.text():
            self.message.clear()
        self.state.scene_changed.emit()
        self.completeChanged.emit()

    def _connected(self, result: JobResult) -> None:
        self._connecting = False
        if not result.ok:
            self.message.error(f"could not connect: {result.error}")
            self.connect_button.setEnabled(True)
            self._set_editable(True)
            self.completeChanged.emit()
            return
        conn = result.value
        for row, role in enumerate(("SLM", "DMD", "DAQ")):
            line = next((d for d in conn.devices if d.role == role), None)
            text = "—" if line is None else (line.identity if line.ok else f"✗ {line.error}")
            self.devices.item(row, 1).setText(text)
        self.devices.resizeRowsToContents()
        self.state.set_connection(conn)
        self.disconnect_button.setEnabled(True)
        if conn.runnable:
            self.message.ok(f"connected: {self.state.config.name} rig")
        else:
            missing = [d.role for d in conn.devices if not d.ok]
            head = f"{', '.join(missing)} not found. " if missing else ""
            self.message.error(head + conn.message)
        self.completeChanged.emit()

