"""The import contract of DESIGN.md ("Dependencies point one way"), checked module by module.

Every ``.py`` under ``instrument/``, ``drivers/`` and ``gui/`` is parsed (never imported); every
import in it — module level, inside functions, under ``TYPE_CHECKING``, relative — is resolved to
an ``angvel.*`` module name and checked against four rules:

* ``instrument-drivers``: ``angvel.instrument`` imports from ``angvel.drivers`` only the device
  base classes and errors (``angvel.drivers.<kind>.base``, ``angvel.drivers.<kind>.errors``, and a
  kind's package ``__init__`` if it imports nothing else of ``angvel.drivers`` but inside a
  device registry's lazy lookup named in :data:`REGISTRY_LOOKUPS`). Exempt: the command-line
  layer (``angvel.instrument.cli`` and every ``*.commands`` module).
* ``drivers-instrument``: ``angvel.drivers`` imports from ``angvel.instrument`` only ``sim``,
  ``optics`` and the base helpers ``checks`` and ``errors``.
* ``gui-private``: nothing outside ``angvel.gui`` imports ``angvel.gui``.
* ``no-cycle``: the graph of sub-packages (``instrument.sim`` … ``gui``) has no cycle, outside
  the command-line layer.

A violation prints as ``module:line imports X (rule)``; a cycle first as the sub-packages in it.
Violations of today's tree in code being reworked elsewhere are listed in
:data:`KNOWN_VIOLATIONS` and :data:`KNOWN_CYCLES`, and must still be violations.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CHECKED_FOLDERS = ("instrument", "drivers", "gui")

#: The nodes of the sub-package graph checked for cycles.
SUBPACKAGES = tuple(
    f"angvel.{name}"
    for name in (
        "instrument.sim",
        "instrument.optics",
        "instrument.signal",
        "instrument.regress",
        "instrument.acquire",
        "instrument.validate",
        "instrument.design",
        "drivers.daq",
        "drivers.dmd",
        "drivers.slm",
        "drivers.display",
        "drivers.bench",
        "gui",
    )
)

#: What ``angvel.drivers`` may import from ``angvel.instrument``.
DRIVERS_MAY_IMPORT = tuple(
    f"angvel.instrument.{name}" for name in ("sim", "optics", "checks", "errors")
)

#: The device registries' lazy lookups: the only functions of a kind's package ``__init__``
#: that may import concrete drivers (so that importing the package imports none). Named one by
#: one, (module, function), so that a new lazy import elsewhere is seen.
REGISTRY_LOOKUPS = frozenset({
    ("angvel.drivers.daq", "driver_registry"),
    ("angvel.drivers.slm", "slm_registry"),
    ("angvel.drivers.dmd", "dmd_registry"),
    ("angvel.drivers.dmd", "display_registry"),
})

#: Violations tolerated on today's tree while the code that has them is reworked elsewhere.
#: Each entry must still be reported: removing the violation forces removing the entry.
#: Format: (module or package of modules, imported module, rule). Empty: every rule holds.
KNOWN_VIOLATIONS: frozenset[tuple[str, str, str]] = frozenset()

#: Cycles of the sub-package graph tolerated on today's tree, as the set of sub-packages in
#: each; every one must still be found exactly (fixing or changing a cycle forces updating its
#: entry). Empty: the graph has no cycle.
KNOWN_CYCLES: frozenset[frozenset[str]] = frozenset()


@dataclass(frozen=True)
class Import:
    """One import statement's target, resolved to an absolute module name."""

    module: str  #: the importing module, ``angvel.<folder>.<...>``
    line: int
    target: str  #: the imported module (a name imported from a package resolves to its submodule)
    function: str | None  #: the enclosing function, None at module (or class) level


@dataclass(frozen=True)
class Violation:
    """One import that breaks a rule."""

    imp: Import
    rule: str

    def matches(self, entry: tuple[str, str, str]) -> bool:
        """True when a KNOWN_VIOLATIONS entry (module or package, imported module, rule) is this."""
        module, target, rule = entry
        return within(self.imp.module, module) and self.imp.target == target and self.rule == rule

    def __str__(self) -> str:
        return f"{self.imp.module}:{self.imp.line} imports {self.imp.target} ({self.rule})"


def module_name(path: Path) -> str:
    """``instrument/acquire/rig.py`` → ``angvel.instrument.acquire.rig`` (``__init__`` → package)."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(["angvel", *parts])


def source_files() -> dict[str, Path]:
    """Module name → file, for every module of the checked folders."""
    return {
        module_name(path): path
        for folder in CHECKED_FOLDERS
        for path in sorted((ROOT / folder).rglob("*.py"))
    }


def _imports_in(module: str, path: Path, known: set[str]) -> Iterator[Import]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]

    def visit(node: ast.AST, function: str | None) -> Iterator[Import]:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.Import):
                for alias in child.names:
                    yield Import(module, child.lineno, alias.name, function)
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    anchor = package.split(".")
                    anchor = anchor[: len(anchor) - (child.level - 1)]
                    base = ".".join(anchor + ([child.module] if child.module else []))
                else:
                    base = child.module or ""
                for alias in child.names:
                    sub = f"{base}.{alias.name}"
                    yield Import(module, child.lineno, sub if sub in known else base, function)
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                yield from visit(child, function or child.name)
            else:
                yield from visit(child, function)

    yield from visit(tree, None)


def all_imports() -> list[Import]:
    """Every import of the checked folders that targets ``angvel`` (one per module, line, target)."""
    files = source_files()
    known = set(files)
    found = (
        imp
        for module, path in files.items()
        for imp in _imports_in(module, path, known)
        if imp.target == "angvel" or imp.target.startswith("angvel.")
    )
    return list(dict.fromkeys(found))


def within(name: str, package: str) -> bool:
    """True when ``name`` is ``package`` or one of its submodules."""
    return name == package or name.startswith(package + ".")


def is_cli(module: str) -> bool:
    """The command-line layer, which may compose concrete devices."""
    return module == "angvel.instrument.cli" or module.rsplit(".", 1)[-1] == "commands"


def _driver_kind(target: str) -> str | None:
    """``angvel.drivers.dmd.video`` → ``angvel.drivers.dmd`` (None for ``angvel.drivers``)."""
    parts = target.split(".")
    return ".".join(parts[:3]) if len(parts) >= 3 else None


def reexports_only_base(package: str, imports: list[Import]) -> bool:
    """True when a kind's package ``__init__`` imports, of ``angvel.drivers``, only its own base
    and errors at module level, and concrete drivers only in a named registry lookup."""
    allowed = {f"{package}.base", f"{package}.errors"}
    for imp in imports:
        if imp.module != package or not within(imp.target, "angvel.drivers"):
            continue
        if imp.function is None and imp.target not in allowed:
            return False
        if imp.function is not None and (package, imp.function) not in REGISTRY_LOOKUPS:
            return False
    return True


def layer_violations(imports: list[Import]) -> list[Violation]:
    """The breaches of rules instrument-drivers, drivers-instrument and gui-private."""
    files = source_files()
    found: list[Violation] = []
    for imp in imports:
        if within(imp.module, "angvel.instrument") and within(imp.target, "angvel.drivers"):
            kind = _driver_kind(imp.target)
            allowed = kind is not None and (
                imp.target in (f"{kind}.base", f"{kind}.errors")
                or (imp.target == kind and f"{kind}.base" in files and reexports_only_base(kind, imports))
            )
            if not allowed and not is_cli(imp.module):
                found.append(Violation(imp, "instrument-drivers"))
        helper = any(within(imp.target, ok) for ok in DRIVERS_MAY_IMPORT)
        if within(imp.module, "angvel.drivers") and within(imp.target, "angvel.instrument") and not helper:
            found.append(Violation(imp, "drivers-instrument"))
        if within(imp.target, "angvel.gui") and not within(imp.module, "angvel.gui"):
            found.append(Violation(imp, "gui-private"))
    return found


def subpackage(module: str) -> str | None:
    """The node of the sub-package graph ``module`` belongs to (None for base helpers)."""
    return next((p for p in SUBPACKAGES if within(module, p)), None)


def _subpackage_edges(imports: list[Import]) -> dict[tuple[str, str], list[Import]]:
    """(from, to) sub-package → the imports that make that edge (CLI layer left out)."""
    edges: dict[tuple[str, str], list[Import]] = {}
    for imp in imports:
        src, dst = subpackage(imp.module), subpackage(imp.target)
        if src and dst and src != dst and not is_cli(imp.module):
            edges.setdefault((src, dst), []).append(imp)
    return edges


def _reachable(edges: dict[tuple[str, str], list[Import]], start: str) -> set[str]:
    seen: set[str] = set()
    todo = [start]
    while todo:
        node = todo.pop()
        if node not in seen:
            seen.add(node)
            todo.extend(dst for src, dst in edges if src == node)
    return seen


def cycles(imports: list[Import]) -> list[list[str]]:
    """The sub-packages that import one another in a circle (strongly connected, ≥ 2 of them)."""
    edges = _subpackage_edges(imports)
    reach = {p: _reachable(edges, p) for p in SUBPACKAGES}
    groups = {frozenset(q for q in reach[p] if p in reach[q]) for p in SUBPACKAGES}
    return sorted(sorted(g) for g in groups if len(g) > 1)


def cycle_violations(imports: list[Import]) -> list[Violation]:
    """Every import that makes an edge of a cycle of the sub-package graph."""
    edges = _subpackage_edges(imports)
    in_cycle = {p: group for group in cycles(imports) for p in group}
    return [
        Violation(imp, "no-cycle")
        for (src, dst), imps in sorted(edges.items())
        if dst in in_cycle.get(src, ())
        for imp in imps
    ]


@pytest.fixture(scope="module")
def imports() -> list[Import]:
    """All angvel imports of the tree, parsed once."""
    return all_imports()


def _check(violations: list[Violation], rules: set[str]) -> None:
    known = {k for k in KNOWN_VIOLATIONS if k[2] in rules}
    new = [v for v in violations if not any(v.matches(k) for k in known)]
    gone = {k for k in known if not any(v.matches(k) for v in violations)}
    message = "\n".join(
        [str(v) for v in new]
        + [f"KNOWN_VIOLATIONS entry no longer violated, remove it: {k}" for k in sorted(gone)]
    )
    assert not new and not gone, message


def test_layers_point_one_way(imports: list[Import]) -> None:
    """instrument → drivers only through base classes and errors; drivers → instrument only
    sim, optics and the helpers; gui imported by nothing outside gui."""
    _check(layer_violations(imports), {"instrument-drivers", "drivers-instrument", "gui-private"})


def test_no_cycle_between_subpackages(imports: list[Import]) -> None:
    """No cycle in the sub-package graph outside the command-line layer (but the known ones)."""
    found = cycles(imports)
    new = [group for group in found if frozenset(group) not in KNOWN_CYCLES]
    gone = [sorted(k) for k in KNOWN_CYCLES if sorted(k) not in found]
    in_new = {p: group for group in new for p in group}
    edges = [v for v in cycle_violations(imports) if subpackage(v.imp.target) in in_new.get(subpackage(v.imp.module), ())]
    lines = (
        ["cycle: " + " ⇄ ".join(group) for group in new]
        + [str(v) for v in edges]
        + ["KNOWN_CYCLES entry no longer a cycle, remove or update it: " + " ⇄ ".join(g) for g in gone]
    )
    assert not new and not gone, "\n".join(lines)


def test_the_parser_sees_every_kind_of_import(tmp_path: Path) -> None:
    """Relative, function-level and from-package imports resolve to the module imported."""
    src = tmp_path / "m.py"
    src.write_text(
        "from . import video\n"
        "from ..slm import base as b\n"
        "import angvel.gui.app\n"
        "def f():\n"
        "    from angvel.drivers.dmd import lightcrafter\n"
    )
    known = {"angvel.drivers.dmd.video", "angvel.drivers.dmd.lightcrafter", "angvel.drivers.slm.base"}
    found = [(i.line, i.target, i.function) for i in _imports_in("angvel.drivers.dmd.m", src, known)]
    assert found == [
        (1, "angvel.drivers.dmd.video", None),
        (2, "angvel.drivers.slm.base", None),
        (3, "angvel.gui.app", None),
        (5, "angvel.drivers.dmd.lightcrafter", "f"),
    ]


def test_the_rules_catch_a_concrete_driver_and_a_cycle() -> None:
    """A made-up concrete-driver import and a two-package cycle are both reported."""
    fake = [
        Import("angvel.instrument.acquire.worker", 3, "angvel.drivers.dmd.lightcrafter", None),
        Import("angvel.instrument.acquire.cli_helpers", 4, "angvel.drivers.dmd.base", None),
        Import("angvel.instrument.acquire.commands", 5, "angvel.drivers.dmd.lightcrafter", None),
        Import("angvel.drivers.dmd.video", 7, "angvel.instrument.acquire.ring", None),
        Import("angvel.instrument.sim.beams", 9, "angvel.gui.app", "f"),
    ]
    assert [str(v) for v in layer_violations(fake)] == [
        "angvel.instrument.acquire.worker:3 imports angvel.drivers.dmd.lightcrafter (instrument-drivers)",
        "angvel.drivers.dmd.video:7 imports angvel.instrument.acquire.ring (drivers-instrument)",
        "angvel.instrument.sim.beams:9 imports angvel.gui.app (gui-private)",
    ]
    assert cycles(fake) == [["angvel.drivers.dmd", "angvel.instrument.acquire"]]
    cycle = [str(v) for v in cycle_violations(fake)]
    assert cycle == [
        "angvel.drivers.dmd.video:7 imports angvel.instrument.acquire.ring (no-cycle)",
        "angvel.instrument.acquire.worker:3 imports angvel.drivers.dmd.lightcrafter (no-cycle)",
        "angvel.instrument.acquire.cli_helpers:4 imports angvel.drivers.dmd.base (no-cycle)",
    ]
