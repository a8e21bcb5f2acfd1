"""Static checks as tests: ruff (pyflakes and syntax errors) over the whole checkout, and mypy
over the public API, so that ``python -m pytest`` (what CI runs) fails on an undefined name, an
unused import or a type error there.

Configuration lives in pyproject.toml (``[tool.ruff]``, ``[tool.mypy]``). Both tools check the
checkout's files, whether angvel is installed editable or not.

mypy and the package layout: the module ``angvel.instrument.sim.beams`` is the file
``instrument/sim/beams.py`` (setup.py maps each folder to ``angvel.<folder>``), so mypy cannot
find the modules in the checkout by their names. The test builds a tree ``angvel/<folder>`` of
symlinks to the checkout's folders (``angvel`` has no ``__init__.py``: a namespace package, as
installed) and runs mypy there with ``MYPYPATH`` at the tree's root. The tree and mypy's cache
live in pytest's cache directory, so a second run only re-checks what changed.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: The checkout's folders installed as ``angvel.<folder>``.
PACKAGE_FOLDERS = ("instrument", "drivers", "gui", "models")

#: What ruff checks: every Python file of the checkout.
RUFF_PATHS = ("instrument", "drivers", "gui", "models", "tests", "benchmarks", "setup.py")

#: The public API that mypy checks, as checkout paths (a folder: every module in it). The core
#: science (simulator, optics, parameter checks, errors), the ONNX runtime and model cards, the
#: SLM and display drivers and the DAQ link and protocol. Modules these import are read for
#: their types but not reported (``follow_imports = "silent"``).
MYPY_SCOPE = (
    "instrument/__init__.py",
    "instrument/errors.py",
    "instrument/checks.py",
    "instrument/sim",
    "instrument/optics",
    "instrument/regress/__init__.py",
    "instrument/regress/runtime.py",
    "instrument/regress/card.py",
    "instrument/regress/onnx_graph.py",
    "drivers/__init__.py",
    "drivers/slm",
    "drivers/display",
    "drivers/daq/__init__.py",
    "drivers/daq/errors.py",
    "drivers/daq/link.py",
    "drivers/daq/protocol.py",
    "models/__init__.py",
)

#: A subprocess that takes longer than this has hung (a cold mypy run takes ~25 s on 2 busy
#: cores, a warm one ~2 s; below pytest-timeout's 300 s so the tool's output is reported).
TIMEOUT_S = 240


def _run_tool(args: list[str], cwd: Path, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    """Run ``python -m <tool> ...``; fail with a clear message if the tool is not installed."""
    out = subprocess.run(
        [sys.executable, "-m", *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=TIMEOUT_S
    )
    if "No module named" in out.stderr and args[0] in out.stderr:
        pytest.fail(f"{args[0]} is not installed: pip install '.[test]'\n{out.stderr}")
    return out


def test_ruff_finds_no_undefined_names_unused_imports_or_syntax_errors() -> None:
    out = _run_tool(
        ["ruff", "check", "--select", "F,E9", "--output-format", "concise", "--no-fix", *RUFF_PATHS],
        cwd=ROOT,
    )
    if out.returncode != 0:
        pytest.fail(f"ruff (rules F, E9) found problems:\n{out.stdout}{out.stderr}", pytrace=False)


def _angvel_tree(base: Path) -> Path:
    """A directory holding ``angvel/<folder>`` → ``<checkout>/<folder>`` symlinks; returns it."""
    src = base / "src"
    (src / "angvel").mkdir(parents=True, exist_ok=True)
    for folder in PACKAGE_FOLDERS:
        link = src / "angvel" / folder
        target = ROOT / folder
        if link.is_symlink() and link.resolve() == target.resolve():
            continue
        if link.is_symlink() or link.exists():
            link.unlink()  # left by a checkout at another place
        try:
            link.symlink_to(target, target_is_directory=True)
        except FileExistsError:  # another test run made it just now
            pass
        assert link.resolve() == target.resolve(), f"{link} does not point into the checkout"
    return src


@pytest.fixture
def mypy_dir(request: pytest.FixtureRequest, tmp_path: Path) -> Path:
    """A place that outlives the test run (pytest's cache) if there is one, else a temporary one."""
    cache = getattr(request.config, "cache", None)
    return cache.mkdir("angvel-mypy") if cache is not None else tmp_path


@pytest.mark.slow  # the first run, with an empty mypy cache
def test_mypy_finds_no_type_errors_in_the_public_api(mypy_dir: Path) -> None:
    src = _angvel_tree(mypy_dir)
    for path in MYPY_SCOPE:
        assert (ROOT / path).exists(), f"MYPY_SCOPE names {path}, which is not in the checkout"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "MYPYPATH", "MYPY_CACHE_DIR")}
    env["MYPYPATH"] = str(src)
    out = _run_tool(
        [
            "mypy",
            "--config-file", str(ROOT / "pyproject.toml"),
            "--cache-dir", str(mypy_dir / "cache"),
            "--no-color-output",
            "--no-pretty",
            *(f"angvel/{path}" for path in MYPY_SCOPE),
        ],
        cwd=src,
        env=env,
    )
    # mypy names the files as it was given them, angvel/<folder>/...: report checkout paths.
    report = re.sub(r"(?m)^angvel/", "", out.stdout + out.stderr)
    if out.returncode != 0:
        pytest.fail(f"mypy found problems in the public API:\n{report}", pytrace=False)
    assert re.search(r"Success: no issues found in \d+ source files", out.stdout), report
