"""The state the wizard's pages share: the rig configuration, the scene, the connection, the
checked grid, the run's outcome, and the two worker threads (:mod:`angvel.gui.wizard.jobs`).

One instance per wizard (no global state); it lives on the GUI thread and is changed only
there, from the jobs' results.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from PySide6.QtCore import QObject, Signal

from angvel.instrument.sim.scene import Scene
from angvel.instrument.validate.rig import RigConfig, default_frame_rate_hz, validation_range_v
from angvel.instrument.validate.run import ValidationSettings

from angvel.gui.gui_thread import GuiThreadCaller
from angvel.gui.wizard.jobs import JobThread
from angvel.gui.wizard.devices import Connection, connect_rig
from angvel.gui.wizard.grid_fields import GridCheck, GridFields, validation_settings
from angvel.gui.wizard.preview import SimulatorCache
from angvel.gui.wizard.runner import RunOutcome


class WizardState(QObject):
    """Shared state of one wizard.

    config: the rig (the virtual bench if None), composed by
    :func:`~angvel.gui.wizard.devices.connect_rig`. The device thread
    is the only one that calls the rig — its Qt windows through :attr:`caller`, on the GUI
    thread —, the compute thread does everything else that may take a while.
    """

    scene_changed = Signal()
    connection_changed = Signal()
    grid_changed = Signal()
    outcome_changed = Signal()

    def __init__(self, config: RigConfig | None, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.given_config = config
        #: Runs the Qt devices' calls on the GUI thread for the device thread.
        self.caller = GuiThreadCaller(self)
        self.config: RigConfig = config if config is not None else RigConfig.virtual()
        self.scene: Scene | None = None
        self.hologram_l: int | None = None
        self.connection: Connection | None = None
        self.fields = GridFields.paper(self.default_frame_rate_hz)
        self.check: GridCheck | None = None
        self.outcome: RunOutcome | None = None
        self.saved: tuple[Path, ...] = ()
        self.simulators = SimulatorCache()
        # the rig the device thread has open; read and written on that thread only, so a
        # connect that ends after the wizard closed is still closed (on_stop)
        self._open_rig = None
        self.device = JobThread("wizard-device", self, on_stop=self._close_open_rig)
        self.compute = JobThread("wizard-compute", self)

    @property
    def default_frame_rate_hz(self) -> float:
        """60 Hz (one frame per VSYNC) on the virtual bench, 20 Hz on a rig of simulated devices,
        the paper's 0.225 Hz on a lab rig (:func:`~angvel.instrument.validate.rig.default_frame_rate_hz`)."""
        return default_frame_rate_hz(self.config)

    @property
    def rig(self) -> Any:
        """The connected rig, or None."""
        return self.connection.rig if self.connection is not None and self.connection.runnable else None

    def settings(self) -> ValidationSettings:
        """The run settings of the current fields (as ``angvel validate`` makes them)."""
        range_v = validation_range_v(self.config)
        return validation_settings(self.fields.frame_rate_hz, self.fields.daq_rate_hz, range_v, self.hologram_l)

    def connect(self, config: RigConfig) -> Connection:
        """Job of the device thread: connect ``config`` (:func:`connect_rig`), after closing
        a rig still open."""
        self._close_open_rig()
        conn = connect_rig(config, self.caller)
        self._open_rig = conn.rig
        return conn

    def _close_open_rig(self) -> None:
        rig, self._open_rig = self._open_rig, None
        if rig is not None:
            rig.close()

    def set_connection(self, connection: Connection | None) -> None:
        """Record a new connection (or none) and tell the pages."""
        self.connection = connection
        self.connection_changed.emit()

    def set_outcome(self, outcome: RunOutcome | None) -> None:
        """Record a run's outcome and tell the pages."""
        self.outcome = outcome
        self.saved = ()
        self.outcome_changed.emit()

    def close_devices(self) -> None:
        """Close the rig on the device thread (queued after whatever runs there)."""
        self.connection = None
        self.device.submit("disconnect", lambda report: self._close_open_rig())

    def shutdown(self, timeout_s: float = 5.0) -> bool:
        """Close the rig and end both threads, waiting up to ``timeout_s`` (s) each. Call
        only when no run is in progress (a run ends first; see the wizard's close). A rig with
        Qt windows is closed through the GUI thread: on the GUI thread, wait with
        ``timeout_s = 0`` and let the event loop run until the threads' ``stopped`` signals."""
        self.close_devices()
        a = self.device.stop(timeout_s)
        b = self.compute.stop(timeout_s)
        return a and b

