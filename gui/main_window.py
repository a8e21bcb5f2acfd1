"""The main window of ``angvel gui``: devices, acquisition controls, the live trace, the
latest bursts with their fits, Ω over time with a histogram, statistics and the log.

Processes and threads. The window's process runs only Qt and drawing. The acquisition engine
runs in a process of its own (:class:`angvel.gui.engine_process.EngineProcess`: its threads would
otherwise hold the GIL against the GUI thread's painting), the SLM/DMD in a QThread
(:class:`angvel.gui.device_worker.DeviceManager`); the window sends them commands and receives
snapshots as Qt signals in the GUI thread, so it never waits on a device, a fit or the HDF5
file. The SLM and DMD rows are the rig's (``[slm]``, ``[dmd]``, ``[display]``;
:func:`angvel.gui.devices.rig_device_handles`); a Qt SLM is a window, so its calls are handed
from the device thread to the GUI thread (:mod:`angvel.gui.gui_thread`). The SLM panel
(:class:`angvel.gui.panels.slm.SlmPanel`) designs or loads the hologram, shows it on the SLM and
reads it back.

The validation wizard (Ctrl+W) runs on the window's rig when it has an SLM, a DMD and a video
port. On a rig with real devices (a Qt SLM, a LightCrafter) the window first disconnects its
own SLM and DMD rows, so that no device is opened twice, and opens the wizard once they are
closed.

Drawing is driven by time, not by data: incoming batches only append to the panels' bounded
buffers; a display QTimer (``render_hz``, default 25 Hz) redraws what changed: the trace on
every frame, the other panels in turn (Ω plot every 2nd frame, the burst plot and the
statistics every 4th), so one pass of the event loop never paints every plot at once.
:attr:`MainWindow.frames` counts the trace redraws (for the responsiveness test).

Closing the window during a run stops the run first (in the engine, the recording is closed
complete) and closes the devices; the window closes when the engine process and the device
thread have ended.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from PySide6.QtCore import QSettings, Qt, QTimer, Signal
from PySide6.QtGui import QAction, QCloseEvent, QKeySequence
from PySide6.QtWidgets import QDockWidget, QLabel, QMainWindow, QSplitter, QVBoxLayout, QWidget

from angvel.gui.device_worker import DeviceManager
from angvel.gui.devices import ABSENT, DISCONNECTED, FAILED, DeviceHandle, DeviceInfo, rig_device_handles
from angvel.gui.engine import FrameBatch, RunSpec
from angvel.gui.engine_process import EngineProcess
from angvel.gui.gui_thread import GuiThreadCaller
from angvel.gui.panels.bursts import BurstPanel
from angvel.gui.panels.controls import ControlsPanel
from angvel.gui.panels.devices import DevicePanel
from angvel.gui.panels.log import BufferedLogHandler, LogPanel
from angvel.gui.panels.omega import OmegaPanel
from angvel.gui.panels.slm import SlmPanel
from angvel.gui.panels.stats import StatsPanel
from angvel.gui.panels.trace import TracePanel
from angvel.gui.settings import GuiSettings, default_data_dir, default_settings
from angvel.instrument.acquire.rig import RigConfig

log = logging.getLogger(__name__)

#: Loggers whose records the log panel shows.
LOGGERS = ("angvel",)
#: Longest wait for the engine process and the device thread on close before the window closes anyway (ms).
CLOSE_DEADLINE_MS = 30_000


class MainWindow(QMainWindow):
    """The lab window (see the module docstring).

    rig: what the engine runs (the virtual bench or a loaded rig file); settings: the
    QSettings store (default: the user's; tests pass one in a temp dir); slm / dmd: device
    handles (default: the rig's ``[slm]`` and ``[dmd]``, :func:`~angvel.gui.devices.rig_device_handles`;
    without those sections absent, or the virtual bench's simulated SLM and emulated
    LightCrafter when ``virtual``);
    render_hz: display refreshes per second; poll_hz: engine polls per second;
    restore_geometry: restore the last window size and dock layout from the settings.

    Signals (emitted in the GUI thread): ``runStateChanged(str)``, ``runStopped(dict)``,
    ``startFailed(str)``, ``wizardOpened(object)`` (the validation wizard, once open).
    """

    runStateChanged = Signal(str)
    runStopped = Signal(object)
    startFailed = Signal(str)
    wizardOpened = Signal(object)

    def __init__(
        self,
        rig: RigConfig,
        *,
        settings: QSettings | None = None,
        virtual: bool = True,
        slm: DeviceHandle | None = None,
        dmd: DeviceHandle | None = None,
        render_hz: float = 25.0,
        poll_hz: float = 40.0,
        restore_geometry: bool = True,
        parent: QWidget | None = None,
    ) -> None:
        super().__init__(parent)
        self.rig = rig
        self.virtual = virtual
        self.settings = GuiSettings(settings if settings is not None else default_settings())
        self.setWindowTitle(f"angvel — {rig.name}")
        self.resize(1600, 1000)
        self.frames = 0  # trace redraws
        self.run_state = "idle"
        self.last_error = ""
        self.last_stop: dict | None = None
        self._restart = False
        self._closing = False
        self._close_ok = False
        self._threads_left = 2
        self._fps = (time.monotonic(), 0)
        self.dmd_backend: Any = None

        # -- logging into the panel (bounded, thread-safe, no signal per record)
        self.log_handler = BufferedLogHandler(logging.INFO)
        self._saved_levels: list[tuple[logging.Logger, int]] = []
        for name in LOGGERS:
            lg = logging.getLogger(name)
            lg.addHandler(self.log_handler)
            if lg.level == logging.NOTSET or lg.level > logging.INFO:
                self._saved_levels.append((lg, lg.level))
                lg.setLevel(logging.INFO)

        # -- devices
        self.caller = GuiThreadCaller(self)  # a Qt SLM's window calls, asked for by the device thread
        self._wizard_pending = False
        if slm is None or dmd is None:
            rig_slm, rig_dmd, backend = rig_device_handles(rig, virtual=virtual, caller=self.caller)
            slm = slm if slm is not None else rig_slm
            if dmd is None:
                dmd, self.dmd_backend = rig_dmd, backend
        self.devices = DeviceManager({"SLM": slm, "DMD": dmd})
        self.engine = EngineProcess(rig, poll_hz=poll_hz)

        # -- panels
        data_dir = Path(self.settings.text("record/dir", str(default_data_dir())))
        self.device_panel = DevicePanel()
        self.slm_panel = SlmPanel(self.devices, rig)
        self.controls = ControlsPanel(data_dir)
        self.trace = TracePanel(seconds=self.settings.number("trace/seconds", 4.0))
        self.bursts = BurstPanel()
        self.omega = OmegaPanel()
        self.stats = StatsPanel()
        self.log_panel = LogPanel(self.log_handler)
        self.banner = QLabel("")
        self.banner.setWordWrap(True)
        self.banner.setStyleSheet("QLabel { background: #ffebe9; color: #82071e; padding: 4px; }")
        self.banner.setVisible(False)
        self._layout()
        self._actions()
        self._restore_settings(restore_geometry)

        # -- wiring (worker signals arrive queued in this thread)
        w = self.engine.worker
        w.frame.connect(self._on_frame)
        w.status.connect(self.stats.set_status)
        w.daqInfo.connect(self.device_panel.set_info)
        w.runState.connect(self._on_run_state)
        w.started.connect(self._on_started)
        w.stopped.connect(self._on_stopped)
        w.startFailed.connect(self._on_start_failed)
        w.ready.connect(self._on_engine_ready)
        self.devices.info.connect(self._on_device_info)
        self.engine.finished.connect(self._thread_done)
        self.devices.finished.connect(self._thread_done)
        self.device_panel.connectRequested.connect(self.connect_device)
        self.device_panel.disconnectRequested.connect(self.disconnect_device)
        self.controls.startRequested.connect(self.start)
        self.controls.stopRequested.connect(self.stop)
        self.stats.windowChanged.connect(self._save_settings)

        self._secondary = ((self.omega,), (self.bursts,), (self.omega,), (self.stats, self.log_panel))
        self._turn = 0
        self.render_timer = QTimer(self)
        self.render_timer.setInterval(max(1, int(round(1000.0 / render_hz))))
        self.render_timer.timeout.connect(self.render)
        self.render_timer.start()
        log.info("angvel gui on %s (%s)", rig.name, "virtual bench" if virtual else rig.source or "rig")

    # -- layout ---------------------------------------------------------------------------------

    def _layout(self) -> None:
        central = QWidget()
        lay = QVBoxLayout(central)
        lay.setContentsMargins(2, 2, 2, 2)
        lay.addWidget(self.banner)
        split = QSplitter(Qt.Orientation.Vertical)
        split.addWidget(self.trace)
        lower = QSplitter(Qt.Orientation.Horizontal)
        lower.addWidget(self.bursts)
        lower.addWidget(self.omega)
        lower.setSizes([600, 700])
        split.addWidget(lower)
        split.setSizes([380, 520])
        lay.addWidget(split)
        self.setCentralWidget(central)
        self.docks: dict[str, QDockWidget] = {}
        for title, widget, area in (("Devices", self.device_panel, Qt.DockWidgetArea.LeftDockWidgetArea),
                                    ("Acquisition", self.controls, Qt.DockWidgetArea.LeftDockWidgetArea),
                                    ("Statistics", self.stats, Qt.DockWidgetArea.LeftDockWidgetArea),
                                    ("SLM", self.slm_panel, Qt.DockWidgetArea.LeftDockWidgetArea),
                                    ("Log", self.log_panel, Qt.DockWidgetArea.BottomDockWidgetArea)):
            d = QDockWidget(title, self)
            d.setObjectName(f"dock-{title}")
            d.setWidget(widget)
            d.setFeatures(QDockWidget.DockWidgetFeature.DockWidgetMovable | QDockWidget.DockWidgetFeature.DockWidgetFloatable)
            self.addDockWidget(area, d)
            self.docks[title] = d
        # the SLM panel is for setting up: a tab behind the statistics
        self.tabifyDockWidget(self.docks["Statistics"], self.docks["SLM"])
        self.docks["Statistics"].raise_()
        self.resizeDocks([self.docks["Devices"]], [560], Qt.Orientation.Horizontal)
        self.resizeDocks([self.docks["Log"]], [150], Qt.Orientation.Vertical)

    def _actions(self) -> None:
        def act(menu: Any, text: str, keys: QKeySequence | str | None, slot: Callable[[], None]) -> QAction:
            a = QAction(text, self)
            if keys is not None:
                a.setShortcut(QKeySequence(keys))
            a.triggered.connect(lambda _=False: slot())
            menu.addAction(a)
            self.addAction(a)  # the shortcut works wherever the focus is
            return a

        bar = self.menuBar()
        m_file = bar.addMenu("&File")
        self.act_record = act(m_file, "Toggle &recording", "Ctrl+R", self.toggle_record)
        act(m_file, "&Quit", "Ctrl+Q", self.close)
        m_run = bar.addMenu("&Run")
        self.act_start = act(m_run, "&Start", "F5", self.start)
        self.act_stop = act(m_run, "S&top", "Shift+F5", self.stop)
        m_tools = bar.addMenu("&Tools")
        act(m_tools, "DMD &validation wizard…", "Ctrl+W", self.open_wizard)
        if self.virtual:
            m_sim = bar.addMenu("&Simulate")
            act(m_sim, "Unplug the DAQ cable (during a run)", None, self.engine.simulate_daq_unplug)
            if self.dmd_backend is not None:
                be = self.dmd_backend
                act(m_sim, "Unplug the DMD's USB cable", None, lambda: self.devices.run_in_device_thread(be.disconnect))
                act(m_sim, "Plug the DMD's USB cable back", None, lambda: self.devices.run_in_device_thread(be.reconnect))

    # -- settings ---------------------------------------------------------------------------------

    def _restore_settings(self, geometry: bool = True) -> None:
        s = self.settings
        c = self.controls
        c.model.setCurrentText(s.text("run/model", self.rig.analysis.model))  # (chooses its preset)
        preset = s.text("run/preset", self.rig.analysis.preset)  # then the one last chosen
        if c.preset.findText(preset) >= 0:
            c.preset.setCurrentText(preset)
        c.rate.setValue(s.number("run/rate_khz", self.rig.daq.rate_hz / 1e3))
        c.record.setChecked(s.flag("record/enabled", False))
        st = self.stats
        st.mode.setCurrentText(s.text("stats/mode", st.mode.currentText()))
        st.count.setValue(s.integer("stats/count", st.count.value()))
        st.seconds.setValue(s.number("stats/seconds", st.seconds.value()))
        if not geometry:
            return
        geo = s.raw("window/geometry")
        if geo is not None:
            self.restoreGeometry(geo)
        state = s.raw("window/state")
        if state is not None:
            self.restoreState(state)

    def _save_settings(self) -> None:
        s = self.settings
        c = self.controls
        s.put("run/preset", c.preset.currentText())
        s.put("run/model", c.model.currentText())
        s.put("run/rate_khz", c.rate.value())
        s.put("record/enabled", c.record.isChecked())
        s.put("record/dir", str(c.data_dir))
        s.put("stats/mode", self.stats.mode.currentText())
        s.put("stats/count", self.stats.count.value())
        s.put("stats/seconds", self.stats.seconds.value())
        s.put("trace/seconds", self.trace.seconds)
        s.put("window/geometry", self.saveGeometry())
        s.put("window/state", self.saveState())
        s.sync()

    # -- commands ---------------------------------------------------------------------------------

    def run_spec(self) -> RunSpec:
        """The run the controls describe now."""
        c = self.controls
        cols = max(200, min(4000, self.trace.plot.width() or 1000))
        return RunSpec(
            preset=c.preset.currentText(),
            model=c.model.currentText().strip(),
            rate_hz=c.rate.value() * 1e3,
            record_path=c.record_path(),
            trace_seconds=self.trace.seconds,
            trace_columns=int(cols),
        )

    def start(self) -> None:
        """Start a run (F5). Returns at once; the engine process starts it."""
        if self._closing or self.run_state not in ("idle", "stopped", "failed"):
            return
        spec = self.run_spec()
        if spec.record_path is not None and spec.record_path.exists():
            self.show_error(f"the recording file {spec.record_path} exists already: choose another (the … button)")
            return
        self.show_error("")
        self._save_settings()
        self.run_state = "starting"  # until the engine says so: a second F5 is ignored
        self.controls.set_running("starting")
        self.engine.start_run(spec)

    def stop(self) -> None:
        """Stop the run (Shift+F5). Returns at once."""
        if self.run_state in ("starting", "running"):
            self.engine.stop_run()

    def toggle_record(self) -> None:
        """Ctrl+R: turn recording on/off. The engine takes the recorder at start, so during a
        run this restarts the run with recording toggled (a new file)."""
        c = self.controls
        c.record.setChecked(not c.record.isChecked())
        if self.run_state == "running":
            if c.record.isChecked():
                c.next_record_name()
            self._restart = True
            self.engine.stop_run()

    def connect_device(self, name: str) -> None:
        """Connect a device (in its thread)."""
        if name == "DAQ":
            self.engine.connect_daq()
        else:
            self.devices.connect_device(name)

    def disconnect_device(self, name: str) -> None:
        """Disconnect a device (the DAQ: stops a run)."""
        if name == "DAQ":
            self.engine.disconnect_daq()
        else:
            self.devices.disconnect_device(name)

    def _real_rows(self) -> list[str]:
        """The SLM/DMD rows whose devices are real (a Qt SLM, a LightCrafter) and open."""
        kinds = {"SLM": (self.rig.slm, "qt"), "DMD": (self.rig.dmd, "lightcrafter")}
        held = []
        for name, (section, real) in kinds.items():
            info = self.device_panel.infos.get(name)
            if section is None or section.kind != real or info is None or info.state in (ABSENT, DISCONNECTED):
                continue
            if info.state != FAILED or info.identity:  # a failed device stays open until disconnected
                held.append(name)
        return held

    def open_wizard(self) -> Any:
        """Ctrl+W: open the DMD validation wizard (non-modal) on the window's rig when it has
        the validation devices. Returns it; or None when it is not available, or when the
        window's own real SLM/DMD must be disconnected first (the wizard then opens once they
        are: :attr:`wizardOpened`)."""
        try:
            from angvel.gui.wizard import ValidationWizard  # noqa: F401 (is it there?)
        except ImportError as exc:
            self.show_error(f"the validation wizard is not available: {exc}")
            return None
        held = self._real_rows()
        if held:
            if not self._wizard_pending:
                self._wizard_pending = True
                log.info("handing the %s to the validation wizard: disconnecting %s here first",
                         " and ".join(held), "it" if len(held) == 1 else "them")
                for name in held:
                    self.devices.disconnect_device(name)
            return None
        return self._make_wizard()

    def _make_wizard(self) -> Any:
        from angvel.gui.wizard import ValidationWizard

        self._wizard_pending = False
        # the window's rig file is the wizard's too, when it has the validation devices
        wiz = ValidationWizard(self, rig=self.rig if self.rig.can_validate else None)
        wiz.setAttribute(Qt.WidgetAttribute.WA_DeleteOnClose)
        wiz.show()
        self.wizardOpened.emit(wiz)
        return wiz

    def show_error(self, text: str) -> None:
        """Show (or with "" hide) the error banner above the plots."""
        self.banner.setText(text)
        self.banner.setVisible(bool(text))
        if text:
            self.last_error = text

    # -- engine events ---------------------------------------------------------------------------

    def _on_frame(self, batch: FrameBatch) -> None:
        self.trace.add_bins(batch.bins)
        if batch.results:
            self.trace.add_results(batch.results, batch.fs)
            self.bursts.add_results(batch.results)
            self.omega.add_results(batch.results)
            self.stats.add_results(batch.results)

    def _on_started(self, info: dict) -> None:
        fs = float(info["fs_hz"])
        self.trace.reset(float(info["seconds_per_bin"]))
        self.bursts.reset(fs)
        self.omega.reset(fs)
        self.stats.reset(fs, model=self.controls.model.currentText().strip())
        self._fps = (time.monotonic(), self.frames)

    def _on_run_state(self, state: str) -> None:
        self.run_state = state
        self.controls.set_running(state)
        self.statusBar().showMessage(f"run: {state}")
        self.runStateChanged.emit(state)

    def _on_stopped(self, summary: dict) -> None:
        self.last_stop = summary
        if summary.get("error"):
            self.show_error(f"the run ended: {summary['error']}")
        if summary.get("files"):
            self.controls.next_record_name()
        if self._restart and not self._closing:
            self._restart = False
            self.start()
        self.runStopped.emit(summary)

    def _on_start_failed(self, message: str) -> None:
        self._restart = False
        self.show_error(f"could not start: {message}")
        self.startFailed.emit(message)

    def _on_engine_ready(self, _none: object = None) -> None:
        if self.run_state == "idle":
            self.statusBar().showMessage("engine ready (fit processes up)")

    def _on_device_info(self, info: DeviceInfo) -> None:
        self.device_panel.set_info(info)
        if self._wizard_pending and not self._closing and not self._real_rows():
            self._make_wizard()

    # -- display ---------------------------------------------------------------------------------

    def render(self) -> None:
        """One display frame: redraw what changed since the last one."""
        if self.trace.render():
            self.frames += 1
        # the other panels take turns, one per frame: what Qt paints in one pass of the event
        # loop stays small (all dirty views of a window are painted in the same pass)
        self._turn = (self._turn + 1) % len(self._secondary)
        for panel in self._secondary[self._turn]:
            panel.render()
        t0, f0 = self._fps
        now = time.monotonic()
        if now - t0 >= 1.0:
            fps = (self.frames - f0) / (now - t0)
            self._fps = (now, self.frames)
            if self.run_state == "running":
                self.statusBar().showMessage(f"run: running — display {fps:.0f} frames/s")

    # -- closing ---------------------------------------------------------------------------------

    def closeEvent(self, event: QCloseEvent) -> None:
        """Stop a run and close the devices (in the engine and the device thread), then close. The first close
        request is deferred until the engine process and the device thread have ended (never
        blocks the event loop)."""
        if self._close_ok:
            self._detach_logging()
            event.accept()
            return
        event.ignore()
        if self._closing:
            return
        self._closing = True
        self._save_settings()
        if self.run_state in ("starting", "running"):
            log.info("closing: stopping the run first")
            self.statusBar().showMessage("stopping the run before closing…")
        self.engine.shutdown()
        self.devices.shutdown()
        QTimer.singleShot(CLOSE_DEADLINE_MS, self._force_close)

    def _thread_done(self) -> None:
        self._threads_left -= 1
        if self._threads_left <= 0 and self._closing:
            self._close_ok = True
            self.caller.close()
            self.render_timer.stop()
            self.log_panel.render()
            self.stats.render()
            self.close()

    def _force_close(self) -> None:
        if not self._close_ok:
            log.error("the engine or device thread did not end within %d s; closing anyway", CLOSE_DEADLINE_MS // 1000)
            self.engine.terminate()
            self._close_ok = True
            self.close()

    def _detach_logging(self) -> None:
        for name in LOGGERS:
            logging.getLogger(name).removeHandler(self.log_handler)
        for lg, level in self._saved_levels:
            lg.setLevel(level)
        self._saved_levels.clear()

    @property
    def closed(self) -> bool:
        """True once the window has really closed (the engine and the device thread ended)."""
        return self._close_ok
