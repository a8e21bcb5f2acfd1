"""Byte-level cross-check with an independent implementation: pycrafter4500 (PyPI) drives the
simulated DLPC350 through its own pyusb code (``usb.core.find`` is redirected to our
backend). Our codec must decode everything it sends, and our commands must produce the same
bytes wherever both implement the same command."""

from __future__ import annotations

import errno
from types import SimpleNamespace

import pytest
import usb.core
import usb.util

pycrafter = pytest.importorskip("pycrafter4500")
pyc = pytest.importorskip("pycrafter4500.pycrafter4500")

from angvel.drivers.dmd import commands as c  # noqa: E402
from angvel.drivers.dmd.clock import ManualClock  # noqa: E402
from angvel.drivers.dmd.emulator import EmulatorBehaviour  # noqa: E402
from angvel.drivers.dmd.emulator_usb import SimulatedDlpc350Backend  # noqa: E402
from angvel.drivers.dmd.protocol import Flags, MessageAssembler, Reply, decode_reply, encode_message  # noqa: E402


def _redirect(monkeypatch, backend, clock):
    real_find = usb.core.find
    monkeypatch.setattr(
        usb.core, "find", lambda *a, **kw: real_find(*a, **{**kw, "backend": backend})
    )
    # pycrafter4500 sleeps 20 ms after every command; let those sleeps advance simulated time.
    monkeypatch.setattr(pyc, "time", SimpleNamespace(sleep=clock.sleep))


@pytest.fixture
def bench(monkeypatch):
    clock = ManualClock()
    # pycrafter starts the sequence 20 ms after asking for validation, so validation must be
    # quicker than that here; no kernel driver, since pycrafter does not detach one
    # (Windows with a libusb driver, as its README describes).
    backend = SimulatedDlpc350Backend(
        clock=clock,
        behaviour=EmulatorBehaviour(validation_busy_s=0.01),
        kernel_driver_attached=False,
    )
    _redirect(monkeypatch, backend, clock)
    return backend


@pytest.fixture
def lcr(bench):
    dev = usb.core.find(idVendor=0x0451, idProduct=0x6401)
    dev.set_configuration()
    yield pyc.dlpc350(dev)
    usb.util.dispose_resources(dev)


def out_reports(backend):
    return [r for d, r in backend.wire_log if d == "out"]


def decoded(backend):
    asm = MessageAssembler()
    msgs = [m for m in (asm.feed(r) for r in out_reports(backend)) if m is not None]
    assert not asm.in_progress
    return msgs


def test_pattern_mode_helper_runs_on_the_emulator(bench):
    pyc.pattern_mode(num_pats=3, bit_depth=1)  # period 4504 µs (222 Hz), LEDs white
    msgs = decoded(bench)
    for m in msgs:  # what it sends is well formed for our codec: flags, length, opcode
        assert m.flags == Flags(read=False, reply=True) and m.sequence == 0
        assert m.length == len(m.body) and not m.oversize
    ops = [m.opcode for m in msgs]
    op = c.Opcode
    assert ops == [
        op.SEQUENCE_START_STOP,
        op.DISPLAY_MODE,
        op.PATTERN_SOURCE,
        op.PATTERN_CONFIG,
        op.TRIGGER_MODE,
        op.EXPOSURE_FRAME_PERIOD,
        op.MAILBOX_CONTROL,
        op.MAILBOX_ADDRESS,
        op.MAILBOX_DATA,
        op.MAILBOX_ADDRESS,
        op.MAILBOX_DATA,
        op.MAILBOX_ADDRESS,
        op.MAILBOX_DATA,
        op.MAILBOX_CONTROL,
        op.VALIDATE,
        op.SEQUENCE_START_STOP,
        op.SEQUENCE_START_STOP,
    ]
    v = {}
    for m in msgs:
        v.setdefault(m.opcode, []).append(
            c.COMMANDS[m.opcode].decode(m.payload) if m.opcode != op.VALIDATE else None
        )
    assert v[op.SEQUENCE_START_STOP] == [
        c.SequenceAction.STOP,
        c.SequenceAction.START,
        c.SequenceAction.START,
    ]
    assert v[op.DISPLAY_MODE] == [c.DisplayMode.PATTERN]
    assert v[op.PATTERN_SOURCE] == [c.PatternSource.VIDEO_PORT]
    assert v[op.TRIGGER_MODE] == [c.TriggerMode.VSYNC]
    assert v[op.EXPOSURE_FRAME_PERIOD] == [c.ExposurePeriod(4504, 4504)]
    assert v[op.PATTERN_CONFIG] == [c.PatternConfig(3, True, 3, 1)]
    assert v[op.MAILBOX_ADDRESS] == [0, 1, 2]
    lut = [c.decode_pattern_lut(d)[0] for d in v[op.MAILBOX_DATA]]
    assert lut == [
        c.PatternLutEntry(c.LutTrigger.EXTERNAL_POSITIVE, 7, 1, 7),  # G7, waits for VSYNC
        c.PatternLutEntry(c.LutTrigger.NONE, 15, 1, 7),  # R7
        c.PatternLutEntry(c.LutTrigger.NONE, 23, 1, 7),  # B7
    ]
    # The emulator accepted every message and is now playing the sequence.
    assert not any(refused for _, refused in bench.device.history)
    st = bench.device.state
    assert st.sequence.value == 2 and st.display_mode.value == 1 and st.lut_entries == 3
    # pycrafter's own status read confirms it (main status bit 1: sequencer running).
    with pyc.connect_usb() as lcr:
        lcr.get_main_status()
        assert lcr.ans[4] & 0x02
    # pycrafter ends every session with a USB reset: the state survives it.
    pyc.video_mode()
    assert st.display_mode.value == 0 and st.sequence.value == 0


# (pycrafter call, our message) pairs for every command both implement.
SHARED = [
    (lambda lcr: lcr.pattern_display("stop"), c.SEQUENCE_START_STOP.write(c.SequenceAction.STOP)),
    (lambda lcr: lcr.set_display_mode("pattern"), c.DISPLAY_MODE.write(c.DisplayMode.PATTERN)),
    (
        lambda lcr: lcr.set_pattern_input_source("flash"),
        c.PATTERN_SOURCE.write(c.PatternSource.FLASH),
    ),
    (
        lambda lcr: lcr.set_pattern_input_source("video"),
        c.PATTERN_SOURCE.write(c.PatternSource.VIDEO_PORT),
    ),
    (lambda lcr: lcr.set_pattern_trigger_mode("vsync"), c.TRIGGER_MODE.write(c.TriggerMode.VSYNC)),
    (
        lambda lcr: lcr.set_exposure_frame_period(694, 1000),
        c.EXPOSURE_FRAME_PERIOD.write(c.ExposurePeriod(694, 1000)),
    ),
    (
        lambda lcr: lcr.set_exposure_frame_period(0x4010, 0x411A),
        c.EXPOSURE_FRAME_PERIOD.write(c.ExposurePeriod(16400, 16666)),
    ),
    # pycrafter's num_images goes on the wire as given; ours is a count sent minus one, so
    # its num_images=0 is our image_lut_entries=1 (see the next test).
    (
        lambda lcr: lcr.set_pattern_config(24, False, 12, 0),
        c.PATTERN_CONFIG.write(c.PatternConfig(24, False, 12, 1)),
    ),
    (
        lambda lcr: lcr.set_pattern_config(128, True, 256, 0),
        c.PATTERN_CONFIG.write(c.PatternConfig(128, True, 256, 1)),
    ),
    (lambda lcr: lcr.open_mailbox(2), c.MAILBOX_CONTROL.write(c.MailboxTarget.PATTERN_LUT)),
    (lambda lcr: lcr.mailbox_set_address(5), c.MAILBOX_ADDRESS.write(5)),
    (
        lambda lcr: lcr.send_pattern_lut(1, 23, 1, 5, True, True, True, False),
        c.MAILBOX_DATA.write(
            [c.PatternLutEntry(c.LutTrigger.EXTERNAL_POSITIVE, 23, 1, 5, True, True, True, False)]
        ),
    ),
    (
        lambda lcr: lcr.send_pattern_lut(3, 2, 8, 0b110, False, False, False, True),
        c.MAILBOX_DATA.write(
            [c.PatternLutEntry(c.LutTrigger.NONE, 2, 8, 0b110, trig_out_prev=True)]
        ),
    ),
    (lambda lcr: lcr.open_mailbox(0), c.MAILBOX_CONTROL.write(c.MailboxTarget.CLOSED)),
    (lambda lcr: lcr.start_pattern_lut_validate(), c.VALIDATE.write()),
    # Refused by the emulator (nothing is running to pause), but the bytes must still match.
    (lambda lcr: lcr.pattern_display("pause"), c.SEQUENCE_START_STOP.write(c.SequenceAction.PAUSE)),
    (lambda lcr: lcr.set_buffer_freeze(True), c.BUFFER_FREEZE.write(True)),
    (lambda lcr: lcr.set_dmd_park(True), c.DMD_PARK.write(True)),
    (lambda lcr: lcr.get_main_status(), c.MAIN_STATUS.read()),
    (lambda lcr: lcr.set_display_mode("video"), c.DISPLAY_MODE.write(c.DisplayMode.VIDEO)),
    (lambda lcr: lcr.set_power_mode(do_standby=True), c.POWER_CONTROL.write(c.PowerMode.STANDBY)),
    (lambda lcr: lcr.set_power_mode(do_standby=False), c.POWER_CONTROL.write(c.PowerMode.NORMAL)),
]


def test_shared_commands_are_byte_identical(bench, lcr):
    for k, (call, ours) in enumerate(SHARED):
        bench.wire_log.clear()
        call(lcr)
        assert out_reports(bench) == encode_message(ours), f"pair {k}: {c.opcode_name(ours.opcode)}"
        # pycrafter got our emulator's reply: an acknowledgement or the data it asked for.
        reply = decode_reply([bytes(lcr.ans)])
        assert reply.sequence == 0 and reply.flags.read == ours.read
        assert reply.nack == (
            ours.opcode == c.Opcode.SEQUENCE_START_STOP and ours.payload == b"\x01"
        ), k


def test_multi_report_message_matches_and_is_reassembled(bench, lcr):
    entries = [c.PatternLutEntry(c.LutTrigger.NONE, k, 1, 7, invert=k % 3 == 0) for k in range(24)]
    data = c.encode_pattern_lut(entries)  # 72 bytes: a 74-byte body over two reports
    lcr.open_mailbox(2)
    lcr.mailbox_set_address(0)
    bench.wire_log.clear()
    lcr.command("w", 0x00, 0x1A, 0x34, list(data))  # pycrafter's own multi-report path
    assert out_reports(bench) == encode_message(c.MAILBOX_DATA.write(entries))
    assert len(out_reports(bench)) == 2
    assert bytes(bench.device.state.pattern_lut[:72]) == data
    assert decode_reply([bytes(lcr.ans)]) == Reply(Flags(read=False, reply=True), 0)


def test_pycrafter_sends_the_image_lut_count_without_minus_one(bench, lcr):
    # Disagreement with the facts sheet (§2.1, 0x1A31 byte 3 = image-LUT entries − 1): for
    # num_images=2 pycrafter sends 2, which the device reads as 3 entries. The field only
    # matters for the flash source; pycrafter's own helper leaves it at 0.
    bench.wire_log.clear()
    lcr.set_pattern_config(
        num_lut_entries=3, do_repeat=True, num_pats_for_trig_out2=3, num_images=2
    )
    (m,) = decoded(bench)
    cfg = c.PatternConfig.from_bytes(m.payload)
    assert (cfg.lut_entries, cfg.patterns_per_trig_out2, cfg.image_lut_entries) == (3, 3, 3)


def test_unknown_commands_are_decoded_and_refused(bench, lcr):
    bench.wire_log.clear()
    lcr.set_gamma_correction(True)  # 0x1A0E: not in the facts sheet, not emulated
    (m,) = decoded(bench)
    assert (m.opcode, m.payload) == (0x1A0E, b"\x80")
    assert decode_reply([bytes(lcr.ans)]).nack  # pycrafter itself never looks at this bit


def test_pycrafter_hits_resource_busy_while_usbhid_is_attached(monkeypatch):
    # On Linux the kernel's HID driver owns the device; pycrafter4500 does not detach it.
    clock = ManualClock()
    backend = SimulatedDlpc350Backend(clock=clock, kernel_driver_attached=True)
    _redirect(monkeypatch, backend, clock)
    with pytest.raises(usb.core.USBError) as e:
        with pyc.connect_usb():
            pass
    assert e.value.errno == errno.EBUSY
