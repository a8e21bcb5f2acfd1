"""``angvel devices``: what is attached and usable, and what is wrong, each with its fix.

Registered with the ``angvel`` command through the ``angvel.commands`` entry point (so
:mod:`angvel.instrument` never imports the drivers' discovery code). The probes are in
:mod:`angvel.drivers.discovery`; this module prints their findings as text or JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import TextIO

from angvel.drivers.discovery import KINDS, NOTE, PROBLEM, DiscoverySetup, Finding, discover

DEVICES_EPILOG = """\
examples:
  angvel devices           serial ports, angvel's USB devices, screens, NI devices; problems with their fix
  angvel devices --json    the same as one JSON object (findings by kind)
Exit status 0 whenever it could look, even with nothing attached or problems found.
"""

#: Section titles of the text output, by finding kind.
TITLES = {
    "serial": "serial ports",
    "usb": "USB (LightCrafter 4500 0451:6401, angvel USB-bulk DAQ 1209:0001)",
    "screen": "screens (SLM, DMD video port)",
    "ni": "NI-DAQmx",
}


def add_subcommands(subparsers: argparse._SubParsersAction) -> None:
    """Add ``devices`` to the ``angvel`` sub-parsers."""
    d = subparsers.add_parser(
        "devices", help="what is attached and usable (serial, USB, screens, NI) and what is wrong",
        epilog=DEVICES_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    d.add_argument("--json", action="store_true", help="machine-readable output (one JSON object)")
    d.set_defaults(func=cmd_devices)


def format_findings(findings: dict[str, list[Finding]]) -> str:
    """The findings as text: one section per kind, one line per finding, its fix below it."""
    lines: list[str] = []
    for kind in KINDS:
        items = findings.get(kind, [])
        if not items:
            continue
        lines.append(TITLES[kind])
        for f in items:
            mark = {PROBLEM: "PROBLEM ", NOTE: "note    "}.get(f.status, "ok      ")
            lines.append(f"  {mark}{f.name}: {f.summary}")
            if f.fix:
                lines.append(f"          fix: {f.fix}")
    n = sum(f.status == PROBLEM for items in findings.values() for f in items)
    lines.append(f"{n} problem(s)" if n else "no problems found")
    return "\n".join(lines)


def findings_json(findings: dict[str, list[Finding]]) -> dict:
    """The findings as plain data: ``{kind: [finding, ...], "problems": count}``."""
    out: dict = {kind: [f.to_dict() for f in findings.get(kind, [])] for kind in KINDS}
    out["problems"] = sum(f.status == PROBLEM for items in findings.values() for f in items)
    return out


def run_devices(as_json: bool = False, setup: DiscoverySetup | None = None, out: TextIO | None = None) -> int:
    """Look (through ``setup``; default: this machine), print the findings to ``out`` (stdout)
    as text or JSON, and return the exit status: 0, since looking worked."""
    stream = out if out is not None else sys.stdout
    findings = discover(setup)
    if as_json:
        stream.write(json.dumps(findings_json(findings), indent=2) + "\n")
    else:
        stream.write(format_findings(findings) + "\n")
    return 0


def cmd_devices(args: argparse.Namespace) -> int:
    """Run ``angvel devices``; returns the exit status."""
    return run_devices(as_json=bool(args.json))
