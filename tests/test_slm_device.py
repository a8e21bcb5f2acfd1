"""The SLM driver contract (ABC + SimulatedSLM), the model table, the PNG writer and the
``angvel hologram`` command function."""

from __future__ import annotations

import math
import struct
import zlib

import numpy as np
import pytest
from angvel.drivers.slm.base import SpatialLightModulator
from angvel.drivers.slm.errors import HologramFormatError, SlmStateError
from angvel.drivers.slm.simulated import SimulatedSLM
from angvel.instrument.optics.carrier import BlazedCarrier
from angvel.instrument.optics.commands import hologram_command
from angvel.instrument.optics.fields import InputBeam
from angvel.instrument.optics.hologram import petal_hologram
from angvel.instrument.optics.hologram_png import (
    encode_png_gray8,
    read_hologram_png,
    write_hologram_png,
)
from angvel.instrument.optics.relay import Iris, Telescope4f
from angvel.instrument.optics.slm_models import SLM_MODELS, slm_model

SMALL = slm_model("SDE1024").cropped(96, 64)


def small_slm(model=SMALL):
    telescope = Telescope4f()
    iris = Iris.on_order(BlazedCarrier(8.0), model.pitch_um, telescope)
    return SimulatedSLM(model, InputBeam(200.0), telescope, iris, serial="SIM-42")


# -- models ----------------------------------------------------------------------------------


def test_sde1024_spec():
    m = slm_model("SDE1024")
    assert (m.width, m.height, m.pitch_um, m.bit_depth) == (1024, 768, 9.0, 8)
    assert m.phase_stroke == pytest.approx(0.8 * math.pi)
    assert m.vendor == "Cambridge Correlators"
    assert m.aperture_mm == pytest.approx((9.216, 6.912))
    assert m.default_lut().levels == 256
    assert m.default_lut().stroke == pytest.approx(0.8 * math.pi)


@pytest.mark.parametrize("name", ["sde1024", "SDE 1024", "sde-1024", "pluto_2", "exulus-hd"])
def test_model_lookup_ignores_case_and_separators(name):
    assert slm_model(name) in SLM_MODELS.values()


def test_every_model_is_complete():
    for name, m in SLM_MODELS.items():
        assert name == m.name and m.source
        assert m.grid().width == m.width and m.grid().pixel_pitch_um == m.pitch_um


# -- driver contract -------------------------------------------------------------------------


def test_simulated_slm_implements_the_abc():
    assert issubclass(SimulatedSLM, SpatialLightModulator)
    slm = small_slm()
    assert slm.constraints is SMALL
    assert not slm.is_open
    with slm:
        assert slm.is_open
        ident = slm.identity()
        assert (ident.model, ident.serial, ident.driver) == (SMALL.name, "SIM-42", "simulated")
        assert ident.vendor == "Cambridge Correlators"
    assert not slm.is_open
    slm.close()  # idempotent


def test_show_before_open_and_after_close():
    slm = small_slm()
    frame = np.zeros(SMALL.shape, dtype=np.uint8)
    with pytest.raises(SlmStateError, match="not open"):
        slm.show(frame)
    with pytest.raises(SlmStateError, match="not open"):
        slm.identity()
    slm.open()
    slm.open()  # idempotent
    with pytest.raises(SlmStateError, match="no hologram"):
        slm.relayed_beam()
    slm.show(frame)
    assert slm.frame is not None and not slm.frame.flags.writeable
    slm.close()
    assert slm.frame is None
    with pytest.raises(SlmStateError):
        slm.relayed_beam()


@pytest.mark.parametrize(
    "frame,match",
    [
        (np.zeros((64, 95), np.uint8), r"\(64, 95\)"),
        (np.zeros((96, 64), np.uint8), r"\(96, 64\)"),
        (np.zeros((64, 96), np.float64), "float64"),
        (np.zeros((64, 96), np.int16), "int16"),
        (np.full((64, 96), 256, np.uint16), "256"),
    ],
)
def test_bad_frames_are_refused(frame, match):
    with small_slm() as slm:
        with pytest.raises(HologramFormatError, match=match):
            slm.show(frame)
        assert slm.frame is None


def test_hologram_for_another_panel_is_refused():
    other = slm_model("SDE1024").cropped(128, 96)
    h = petal_hologram(1, 120.0, other, carrier=BlazedCarrier(8.0))
    with small_slm() as slm:
        with pytest.raises(HologramFormatError, match="SDE1024\\[128x96\\]"):
            slm.show(h)


def test_show_copies_the_frame():
    frame = np.zeros(SMALL.shape, dtype=np.uint8)
    with small_slm() as slm:
        slm.show(frame)
        frame[:] = 7
        assert slm.frame.max() == 0


# -- PNG -------------------------------------------------------------------------------------


def parse_png(data: bytes):
    """An independent minimal parse: chunk list with CRC check, IHDR, raw scanlines."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, chunks = 8, []
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        kind = data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + length]
        (crc,) = struct.unpack(">I", data[pos + 8 + length : pos + 12 + length])
        assert crc == zlib.crc32(kind + body)
        chunks.append((kind, body))
        pos += 12 + length
    return chunks


def test_png_structure_and_round_trip(tmp_path):
    rng = np.random.default_rng(7)
    image = rng.integers(0, 256, size=(37, 53), dtype=np.uint8)
    path = write_hologram_png(image, tmp_path / "frame.png", text={"note": "test"})
    data = path.read_bytes()
    chunks = parse_png(data)
    kinds = [k for k, _ in chunks]
    assert kinds[0] == b"IHDR" and kinds[-1] == b"IEND" and b"IDAT" in kinds
    assert struct.unpack(">IIBBBBB", chunks[0][1]) == (53, 37, 8, 0, 0, 0, 0)
    raw = zlib.decompress(b"".join(b for k, b in chunks if k == b"IDAT"))
    rows = np.frombuffer(raw, np.uint8).reshape(37, 54)
    assert np.all(rows[:, 0] == 0)
    np.testing.assert_array_equal(rows[:, 1:], image)
    back, text = read_hologram_png(path)
    np.testing.assert_array_equal(back, image)
    assert text["note"] == "test"


def test_png_refuses_non_uint8(tmp_path):
    with pytest.raises(HologramFormatError, match="uint16"):
        encode_png_gray8(np.zeros((4, 4), np.uint16))
    with pytest.raises(HologramFormatError):
        encode_png_gray8(np.zeros((4, 4, 3), np.uint8))


def test_png_with_corrupt_crc_is_refused(tmp_path):
    data = bytearray(encode_png_gray8(np.zeros((4, 4), np.uint8)))
    data[-20] ^= 0xFF  # inside IDAT
    (tmp_path / "bad.png").write_bytes(bytes(data))
    with pytest.raises(HologramFormatError, match="CRC"):
        read_hologram_png(tmp_path / "bad.png")


# -- the command -----------------------------------------------------------------------------


def test_hologram_command_writes_the_panel_frame(tmp_path):
    out = tmp_path / "holo.png"
    h = hologram_command(4, 1000.0, "SDE1024", out, relative_phase=0.5)
    gray, text = read_hologram_png(out)
    assert gray.shape == (768, 1024) and gray.dtype == np.uint8
    np.testing.assert_array_equal(gray, h.gray)
    assert text["l"] == "4" and text["slm"] == "SDE1024" and text["encoding"] == "bessel-j1"
    assert float(text["lut_stroke_rad"]) == pytest.approx(0.8 * math.pi)
    # content-independent gray map: the type-3 hologram stays within the 0.8π stroke
    assert int(text["gray_max"]) <= 255 and h.encoding.amplitude_factor == pytest.approx(0.5122, abs=1e-4)


def test_hologram_command_options(tmp_path):
    h = hologram_command(
        3,
        800.0,
        "SDE1024",
        tmp_path / "h.png",
        input_waist=2400.0,
        carrier_period=10.0,
        carrier_angle_deg=45.0,
        encoding="sinc",
        two_pi_gray=200,
    )
    assert h.lut.two_pi_level == pytest.approx(200.0)
    assert h.carrier.angle == pytest.approx(math.pi / 4)
    assert h.encoding.name == "sinc"
    assert h.metadata["input_waist_um"] == "2400"
    assert h.gray.max() < 200  # wrapped sawtooth: level 200 (= 2π) is level 0
