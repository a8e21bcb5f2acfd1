"""The real LightCrafter 4500 driver (pyusb transport + controller + adapter), unmodified,
against the simulated DLPC350 backend: end to end, faults, and bad input."""

from __future__ import annotations

import errno

import numpy as np
import pytest
import usb.core

from angvel.instrument.errors import AngvelError
from angvel.instrument.sim.grid import Grid
from angvel.instrument.sim.trajectory import ArcTrajectory

from angvel.drivers.dmd import commands as c
from angvel.drivers.dmd.base import (
    DmdDevice,
    DmdIdentity,
    DmdState,
    PlaybackState,
    PlaybackStatus,
    ValidationReport,
)
from angvel.drivers.dmd.clock import ManualClock
from angvel.drivers.dmd.emulator import EmulatorBehaviour
from angvel.drivers.dmd.emulator_usb import SimulatedDlpc350Backend
from angvel.drivers.dmd.errors import (
    DmdDisconnectedError,
    DmdNackError,
    DmdNotFoundError,
    DmdParameterError,
    DmdStateError,
    DmdTimeoutError,
    DmdUsbError,
    DmdValidationError,
)
from angvel.drivers.dmd.lightcrafter import LCR4500_CONSTRAINTS, LightCrafter4500
from angvel.drivers.dmd.protocol import MessageAssembler
from angvel.instrument.optics.dmd_render import DiscTransit
from angvel.drivers.dmd.sequence import PatternSequence
from angvel.drivers.dmd.usb_transport import Dlpc350UsbTransport, UsbSettings
from angvel.drivers.dmd.video import DmdVideo, Playback, PlaybackMode, make_video


@pytest.fixture
def clock():
    return ManualClock()


@pytest.fixture
def backend(clock):
    return SimulatedDlpc350Backend(clock=clock, behaviour=EmulatorBehaviour(validation_busy_s=0.2))


@pytest.fixture
def dmd(backend, clock):
    d = LightCrafter4500(
        backend=backend, clock=clock, settings=UsbSettings(timeout_ms=500, retries=2)
    )
    d.open()
    yield d
    d.close()


@pytest.fixture(scope="module")
def video():
    # The paper's validation geometry (Fig. 3): R = 1200 px, D = 1250 px, φ = 0, Ω = 654 rad/s.
    tr = DiscTransit(
        ArcTrajectory(R=1200, D=1250, phi=0.0, omega=654.0), 20.0, 100e3, Grid(986, 616)
    )
    return make_video(tr)


def sent_messages(backend):
    asm = MessageAssembler()
    out = []
    for direction, report in backend.wire_log:
        if direction == "out":
            m = asm.feed(report)
            if m is not None:
                out.append(m)
    return out


def test_upload_end_to_end(dmd, backend, video):
    status = dmd.upload(video)
    assert status.running and dmd.state is DmdState.RUNNING
    assert status.state is PlaybackState.PLAYING and status.healthy and status.validation.ok
    assert dmd.controller.display_mode() == c.DisplayMode.PATTERN
    assert dmd.diagnostics() == {
        "sequence": "start",
        "display mode": "pattern",
        "main status": "sequencer running",
        "hardware status": "healthy",
    }
    # The device holds exactly what the video asked for, read back over USB.
    ctl = dmd.controller
    assert ctl.pattern_lut() == video.sequence.entries
    assert ctl.exposure_period() == c.ExposurePeriod(694, 694)
    assert ctl.pattern_config() == c.PatternConfig(24, True, 24, 1)
    assert ctl.trigger_mode() == c.TriggerMode.VSYNC
    assert ctl.pattern_source() == c.PatternSource.VIDEO_PORT
    assert ctl.input_source() == c.InputSourceSetting(c.InputSource.PARALLEL, c.PortWidth.BITS_24)
    assert ctl.main_status().sequencer_running
    # Order on the wire: LUT data, then validation, then start.
    ops = [m.opcode for m in sent_messages(backend) if not m.flags.read]
    assert ops.index(c.Opcode.MAILBOX_DATA) < ops.index(c.Opcode.VALIDATE)
    assert ops.index(c.Opcode.VALIDATE) < len(ops) - 1 - ops[::-1].index(
        c.Opcode.SEQUENCE_START_STOP
    )
    # Every video frame, shown through the device's video port, becomes the right mirrors.
    for i in range(video.n_video_frames):
        states = backend.device.mirror_states(video.video_frame(i))
        for k in range(min(24, video.n_binary_frames - 24 * i)):
            assert np.array_equal(states[k].image, video.rendered.binary_frame(24 * i + k))
    dmd.pause()
    assert dmd.status().state is PlaybackState.PAUSED and dmd.state is DmdState.PAUSED
    assert dmd.start().running
    dmd.stop()
    stopped = dmd.status()
    assert stopped.state is PlaybackState.STOPPED and not stopped.running
    assert dmd.state is DmdState.CONFIGURED and not dmd.controller.main_status().sequencer_running


def test_hold_mode_upload(dmd, video):
    hold = make_video(video.rendered.transit, Playback(mode=PlaybackMode.HOLD))
    status = dmd.upload(hold)
    assert status.running
    assert dmd.controller.pattern_config().lut_entries == 1
    assert dmd.controller.exposure_period().exposure_us > 16_000


def test_begin_upload_returns_a_future(dmd, video):
    fut = dmd.begin_upload(video)
    assert fut.result(timeout=10).running


def test_open_detaches_usbhid_and_close_gives_it_back(backend, clock):
    dev = LightCrafter4500(backend=backend, clock=clock)
    dev.open()
    assert backend._kernel_drivers == set()
    dev.close()
    assert backend._kernel_drivers == {0, 1}


def test_open_wakes_a_device_in_standby(backend, clock):
    backend.device.state.power = 1
    with LightCrafter4500(backend=backend, clock=clock) as dev:
        assert dev.controller.power_mode() == c.PowerMode.NORMAL
    assert clock.now() >= 2.0  # waited for the wake


def test_illegal_exposure_is_decoded_from_the_device_validation(dmd, video, backend):
    # Sent as it is (host check off), so that the DLPC350 itself judges 200 µs at 1 bit.
    bad = PatternSequence(video.sequence.entries, c.ExposurePeriod(200, 200))
    dmd.controller.apply_sequence(bad, check=False)
    with pytest.raises(
        DmdValidationError, match="exposure or frame period invalid.*exposure 200 µs"
    ) as e:
        dmd.controller.validate()
    assert e.value.result.exposure_period_invalid and not e.value.result.pattern_number_invalid
    with pytest.raises(DmdNackError, match="SEQUENCE_START_STOP"):
        dmd.controller.set_sequence(c.SequenceAction.START)  # the device will not start it


def test_warning_only_validation_still_starts(dmd, video):
    # 600 µs in a 694 µs period: the device warns (gap < 230 µs) but accepts.
    seq = PatternSequence(
        tuple(
            c.PatternLutEntry(
                e.trigger, e.pattern_number, 1, 7, black_fill=True, buffer_swap=e.buffer_swap
            )
            for e in video.sequence.entries
        ),
        c.ExposurePeriod(600, 694),
    )
    dmd.controller.apply_sequence(seq, check=False)
    result = dmd.controller.validate()
    assert result.ok and result.period_gap_short
    dmd.controller.set_sequence(c.SequenceAction.START)
    assert dmd.controller.main_status().sequencer_running


def test_forbidden_exposure_refused_before_anything_is_sent(dmd, video, backend):
    bad = DmdVideo(
        video.rendered,
        video.playback,
        PatternSequence(video.sequence.entries, c.ExposurePeriod(600, 694)),
    )
    before = len(backend.wire_log)
    with pytest.raises(DmdParameterError, match="frame period − exposure = 94 µs"):
        dmd.upload(bad)
    with pytest.raises(DmdParameterError, match="needs black fill"):
        dmd.begin_upload(bad)
    assert len(backend.wire_log) == before


def test_timeout_gives_a_clear_error_with_the_usb_cause(dmd, backend, clock):
    backend.drop_replies(10)
    t0 = clock.now()
    with pytest.raises(
        DmdTimeoutError, match=r"read MAIN_STATUS \(0x1A0C\): no reply after 3 attempt"
    ) as e:
        dmd.controller.main_status()
    assert isinstance(e.value.__cause__, DmdTimeoutError)
    assert isinstance(e.value.__cause__.__cause__, usb.core.USBTimeoutError)
    assert "endpoint 0x81" in str(e.value.__cause__)
    assert clock.now() - t0 >= 3 * 0.5  # three reads of 500 ms each


def test_retry_recovers_and_drops_the_late_reply(dmd, backend):
    n = len(backend.device.history)
    backend.inject_read_timeouts(1)  # the reply stays queued and arrives late
    assert dmd.controller.display_mode() == c.DisplayMode.VIDEO
    assert len(backend.device.history) == n + 2  # asked twice
    assert backend.device.pending_reports == 0  # the stale reply was read and discarded
    assert dmd.controller.hardware_status().healthy  # and the next exchange is in step


def test_mailbox_data_is_not_resent_after_a_timeout(dmd, backend, video):
    dmd.controller.open_mailbox(c.MailboxTarget.PATTERN_LUT)
    backend.drop_replies(1)
    with pytest.raises(DmdTimeoutError, match="1 attempt"):
        dmd.controller.write_mailbox(c.encode_pattern_lut(video.sequence.entries))
    assert sum(m.opcode == c.Opcode.MAILBOX_DATA for m, _ in backend.device.history) == 1


def test_nack_gives_a_clear_error(dmd, backend):
    backend.force_nack(c.Opcode.DISPLAY_MODE)
    with pytest.raises(
        DmdNackError, match=r"refused write DISPLAY_MODE \(0x1A1B\).*payload 01"
    ) as e:
        dmd.controller.set_display_mode(c.DisplayMode.PATTERN)
    assert e.value.opcode == 0x1A1B


def test_nack_during_upload_marks_the_device_failed(dmd, backend, video):
    backend.force_nack(c.Opcode.PATTERN_CONFIG)
    with pytest.raises(DmdNackError, match="PATTERN_CONFIG"):
        dmd.upload(video)
    assert dmd.state is DmdState.FAILED


def test_disconnect_is_reported_and_close_still_works(dmd, backend):
    backend.disconnect()
    with pytest.raises(DmdDisconnectedError, match="gone"):
        dmd.status()
    assert dmd.state is DmdState.FAILED
    dmd.close()
    assert dmd.state is DmdState.CLOSED
    backend.reconnect()
    dmd.open()
    assert dmd.status().healthy


def test_absent_device_names_the_ids(clock):
    backend = SimulatedDlpc350Backend(clock=clock)
    backend.disconnect()
    with pytest.raises(DmdNotFoundError, match="VID 0x0451 PID 0x6401"):
        LightCrafter4500(backend=backend, clock=clock).open()


def test_resource_busy_explained_when_usbhid_is_not_detached(clock):
    backend = SimulatedDlpc350Backend(clock=clock)
    t = Dlpc350UsbTransport(UsbSettings(detach_interfaces=()), backend, clock)
    with pytest.raises(DmdUsbError, match="Resource busy.*usbhid") as e:
        t.open()
    assert e.value.__cause__.errno == errno.EBUSY
    assert not t.is_open


def test_operations_need_an_open_device(backend, clock, video):
    dev = LightCrafter4500(backend=backend, clock=clock)
    with pytest.raises(DmdStateError, match="closed"):
        dev.upload(video)
    with pytest.raises(DmdStateError, match="not open"):
        dev.controller.main_status()


def test_all_errors_are_angvel_errors():
    for cls in (
        DmdTimeoutError,
        DmdNackError,
        DmdNotFoundError,
        DmdValidationError,
        DmdParameterError,
    ):
        assert issubclass(cls, AngvelError)


def test_software_reset_then_reopen_finds_the_rebooted_device(dmd, backend, clock, video):
    dmd.upload(video)
    dmd.controller.software_reset()  # no acknowledgement; the device drops off the bus
    with pytest.raises(DmdDisconnectedError):
        dmd.status()
    dmd.close()
    with pytest.raises(DmdNotFoundError):
        dmd.open()  # still rebooting
    clock.sleep(backend.device.behaviour.reboot_s)
    dmd.open()  # re-enumerated: usbhid detached again, configuration set again
    status = dmd.status()
    assert status.state is PlaybackState.STOPPED and "video mode" in status.detail
    assert dmd.diagnostics()["display mode"] == "video"


def test_bench_check_runs_on_the_emulator(capsys):
    from angvel.drivers.dmd.usb_transport import _bench_check

    assert _bench_check(["--emulator"]) == 0
    out = capsys.readouterr().out
    assert "version:" in out and "3.0.0" in out and "display mode: VIDEO" in out


def test_exposure_command_applies_the_device_rules_when_given_a_bit_depth(dmd, backend):
    before = len(backend.wire_log)
    with pytest.raises(DmdParameterError, match="below the DLPC350 minimum of 8333 µs for 8-bit"):
        dmd.controller.set_exposure_period(c.ExposurePeriod(5000, 5000), bit_depth=8)
    with pytest.raises(DmdParameterError, match="gap of at least 230 µs"):
        dmd.controller.set_exposure_period(c.ExposurePeriod(1000, 1100), bit_depth=1)
    assert len(backend.wire_log) == before
    dmd.controller.set_exposure_period(c.ExposurePeriod(1000, 1230), bit_depth=1)
    assert dmd.controller.exposure_period() == c.ExposurePeriod(1000, 1230)


# --- the device-neutral base interface ------------------------------------------------------


def test_identity_is_read_from_the_device(dmd):
    ident = dmd.identity()
    assert ident == DmdIdentity(
        "DLP LightCrafter 4500 (DLPC350)", "USB VID 0x0451 PID 0x6401", dmd.controller.firmware_tag()
    )
    assert str(ident).startswith("DLP LightCrafter 4500 (DLPC350) at USB VID 0x0451 PID 0x6401, firmware ")


def test_identity_and_diagnostics_need_an_open_device(backend, clock):
    dev = LightCrafter4500(backend=backend, clock=clock)
    with pytest.raises(DmdStateError, match="closed"):
        dev.identity()
    with pytest.raises(DmdStateError, match="closed"):
        dev.diagnostics()


@pytest.mark.parametrize(
    ("sequence", "running_bit", "hardware", "state", "healthy"),
    [
        (c.SequenceAction.START, True, c.HardwareStatus(), PlaybackState.PLAYING, True),
        # START commanded but the sequencer-running bit clear: not playing
        (c.SequenceAction.START, False, c.HardwareStatus(), PlaybackState.STOPPED, True),
        (c.SequenceAction.PAUSE, False, c.HardwareStatus(), PlaybackState.PAUSED, True),
        (c.SequenceAction.STOP, False, c.HardwareStatus(), PlaybackState.STOPPED, True),
        (c.SequenceAction.START, True, c.HardwareStatus(sequencer_error=True), PlaybackState.PLAYING, False),
    ],
)
def test_dlpc350_status_decodes_to_a_playback_state(sequence, running_bit, hardware, state, healthy):
    from angvel.drivers.dmd.lightcrafter import decode_status

    st = decode_status(sequence, c.MainStatus(sequencer_running=running_bit), hardware, c.DisplayMode.PATTERN)
    assert (st.state, st.healthy, st.running) == (state, healthy, state is PlaybackState.PLAYING and healthy)
    assert st.detail.startswith(f"DLPC350 sequence {sequence.name}, pattern mode")
    if not healthy:
        assert "hardware sequencer error" in st.detail and "device fault" in str(st)


class _FakeDmd(DmdDevice):
    """A DMD in memory, to check the base class's logic without any DLPC350."""

    def __init__(self, report: ValidationReport, healthy: bool = True) -> None:
        super().__init__()
        self.report, self.healthy, self.playback = report, healthy, PlaybackState.STOPPED

    constraints = LCR4500_CONSTRAINTS

    def _do_open(self) -> None:
        pass

    def _do_close(self) -> None:
        pass

    def _do_configure(self, sequence: PatternSequence) -> None:
        pass

    def _do_validate(self) -> ValidationReport:
        return self.report

    def _do_playback(self, state: PlaybackState) -> None:
        self.playback = state

    def _do_status(self) -> PlaybackStatus:
        return PlaybackStatus(self.playback, self.healthy, "fake registers")


def test_base_refusal_carries_the_report_and_leaves_the_device_configured(video):
    report = ValidationReport(False, ("pattern number invalid",), ("period gap short",))
    with _FakeDmd(report) as dmd:
        with pytest.raises(
            DmdValidationError, match="rejected the sequence on validation: pattern number invalid; warnings: period gap"
        ) as e:
            dmd.upload(video)
        assert e.value.result is report and dmd.state is DmdState.CONFIGURED
        assert dmd.playback is PlaybackState.STOPPED  # never started


def test_base_upload_checks_the_status_after_start(video):
    with _FakeDmd(ValidationReport(True), healthy=False) as dmd:
        with pytest.raises(DmdStateError, match=r"did not start: device reports playing, device fault \(fake registers\)"):
            dmd.upload(video)
        assert dmd.state is DmdState.FAILED
    with _FakeDmd(ValidationReport(True, warnings=("w",))) as dmd:
        status = dmd.upload(video)
        assert status.running and status.validation == ValidationReport(True, (), ("w",))
        dmd.pause()
        assert dmd.playback is PlaybackState.PAUSED and dmd.state is DmdState.PAUSED


def test_base_identity_and_diagnostics_default_to_the_class_name_and_nothing():
    with _FakeDmd(ValidationReport(True)) as dmd:
        assert dmd.identity() == DmdIdentity("_FakeDmd") and str(dmd.identity()) == "_FakeDmd"
        assert dmd.diagnostics() == {}
