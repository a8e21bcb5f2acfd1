"""The installed distribution: everything lives under one ``angvel`` namespace.

These run the installed ``angvel`` from a directory outside the checkout, so an import that only
works because the repository root is on ``sys.path`` fails here.
"""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TOP_LEVEL = ("instrument", "drivers", "gui", "models")


def _outside(tmp_path: Path, code: str) -> str:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_installed_namespace_imports_from_outside_the_checkout(tmp_path):
    code = (
        "import importlib.util, json\n"
        "import angvel.instrument, angvel.drivers, angvel.models, angvel.gui\n"
        "from angvel.instrument.regress.runtime import bundled_model_path\n"
        "from angvel.instrument.sim.scene import load_scene\n"
        f"tops = {{n: importlib.util.find_spec(n) is not None for n in {TOP_LEVEL!r}}}\n"
        "print(json.dumps({'tops': tops, 'model': bundled_model_path('default').is_file(),\n"
        "                  'scene': load_scene('paper').name}))\n"
    )
    got = json.loads(_outside(tmp_path, code))
    assert got["tops"] == {n: False for n in TOP_LEVEL}, "a generic top-level package is installed"
    assert got["model"] is True
    assert got["scene"] == "paper"


def test_console_script_runs_from_outside_the_checkout(tmp_path):
    script = Path(sys.executable).parent / "angvel"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run([str(script), "--version"], cwd=tmp_path, env=env, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("angvel ")


def test_no_module_imports_a_top_level_folder_by_its_own_name():
    offenders = []
    for top in (*TOP_LEVEL, "tests", "benchmarks"):
        for path in sorted((ROOT / top).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
                names = []
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                for name in names:
                    if name.split(".")[0] in TOP_LEVEL:
                        offenders.append(f"{path.relative_to(ROOT)}:{node.lineno}: {name}")
    assert not offenders, "import angvel.<folder> instead:\n" + "\n".join(offenders)
