"""The DAQ wire protocol codec (docs/daq-protocol.md): layout, CRC, incremental parsing, resync."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest

from angvel.drivers.daq.base import DaqConstraints
from angvel.drivers.daq.errors import DaqCommandError, DaqIdentityError, DaqProtocolError
from angvel.drivers.daq.protocol import (
    MAX_FRAME_LEN,
    MAX_SAMPLES,
    Capabilities,
    DataFrame,
    FrameParser,
    ReplyFrame,
    SampleFormat,
    command_line,
    crc32,
    encode_data_frame,
    encode_reply_frame,
    format_capabilities,
    format_identity,
    parse_capabilities,
    parse_identity,
    parse_reply,
    volts_to_codes,
)


def data_frames(rng: np.random.Generator, n_frames: int, n: int = 8) -> tuple[list[bytes], list[np.ndarray]]:
    frames, values = [], []
    for k in range(n_frames):
        v = rng.normal(size=n).astype(np.float32)
        frames.append(encode_data_frame(k * n, v, SampleFormat.F32))
        values.append(v)
    return frames, values


def test_crc_is_the_documented_crc32():
    # CRC-32/ISO-HDLC check value (the one docs/daq-protocol.md quotes)
    assert crc32(b"123456789") == 0xCBF43926
    assert crc32(b"123456789") == zlib.crc32(b"123456789")


def test_data_frame_layout_matches_the_documented_table():
    codes = np.array([1, -2, 32767], dtype=np.int16)
    frame = encode_data_frame(0x0102030405060708, codes, SampleFormat.I16, channel=3, scale=0.5)
    # built by hand from the table in docs/daq-protocol.md
    head = b"\xa5\x5a\xc3\x3c" + bytes([1, 1, 1, 3]) + struct.pack("<HH", 3, 0)
    head += struct.pack("<Q", 0x0102030405060708) + struct.pack("<f", 0.5)
    head += struct.pack("<I", zlib.crc32(head))
    body = head + struct.pack("<3h", 1, -2, 32767)
    assert frame == body + struct.pack("<I", zlib.crc32(body))
    assert len(frame) == 28 + 6 + 4


def test_reply_frame_layout():
    frame = encode_reply_frame("OK RATE 100000.0")
    assert frame[:8] == b"\xa5\x5a\xc3\x3c" + bytes([1, 2, 0, 0])
    assert struct.unpack_from("<H", frame, 8)[0] == len("OK RATE 100000.0")
    assert frame[28:-4] == b"OK RATE 100000.0"


def test_round_trip_in_any_chunking():
    rng = np.random.default_rng(1)
    frames, values = data_frames(rng, 20, n=37)
    stream = b"".join(frames[:10]) + encode_reply_frame("OK STOP 370") + b"".join(frames[10:])
    for chunk in (1, 3, 28, 1000, len(stream)):
        parser = FrameParser()
        out = []
        for i in range(0, len(stream), chunk):
            out += parser.feed(stream[i : i + chunk])
        assert len(out) == 21 and parser.stats.garbage_bytes == 0 and parser.buffered == 0
        assert out[10] == ReplyFrame("OK STOP 370")
        data = [f for f in out if isinstance(f, DataFrame)]
        for k, (f, v) in enumerate(zip(data, values, strict=True)):
            assert f.first_index == 37 * k and f.sample_format is SampleFormat.F32
            assert np.array_equal(f.volts(), v.astype(np.float64))


def test_i16_volts_are_codes_times_scale():
    codes, scale = volts_to_codes(np.array([0.0, 1.0, -10.0, 10.0, 20.0]), 10.0)
    assert scale == 10.0 / 32768
    assert codes.tolist() == [0, 3277, -32768, 32767, 32767]
    (f,) = FrameParser().feed(encode_data_frame(0, codes, SampleFormat.I16, scale=scale))
    assert np.array_equal(f.volts(), codes * (10.0 / 32768))


def test_resync_after_garbage_between_frames():
    rng = np.random.default_rng(2)
    frames, _ = data_frames(rng, 30)
    junk_total = 0
    parts = []
    for k, f in enumerate(frames):
        if k % 3 == 0:
            junk = rng.integers(0, 256, int(rng.integers(1, 200)), dtype=np.uint8).tobytes()
            junk += b"\xa5\x5a\xc3"  # a partial sync word in the garbage
            junk_total += len(junk)
            parts.append(junk)
        parts.append(f)
    parser = FrameParser()
    out = parser.feed(b"".join(parts))
    assert [f.first_index for f in out] == [8 * k for k in range(30)]
    assert parser.stats.garbage_bytes == junk_total


@pytest.mark.parametrize("xor", [0x01, 0x80, 0xFF])
def test_a_corrupted_byte_anywhere_loses_exactly_that_frame(xor):
    rng = np.random.default_rng(3)
    frames, _ = data_frames(rng, 3, n=4)
    for pos in range(len(frames[1])):
        bad = bytearray(frames[1])
        bad[pos] ^= xor
        parser = FrameParser()
        out = parser.feed(frames[0] + bytes(bad) + frames[2])
        assert [f.first_index for f in out] == [0, 8], f"byte {pos}"
        assert parser.buffered == 0


def test_a_corrupted_length_does_not_hold_back_later_frames():
    """A count field corrupted to a huge value is caught by the header CRC, so the next
    frame comes out at once rather than after MAX_FRAME_LEN more bytes."""
    rng = np.random.default_rng(4)
    frames, _ = data_frames(rng, 2, n=4)
    bad = bytearray(frames[0])
    bad[8:10] = struct.pack("<H", MAX_SAMPLES)
    out = FrameParser().feed(bytes(bad) + frames[1])
    assert [f.first_index for f in out] == [4]


def test_a_truncated_frame_does_not_swallow_the_next():
    rng = np.random.default_rng(5)
    frames, _ = data_frames(rng, 3, n=64)
    out = FrameParser().feed(frames[0] + frames[1][:100] + frames[2])
    assert [f.first_index for f in out] == [0, 128]


def test_buffer_is_bounded():
    parser = FrameParser()
    rng = np.random.default_rng(6)
    for _ in range(50):
        parser.feed(rng.integers(0, 256, 10_000, dtype=np.uint8).tobytes())
        assert parser.buffered < MAX_FRAME_LEN
    big = encode_data_frame(0, np.zeros(MAX_SAMPLES, np.float32), SampleFormat.F32)
    assert len(big) == MAX_FRAME_LEN
    parser.feed(big[:-1])
    assert parser.buffered <= MAX_FRAME_LEN
    assert len(parser.feed(big[-1:])) == 1


def test_encoder_refuses_bad_frames():
    with pytest.raises(DaqProtocolError, match="4097"):
        encode_data_frame(0, np.zeros(MAX_SAMPLES + 1, np.float32), SampleFormat.F32)
    with pytest.raises(DaqProtocolError, match="integer ADC codes"):
        encode_data_frame(0, np.zeros(3), SampleFormat.I16)
    with pytest.raises(DaqProtocolError, match="at most 1024"):
        encode_reply_frame("x" * 1025)


def test_command_lines():
    assert command_line("RATE 100000") == b"RATE 100000\n"
    for bad in ("RATE 1\nSTART", "RATE µ", "X" * 300):
        with pytest.raises(DaqProtocolError):
            command_line(bad)


def test_replies_are_matched_to_their_command():
    assert parse_reply("RATE 1000", "OK RATE 1000.0", "p") == "1000.0"
    assert parse_reply("IDN?", "OK IDN AVDAQ/1,a,b,c,d", "p") == "AVDAQ/1,a,b,c,d"
    assert parse_reply("RATE 1000", "OK CAP rate_min=1", "p") is None  # a stale answer
    with pytest.raises(DaqCommandError, match="300000 Hz is outside") as info:
        parse_reply("RATE 300000", "ERR RATE 300000 Hz is outside 100..250000 Hz", "port X")
    assert info.value.command == "RATE 300000" and "port X" in str(info.value)
    with pytest.raises(DaqProtocolError, match="neither OK nor ERR"):
        parse_reply("RATE 1000", "hello", "p")


def test_identity_and_capabilities_text():
    ident = parse_identity(format_identity("acme", "DAQ-7", "0042", "2.1"), "port")
    assert (ident.vendor, ident.model, ident.serial_number, ident.firmware) == (
        "acme",
        "DAQ-7",
        "0042",
        "2.1",
    )
    with pytest.raises(DaqIdentityError, match="'SCPI,Keysight,34465A'"):
        parse_identity("SCPI,Keysight,34465A", "port")
    caps = Capabilities(DaqConstraints(100.0, 2.5e5, (10.0, 0.2), (0, 1, 2)), (SampleFormat.I16,), 512)
    assert parse_capabilities(format_capabilities(caps), "port") == caps
    with pytest.raises(DaqProtocolError, match="rate_max"):
        parse_capabilities("rate_min=1 ranges=10 channels=0 formats=I16 max_count=1", "port")
    with pytest.raises(DaqProtocolError, match="malformed"):
        parse_capabilities("rate_min=x rate_max=1 ranges=10 channels=0 formats=I16 max_count=1", "port")
