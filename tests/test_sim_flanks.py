"""The flank cut of a simulated flow (FlowStream's ``flank_cut``, the issue-11 flank test):
every sample of a transit's power below the fraction × its peak holds noise only, and the cut
stream has the same transits and the same noise as the uncut one."""

import numpy as np
import pytest

from angvel.instrument.errors import ParameterError
from angvel.instrument.sim.scene import load_scene
from angvel.instrument.sim.stream import FlowStream


def _streams(cut: float, noise: bool):
    scene = load_scene("paper")
    if not noise:
        from dataclasses import replace

        scene = replace(scene, detector=replace(scene.detector, noise_std=0.0))
    a = FlowStream(scene, np.random.default_rng(7), n_transits=6)
    b = FlowStream(scene, np.random.default_rng(7), n_transits=6, flank_cut=cut)
    return a, a.read_to_end(), b, b.read_to_end()


@pytest.mark.parametrize("cut", [1e-6, 0.02, 0.5, 0.999])
def test_cut_removes_the_flanks_and_keeps_the_rest(cut):
    a, clean, b, cut_clean = _streams(cut, noise=False)
    assert [t.start for t in a.truth] == [t.start for t in b.truth]
    assert [t.omega for t in a.truth] == [t.omega for t in b.truth]
    assert clean.size == cut_clean.size
    for t in a.truth:
        seg, seg_cut = clean[t.start:t.stop], cut_clean[t.start:t.stop]
        low = seg < cut * t.peak
        # below the cut only zero signal is left, above it the signal is untouched
        assert np.all(seg_cut[low] == 0.0)
        np.testing.assert_array_equal(seg_cut[~low], seg[~low])
        assert low.any() and (~low).any()


def test_cut_stream_has_the_same_noise():
    a, noisy, b, noisy_cut = _streams(0.02, noise=True)
    a0, clean, b0, clean_cut = _streams(0.02, noise=False)
    np.testing.assert_allclose(noisy - clean, noisy_cut - clean_cut, rtol=0, atol=1e-9)


@pytest.mark.parametrize("bad", [0.0, 1.0, -0.1, 2.0, float("nan"), "0.02"])
def test_bad_flank_cut_is_refused_by_name(bad):
    with pytest.raises(ParameterError, match="flank_cut"):
        FlowStream(load_scene("paper"), np.random.default_rng(0), n_transits=1, flank_cut=bad)
