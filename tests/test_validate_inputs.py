"""Bad validation input is refused with a clear error before anything reaches a device; the
grid, the frame averaging and the rig file behave as documented."""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np
import pytest
from angvel.instrument.sim.grid import Grid
from angvel.instrument.validate.averaging import AveragingError, FrameAveraging
from angvel.instrument.validate.grid import GridError, ValidationGrid, parse_grid
from angvel.instrument.validate.rig import (
    AcquisitionSettings,
    Recording,
    RigConfigError,
    check_validation_rig,
    load_rig,
    rig_from_dict,
    validation_range_v,
)
from angvel.instrument.validate.run import (
    ValidationInputError,
    ValidationSettings,
    plan_runs,
    run_validation,
)
from angvel.drivers.dmd.video import hold_video


class UntouchableRig:
    """A rig that fails the test if the validation touches it."""

    name = "untouchable"
    calls: list = []

    @property
    def panel(self):
        self.calls.append("panel")
        raise AssertionError("the rig was used")

    def make_video(self, transit, frame_rate_hz, placement=None):
        """Building a video touches no device (it is pattern design)."""
        return hold_video(transit, frame_rate_hz, placement)

    def __getattr__(self, item):
        self.calls.append(item)
        raise AssertionError(f"the rig was used: {item}")


def test_paper_grid():
    g = ValidationGrid.paper()
    assert len(g) == 70 and g.R == 1200.0 and g.phi == 0.0
    assert g.D[0] == 1150.0 and g.D[-1] == 1305.0 and len(g.D) == 10
    assert g.omega[0] == 223.0 and g.omega[-1] == 655.0 and len(g.omega) == 7
    assert parse_grid("paper") == g


@pytest.mark.parametrize(
    "spec, words",
    [
        ("D=1300:1150:10,omega=223:655:7", "empty"),
        ("D=1150:1305:0,omega=223:655:7", "empty"),
        ("D=1150:1305:10", "omega is missing"),
        ("D=1150:1305:10,omega=223:655:7,l=3", "unknown item"),
        ("D=a:b:c,omega=300", "not a number"),
    ],
)
def test_bad_grids_name_the_key(spec, words):
    with pytest.raises(GridError, match=words):
        parse_grid(spec)


def test_trajectory_leaving_the_dmd_is_refused_before_any_device_call(paper_scene):
    """On a scene grid larger than the 1283 x 802 px mirror array, a disc near the grid edge
    would leave the DMD."""
    scene = replace(paper_scene, grid=Grid(1400, 1000))
    grid = parse_grid("R=1200,phi=0,D=1250,omega=300")
    with pytest.raises(ValidationInputError, match="leaves the DMD") as info:
        run_validation(UntouchableRig(), grid, scene)
    assert "D = 1250" in str(info.value)
    assert UntouchableRig.calls == []


def test_omega_too_fast_for_fs_is_refused(paper_scene):
    grid = parse_grid("D=1250,omega=223:20000:2")
    with pytest.raises(ValidationInputError, match="too fast") as info:
        run_validation(UntouchableRig(), grid, paper_scene)
    assert "20000" in str(info.value) and "25" in str(info.value)
    assert UntouchableRig.calls == []


def test_frame_rate_too_fast_for_the_daq_is_refused(paper_scene):
    settings = ValidationSettings(frame_rate_hz=60.0, acquisition=AcquisitionSettings(rate_hz=20_000.0))
    with pytest.raises(ValidationInputError, match="fs/2"):
        plan_runs(parse_grid("D=1250,omega=300"), paper_scene, settings, make_video=hold_video)


def test_averaging_follows_the_paper_scaled_to_the_frame_rate():
    paper = FrameAveraging.for_frame_rate(0.225)
    assert paper.cutoff_hz == pytest.approx(50.0) and paper.order == 5
    assert paper.middle_fraction * (1 / 0.225) == pytest.approx(4.0)
    fast = FrameAveraging.for_frame_rate(60.0)
    assert fast.cutoff_hz == pytest.approx(50.0 * 60 / 0.225)
    with pytest.raises(AveragingError):
        fast.check(20_000.0)


def test_averaging_recovers_frame_values_and_removes_the_dark_level():
    """Synthetic recording: 20 frames of known level on a dark level of 5 mV with noise."""
    rng = np.random.default_rng(4)
    fs, rate = 100_000.0, 60.0
    avg = FrameAveraging.for_frame_rate(rate)
    levels = np.abs(np.sin(np.arange(20) / 3.0))
    d = 1 / rate
    lead = 0.1
    n = int((2 * lead + 20 * d) * fs)
    t = np.arange(n) / fs
    v = np.full(n, 0.005)
    k = np.floor((t - lead) / d).astype(int)
    on = (k >= 0) & (k < 20)
    v[on] += levels[k[on]]
    v += 0.01 * rng.standard_normal(n)
    rec = Recording(v, fs, lead + d * np.arange(20), d, (0.0, lead), (lead + 20 * d, n / fs))
    values, _ = avg.frame_values(rec)
    assert np.max(np.abs(values - levels)) < 3e-3


LAB = {
    "rig": {"name": "lab"},
    "slm": {"kind": "qt", "screen": "HDMI-1", "model": "SDE1024"},
    "dmd": {"kind": "lightcrafter"},
    "display": {"kind": "qt", "screen": 1},
    "daq": {"driver": "serial", "range_v": 5.0, "options": {"url": "/dev/ttyACM0"}},
}


def test_rig_files_name_the_bad_key(tmp_path):
    cfg = rig_from_dict(LAB)
    assert not cfg.is_virtual and cfg.can_validate and cfg.daq.options["url"] == "/dev/ttyACM0"
    assert cfg.slm.screen == "HDMI-1" and cfg.display.screen == 1 and validation_range_v(cfg) == 5.0
    assert rig_from_dict({**LAB, "slm": {"kind": "external"}}).slm.kind == "external"
    good = LAB
    bad = [
        ({**good, "dmd": {"kind": "dlp9000"}}, "dmd.kind: must be one of simulated, lightcrafter, got 'dlp9000'"),
        ({**good, "slm": {"kind": "qt"}}, "slm.screen"),
        ({**good, "slm": {"kind": "qt", "screen": 0, "model": "LCOS-9"}}, "slm.model"),
        ({**good, "daq": {"driver": "bench"}}, "daq.driver = 'bench' sees only simulated light"),
        ({**good, "dmd": {"kind": "simulated"}}, "display.kind must be 'simulated'"),
        ({**good, "dmd": {"kind": "simulated"}, "display": {"kind": "simulated"}}, "daq.driver = 'serial'"),
        ({**good, "slm": {"kind": "simulated"}}, "slm.kind = 'simulated'"),
        ({k: v for k, v in good.items() if k != "slm"}, "slm.kind is required"),
        ({k: v for k, v in good.items() if k != "display"}, r"\[display\] section is missing"),
        ({**good, "rig": {"clock": "fast"}}, "rig.clock"),
        ({**good, "rig": {"imperfections": "none"}}, "rig.imperfections sets up the virtual bench"),
        ({**good, "daq": {"driver": "serial", "rate": 1, "options": {"url": "/dev/x"}}}, "unknown key 'daq.rate'"),
        ({**good, "daq": {"driver": "serial", "options": {"port": "/dev/ttyACM0"}}}, "daq.options.port"),
        ({"slm": {"kind": "simulated"}}, r"\[slm\] is part of the validation rig and needs a \[dmd\]"),
        ({"dmd": {"kind": "simulated"}, "daq": {"driver": "bench", "options": {"seed": 3}}}, "rig.seed"),
    ]
    for table, key in bad:
        with pytest.raises(RigConfigError, match=key):
            rig_from_dict(table)
    path = tmp_path / "rig.toml"
    path.write_text('[rig]\nname = "v"\n[slm]\nkind = "simulated"\n[dmd]\nkind = "simulated"\n'
                    '[display]\nkind = "simulated"\n[daq]\ndriver = "bench"\nrange_v = 1.0\n')
    cfg = load_rig(path)
    assert cfg.is_virtual and cfg.can_validate and validation_range_v(cfg) == 1.0
    path.write_text('[slm]\nkind = "simulated"\n[dmd]\nkind = "simulated"\n[display]\nkind = "simulated"\n'
                    '[daq]\ndriver = "bench"\n[bench]\nx = 1\n')
    with pytest.raises(RigConfigError, match=r"unknown section \[bench\]"):
        load_rig(path)


def test_an_old_validation_rig_file_still_loads(tmp_path, caplog):
    """``[daq] kind = ...`` with an inline ``options`` table: read as ``daq.driver``, one
    warning line says to rename it; both keys at once are refused."""
    path = tmp_path / "old.toml"
    path.write_text('[rig]\nname = "lab"\nseed = 1\nimperfections = "none"\n[slm]\nkind = "simulated"\n'
                    '[dmd]\nkind = "simulated"\n[display]\nkind = "simulated"\n[daq]\nkind = "bench"\n'
                    'range_v = 5.0\n')
    with caplog.at_level("WARNING"):
        cfg = load_rig(path)
    assert cfg.daq.driver == "bench" and cfg.daq.range_v == 5.0 and (cfg.seed, cfg.imperfections) == (1, "none")
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert len(warnings) == 1 and "daq.kind is the old name of daq.driver" in warnings[0]
    lab = rig_from_dict({**LAB, "daq": {"kind": "serial", "options": {"url": "/dev/ttyACM0"}}})
    assert lab.daq.driver == "serial" and lab.daq.options == {"url": "/dev/ttyACM0"}
    with pytest.raises(RigConfigError, match="daq.kind: is the old name of daq.driver; give only daq.driver"):
        rig_from_dict({**LAB, "daq": {"kind": "serial", "driver": "serial", "options": {"url": "/dev/x"}}})


def test_a_rig_without_a_dmd_cannot_be_validated(tmp_path, capsys):
    """A live-path rig file (only [daq]) loads, and ``angvel validate --rig`` says which
    section is missing, before any device is opened."""
    path = tmp_path / "live.toml"
    path.write_text('[daq]\ndriver = "sim-serial"\n')
    cfg = load_rig(path)
    assert not cfg.can_validate
    with pytest.raises(RigConfigError, match=r"no \[dmd\] section.*virtual-bench.toml"):
        check_validation_rig(cfg)
    args = _parser().parse_args(["validate", "--rig", str(path), "--out", str(tmp_path / "v")])
    with pytest.raises(RigConfigError, match=r"no \[dmd\] section"):
        args.func(args)


def test_bench_options_with_a_rig_file_are_refused(tmp_path):
    args = _parser().parse_args(["validate", "--rig", "rig.toml", "--seed", "3", "--out", str(tmp_path)])
    from angvel.instrument.errors import ParameterError

    with pytest.raises(ParameterError, match="--seed sets up the virtual bench without --rig"):
        args.func(args)


def _parser():
    from angvel.instrument.validate.commands import add_subcommands

    parser = argparse.ArgumentParser(prog="angvel")
    add_subcommands(parser.add_subparsers(dest="command", required=True))
    return parser


def test_cli_validate_refuses_an_empty_grid_before_building_the_rig(tmp_path, monkeypatch):
    import angvel.drivers.compose

    def no_rig(*a, **k):
        raise AssertionError("a rig was built")

    monkeypatch.setattr(angvel.drivers.compose, "build_rig", no_rig)
    args = _parser().parse_args(["validate", "--grid", "D=1150:1305:10,omega=655:223:7", "--out", str(tmp_path)])
    with pytest.raises(GridError, match="empty"):
        args.func(args)


def test_cli_hologram_writes_the_png(tmp_path, capsys):
    from angvel.instrument.optics.hologram_png import read_hologram_png

    out = tmp_path / "holo.png"
    args = _parser().parse_args(["hologram", "--l", "4", "--w0", "1000", "--slm", "SDE1024", "--out", str(out)])
    assert args.func(args) == 0
    gray, text = read_hologram_png(out)
    assert gray.shape == (768, 1024) and text["l"] == "4"
    assert "SDE1024" in capsys.readouterr().out
    bad = _parser().parse_args(["hologram", "--l", "0", "--w0", "1000", "--out", str(out)])
    from angvel.instrument.errors import ParameterError

    with pytest.raises(ParameterError, match="l"):
        bad.func(bad)
