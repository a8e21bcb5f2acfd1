"""The hardware rig: real SLM, LightCrafter 4500 and DAQ driven for a validation run."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from angvel.drivers.bench.base import AcquisitionSettings, Recording
from angvel.drivers.bench.errors import BenchError
from angvel.drivers.bench.timing import frame_timing
from angvel.drivers.daq.base import DaqDriver
from angvel.drivers.dmd.video import DmdVideo, hold_video
from angvel.instrument.optics.dmd_geometry import BeamOnDmd
from angvel.instrument.optics.dmd_render import DiscTransit
from angvel.instrument.optics.hologram import Hologram
from angvel.instrument.optics.slm_models import SLMModel, slm_model


class HardwareRig:
    """Real devices: an SLM on a screen (or external), the LightCrafter 4500 over USB with its
    video port on a screen, and a DAQ driver from :mod:`angvel.drivers.daq`. The DAQ is read on a
    thread while the video plays on the GUI thread; frame times come from the flip times
    plus one VSYNC of DMD latency, aligned to the DAQ's sample 0 by the host clocks: sample 0
    is put at the earliest of (arrival − samples so far / rate) over the blocks, so the
    estimate is as late as the quickest block's latency (which the middle-of-frame averaging
    absorbs at slow frame rates). ``name`` and ``details`` (called by :meth:`describe`, its
    entries merged in) say what the rig is, e.g. a rig of simulated devices behind these
    drivers (:mod:`angvel.drivers.bench.coupled`); ``closing``: more to close after the devices
    (that rig's simulated light). Untested on hardware."""

    def __init__(self, slm: Any, dmd: Any, port: Any, daq: DaqDriver, *, name: str = "hardware rig",
                 details: Callable[[], dict] | None = None, closing: tuple[Any, ...] = ()) -> None:
        self.name = name
        self.details = details
        self.closing = tuple(closing)
        self.slm, self.dmd, self.port, self.daq = slm, dmd, port, daq
        if slm is not None:
            slm.open()
        dmd.open()
        port.open()
        daq.open()

    @property
    def panel(self) -> SLMModel:
        """The SLM panel holograms are designed for (the SDE1024 for an external SLM)."""
        return self.slm.constraints if self.slm is not None else slm_model("SDE1024")

    def show_hologram(self, hologram: Hologram) -> None:
        """Show the hologram (nothing to do for an external SLM)."""
        if self.slm is not None:
            self.slm.show(hologram)

    def make_video(self, transit: DiscTransit, frame_rate_hz: float, placement: BeamOnDmd | None = None) -> DmdVideo:
        """The LightCrafter's HOLD video of ``transit`` (:func:`angvel.drivers.dmd.video.hold_video`)."""
        return hold_video(transit, frame_rate_hz, placement)

    def upload(self, video: DmdVideo) -> Any:
        """Configure, validate and start the video on the LightCrafter."""
        return self.dmd.upload(video)

    def record(self, video: DmdVideo, acquisition: AcquisitionSettings) -> Recording:
        """Play ``video`` on the LightCrafter's screen while a thread reads the DAQ."""
        daq = self.daq
        daq.configure(acquisition.rate_hz, acquisition.range_v, acquisition.channel)
        blocks: list[Any] = []
        stop = threading.Event()
        errors: list[BaseException] = []

        def reader() -> None:
            try:
                while not stop.is_set():
                    b = daq.read(timeout_s=0.5)
                    if b is not None:
                        blocks.append((time.monotonic(), b))
            except BaseException as exc:  # reported below
                errors.append(exc)

        daq.start()
        thread = threading.Thread(target=reader, name="validation-daq", daemon=True)
        thread.start()
        time.sleep(acquisition.dark_s)
        record = self.port.play(video)
        time.sleep(acquisition.dark_s)
        stop.set()
        thread.join(timeout=5.0)
        daq.stop()
        if errors:
            raise errors[0]
        if not blocks:
            raise BenchError("the DAQ delivered no samples during the video")
        fs = daq.config.rate_hz
        # host time of sample 0: each block says "no earlier than arrival − its end / fs"; the
        # quickest block's bound is the tightest (latency only ever makes a block late)
        ends = np.cumsum([b.samples.size for _, b in blocks])
        t0 = min(mono - end / fs for (mono, _), end in zip(blocks, ends))
        samples = np.concatenate([b.samples for _, b in blocks])
        vsync = record.vsync_s
        timing = frame_timing(video, (np.asarray(record.flip_s) - t0) / vsync, vsync)
        return Recording(samples, fs, timing.start_s, timing.duration_s, (0.0, timing.mirrors_on_s - vsync),
                         (timing.end_s, samples.size / fs), daq.stats.lost_samples)

    def describe(self) -> dict:
        """Which devices, for the report."""
        return {"rig": self.name, "slm": repr(self.slm), "dmd": "LightCrafter4500 (USB)", "daq": repr(self.daq),
                **(self.details() if self.details is not None else {})}

    def close(self) -> None:
        """Close every device, then what ``closing`` names."""
        for dev in (self.daq, self.port, self.dmd, self.slm, *self.closing):
            if dev is not None:
                dev.close()
