"""Shared fixtures: the paper scene and its simulator are built once per test session.

Subprocesses the tests start (``python -m instrument...``) import this checkout, not whatever
copy of angvel happens to be installed: the checkout goes first on their PYTHONPATH.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

_ROOT = str(Path(__file__).resolve().parents[1])
os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (_ROOT, os.environ.get("PYTHONPATH", "")) if p)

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


@pytest.fixture(scope="module")
def pool():
    """A started fit-process pool (2 processes) shared by one test module's live sessions."""
    from instrument.acquire.worker import make_fit_pool

    p = make_fit_pool(2)
    yield p
    p.shutdown(wait=True, cancel_futures=True)


@pytest.fixture
def no_leaked_threads():
    """Fails a test that leaves a thread running (each thread it started gets 5 s to end).
    Modules use it with ``pytestmark = pytest.mark.usefixtures("no_leaked_threads")``."""
    import threading

    before = set(threading.enumerate())
    yield
    extra = [t for t in threading.enumerate() if t not in before]
    for t in extra:
        t.join(5.0)
    assert not [t.name for t in extra if t.is_alive()]
