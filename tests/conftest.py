"""Shared fixtures: the paper scene and its simulator are built once per test session.

The tests import the installed ``angvel`` package (``pip install ".[test]"``, or ``-e`` while
developing); the checkout's top-level folders are never imported by their own names, and the
subprocesses the tests start (``python -m angvel.instrument...``) import the same installation.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from angvel.instrument.sim.scene import Scene, load_scene
from angvel.instrument.sim.simulator import Simulator


@pytest.fixture(scope="session", autouse=True)
def _session_cache_home(tmp_path_factory: pytest.TempPathFactory):
    """The whole session's ``XDG_CACHE_HOME`` (and so every subprocess's): a test never reads
    or writes the user's own cache (simulated flow points, held-out sets), and the points one
    test simulates are the next one's. A test that checks a cache gives it its own folder."""
    old = os.environ.get("XDG_CACHE_HOME")
    os.environ["XDG_CACHE_HOME"] = str(tmp_path_factory.mktemp("user-cache"))
    yield
    if old is None:
        os.environ.pop("XDG_CACHE_HOME", None)
    else:
        os.environ["XDG_CACHE_HOME"] = old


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
    from angvel.instrument.signal.detector import DetectorSettings

    return DetectorSettings.for_scene(paper_scene)


@pytest.fixture(scope="session")
def shared_flow_cache_home(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An ``XDG_CACHE_HOME`` shared by the ``angvel measure`` runs of one test session, so that
    a stated flow's simulated point (instrument/regress/flowcal.py, kept by a content key of
    scene, Ω, detector, model, preset, transits, seed and version) is simulated once for the
    session: the solid-body flow at 400 rad/s with 300 transits a point is the first point of
    tests in test_measure_flow.py and test_beyond_envelope.py alike. The key's correctness is
    tests/test_flowcal.py's; a test of the cache's behaviour keeps a directory of its own."""
    return tmp_path_factory.mktemp("xdg-cache")


@pytest.fixture(scope="module")
def pool():
    """A started fit-process pool (2 processes) shared by one test module's live sessions."""
    from angvel.instrument.acquire.worker import make_fit_pool

    p = make_fit_pool(2)
    yield p
    p.shutdown(wait=True, cancel_futures=True)


@pytest.fixture
def no_leaked_threads_or_processes():
    """Fails a test that leaves a thread (each gets 5 s to end) or a child process running.
    Modules use it with ``pytestmark = pytest.mark.usefixtures("no_leaked_threads_or_processes")``."""
    import multiprocessing
    import threading

    threads = set(threading.enumerate())
    children = set(multiprocessing.active_children())
    yield
    extra = [t for t in threading.enumerate() if t not in threads]
    for t in extra:
        t.join(5.0)
    assert not [t.name for t in extra if t.is_alive()]
    assert not [p for p in multiprocessing.active_children() if p not in children]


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


def pytest_addoption(parser: pytest.Parser) -> None:
    """``--hardware RIG.toml``: run tests/test_hardware.py against the devices of that rig file."""
    parser.addoption(
        "--hardware", metavar="RIG.toml", default=None,
        help="run the hardware tests (tests/test_hardware.py) against the devices of this rig file; "
        "without it they are skipped",
    )


#: Worker processes of the suite (pytest-xdist, ``-n auto`` in pyproject.toml): the CI machine
#: has 2 cores, and most tests wait on pseudo-terminals, event loops and child processes.
SUITE_WORKERS = 2


def pytest_xdist_auto_num_workers(config: pytest.Config) -> int:
    """``-n auto``: :data:`SUITE_WORKERS`, or none (one process) with ``--hardware`` — real
    devices are opened once, not by two workers at a time."""
    return 0 if config.getoption("--hardware", None) else SUITE_WORKERS


@pytest.fixture(scope="session")
def hardware_rig(request: pytest.FixtureRequest) -> Path:
    """The rig file given with ``--hardware RIG.toml`` (relative to where pytest was started);
    skips the test when the option is not given, fails when the file does not exist."""
    value = request.config.getoption("--hardware")
    if value is None:
        pytest.skip("hardware test: needs real devices; run pytest --hardware RIG.toml")
    path = Path(request.config.invocation_params.dir) / value
    if not path.is_file():
        pytest.fail(f"--hardware {value!r}: no such rig file ({path})", pytrace=False)
    return path
