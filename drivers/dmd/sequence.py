"""A complete pattern-mode configuration for the DLPC350, and the host-side check of the
device's rules, so that a sequence the device would reject is refused before anything is
sent.
"""

from __future__ import annotations

from dataclasses import dataclass

from angvel.instrument.checks import positive_float

from angvel.drivers.dmd import rules
from angvel.drivers.dmd.commands import (
    ExposurePeriod,
    LutTrigger,
    PatternConfig,
    PatternLutEntry,
    PatternSource,
    TriggerMode,
)
from angvel.drivers.dmd.errors import DmdParameterError


@dataclass(frozen=True)
class PatternSequence:
    """What the DLPC350 must be told to play a pattern sequence.

    entries: the pattern LUT (1–128 entries), in display order; timing: exposure and frame
    period per entry, µs; trigger_mode and source: 0x1A23 and 0x1A22; repeat: loop the LUT;
    video_rate_hz: input frame rate, Hz (sets the VSYNC budget). Construction checks only
    types; :meth:`check` applies the device's rules.
    """

    entries: tuple[PatternLutEntry, ...]
    timing: ExposurePeriod
    trigger_mode: TriggerMode = TriggerMode.VSYNC
    source: PatternSource = PatternSource.VIDEO_PORT
    repeat: bool = True
    video_rate_hz: float = rules.VIDEO_RATE_HZ

    def __post_init__(self) -> None:
        object.__setattr__(self, "entries", tuple(self.entries))
        for k, e in enumerate(self.entries):
            if not isinstance(e, PatternLutEntry):
                raise DmdParameterError(f"LUT entry {k} must be a PatternLutEntry, got {e!r}")
        if not isinstance(self.timing, ExposurePeriod):
            raise DmdParameterError(f"timing must be an ExposurePeriod, got {self.timing!r}")
        object.__setattr__(self, "trigger_mode", TriggerMode(self.trigger_mode))
        object.__setattr__(self, "source", PatternSource(self.source))
        object.__setattr__(
            self, "video_rate_hz", positive_float("video_rate_hz", self.video_rate_hz)
        )

    @property
    def config(self) -> PatternConfig:
        """The 0x1A31 pattern configuration: all entries, one TRIG_OUT2 pulse per pass."""
        n = len(self.entries)
        if not 1 <= n <= rules.MAX_PATTERN_LUT_ENTRIES:
            raise DmdParameterError(f"a pattern LUT has 1..128 entries, got {n}")
        return PatternConfig(lut_entries=n, repeat=self.repeat, patterns_per_trig_out2=n)

    def violations(self) -> list[str]:
        """Every rule of the DLPC350 this sequence breaks, each naming the values (empty if
        the device should accept it)."""
        out: list[str] = []
        n = len(self.entries)
        exp, per = self.timing.exposure_us, self.timing.period_us
        if not 1 <= n <= rules.MAX_PATTERN_LUT_ENTRIES:
            out.append(f"a pattern LUT has 1..{rules.MAX_PATTERN_LUT_ENTRIES} entries, got {n}")
        out += exposure_violations(self.timing, sorted({e.bit_depth for e in self.entries}))
        for k, e in enumerate(self.entries):
            if 1 <= e.bit_depth <= 8 and not rules.pattern_number_allowed(
                e.pattern_number, e.bit_depth
            ):
                out.append(
                    f"LUT entry {k}: pattern number {e.pattern_number} does not exist at "
                    f"bit depth {e.bit_depth} (0..{rules.patterns_per_buffer(e.bit_depth) - 1})"
                )
            if e.black_fill and e.trig_out_prev:
                out.append(f"LUT entry {k}: black fill cannot be combined with a shared TRIG_OUT1")
            if exp < per and not e.black_fill:
                # TI's SDK inserts black fill whenever exposure < period: the mirrors must
                # be dark for the rest of the period.
                out.append(f"LUT entry {k}: exposure {exp} µs < period {per} µs needs black fill")
        if self.trigger_mode == TriggerMode.VSYNC and n:
            if self.entries[0].trigger != LutTrigger.EXTERNAL_POSITIVE:
                out.append(
                    f"in VSYNC trigger mode LUT entry 0 must wait for VSYNC "
                    f"(trigger EXTERNAL_POSITIVE), got {self.entries[0].trigger.name}"
                )
            budget = rules.vsync_budget_us(self.video_rate_hz)
            for start, count in _vsync_groups(self.entries):
                if count * per > budget:
                    out.append(
                        f"LUT entries {start}..{start + count - 1}: {count} × {per} µs = "
                        f"{count * per} µs exceed the {budget:.0f} µs between VSYNCs at "
                        f"{self.video_rate_hz:g} Hz"
                    )
        return out

    def check(self) -> None:
        """Raise DmdParameterError listing every broken rule (see :meth:`violations`)."""
        bad = self.violations()
        if bad:
            raise DmdParameterError("pattern sequence refused: " + "; ".join(bad))


def exposure_violations(timing: ExposurePeriod, bit_depths: list[int] | tuple[int, ...]) -> list[str]:
    """The DLPC350's exposure rules that ``timing`` breaks for patterns of ``bit_depths``
    (1–8), each naming the values: exposure ≤ period ≤ 200 s, exposure == period or at least
    230 µs shorter, exposure ≥ the minimum for every bit depth used (1 bit: 235 µs …
    8 bits: 8333 µs)."""
    out: list[str] = []
    exp, per = timing.exposure_us, timing.period_us
    if per > rules.MAX_EXPOSURE_US:
        out.append(f"frame period {per} µs exceeds {rules.MAX_EXPOSURE_US} µs")
    if exp > per:
        out.append(f"exposure {exp} µs exceeds the frame period {per} µs")
    elif 0 < per - exp < rules.PERIOD_GAP_US:
        out.append(
            f"frame period − exposure = {per - exp} µs (exposure {exp} µs, period {per} µs): "
            f"the DLPC350 needs exposure == period or a gap of at least {rules.PERIOD_GAP_US} µs"
        )
    for d in bit_depths:
        if not 1 <= d <= 8:
            out.append(f"bit depth {d} is not 1..8")
        elif exp < rules.MIN_EXPOSURE_US[d]:
            out.append(
                f"exposure {exp} µs is below the DLPC350 minimum of "
                f"{rules.MIN_EXPOSURE_US[d]} µs for {d}-bit patterns"
            )
    return out


def check_exposure(timing: ExposurePeriod, bit_depth: int = 1) -> None:
    """Raise DmdParameterError if the DLPC350 forbids ``timing`` for ``bit_depth``-bit
    patterns (see :func:`exposure_violations`)."""
    bad = exposure_violations(timing, [bit_depth])
    if bad:
        raise DmdParameterError("exposure refused: " + "; ".join(bad))


def _vsync_groups(entries: tuple[PatternLutEntry, ...]) -> list[tuple[int, int]]:
    """(first index, count) of each run of entries started by a VSYNC-waiting entry."""
    starts = [
        k
        for k, e in enumerate(entries)
        if e.trigger in (LutTrigger.EXTERNAL_POSITIVE, LutTrigger.EXTERNAL_NEGATIVE)
    ]
    if not starts or starts[0] != 0:
        starts = [0] + starts
    bounds = starts + [len(entries)]
    return [(bounds[i], bounds[i + 1] - bounds[i]) for i in range(len(starts))]
