"""The SLM panel: the hologram that makes the probe beam, on the rig's SLM.

Generate the rig's scene's petal hologram for the connected SLM's panel (the hologram a
validation run shows), or load one from an 8-bit PNG; show it on the SLM; read it back and
verify it (match, or mismatch with the pixels that differ and the largest phase difference);
the LUT in use is shown with it. :mod:`angvel.gui.slm_hologram` does the work, as jobs of the
device thread (:meth:`angvel.gui.device_worker.DeviceManager.submit`): the GUI thread only
submits and shows the results. A Qt SLM's own window calls run on the GUI thread (one short
paint and read-back, :mod:`angvel.gui.gui_thread`); the liquid crystal's settle time is waited
in the device thread.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QImage, QPixmap
from PySide6.QtWidgets import QFileDialog, QHBoxLayout, QLabel, QPushButton, QVBoxLayout, QWidget

from angvel.gui.device_worker import DeviceJobResult
from angvel.gui.devices import CONNECTED, RUNNING, DeviceInfo
from angvel.gui.panels.elided import ElidedLabel
from angvel.gui.slm_hologram import (
    PanelHologram,
    SlmPanelError,
    Verification,
    file_hologram,
    lut_text,
    read_back,
    scene_hologram,
    show_and_verify,
    verify,
)

#: Tags of the panel's device jobs.
GENERATE, LOAD, SHOW, VERIFY = "slm-generate", "slm-load", "slm-show", "slm-verify"
#: Every panel pixel of the thumbnail stands for THUMB_STEP × THUMB_STEP SLM pixels.
THUMB_STEP = 4


def _slm(handles: Any) -> Any:
    h = handles.get("SLM")
    if h is None or h.device is None:
        raise SlmPanelError("connect the SLM first (the Devices panel)")
    return h.device


class SlmPanel(QWidget):
    """The SLM panel (module docstring). ``devices``: the window's
    :class:`~angvel.gui.device_worker.DeviceManager`; ``rig``: the rig description whose scene
    the hologram is designed for (its ``analysis.load_scene()``).

    Signal ``jobFinished(str)`` (GUI thread): a job of this panel ended (its tag).
    """

    jobFinished = Signal(str)

    def __init__(self, devices: Any, rig: Any, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.devices = devices
        self.rig = rig
        self.hologram: PanelHologram | None = None
        self.verification: Verification | None = None
        self.error = ""
        self.busy = ""  # the tag of the job in progress
        self.slm_state = ""
        self._scene: Any = None  # loaded once, in the device thread

        scene = rig.analysis.scene_name
        self.generate_button = QPushButton("Generate")
        self.generate_button.setToolTip(f"the petal hologram of the rig's scene ({scene}) for the SLM's panel")
        self.load_button = QPushButton("Load PNG…")
        self.load_button.setToolTip("an 8-bit grayscale PNG of the panel's size (angvel hologram writes them)")
        self.show_button = QPushButton("Show on SLM")
        self.verify_button = QPushButton("Read back")
        self.verify_button.setToolTip("read the frame back from the SLM and compare it with the hologram")
        self.source = ElidedLabel(f"no hologram yet (Generate: the scene {scene!r})", lines=2, wrap=True)
        self.lut = ElidedLabel("LUT: —", lines=2, wrap=True, small=True)
        self.result = ElidedLabel("", lines=2, wrap=True)
        self.thumb = QLabel()
        self.thumb.setAlignment(Qt.AlignmentFlag.AlignCenter)
        self.thumb.setFixedHeight(768 // THUMB_STEP)

        top = QHBoxLayout()
        top.addWidget(self.generate_button)
        top.addWidget(self.load_button)
        top.addStretch(1)
        mid = QHBoxLayout()
        mid.addWidget(self.show_button)
        mid.addWidget(self.verify_button)
        mid.addStretch(1)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(4, 4, 4, 4)
        lay.addLayout(top)
        lay.addWidget(self.source)
        lay.addWidget(self.lut)
        lay.addLayout(mid)
        lay.addWidget(self.result)
        lay.addWidget(self.thumb)
        lay.addStretch(1)

        self.generate_button.clicked.connect(self.generate)
        self.load_button.clicked.connect(lambda _=False: self.choose_file())
        self.show_button.clicked.connect(self.show_on_slm)
        self.verify_button.clicked.connect(self.verify_shown)
        devices.jobDone.connect(self._job_done)
        devices.info.connect(self._device_info)
        self._enable()

    # -- requests -----------------------------------------------------------------------------

    @property
    def connected(self) -> bool:
        """True while the SLM row says connected."""
        return self.slm_state in (CONNECTED, RUNNING)

    def _submit(self, tag: str, job: Any) -> bool:
        if self.busy:
            return False
        if not self.devices.submit(tag, job):
            return False
        self.busy = tag
        self._enable()
        return True

    def generate(self) -> bool:
        """Design the scene's hologram for the connected SLM's panel (device thread). Returns
        False if not submitted (a job of this panel runs, or the device thread is closing)."""
        rig = self.rig

        def job(handles: Any) -> PanelHologram:
            panel = _slm(handles).constraints
            if self._scene is None:
                self._scene = rig.analysis.load_scene()
            return scene_hologram(self._scene, panel)

        return self._submit(GENERATE, job)

    def load(self, path: str | Path) -> bool:
        """Load the hologram PNG ``path`` for the connected SLM's panel (device thread)."""
        p = Path(path)
        return self._submit(LOAD, lambda handles: file_hologram(p, _slm(handles).constraints))

    def choose_file(self) -> None:
        """Ask for a hologram PNG, then load it."""
        name, _ = QFileDialog.getOpenFileName(self, "Hologram", str(Path.cwd()), "8-bit PNG (*.png)")
        if name:
            self.load(name)

    def show_on_slm(self) -> bool:
        """Show the hologram on the SLM, read it back and verify it (device thread)."""
        h = self.hologram
        if h is None:
            return False
        return self._submit(SHOW, lambda handles: show_and_verify(_slm(handles), h))

    def verify_shown(self) -> bool:
        """Read the SLM's frame back and compare it with the hologram (device thread)."""
        h = self.hologram
        if h is None:
            return False

        def job(handles: Any) -> Verification:
            shown, where = read_back(_slm(handles))
            return verify(h.gray, shown, h.lut, where)

        return self._submit(VERIFY, job)

    # -- results ------------------------------------------------------------------------------

    def _device_info(self, info: DeviceInfo) -> None:
        if info.name != "SLM":
            return
        if info.state != self.slm_state:
            self.slm_state = info.state
            self._enable()

    def _job_done(self, result: DeviceJobResult) -> None:
        if result.tag not in (GENERATE, LOAD, SHOW, VERIFY) or result.tag != self.busy:
            return
        self.busy = ""
        self.error = result.error
        if not result.ok:
            self.result.setText(f"✗ {result.error}")
        elif result.tag in (GENERATE, LOAD):
            self._set_hologram(result.value)
        else:
            v: Verification = result.value
            self.verification = v
            self.result.setText(("✓ " if v.match else "✗ ") + v.text() + (f" — {v.note}" if v.note else ""))
            self.result.set_tooltip(self.result.text())
        self._enable()
        self.jobFinished.emit(result.tag)

    def _set_hologram(self, h: PanelHologram) -> None:
        self.hologram = h
        self.verification = None
        g = h.gray
        self.source.setText(f"{h.source}; gray {int(g.min())}…{int(g.max())}")
        self.source.set_tooltip(self.source.text())
        self.lut.setText(f"LUT: {lut_text(h.lut)} — {h.lut_source}")
        self.lut.set_tooltip(self.lut.text())
        self.result.setText("not shown yet")
        small = np.ascontiguousarray(g[::THUMB_STEP, ::THUMB_STEP].astype(np.uint8))
        img = QImage(small.data, small.shape[1], small.shape[0], small.shape[1], QImage.Format.Format_Grayscale8).copy()
        self.thumb.setPixmap(QPixmap.fromImage(img))

    def _enable(self) -> None:
        idle = not self.busy and self.connected
        self.generate_button.setEnabled(idle)
        self.load_button.setEnabled(idle)
        self.show_button.setEnabled(idle and self.hologram is not None)
        self.verify_button.setEnabled(idle and self.hologram is not None)
