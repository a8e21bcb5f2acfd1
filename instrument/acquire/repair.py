"""Clearing the writer flags a killed recorder leaves in its file (``angvel recording repair``).

A recording is written in SWMR mode: while the writer has it open, the file's superblock
carries the status flags "open for writing" and "open for SWMR writing". A writer that
closes the file clears them; one that is killed (``kill -9``, a crash, a power cut) leaves
them set. Such a file holds everything up to the last flush and :func:`open_recording`
(an SWMR reader, ``h5py.File(path, "r", libver="latest", swmr=True)``) reads it — but a
plain ``h5py.File(path)``, ``h5dump`` and HDFView refuse it: "file is already open for
write (may use <h5clear file> to clear file consistency flags)".

:func:`repair_recording` clears those two flags in place (the superblock's status byte,
with its checksum recomputed: what ``h5clear -s`` does, without the HDF5 tools), after
making sure no process still has the file open, then checks that a plain reader opens it.
Nothing else in the file changes. The daemon does it at start for the recordings in its
directory (:func:`repair_directory`), one log line per file.
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path

import h5py

from angvel.instrument.acquire.errors import RecordingFormatError, RecordingInUseError
from angvel.instrument.acquire.h5layout import FORMAT_NAME
from angvel.instrument.acquire.runfile import _SWMR_WRITE_ACCESS, _WRITE_ACCESS, HDF5_SIGNATURE, _lookup3

log = logging.getLogger(__name__)

#: The superblock status flags a writer sets and a clean close clears.
WRITER_FLAGS = _WRITE_ACCESS | _SWMR_WRITE_ACCESS

#: Where open files cannot be listed (no /proc), a file modified less than this long ago (s)
#: is taken to be still written.
DEFAULT_IDLE_S = 10.0


@dataclass(frozen=True)
class RepairResult:
    """What :func:`repair_recording` did to ``path``. flags_before: the writer flags it found
    (0: the file was closed by its writer, nothing to do); raw_samples: the samples the
    file's ``progress`` row says were flushed (all readable now), None if the file is not an
    angvel recording."""

    path: Path
    flags_before: int
    raw_samples: int | None

    @property
    def repaired(self) -> bool:
        """True if writer flags were found and cleared."""
        return self.flags_before != 0

    def describe(self) -> str:
        """One line for a log or a terminal."""
        if not self.repaired:
            return f"{self.path}: closed by its writer, nothing to clear"
        held = "" if self.raw_samples is None else f"; it holds {self.raw_samples} flushed samples"
        return (f"{self.path}: cleared the writer flags (0x{self.flags_before:02x}) its writer left when it was "
                f"killed; plain HDF5 readers open it now{held}")


def _superblock(path: Path) -> tuple[bytes, int]:
    """The file's superblock (version 2 or 3, at offset 0) and the length of its checksummed
    part. Raises RecordingFormatError naming the file otherwise."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(12 + 4 * 8 + 4)
    except FileNotFoundError:
        raise RecordingFormatError(f"recording {str(path)!r} does not exist") from None
    if len(head) < 12 or head[:8] != HDF5_SIGNATURE:
        raise RecordingFormatError(f"{str(path)!r} is not an HDF5 file (no HDF5 signature at its start)")
    version, size_offsets = head[8], head[9]
    if version < 2:
        return head, 0  # superblocks v0/v1 carry no writer flags
    end = 12 + 4 * size_offsets
    if version > 3 or len(head) < end + 4 or _lookup3(head[:end]) != int.from_bytes(head[end:end + 4], "little"):
        raise RecordingFormatError(
            f"{str(path)!r}: superblock version {version} is not one angvel can repair; use `h5clear -s` (HDF5 tools)"
        )
    return head[: end + 4], end


def writer_flags(path: str | os.PathLike) -> int:
    """The writer flags (:data:`WRITER_FLAGS`) set in the superblock of ``path``: 0 for a file
    its writer closed. Raises RecordingFormatError if it is not an HDF5 file angvel can read."""
    head, end = _superblock(Path(path))
    return head[11] & WRITER_FLAGS if end else 0


def processes_with_file_open(path: str | os.PathLike) -> list[int] | None:
    """Process ids that have ``path`` open, from ``/proc`` (Linux): only the processes this
    user may inspect. None where open files cannot be listed (no ``/proc``)."""
    proc = Path("/proc")
    if not (proc / "self" / "fd").is_dir():
        return None
    st = os.stat(path)
    target = (st.st_dev, st.st_ino)
    pids = []
    for entry in proc.iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fds = list((entry / "fd").iterdir())
        except OSError:  # gone, or another user's
            continue
        for fd in fds:
            try:
                s = os.stat(fd)
            except OSError:
                continue
            if (s.st_dev, s.st_ino) == target:
                pids.append(int(entry.name))
                break
    return pids


def _check_not_in_use(path: Path, idle_s: float) -> None:
    pids = processes_with_file_open(path)
    if pids:
        who = "this process" if pids == [os.getpid()] else f"process{'es' if len(pids) > 1 else ''} {', '.join(map(str, pids))}"
        raise RecordingInUseError(
            f"{str(path)!r} is open in {who}: its writer may still be recording; stop it first "
            "(or read the file as it is with open_recording, an SWMR reader)"
        )
    if pids is None:
        age = time.time() - path.stat().st_mtime
        if age < idle_s:
            raise RecordingInUseError(
                f"{str(path)!r} was modified {age:.1f} s ago: its writer may still be recording "
                "(open files cannot be listed here); stop it first, or repair with --force"
            )


def _raw_samples(path: Path) -> int | None:
    """The progress row's ``raw_samples`` of an angvel recording opened by a plain reader."""
    with h5py.File(path, "r") as h5:
        if h5.attrs.get("format") != FORMAT_NAME:
            return None
        runs = [k for k in h5 if k.startswith("run_") and "progress" in h5[k]]
        return sum(int(h5[k]["progress"][0]["raw_samples"]) for k in runs)


def repair_recording(path: str | os.PathLike, *, force: bool = False, idle_s: float = DEFAULT_IDLE_S) -> RepairResult:
    """Clear the writer flags a killed writer left in ``path`` (see the module docstring), so
    that plain HDF5 readers (``h5py.File(path)``, h5dump, HDFView) open it.

    Refuses (RecordingInUseError) while a process has the file open — or, where open files
    cannot be listed, while it was modified less than ``idle_s`` s ago — unless ``force``.
    A file closed by its writer is left untouched (``result.repaired`` is False). Raises
    RecordingFormatError if the file is not HDF5 with a superblock angvel can patch, or if a
    plain reader still cannot open it afterwards (the flags are then put back as they were).
    """
    p = Path(path)
    head, end = _superblock(p)
    flags = head[11] & WRITER_FLAGS if end else 0
    if not flags:
        return RepairResult(p, 0, _raw_samples(p))
    if not force:
        _check_not_in_use(p, idle_s)
    patched = bytearray(head)
    patched[11] = head[11] & ~WRITER_FLAGS
    patched[end:end + 4] = _lookup3(bytes(patched[:end])).to_bytes(4, "little")
    _write_head(p, bytes(patched))
    try:
        samples = _raw_samples(p)
    except OSError as exc:
        _write_head(p, head)
        raise RecordingFormatError(
            f"{str(p)!r}: HDF5 cannot open it even without the writer flags ({exc}); left as it was"
        ) from exc
    return RepairResult(p, flags, samples)


def _write_head(path: Path, head: bytes) -> None:
    with open(path, "r+b") as fh:
        fh.write(head)
        fh.flush()
        os.fsync(fh.fileno())


def repair_directory(directory: str | os.PathLike, logger: logging.Logger | None = None) -> list[RepairResult]:
    """Clear the writer flags of every recording (``*.h5``) in ``directory`` that a killed
    writer left (what the daemon does at start), logging one line per such file: INFO when
    it was cleared, WARNING when it was left as it is (in use, or not repairable). Files their
    writer closed, and HDF5 files that are not angvel recordings, are left alone silently.
    Returns what was done to each file that had writer flags."""
    out = logger or log
    done = []
    for path in sorted(Path(directory).glob("*.h5")):
        try:
            if not writer_flags(path) or not _is_recording(path):
                continue
            result = repair_recording(path)
        except (RecordingFormatError, RecordingInUseError, OSError) as exc:
            out.warning("left the recording %s as it is: %s", path, exc)
            continue
        out.info("%s", result.describe())
        done.append(result)
    return done


def _is_recording(path: Path) -> bool:
    """True if an SWMR reader opens ``path`` and it says it is an angvel recording."""
    try:
        with h5py.File(path, "r", libver="latest", swmr=True) as h5:
            return h5.attrs.get("format") == FORMAT_NAME
    except OSError:
        return False


def cmd_recording_repair(args) -> int:
    """``angvel recording repair FILE...``: clear the writer flags of each file; one line per
    file on stdout (an error on stderr). Exit status 0, or 2 if a file could not be repaired."""
    import sys

    status = 0
    for path in args.files:
        try:
            print(repair_recording(path, force=args.force).describe())
        except (RecordingFormatError, RecordingInUseError, OSError) as exc:
            print(f"angvel: error: {exc}", file=sys.stderr)
            status = 2
    return status


def add_subcommands(subparsers) -> None:
    """Add ``recording repair`` to the ``angvel`` sub-parsers."""
    r = subparsers.add_parser("recording", help="recordings: repair one left by a killed writer")
    rsub = r.add_subparsers(dest="what", metavar="WHAT", required=True)
    rep = rsub.add_parser(
        "repair",
        help="clear the writer flags a killed writer left, so plain HDF5 tools (h5py, h5dump, HDFView) open the file",
        description="A recording whose writer was killed holds everything up to its last flush and opens with "
                    "angvel (an SWMR reader), but plain HDF5 readers refuse it: 'file is already open for write'. "
                    "This clears the superblock's writer flags in place (like `h5clear -s`), once no process "
                    "has the file open. Nothing else in the file changes.",
    )
    rep.add_argument("files", nargs="+", type=Path, metavar="FILE.h5")
    rep.add_argument("--force", action="store_true",
                     help="do not check whether a process still has the file open (only if its writer is surely gone)")
    rep.set_defaults(func=cmd_recording_repair)
