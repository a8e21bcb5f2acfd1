"""One widget per panel of the main window: devices, acquisition controls, live trace,
latest bursts, Ω estimates, statistics, log. Panels hold bounded buffers and redraw only
from :meth:`render` calls of the window's display timer, never per data chunk."""
