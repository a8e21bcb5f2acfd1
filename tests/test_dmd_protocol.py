"""DLPC350 wire format and typed commands: exact report layout (facts sheet §1.1–1.3, §2),
multi-report messages and replies, NACK, and a round trip for every implemented command."""

from __future__ import annotations

import pytest

from angvel.drivers.dmd import commands as c
from angvel.drivers.dmd.errors import DmdParameterError, DmdProtocolError
from angvel.drivers.dmd.protocol import (
    MAX_BODY_SIZE,
    Flags,
    Message,
    MessageAssembler,
    Reply,
    decode_message,
    decode_reply,
    encode_message,
    encode_reply,
    reports_needed,
)


def test_flag_byte_layout():
    assert Flags(read=True, reply=True).to_byte() == 0xC0  # pycrafter's read flags
    assert Flags(read=False, reply=True).to_byte() == 0x40  # pycrafter's write flags
    assert Flags(read=False, reply=True, nack=True, destination=7).to_byte() == 0x67
    for b in range(256):
        f = Flags.from_byte(b)
        assert f.to_byte() == b & ~0x18  # bits 4:3 reserved


def test_single_report_layout_start_sequence():
    # 0x1A24 start = 2, acked write, sequence 5: flags, seq, length LE (2 opcode + 1
    # payload), CMD3, CMD2, payload, zero padding to 64 bytes.
    (report,) = encode_message(c.SEQUENCE_START_STOP.write(c.SequenceAction.START, sequence=5))
    assert report == bytes([0x40, 5, 3, 0, 0x24, 0x1A, 2]) + bytes(57)


def test_read_message_layout():
    (report,) = encode_message(c.MAIN_STATUS.read())
    assert report[:6] == bytes([0xC0, 0, 2, 0, 0x0C, 0x1A])
    assert report[6:] == bytes(58)


@pytest.mark.parametrize(
    "payload_len, n_reports",
    [(0, 1), (58, 1), (59, 2), (58 + 64, 2), (58 + 65, 3), (MAX_BODY_SIZE - 2, 9)],
)
def test_multi_report_split_and_reassembly(payload_len, n_reports):
    payload = bytes((7 * k + 1) % 256 for k in range(payload_len))
    msg = Message(0x1A34, payload, sequence=9)
    reports = encode_message(msg)
    assert len(reports) == n_reports == reports_needed(payload_len + 2)
    assert all(len(r) == 64 for r in reports)
    # First report: header + 60 body bytes; continuations carry no header.
    assert reports[0][:4] == bytes([0x40, 9]) + (payload_len + 2).to_bytes(2, "little")
    assert reports[0][6 : 6 + min(58, payload_len)] == payload[:58]
    if n_reports > 1:
        assert reports[1][: min(64, payload_len - 58)] == payload[58 : 58 + 64]
    rec = decode_message(reports)
    assert (rec.opcode, rec.payload, rec.sequence, rec.flags) == (0x1A34, payload, 9, msg.flags)
    assert not rec.oversize


def test_body_over_512_bytes_is_refused():
    with pytest.raises(DmdParameterError, match="512"):
        Message(0x1A34, bytes(MAX_BODY_SIZE - 1))


def test_assembler_accepts_hidapi_report_id_and_rejects_other_sizes():
    (report,) = encode_message(c.DISPLAY_MODE.write(c.DisplayMode.PATTERN))
    rec = MessageAssembler().feed(b"\x00" + report)  # hidapi: 65 bytes, report ID 0 first
    assert rec is not None and rec.opcode == 0x1A1B and rec.payload == b"\x01"
    with pytest.raises(DmdProtocolError, match="63 bytes"):
        MessageAssembler().feed(report[:63])


def test_assembler_flags_oversize_length_and_stays_in_step():
    asm = MessageAssembler()
    head = bytes([0x40, 1]) + (600).to_bytes(2, "little") + bytes(60)
    assert asm.feed(head) is None
    out = None
    for _ in range(reports_needed(600) - 1):
        assert out is None
        out = asm.feed(bytes(64))
    assert out is not None and out.oversize
    (nxt,) = encode_message(c.MAIN_STATUS.read())
    assert asm.feed(nxt).opcode == 0x1A0C


@pytest.mark.parametrize("n", [0, 1, 60, 61, 124, 125, 384, 512])
def test_reply_round_trip_including_long_replies(n):
    data = bytes((3 * k + 2) % 256 for k in range(n))
    reply = Reply(Flags(read=True, reply=True), 17, data)
    reports = encode_reply(reply)
    assert len(reports) == reports_needed(n)
    assert reports[0][:4] == bytes([0xC0, 17]) + n.to_bytes(2, "little")
    assert reports[0][4 : 4 + min(n, 60)] == data[:60]  # data start at byte 4, no opcode
    assert decode_reply(reports) == reply


def test_reply_with_wrong_report_count_is_refused():
    reports = encode_reply(Reply(Flags(read=True, reply=True), 1, bytes(100)))
    with pytest.raises(DmdProtocolError, match="2 reports"):
        decode_reply(reports[:1])


def test_nack_bit_decoded():
    (r,) = encode_reply(Reply(Flags(read=False, reply=True, nack=True), 3))
    assert r[0] == 0x60
    assert decode_reply([r]).nack


# --- typed commands --------------------------------------------------------------------------

_ENTRY = c.PatternLutEntry(c.LutTrigger.EXTERNAL_POSITIVE, 23, 1, 0b101, True, True, True, False)
_ENTRIES = tuple(
    c.PatternLutEntry(
        c.LutTrigger.EXTERNAL_POSITIVE if k == 0 else c.LutTrigger.NONE, k, 1, 7, buffer_swap=k == 0
    )
    for k in range(24)
)

#: A sample value for every command: (write value or None, read value or None).
SAMPLES = {
    c.Opcode.POWER_CONTROL: (c.PowerMode.STANDBY, c.PowerMode.STANDBY),
    c.Opcode.VERSION: (
        None,
        c.Version(
            *(
                c.FirmwareVersion(3, 2, 513),
                c.FirmwareVersion(2, 0, 0),
                c.FirmwareVersion(1, 7, 0xFFFF),
                c.FirmwareVersion(255, 1, 0),
            )
        ),
    ),
    c.Opcode.DMD_PARK: (True, None),
    c.Opcode.SOFTWARE_RESET: ("no payload", None),
    c.Opcode.LED_CURRENT: (c.LedCurrent(10, 200, 255), c.LedCurrent(10, 200, 255)),
    c.Opcode.BUFFER_FREEZE: (True, True),
    c.Opcode.INPUT_SOURCE: (c.InputSourceSetting(c.InputSource.FPD_LINK, c.PortWidth.BITS_8),) * 2,
    c.Opcode.LED_ENABLE: (c.LedEnable(True, False, True, False),) * 2,
    c.Opcode.HARDWARE_STATUS: (None, c.HardwareStatus(True, True, False, True, True)),
    c.Opcode.SYSTEM_STATUS: (None, c.SystemStatus(False)),
    c.Opcode.MAIN_STATUS: (None, c.MainStatus(True, False, True, True)),
    c.Opcode.VALIDATE: ("start", c.ValidationResult(False, True, False, True, False, True)),
    c.Opcode.DISPLAY_MODE: (c.DisplayMode.PATTERN,) * 2,
    c.Opcode.TRIG_OUT1: (c.TrigOut1(True, 3, 250),) * 2,
    c.Opcode.TRIG_OUT2: (c.TrigOut2(True, 77),) * 2,
    c.Opcode.PATTERN_SOURCE: (c.PatternSource.FLASH,) * 2,
    c.Opcode.TRIGGER_MODE: (c.TriggerMode.VAR_EXPOSURE_VSYNC,) * 2,
    c.Opcode.SEQUENCE_START_STOP: (c.SequenceAction.PAUSE,) * 2,
    c.Opcode.EXPOSURE_FRAME_PERIOD: (c.ExposurePeriod(16_400, 16_666),) * 2,
    c.Opcode.PATTERN_CONFIG: (c.PatternConfig(128, False, 256, 64),) * 2,
    c.Opcode.MAILBOX_ADDRESS: (127, 127),
    c.Opcode.MAILBOX_CONTROL: (c.MailboxTarget.VAR_EXPOSURE_LUT,) * 2,
    c.Opcode.MAILBOX_DATA: (_ENTRIES, c.encode_pattern_lut(_ENTRIES)),
    c.Opcode.FIRMWARE_TAG: (None, "DLPC350 FW 3.0.0"),
}


def test_every_command_has_a_round_trip_sample():
    assert set(SAMPLES) == set(c.COMMANDS)


@pytest.mark.parametrize("opcode", sorted(c.COMMANDS), ids=lambda o: c.Opcode(o).name)
def test_command_round_trip(opcode):
    cmd = c.COMMANDS[opcode]
    write_value, read_value = SAMPLES[opcode]
    if cmd.write_size is not None:
        msg = cmd.write(None if isinstance(write_value, str) else write_value, sequence=42)
        rec = decode_message(encode_message(msg))
        assert (rec.opcode, rec.sequence, rec.flags.read) == (opcode, 42, False)
        assert rec.flags.reply == cmd.acked
        if cmd.write_size != c.VARIABLE:
            assert len(rec.payload) == cmd.write_size
        if cmd.decode is not None and cmd.read_size is not None and opcode != c.Opcode.VALIDATE:
            # Same encoding both ways: what is written decodes back to the value.
            back = cmd.decode(rec.payload)
            expected = read_value if opcode == c.Opcode.MAILBOX_DATA else write_value
            assert back == expected
    else:
        with pytest.raises(DmdParameterError, match="cannot be written"):
            cmd.write(read_value)
    if cmd.read_size is not None:
        (req,) = encode_message(cmd.read())
        assert req[0] == 0xC0 and int.from_bytes(req[4:6], "little") == opcode
        data = (
            cmd.encode(read_value)
            if cmd.encode is not None and opcode != c.Opcode.VALIDATE
            else None
        )
        if data is None or opcode == c.Opcode.MAILBOX_DATA:
            data = read_value.to_bytes() if hasattr(read_value, "to_bytes") else bytes(read_value)
        reply = decode_reply(encode_reply(Reply(Flags(read=True, reply=True), 42, data)))
        assert cmd.parse(reply.data) == read_value
    else:
        with pytest.raises(DmdParameterError, match="cannot be read"):
            cmd.read()


def test_exposure_period_wire_order():
    # exposure first, then period, each LE u32 [TI-API, PYC]
    assert c.ExposurePeriod(0x4010, 0x411A).to_bytes() == bytes(
        [0x10, 0x40, 0, 0, 0x1A, 0x41, 0, 0]
    )


def test_pattern_config_fields_are_minus_one():
    assert c.PatternConfig(24, True, 24, 1).to_bytes() == bytes([23, 1, 23, 0])
    assert c.PatternConfig(1).patterns_per_trig_out2 == 1


def test_pattern_lut_entry_bit_positions():
    word = 1 | 23 << 2 | 1 << 8 | 0b101 << 12 | 1 << 16 | 1 << 17 | 1 << 18
    assert _ENTRY.to_word() == word
    assert _ENTRY.to_bytes() == word.to_bytes(3, "little")
    assert c.PatternLutEntry.from_bytes(_ENTRY.to_bytes()) == _ENTRY
    e = c.PatternLutEntry(c.LutTrigger.NONE, 0, 8, 0, trig_out_prev=True)
    assert e.to_word() == 3 | 8 << 8 | 1 << 19


@pytest.mark.parametrize(
    "bit, name",
    [
        (0, "exposure_period_invalid"),
        (1, "pattern_number_invalid"),
        (2, "trig_out1_overlap"),
        (3, "post_vector_missing"),
        (4, "period_gap_short"),
        (7, "busy"),
    ],
)
def test_validation_bits_decoded(bit, name):
    r = c.ValidationResult.from_bytes(bytes([1 << bit]))
    assert getattr(r, name)
    assert (
        sum(
            getattr(r, f)
            for f in (
                "busy",
                "exposure_period_invalid",
                "pattern_number_invalid",
                "trig_out1_overlap",
                "post_vector_missing",
                "period_gap_short",
            )
        )
        == 1
    )
    assert r.ok == (bit >= 2 and bit != 7)
    assert r.to_bytes() == bytes([1 << bit])


def test_version_word_layout():
    v = c.Version.from_bytes((0x03020201).to_bytes(4, "little") + bytes(12))
    assert v.application == c.FirmwareVersion(3, 2, 0x0201)
    assert str(v.application) == "3.2.513"


def test_power_readback_any_low_bit_means_standby():
    assert c.POWER_CONTROL.parse(b"\x02") == c.PowerMode.STANDBY
    assert c.POWER_CONTROL.parse(b"\x00") == c.PowerMode.NORMAL


@pytest.mark.parametrize(
    "make, text",
    [
        (lambda: c.PatternConfig(129), "lut_entries"),
        (lambda: c.PatternConfig(24, image_lut_entries=0), "image_lut_entries"),
        (lambda: c.ExposurePeriod(0, 100), "exposure_us"),
        (lambda: c.ExposurePeriod(100, 2**32), "period_us"),
        (lambda: c.PatternLutEntry(c.LutTrigger.NONE, 64), "pattern_number"),
        (lambda: c.PatternLutEntry(5, 0), "LUT trigger"),
        (lambda: c.DISPLAY_MODE.write(2), "display mode"),
        (lambda: c.MAILBOX_ADDRESS.write(128), "mailbox address"),
        (lambda: c.encode_pattern_lut(_ENTRIES * 6), "1..128"),
    ],
)
def test_unencodable_values_are_refused_with_their_name(make, text):
    with pytest.raises(DmdParameterError, match=text):
        make()


def test_reply_size_checked():
    with pytest.raises(DmdProtocolError, match="8 data bytes"):
        c.EXPOSURE_FRAME_PERIOD.parse(bytes(4))
    with pytest.raises(DmdProtocolError, match="empty"):
        c.FIRMWARE_TAG.parse(b"")
    with pytest.raises(DmdProtocolError, match="undefined value 9"):
        c.DISPLAY_MODE.parse(b"\x09")
