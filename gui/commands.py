"""``angvel gui``: registered with the ``angvel`` command through the ``angvel.commands``
entry point (so :mod:`instrument` never imports the GUI). Importing this module does not
import Qt: the window is imported when the command runs, with a clear error when the ``gui``
extra is not installed.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from angvel.instrument.errors import AngvelError

GUI_EPILOG = """\
examples:
  angvel gui                                   the virtual bench (simulated SLM, DMD and DAQ)
  angvel gui --rig rig.toml                    a rig file: its DAQ, SLM and DMD; the SLM panel and the wizard on it
  angvel gui --screenshot main.png --after 8   run 8 s on the bench, save the window, exit
  angvel gui --screenshot main.png --slm-screenshot slm.png --after 8
                                               also show the scene's hologram on the SLM, save the SLM tab
  angvel gui --wizard-screenshots docs/screenshots   save every page of the validation wizard, exit
Keyboard: F5 start, Shift+F5 stop, Ctrl+R record, Ctrl+W validation wizard, Ctrl+Q quit.
"""


class GuiUnavailableError(AngvelError):
    """The GUI cannot start: the ``gui`` extra (PySide6, pyqtgraph) is not installed."""


def _seconds(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(v) or v < 0:
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text!r}")
    return v


def add_subcommands(subparsers: argparse._SubParsersAction) -> None:
    """Add ``gui`` to the ``angvel`` sub-parsers."""
    g = subparsers.add_parser(
        "gui", help="the lab window: devices, live signal, bursts, Ω; the DMD validation wizard",
        epilog=GUI_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    src = g.add_mutually_exclusive_group()
    src.add_argument("--bench", choices=["virtual"], default=None, help="the virtual bench (the default)")
    src.add_argument("--rig", type=Path, default=None, metavar="RIG.toml", help="rig file (docs/rigs/; the same file as angvel measure and angvel validate)")
    g.add_argument("--screenshot", type=Path, default=None, metavar="FILE",
                   help="acquire for --after seconds, save a PNG of the main window and exit")
    g.add_argument("--after", type=_seconds, default=5.0, metavar="S",
                   help="seconds of acquisition before --screenshot / --slm-screenshot (default 5)")
    g.add_argument("--slm-screenshot", type=Path, default=None, metavar="FILE",
                   help="during that run, design the scene's hologram, show it on the SLM, read it back and "
                        "save a PNG of the SLM tab (with or without --screenshot)")
    g.add_argument("--wizard-screenshots", type=Path, default=None, metavar="DIR",
                   help="walk the validation wizard on the bench, save one PNG per page into DIR and exit")
    g.add_argument("--seed", type=int, default=0, help="seed of the virtual bench's simulated flow (default 0)")
    g.set_defaults(func=cmd_gui)


def cmd_gui(args: argparse.Namespace) -> int:
    """Run the GUI (or take the screenshots); returns the exit status. Raises
    GuiUnavailableError when PySide6 or pyqtgraph is missing."""
    try:
        import pyqtgraph  # noqa: F401
        import PySide6  # noqa: F401
    except ImportError as exc:
        raise GuiUnavailableError(
            f"the GUI needs the gui extra ({exc.name} is missing): pip install 'angvel[gui]'"
        ) from None
    from angvel.gui.app import run_gui

    return run_gui(args)
