"""The simulated DLPC350 behind a pyusb backend, driven with raw pyusb calls and raw reports,
against the emulator list of the facts sheet (§6)."""

from __future__ import annotations

import errno

import numpy as np
import pytest
import usb.core
import usb.util

from angvel.drivers.dmd import commands as c
from angvel.drivers.dmd.clock import ManualClock
from angvel.drivers.dmd.emulator import EmulatorBehaviour, LutWord
from angvel.drivers.dmd.emulator_usb import SimulatedDlpc350Backend
from angvel.drivers.dmd.protocol import Message, decode_reply, decode_reply_header, encode_message

BUSY_S = 0.05


@pytest.fixture
def clock():
    return ManualClock()


@pytest.fixture
def backend(clock):
    return SimulatedDlpc350Backend(
        clock=clock, behaviour=EmulatorBehaviour(validation_busy_s=BUSY_S, wake_s=2.0)
    )


@pytest.fixture
def dev(backend):
    """The pyusb Device, usbhid detached and configured, as a careful host does it."""
    d = usb.core.find(idVendor=0x0451, idProduct=0x6401, backend=backend)
    for i in (0, 1):
        if d.is_kernel_driver_active(i):
            d.detach_kernel_driver(i)
    d.set_configuration()
    yield d
    usb.util.dispose_resources(d)


def send(dev, msg: Message) -> None:
    for r in encode_message(msg):
        assert dev.write(0x01, r, 100) == 64


def receive(dev):
    first = bytes(dev.read(0x81, 64, 100))
    head = decode_reply_header(first)
    return decode_reply([first] + [bytes(dev.read(0x81, 64, 100)) for _ in range(head.reports - 1)])


def ask(dev, msg: Message):
    send(dev, msg)
    return receive(dev)


def write_ok(dev, cmd, value=None):
    r = ask(dev, cmd.write(value))
    assert not r.nack, f"{cmd.name} refused"
    return r


def read(dev, cmd):
    r = ask(dev, cmd.read())
    assert not r.nack
    return cmd.parse(r.data)


def configure_24(dev, exposure=694, period=694, entries=None):
    entries = entries or [
        c.PatternLutEntry(
            c.LutTrigger.EXTERNAL_POSITIVE if k == 0 else c.LutTrigger.NONE,
            k,
            1,
            7,
            buffer_swap=k == 0,
        )
        for k in range(24)
    ]
    write_ok(dev, c.DISPLAY_MODE, c.DisplayMode.PATTERN)
    write_ok(dev, c.PATTERN_SOURCE, c.PatternSource.VIDEO_PORT)
    write_ok(dev, c.TRIGGER_MODE, c.TriggerMode.VSYNC)
    write_ok(dev, c.EXPOSURE_FRAME_PERIOD, c.ExposurePeriod(exposure, period))
    write_ok(dev, c.PATTERN_CONFIG, c.PatternConfig(len(entries)))
    write_ok(dev, c.MAILBOX_CONTROL, c.MailboxTarget.PATTERN_LUT)
    write_ok(dev, c.MAILBOX_ADDRESS, 0)
    write_ok(dev, c.MAILBOX_DATA, entries)
    write_ok(dev, c.MAILBOX_CONTROL, c.MailboxTarget.CLOSED)


def validate(dev, clock) -> c.ValidationResult:
    write_ok(dev, c.VALIDATE)
    assert read(dev, c.VALIDATE).busy
    clock.sleep(BUSY_S)
    return read(dev, c.VALIDATE)


# --- USB presence ----------------------------------------------------------------------------


def test_presents_the_lightcrafter_ids_and_strings(backend):
    d = usb.core.find(idVendor=0x0451, idProduct=0x6401, backend=backend)
    assert d is not None
    assert usb.util.get_string(d, d.iManufacturer) == "Texas Instruments"
    cfg = d[0]
    assert [i.bInterfaceNumber for i in cfg] == [0, 1]
    eps = {e.bEndpointAddress for e in cfg[(0, 0)]}
    assert eps == {0x01, 0x81}
    assert usb.core.find(idVendor=0x0451, idProduct=0xC900, backend=backend) is None


def test_usbhid_must_be_detached_before_set_configuration(backend):
    d = usb.core.find(idVendor=0x0451, idProduct=0x6401, backend=backend)
    assert d.is_kernel_driver_active(0) and d.is_kernel_driver_active(1)
    with pytest.raises(usb.core.USBError) as e:
        d.set_configuration()
    assert e.value.errno == errno.EBUSY
    d.detach_kernel_driver(0)
    d.detach_kernel_driver(1)
    d.set_configuration()
    usb.util.dispose_resources(d)


def test_transfers_before_set_configuration_time_out():
    backend = SimulatedDlpc350Backend(kernel_driver_attached=False)
    d = usb.core.find(idVendor=0x0451, idProduct=0x6401, backend=backend)
    with pytest.raises(usb.core.USBTimeoutError):
        d.write(0x01, encode_message(c.MAIN_STATUS.read())[0], 10)


# --- replies -----------------------------------------------------------------------------------


def test_read_with_nothing_pending_times_out_not_zeros(dev, clock):
    with pytest.raises(usb.core.USBTimeoutError):
        dev.read(0x81, 64, 250)
    assert clock.now() == pytest.approx(0.25)  # the read took its whole timeout


def test_reply_only_when_asked(dev, backend):
    send(dev, Message(c.Opcode.DISPLAY_MODE, b"\x01", read=False, reply=False))
    with pytest.raises(usb.core.USBTimeoutError):
        dev.read(0x81, 64, 10)
    assert backend.device.state.display_mode.value == 1  # executed all the same
    r = ask(dev, Message(c.Opcode.DISPLAY_MODE, b"\x00", read=False, reply=True, sequence=77))
    assert (r.sequence, r.flags.read, r.flags.reply, r.nack, r.data) == (
        77,
        False,
        True,
        False,
        b"",
    )


def test_read_reply_carries_data_from_byte_4(dev):
    send(dev, Message(c.Opcode.HARDWARE_STATUS, read=True, sequence=9))
    raw = bytes(dev.read(0x81, 64, 10))
    assert raw[:5] == bytes([0xC0, 9, 1, 0, 0x01])  # flags, seq, length 1, healthy status


@pytest.mark.parametrize(
    "msg",
    [
        Message(0xABCD, b""),  # unknown opcode
        Message(0x1A2A, bytes(6)),  # DLPC900 pattern-on-the-fly init: not on a DLPC350
        Message(0x1A2B, bytes(10)),
        Message(c.Opcode.DISPLAY_MODE, b"\x02"),  # only 0/1 exist
        Message(c.Opcode.EXPOSURE_FRAME_PERIOD, bytes(4)),  # wrong payload size
        Message(c.Opcode.PATTERN_SOURCE, b"\x01"),  # reserved source
        Message(c.Opcode.TRIGGER_MODE, b"\x05"),
        Message(c.Opcode.MAILBOX_DATA, bytes(3)),  # mailbox closed
        Message(c.Opcode.SEQUENCE_START_STOP, b"\x02"),  # start in video mode
        Message(c.Opcode.VERSION, b"", read=False),  # read-only command written
        Message(c.Opcode.MAIN_STATUS, b"", destination=1),  # RFC destination not emulated
    ],
    ids=lambda m: f"{m.opcode:04X}",
)
def test_nack(dev, msg):
    r = ask(dev, msg)
    assert r.nack and r.data == b""
    assert r.flags.reply


def test_oversize_message_is_consumed_and_refused(dev):
    head = bytes([0x40, 3]) + (700).to_bytes(2, "little") + bytes([0x34, 0x1A]) + bytes(58)
    dev.write(0x01, head, 10)
    for _ in range(10):  # 60 + 10 × 64 ≥ 700
        dev.write(0x01, bytes(64), 10)
    assert receive(dev).nack
    assert read(dev, c.MAIN_STATUS) == c.MainStatus()  # the stream is still in step


def test_hidapi_writes_with_report_id(dev):
    (r,) = encode_message(c.SYSTEM_STATUS.read())
    dev.write(0x01, b"\x00" + r, 10)
    assert c.SYSTEM_STATUS.parse(receive(dev).data).memory_test_passed


# --- state read-back in wire encodings --------------------------------------------------------


def test_state_reads_back_in_wire_encoding(dev):
    values = {
        c.INPUT_SOURCE: c.InputSourceSetting(c.InputSource.TEST_PATTERN, c.PortWidth.BITS_16),
        c.PATTERN_SOURCE: c.PatternSource.FLASH,
        c.TRIGGER_MODE: c.TriggerMode.INTERNAL_OR_EXTERNAL,
        c.EXPOSURE_FRAME_PERIOD: c.ExposurePeriod(8333, 10_000),
        c.PATTERN_CONFIG: c.PatternConfig(37, False, 5, 12),
        c.LED_ENABLE: c.LedEnable(True, True, False, False),
        c.LED_CURRENT: c.LedCurrent(1, 2, 3),
        c.TRIG_OUT1: c.TrigOut1(True, 1, 2),
        c.TRIG_OUT2: c.TrigOut2(False, 9),
        c.BUFFER_FREEZE: True,
        c.MAILBOX_CONTROL: c.MailboxTarget.IMAGE_LUT,
        c.MAILBOX_ADDRESS: 33,
    }
    for cmd, v in values.items():
        write_ok(dev, cmd, v)
    for cmd, v in values.items():
        assert read(dev, cmd) == v, cmd.name
    assert read(dev, c.MAIN_STATUS).buffer_frozen


def test_ti_whole_lut_and_pycrafter_per_entry_writes_agree(dev, backend):
    entries = [c.PatternLutEntry(c.LutTrigger.NONE, k, 1, 7, invert=k % 2 == 1) for k in range(24)]
    write_ok(dev, c.PATTERN_CONFIG, c.PatternConfig(24))
    write_ok(dev, c.MAILBOX_CONTROL, c.MailboxTarget.PATTERN_LUT)
    write_ok(dev, c.MAILBOX_ADDRESS, 0)
    write_ok(dev, c.MAILBOX_DATA, entries)  # one 74-byte message over two reports
    whole = bytes(backend.device.state.pattern_lut)
    backend.device.state.pattern_lut[:] = bytes(len(whole))
    for k, e in enumerate(entries):  # pycrafter4500 style: address before each entry
        write_ok(dev, c.MAILBOX_ADDRESS, k)
        write_ok(dev, c.MAILBOX_DATA, [e])
    assert bytes(backend.device.state.pattern_lut) == whole
    lut = read(dev, c.MAILBOX_DATA)  # the configured 24 entries, a two-report reply
    assert c.decode_pattern_lut(lut) == tuple(entries)


def test_mailbox_write_beyond_lut_end_refused(dev):
    write_ok(dev, c.MAILBOX_CONTROL, c.MailboxTarget.PATTERN_LUT)
    write_ok(dev, c.MAILBOX_ADDRESS, 127)
    e = c.PatternLutEntry(c.LutTrigger.NONE, 0)
    assert ask(dev, c.MAILBOX_DATA.write([e, e])).nack


# --- validation, start, status -----------------------------------------------------------------


def test_validation_busy_then_good_then_start(dev, clock):
    configure_24(dev)
    assert ask(dev, c.SEQUENCE_START_STOP.write(c.SequenceAction.START)).nack  # never validated
    write_ok(dev, c.VALIDATE)
    clock.sleep(BUSY_S / 2)
    assert read(dev, c.VALIDATE).busy
    assert ask(dev, c.SEQUENCE_START_STOP.write(c.SequenceAction.START)).nack  # still busy
    clock.sleep(BUSY_S / 2)
    result = read(dev, c.VALIDATE)
    assert not result.busy and result.ok and not result.warnings
    assert not read(dev, c.MAIN_STATUS).sequencer_running
    write_ok(dev, c.SEQUENCE_START_STOP, c.SequenceAction.START)
    assert read(dev, c.SEQUENCE_START_STOP) == c.SequenceAction.START
    assert read(dev, c.MAIN_STATUS).sequencer_running
    # Configuration while running is refused (TI: stop first).
    assert ask(dev, c.EXPOSURE_FRAME_PERIOD.write(c.ExposurePeriod(500, 694))).nack
    write_ok(dev, c.SEQUENCE_START_STOP, c.SequenceAction.PAUSE)
    assert not read(dev, c.MAIN_STATUS).sequencer_running
    write_ok(dev, c.SEQUENCE_START_STOP, c.SequenceAction.START)  # resume: validation still good
    write_ok(dev, c.SEQUENCE_START_STOP, c.SequenceAction.STOP)
    assert read(dev, c.SEQUENCE_START_STOP) == c.SequenceAction.STOP


def test_config_change_makes_validation_stale(dev, clock):
    configure_24(dev)
    assert validate(dev, clock).ok
    write_ok(dev, c.EXPOSURE_FRAME_PERIOD, c.ExposurePeriod(690, 690))
    assert ask(dev, c.SEQUENCE_START_STOP.write(c.SequenceAction.START)).nack
    assert validate(dev, clock).ok
    write_ok(dev, c.SEQUENCE_START_STOP, c.SequenceAction.START)


def _entries(n=24, **kw):
    return [
        c.PatternLutEntry(
            c.LutTrigger.EXTERNAL_POSITIVE if k == 0 else c.LutTrigger.NONE, k, 1, 7, **kw
        )
        for k in range(n)
    ]


@pytest.mark.parametrize(
    "exposure, period, entries, flags",
    [
        (200, 200, _entries(24), {"exposure_period_invalid"}),  # below the 1-bit minimum 235 µs
        (700, 694, _entries(24), {"exposure_period_invalid"}),  # exposure > period
        (800, 800, _entries(24), {"exposure_period_invalid"}),  # 24 × 800 µs > 16 667 µs VSYNC
        (600, 694, _entries(24, black_fill=True), {"period_gap_short"}),  # gap 94 µs < 230
        (400, 694, _entries(24), {"post_vector_missing"}),  # no black before the VSYNC entry
        (400, 694, _entries(24, black_fill=True), set()),
        (694, 694, _entries(24, black_fill=True, trig_out_prev=True), {"trig_out1_overlap"}),
        (
            694,
            694,
            [c.PatternLutEntry(c.LutTrigger.EXTERNAL_POSITIVE, 30, 1)],
            {"pattern_number_invalid"},
        ),
        (
            8333,
            8333,
            [c.PatternLutEntry(c.LutTrigger.EXTERNAL_POSITIVE, 3, 8)],
            {"pattern_number_invalid"},
        ),
        (
            8000,
            8000,
            [c.PatternLutEntry(c.LutTrigger.EXTERNAL_POSITIVE, 2, 8)],
            {"exposure_period_invalid"},
        ),
        (8333, 8333, [c.PatternLutEntry(c.LutTrigger.EXTERNAL_POSITIVE, 2, 8)], set()),
        (694, 694, [c.PatternLutEntry(c.LutTrigger.EXTERNAL_POSITIVE, 25, 1)], set()),  # white fill
    ],
)
def test_validation_rules(dev, clock, exposure, period, entries, flags):
    configure_24(dev, exposure, period, entries)
    result = validate(dev, clock)
    names = {
        "exposure_period_invalid",
        "pattern_number_invalid",
        "trig_out1_overlap",
        "post_vector_missing",
        "period_gap_short",
    }
    assert {n for n in names if getattr(result, n)} == flags
    started = not ask(dev, c.SEQUENCE_START_STOP.write(c.SequenceAction.START)).nack
    assert started == result.ok


def test_unwritten_lut_entries_fail_validation(dev, clock):
    configure_24(dev, entries=_entries(3))
    write_ok(dev, c.PATTERN_CONFIG, c.PatternConfig(5))  # entries 3 and 4 never written
    assert validate(dev, clock).pattern_number_invalid


def test_standby_refuses_configuration_and_wake_takes_time(dev, backend, clock):
    write_ok(dev, c.POWER_CONTROL, c.PowerMode.STANDBY)
    assert read(dev, c.POWER_CONTROL) == c.PowerMode.STANDBY
    assert read(dev, c.MAIN_STATUS).dmd_parked
    assert ask(dev, c.DISPLAY_MODE.write(c.DisplayMode.PATTERN)).nack
    write_ok(dev, c.POWER_CONTROL, c.PowerMode.NORMAL)
    assert ask(dev, c.DISPLAY_MODE.write(c.DisplayMode.PATTERN)).nack  # still waking
    clock.sleep(2.0)
    write_ok(dev, c.DISPLAY_MODE, c.DisplayMode.PATTERN)
    assert not read(dev, c.MAIN_STATUS).dmd_parked


def test_display_mode_change_lags_when_configured():
    clock = ManualClock()
    backend = SimulatedDlpc350Backend(
        clock=clock, kernel_driver_attached=False, behaviour=EmulatorBehaviour(state_latency_s=0.15)
    )
    d = usb.core.find(idVendor=0x0451, idProduct=0x6401, backend=backend)
    d.set_configuration()
    write_ok(d, c.DISPLAY_MODE, c.DisplayMode.PATTERN)
    assert read(d, c.DISPLAY_MODE) == c.DisplayMode.VIDEO
    clock.sleep(0.2)
    assert read(d, c.DISPLAY_MODE) == c.DisplayMode.PATTERN


def test_usb_reset_keeps_state_software_reset_reboots(dev, backend, clock):
    configure_24(dev)
    assert validate(dev, clock).ok
    write_ok(dev, c.SEQUENCE_START_STOP, c.SequenceAction.START)
    dev.reset()
    assert read(dev, c.MAIN_STATUS).sequencer_running  # state survives a USB reset
    send(dev, c.SOFTWARE_RESET.write())
    with pytest.raises(usb.core.USBError) as e:
        dev.read(0x81, 64, 10)
    assert e.value.errno == errno.ENODEV
    assert usb.core.find(idVendor=0x0451, idProduct=0x6401, backend=backend) is None
    clock.sleep(backend.device.behaviour.reboot_s)
    d2 = usb.core.find(idVendor=0x0451, idProduct=0x6401, backend=backend)
    assert d2 is not None
    assert d2.is_kernel_driver_active(0)  # a fresh enumeration: usbhid bound again
    d2.detach_kernel_driver(0)
    d2.detach_kernel_driver(1)
    d2.set_configuration()
    assert read(d2, c.DISPLAY_MODE) == c.DisplayMode.VIDEO
    assert not read(d2, c.MAIN_STATUS).sequencer_running
    usb.util.dispose_resources(d2)


def test_forced_nack_and_disconnect_hooks(dev, backend):
    backend.force_nack(c.Opcode.MAIN_STATUS)
    assert ask(dev, c.MAIN_STATUS.read()).nack
    assert not ask(dev, c.MAIN_STATUS.read()).nack  # only once
    backend.disconnect()
    with pytest.raises(usb.core.USBError) as e:
        dev.write(0x01, bytes(64), 10)
    assert e.value.errno == errno.ENODEV


# --- mirrors -------------------------------------------------------------------------------------


def test_mirror_states_select_planes_in_device_order(backend):
    rng = np.random.default_rng(1)
    frame = rng.integers(0, 256, size=(1140, 912, 3), dtype=np.uint8)
    words = [LutWord(3, k, 1, 7, False, False, False, False) for k in range(26)]
    words.append(LutWord(3, 5, 1, 7, True, False, False, False))
    states = backend.device.mirror_states(frame, words)
    green, red, blue = frame[:, :, 1], frame[:, :, 0], frame[:, :, 2]
    for k in range(8):
        assert np.array_equal(states[k].image, (green >> k) & 1 == 1)
        assert np.array_equal(states[8 + k].image, (red >> k) & 1 == 1)
        assert np.array_equal(states[16 + k].image, (blue >> k) & 1 == 1)
    assert not states[24].image.any() and states[25].image.all()  # black, white fill
    assert np.array_equal(states[26].image, ~states[5].image)  # inverted


def test_mirror_states_equal_the_plane_formula_inverted_repeated_and_from_a_strided_frame(backend):
    """The decoding (each channel copied out once, bits taken in place) gives what the formula
    (frame[:, :, ch] >> bit) & 1 == 1 gives, for every plane inverted too, for entries that
    share a plane (each its own array), and for a frame that is a view of a larger array."""
    rng = np.random.default_rng(2)
    big = rng.integers(0, 256, size=(1140, 912, 4), dtype=np.uint8)
    frame = big[:, :, 1:]  # not contiguous: the channels are a stride of 4 apart
    words = [LutWord(0, k, 1, 7, True, False, False, False) for k in (*range(26), 0x3F)]
    words += [LutWord(0, 13, 1, 7, False, False, False, False)] * 2
    states = backend.device.mirror_states(frame, words)
    for k in range(24):
        ch, bit = ((1, 0, 2)[k // 8], k % 8)
        expected = (frame[:, :, ch] >> bit) & 1 == 1
        assert states[k].image.dtype == bool and np.array_equal(states[k].image, ~expected), k
    assert states[24].image.all() and not states[25].image.any() and states[26].image.all()  # inverted fills
    assert np.array_equal(states[27].image, (frame[:, :, 0] >> 5) & 1 == 1)
    assert np.array_equal(states[27].image, states[28].image) and states[27].image is not states[28].image
    assert [s.entry for s in states] == list(range(len(words)))


def test_a_held_frame_shows_the_very_same_mirror_images_and_a_changed_one_new_ones(dev, backend, clock):
    configure_24(dev)
    assert validate(dev, clock).ok
    write_ok(dev, c.SEQUENCE_START_STOP, c.SequenceAction.START)
    dmd = backend.device
    frame = np.zeros((1140, 912, 3), np.uint8)
    frame[10:20, 30:40, 1] = 0b101  # planes 0 and 2
    assert dmd.feed_video_frame(frame) == []  # nothing received before
    first = dmd.feed_video_frame(frame)
    assert first[0].image.sum() == 100 and first[2].image.sum() == 100 and not first[1].image.any()
    again = dmd.feed_video_frame(frame.copy())  # an equal frame in another array: held
    assert all(a.image is b.image for a, b in zip(first, again, strict=True))
    frame[10:20, 30:40, 1] = 0b10  # the same writeable array, changed in place: a new frame
    late = dmd.feed_video_frame(frame)  # still the frame before (one VSYNC of latency)
    assert all(a.image is b.image for a, b in zip(first, late, strict=True))
    changed = dmd.feed_video_frame(frame)
    assert changed[1].image.sum() == 100 and not changed[0].image.any() and not changed[2].image.any()
    kept = np.zeros_like(frame)
    kept[500, 600, 2] = 0x80  # plane 23
    kept.setflags(write=False)  # read-only and owning its memory: kept without a copy
    dmd.feed_video_frame(kept)
    shown = dmd.feed_video_frame(kept)
    assert shown[23].image[500, 600] and shown[23].image.sum() == 1
    assert sum(s.image.sum() for s in shown[:23]) == 0
    assert all(a.image is b.image for a, b in zip(shown, dmd.feed_video_frame(kept), strict=True))


def test_video_frames_show_one_frame_late_and_only_while_running(dev, backend, clock):
    f1 = np.zeros((1140, 912, 3), np.uint8)
    f1[100:110, 200:210, 1] = 0b1  # plane 0
    f2 = np.zeros_like(f1)
    f2[500, 600, 2] = 0x80  # plane 23
    configure_24(dev)
    assert validate(dev, clock).ok
    assert backend.device.feed_video_frame(f1) == []  # not started: the sequencer shows nothing
    write_ok(dev, c.SEQUENCE_START_STOP, c.SequenceAction.START)
    shown = backend.device.feed_video_frame(f2)  # shows the frame received one VSYNC earlier
    assert len(shown) == 24 and shown[0].image.sum() == 100 and shown[0].exposure_us == 694
    assert sum(s.image.sum() for s in shown[1:]) == 0
    shown = backend.device.feed_video_frame(f1)
    assert shown[23].image[500, 600] and shown[23].image.sum() == 1
    assert sum(s.image.sum() for s in shown[:23]) == 0
    write_ok(dev, c.SEQUENCE_START_STOP, c.SequenceAction.STOP)
    assert backend.device.feed_video_frame(f2) == []
