"""Page 3: preview of one run's video — a few binary DMD frames (the disc in white over the
scene's petal beam in gray) and the burst the simulation says the detector should see.

The video is built by the same :func:`~angvel.instrument.validate.run.plan_runs` as the run; it is
made on the compute thread.
"""

from __future__ import annotations

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import QComboBox, QGridLayout, QHBoxLayout, QLabel, QVBoxLayout, QWizardPage

from angvel.gui.wizard.jobs import JobResult
from angvel.gui.wizard.plots import BurstPlot, frame_gray, gray_pixmap
from angvel.gui.wizard.preview import Preview, preview_run
from angvel.gui.wizard.state import WizardState
from angvel.gui.wizard.widgets import MessageLabel

#: Frames shown.
N_FRAMES = 4


class PreviewPage(QWizardPage):
    """A chosen run's frames and simulated burst (module docstring)."""

    #: Emitted when the preview is drawn / when it could not be made.
    preview_ready = Signal()
    preview_failed = Signal()

    def __init__(self, state: WizardState) -> None:
        super().__init__()
        self.state = state
        self.setTitle("3 · Preview of a video")
        self.setSubTitle("What the DMD will show for one run, and the burst the simulation expects from it.")
        self._request = 0
        self.preview: Preview | None = None

        self.run_choice = QComboBox()
        self.info = QLabel()
        self.info.setWordWrap(True)
        self.frames = [QLabel() for _ in range(N_FRAMES)]
        self.captions = [QLabel() for _ in range(N_FRAMES)]
        grid = QGridLayout()
        for i, (img, cap) in enumerate(zip(self.frames, self.captions, strict=True)):
            img.setAlignment(Qt.AlignmentFlag.AlignCenter)
            img.setMinimumSize(160, 100)
            cap.setAlignment(Qt.AlignmentFlag.AlignCenter)
            grid.addWidget(img, 0, i)
            grid.addWidget(cap, 1, i)
        self.plot = BurstPlot("simulated burst")
        self.message = MessageLabel()
        top = QHBoxLayout()
        top.addWidget(QLabel("Run"))
        top.addWidget(self.run_choice, 1)
        layout = QVBoxLayout(self)
        layout.addLayout(top)
        layout.addWidget(self.info)
        layout.addLayout(grid)
        layout.addWidget(self.plot, 1)
        layout.addWidget(self.message)

        self.run_choice.currentIndexChanged.connect(self._chosen)
        state.compute.signals.done.connect(self._job_done)

    def initializePage(self) -> None:  # noqa: N802 (Qt's name)
        """List the grid's runs and preview the first (or the paper's Fig. 3c run if present)."""
        grid = self.state.check.grid if self.state.check is not None else None
        self.run_choice.blockSignals(True)
        self.run_choice.clear()
        if grid is not None:
            for p in grid.points:
                self.run_choice.addItem(f"D = {p.D:g} px, Ω = {p.omega:g} rad/s (R = {p.R:g} px, φ = {p.phi:g} rad)")
        self.run_choice.blockSignals(False)
        self._chosen(0)

    def _chosen(self, index: int) -> None:
        check, scene = self.state.check, self.state.scene
        if check is None or not check.ok or scene is None or index < 0:
            return
        self._request += 1
        self.preview = None
        self.message.info("rendering the video…")
        grid, settings, sims = check.grid, self.state.settings(), self.state.simulators
        def job(report):
            p = preview_run(grid, index, scene, settings, sims, N_FRAMES)
            return p, [frame_gray(f, p.beam) for f in p.frames]

        self.state.compute.submit(f"preview:{self._request}", job)

    def _job_done(self, result: JobResult) -> None:
        if not result.tag.startswith("preview:") or int(result.tag.split(":")[1]) != self._request:
            return
        if not result.ok:
            self.message.error(result.error)
            self.preview_failed.emit()
            return
        p: Preview = result.value[0]
        self.preview = p
        for img, cap, k, gray in zip(self.frames, self.captions, p.frame_index, result.value[1], strict=False):
            pix = gray_pixmap(gray)
            img.setPixmap(pix.scaled(img.width(), img.height(), Qt.AspectRatioMode.KeepAspectRatio,
                                     Qt.TransformationMode.SmoothTransformation))
            cap.setText(f"frame {k + 1} of {p.n_frames}")
        self.plot.show_bursts(None, p.simulated, f"simulated burst, D = {p.point.D:g} px, Ω = {p.point.omega:g} rad/s")
        fr = self.state.fields.frame_rate_hz
        self.info.setText(
            f"{p.n_frames} binary frames (one per sample at the scene's fs, angular step Ω/fs); "
            f"held {1 / fr:.4g} s each at {fr:g} Hz → {p.duration_s:.4g} s of play-out. "
            "Mirror array shown with the physical aspect of the diamond lattice."
        )
        self.message.clear()
        self.preview_ready.emit()
