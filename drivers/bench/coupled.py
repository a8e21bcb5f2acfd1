"""A rig of simulated devices behind their real transports, joined by the bench's physics.

Such a rig (``dmd.transport = "emulated"`` in a rig file, docs/rigs/simulated-devices.toml)
is driven through the real drivers and transports: the SLM is the Qt SLM's full-screen window
(:class:`~angvel.drivers.slm.qt_slm.QtSLM`), the DMD the LightCrafter 4500 driver over pyusb on the
DLPC350 emulator's backend, its video port a full-screen window on a second screen, and the DAQ
the serial driver reading the simulated DAQ on a pseudo-terminal. :class:`CoupledLight` is the
light between them, with the virtual bench's optics (:class:`~angvel.drivers.bench.light.BenchLight`):

* **SLM → beam.** A simulated panel is plugged into the SLM's screen
  (:meth:`CoupledLight.slm_screen`, a :data:`~angvel.drivers.display.qt.ScreenSink`): it reads back
  what the window shows and computes the beam that hologram makes on the DMD's mirrors (the
  computed optics of the virtual bench: input beam, panel, 4f relay, iris). The computation
  (≈ 0.5 s) runs on a thread of its own; until it is done the beam is the previous one, as
  while a liquid crystal settles. A uniform frame (a dark window) has no carrier: no light
  passes the iris on the first order, so there is no beam.
* **Video port → mirrors.** The emulator's video input is plugged into the video port's screen
  (:meth:`CoupledLight.video_screen`): each frame the window shows, read back from it, is sent
  to the DLPC350 at the moment it was painted, and sent again every VSYNC (1/60 s) until the
  next one — a link whose VSYNC follows the source's flips, which is what
  :func:`~angvel.drivers.bench.timing.frame_timing` assumes of a hardware rig's flip times. The
  mirror states the emulator returns (those of the frame before: one VSYNC of latency, and
  only while the driver has a VSYNC-triggered sequence running) are lit by the beam until the
  next VSYNC.
* **Detector → DAQ.** The simulated DAQ samples :meth:`CoupledLight.detector_volts` at its
  samples' times on the host's monotonic clock — the power of the lit mirrors through the
  bench's photodetector, with ``rig.imperfections``' noise seeded by ``rig.seed``. Its START
  waits for a beam still being computed (:meth:`CoupledLight.prepare`).

The screens, the pseudo-terminal and the USB backend are the real ones; only the hardware
behind them is simulated, so everything a validation does on this rig goes through the code a
lab rig runs, and a validation on it measures the bench's physics.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import replace
from typing import Any

import numpy as np

from angvel.drivers.bench.errors import BenchError
from angvel.drivers.bench.imperfections import BenchImperfections, BenchOptics
from angvel.drivers.bench.light import BenchLight
from angvel.drivers.bench.timing import VSYNC_HZ
from angvel.drivers.dmd.emulator_usb import SimulatedDlpc350Backend
from angvel.instrument.optics.slm_models import slm_model

__all__ = ["CoupledLight", "SCREEN_ROLES"]

log = logging.getLogger(__name__)

#: The screens of a rig the light is plugged into: the SLM's and the DMD's video port's.
SCREEN_ROLES = ("slm", "display")
#: Lit stretches kept when no DAQ asks for them, s (a DAQ asks for times at most its FIFO behind).
KEEP_LIGHT_S = 2.0
#: Longest wait for the beam thread to stop at close, s.
THREAD_WAIT_S = 10.0

_NOTHING = object()  # no SLM frame waiting for the beam thread


class CoupledLight:
    """The light of a rig of simulated devices (module docstring).

    imperfections, optics, rng: the virtual bench's (:class:`~angvel.drivers.bench.BenchImperfections`,
    :class:`~angvel.drivers.bench.BenchOptics`, a seeded generator for the detector's noise); panel:
    the SLM model behind the SLM's screen (its bit depth is the screen's, whatever the
    imperfections say); backend: the DLPC350 emulator's pyusb backend the LightCrafter driver
    talks to (default: a new one on the host's clock). Counters for tests and reports:
    :attr:`beams` (SLM frames whose beam was computed), :attr:`frames` (video frames received),
    :attr:`vsyncs` (VSYNCs sent to the emulator). Close with :meth:`close`.
    """

    def __init__(self, imperfections: BenchImperfections, optics: BenchOptics, rng: np.random.Generator, *,
                 panel: str = "SDE1024", backend: SimulatedDlpc350Backend | None = None) -> None:
        model = slm_model(panel)
        imperfections = replace(imperfections, slm_bit_depth=model.bit_depth)  # a screen carries 8 bits
        self.light = BenchLight(imperfections, replace(optics, slm_model=panel), rng)
        self.backend = backend if backend is not None else SimulatedDlpc350Backend()
        self._lock = threading.RLock()  # the video link and the light
        # the light's time is the host's monotonic clock from here (the detector's drifts run from 0)
        self._origin = time.monotonic()
        self._frame: np.ndarray | None = None  # what the video port's screen shows; None: no signal
        self._next_vsync: float | None = None
        self._last_vsync = -math.inf
        self._beam_cv = threading.Condition()
        self._waiting: Any = _NOTHING  # the newest SLM frame (gray) not yet taken by the beam thread
        self._computing = False
        self._beam_thread: threading.Thread | None = None
        self._closed = False
        self.beams = 0
        self.frames = 0
        self.vsyncs = 0

    # -- what is plugged into the screens ---------------------------------------------------------

    def screen_sink(self, role: str) -> Any:
        """The :data:`~angvel.drivers.display.qt.ScreenSink` for the screen of ``role``: "slm"
        (:meth:`slm_screen`) or "display" (:meth:`video_screen`). Raises BenchError otherwise."""
        if role == "slm":
            return self.slm_screen
        if role == "display":
            return self.video_screen
        raise BenchError(f"no screen {role!r} in a rig of simulated devices; the screens are {SCREEN_ROLES}")

    def slm_screen(self, rgb: np.ndarray | None, t: float) -> None:
        """The SLM's screen shows ``rgb`` from time ``t`` (None: its window closed): the
        simulated panel takes the gray levels (the red channel) and its beam is computed on
        the beam thread; only the newest frame waiting is computed."""
        gray = None if rgb is None else np.ascontiguousarray(rgb[:, :, 0])
        with self._beam_cv:
            if self._closed:
                return
            self._waiting = gray
            if self._beam_thread is None:
                self._beam_thread = threading.Thread(target=self._beam_loop, name="coupled-light beam", daemon=True)
                self._beam_thread.start()
            self._beam_cv.notify_all()

    def video_screen(self, rgb: np.ndarray | None, t: float) -> None:
        """The video port's screen shows ``rgb`` from time ``t`` (host monotonic s; None: its
        window closed, no more VSYNCs): sent to the DLPC350 at ``t`` — or just after the last
        VSYNC already sent, if a DAQ has asked for the light past ``t`` meanwhile — and every
        VSYNC after until the next frame."""
        t -= self._origin
        with self._lock:
            self._advance(t, before=True)
            if rgb is None:
                self._frame = self._next_vsync = None
                return
            rgb.setflags(write=False)  # ours from here: the emulator may keep it as it is
            self._frame = rgb
            self.frames += 1
            at = t if t > self._last_vsync else self._last_vsync + 1e-6
            self._vsync(at)

    # -- the DAQ's side ---------------------------------------------------------------------------

    def prepare(self, timeout_s: float) -> bool:
        """Wait (at most ``timeout_s`` s) until the beam of the SLM's newest frame is computed;
        True if it is (:class:`~angvel.drivers.daq.sim.core.DetectorSignal`). Never raises."""
        deadline = time.monotonic() + max(0.0, timeout_s)
        with self._beam_cv:
            while self._waiting is not _NOTHING or self._computing:
                left = deadline - time.monotonic()
                if left <= 0 or self._closed:
                    return False
                self._beam_cv.wait(left)
        return True

    def detector_volts(self, t: np.ndarray, fs_hz: float) -> np.ndarray:
        """The photodetector's output at times ``t`` (host monotonic s, increasing, not in the
        future) sampled at ``fs_hz``, V: the VSYNCs up to ``t[-1]`` are sent first."""
        t = np.asarray(t, dtype=np.float64) - self._origin
        with self._lock:
            self._advance(float(t[-1]), before=False)
            return self.light.detector_volts(t, fs_hz)

    # -- machinery --------------------------------------------------------------------------------

    def _advance(self, until: float, *, before: bool) -> None:
        """Send the VSYNCs due up to ``until`` (s; strictly before it when ``before``). Repeats
        of a frame the emulator already has, whose light nobody can ask for any more (over
        :data:`KEEP_LIGHT_S` ago), are skipped: they would change nothing."""
        if self._next_vsync is None:
            return
        behind = until - KEEP_LIGHT_S - self._next_vsync
        if behind > 0:  # the frame was sent at its flip: the emulator has it
            self._next_vsync += math.floor(behind * VSYNC_HZ) / VSYNC_HZ
        while self._next_vsync is not None and (self._next_vsync < until if before else self._next_vsync <= until):
            self._vsync(self._next_vsync)

    def _vsync(self, at: float) -> None:
        """A VSYNC at ``at`` (s) with the screen's frame: what the mirrors showed ends, what the
        emulator returns is lit by the beam in use."""
        assert self._frame is not None
        states = self.backend.device.feed_video_frame(self._frame)
        mirrors = self.light.mirrors
        mirrors.clip(at)
        mirrors.forget_before(at - KEEP_LIGHT_S)
        self.light.vsync(at, states)
        self._last_vsync = at
        self._next_vsync = at + 1.0 / VSYNC_HZ
        self.vsyncs += 1

    def _beam_loop(self) -> None:
        while True:
            with self._beam_cv:
                while self._waiting is _NOTHING and not self._closed:
                    self._beam_cv.wait()
                if self._closed:
                    return
                gray, self._waiting = self._waiting, _NOTHING
                self._computing = True
            try:
                power = self._beam_of(gray)
            except Exception as exc:  # a frame the panel cannot take: no beam, said in the log
                log.error("simulated SLM panel: %s", exc)
                power = None
            with self._lock:
                self.light.use_beam(power)
            with self._beam_cv:
                self._computing = False
                self.beams += 1
                self._beam_cv.notify_all()

    def _beam_of(self, gray: np.ndarray | None) -> np.ndarray | None:
        """The beam's power on each mirror for the gray frame on the SLM's screen, W; None for
        no signal or a uniform frame (no carrier: nothing passes the first-order iris)."""
        if gray is None or int(gray.min()) == int(gray.max()):
            return None
        return self.light.beam_for(gray)

    # -- life ---------------------------------------------------------------------------------------

    def describe(self) -> dict:
        """The optics and imperfections, and what the light has seen, for a report."""
        return {**self.light.describe(), "slm frames computed": self.beams, "video frames": self.frames,
                "vsyncs": self.vsyncs}

    def close(self) -> None:
        """Stop the beam thread and close the simulated panel (idempotent). Raises BenchError if
        the thread does not stop."""
        with self._beam_cv:
            self._closed = True
            thread, self._beam_thread = self._beam_thread, None
            self._beam_cv.notify_all()
        if thread is not None:
            thread.join(THREAD_WAIT_S)
            if thread.is_alive():
                raise BenchError(f"the simulated SLM's beam thread did not stop within {THREAD_WAIT_S:g} s")
        self.light.close()
