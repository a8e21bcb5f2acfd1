"""The virtual bench: simulated SLM → emulated DMD → photodetector → bench DAQ, on one clock."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from angvel.drivers.bench.base import AcquisitionSettings, Recording
from angvel.drivers.bench.clock import BenchClock
from angvel.drivers.bench.errors import BenchError
from angvel.drivers.bench.imperfections import BenchImperfections, BenchOptics
from angvel.drivers.bench.light import BenchLight
from angvel.drivers.bench.timing import frame_timing
from angvel.drivers.bench.video_port import SimulatedVideoPort
from angvel.drivers.daq.sim.bench import BenchDaq
from angvel.drivers.dmd.emulator_usb import SimulatedDlpc350Backend
from angvel.drivers.dmd.lightcrafter import LightCrafter4500
from angvel.drivers.dmd.video import DmdVideo, hold_video
from angvel.instrument.optics.dmd_render import DiscTransit
from angvel.instrument.errors import ParameterError
from angvel.instrument.optics.dmd_geometry import BeamOnDmd
from angvel.instrument.optics.hologram import Hologram
from angvel.instrument.optics.slm_models import SLMModel


class VirtualBench:
    """The simulated rig of paper Fig. 3a on one clock (module docstring).

    imperfections: :class:`BenchImperfections`; optics: :class:`BenchOptics`; rng: seeded
    generator for the detector noise; paced: real-time instead of free-running;
    placement: where the beam axis lies on the DMD (default: the array centre).
    Use as a context manager or call :meth:`close`.
    """

    name = "virtual bench"

    def __init__(
        self,
        imperfections: BenchImperfections | None = None,
        optics: BenchOptics | None = None,
        rng: np.random.Generator | None = None,
        *,
        paced: bool = False,
        placement: BeamOnDmd | None = None,
        real_slm: Any = None,
    ) -> None:
        if rng is None:
            raise ParameterError("the virtual bench needs a seeded numpy.random.Generator (rng)")
        self.imperfections = imperfections if imperfections is not None else BenchImperfections.default()
        self.optics = optics if optics is not None else BenchOptics()
        self.placement = placement if placement is not None else BeamOnDmd(px_um=self.optics.dmd_px_um)
        self.clock = BenchClock(paced=paced)
        self.epoch = time.time()
        #: the optics and detector (the SLM's beam on the mirrors, their light, the volts)
        self.light = BenchLight(self.imperfections, self.optics, rng, self.placement)
        self.slm = self.light.slm
        self.detector = self.light.detector
        self.real_slm = real_slm
        self.backend = SimulatedDlpc350Backend(clock=self.clock)
        self.dmd = LightCrafter4500(backend=self.backend, clock=self.clock)
        self.port = SimulatedVideoPort(self.backend.device, self.clock, self.light)
        self.daq = BenchDaq.on_bench(self)
        if real_slm is not None:
            real_slm.open()
        self.dmd.open()
        self.daq.open()

    # -- devices --------------------------------------------------------------------------------

    @property
    def panel(self) -> SLMModel:
        """The SLM panel the bench models (design holograms for it)."""
        return self.slm.constraints

    @property
    def mirror_power_w(self) -> np.ndarray | None:
        """The beam's power on each DMD mirror for the hologram shown, W (None before one is)."""
        return self.light.mirror_power_w

    def show_hologram(self, hologram: Hologram | np.ndarray) -> None:
        """Show a hologram on the SLM (and on the real screen, if one is attached); recompute
        the beam on the mirrors."""
        if self.real_slm is not None:
            self.real_slm.show(hologram)
        self.light.show(hologram)

    def make_video(self, transit: DiscTransit, frame_rate_hz: float, placement: BeamOnDmd | None = None) -> DmdVideo:
        """The LightCrafter's HOLD video of ``transit`` (:func:`angvel.drivers.dmd.video.hold_video`)."""
        return hold_video(transit, frame_rate_hz, placement)

    def upload(self, video: DmdVideo) -> Any:
        """Configure, validate and start ``video`` on the DMD (the real driver, emulated device)."""
        return self.dmd.upload(video)

    def optical_power(self, t: np.ndarray) -> np.ndarray:
        """Power reaching the detector at times ``t`` (s, increasing), W; none (0 W) while no
        hologram is shown (the iris passes only the hologram's first order)."""
        return self.light.optical_power(t)

    def detector_volts(self, t: np.ndarray, fs_hz: float) -> np.ndarray:
        """The detector output at times ``t`` (s), V."""
        return self.light.detector_volts(t, fs_hz)

    # -- a validation run ---------------------------------------------------------------------------

    def record(self, video: DmdVideo, acquisition: AcquisitionSettings) -> Recording:
        """Record the detector while ``video`` (already uploaded and running) plays: dark for
        ``acquisition.dark_s``, the video from the next VSYNC, dark again."""
        if self.mirror_power_w is None:
            raise BenchError("show a hologram before recording: the bench has no beam")
        daq, clock = self.daq, self.clock
        daq.configure(acquisition.rate_hz, acquisition.range_v, acquisition.channel)
        daq.start()
        t0 = daq.start_time
        fs = daq.config.rate_hz
        first_tick = int(math.ceil((t0 + acquisition.dark_s) * clock.tick_hz))
        self.port.play(video, first_tick)
        vsync = 1.0 / clock.tick_hz
        holds = np.array([h for _, h in video.display_schedule()], dtype=np.int64)
        sent = first_tick + np.concatenate([[0], np.cumsum(holds)[:-1]])
        timing = frame_timing(video, sent, vsync)
        video_end = timing.end_s
        t_end = video_end + acquisition.dark_s
        chunks = []
        n_total = int(math.ceil((t_end - t0) * fs))
        got = 0
        while got < n_total:
            block = daq.read(timeout_s=1.0)
            if block is None:
                continue
            chunks.append(block.samples)
            got += block.samples.size
        daq.stop()
        samples = np.concatenate(chunks)[:n_total]
        return Recording(
            samples=samples,
            fs_hz=fs,
            frame_start_s=timing.start_s - t0,
            frame_duration_s=timing.duration_s,
            dark_before_s=(0.0, first_tick * vsync - t0),
            dark_after_s=(video_end - t0, t_end - t0),
            lost_samples=daq.stats.lost_samples,
        )

    def describe(self) -> dict:
        """Devices, optics and imperfections, for the report."""
        return {
            "rig": self.name,
            "clock": "paced" if self.clock.paced else "free-running (simulated time)",
            "slm": f"simulated {self.panel.name} ({self.panel.bit_depth}-bit)"
            + ("" if self.real_slm is None else " + real screen"),
            "dmd": "LightCrafter4500 driver on the simulated DLPC350 (pyusb backend)",
            "daq": "bench DAQ (16-bit, simulated photodetector)",
            **self.light.describe(),
        }

    def close(self) -> None:
        """Close every device (idempotent)."""
        self.daq.close()
        self.dmd.close()
        self.light.close()
        if self.real_slm is not None:
            self.real_slm.close()
        self.clock.set_tick_handler(None)

    def __enter__(self) -> VirtualBench:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
