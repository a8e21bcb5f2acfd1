"""Shared fixtures: the paper scene and its simulator are built once per test session."""

from __future__ import annotations

import pytest

from instrument.sim.scene import Scene, load_scene
from instrument.sim.simulator import Simulator


@pytest.fixture(scope="session")
def paper_scene() -> Scene:
    return load_scene("paper")


@pytest.fixture(scope="session")
def quiet_paper_scene(paper_scene: Scene) -> Scene:
    return paper_scene.with_detector(noise_std=0.0)


@pytest.fixture(scope="session")
def paper_sim(quiet_paper_scene: Scene) -> Simulator:
    sim = Simulator(quiet_paper_scene)
    sim.field  # build once
    return sim


@pytest.fixture(scope="session")
def paper_detector_settings(paper_scene):
    from instrument.signal.detector import DetectorSettings

    return DetectorSettings.for_scene(paper_scene)
