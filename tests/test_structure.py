"""The shape of src/vfkit, read statically (no vfkit module is imported): no source file over
800 lines, no function over 100 lines, no class or function defined in an ``__init__.py``, the
median module at most 200 lines, and dependencies that point downward only (the layers of
README.md's Layout section; every import is read with ``ast``, at module level and inside
functions).

``ALLOWED`` lists today's known violations, each with its current size: a new violation fails,
and so does an allowlisted one that grew. An entry that is fixed is reported (in the warnings
summary, with the whole allowlist) so that it is taken out and the list shrinks; the aim is an
empty list."""

from __future__ import annotations

import ast
import statistics
import warnings
from collections import defaultdict
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "vfkit"
MAX_FILE_LINES = 800
MAX_FUNCTION_LINES = 100
MAX_MEDIAN_MODULE_LINES = 200

#: the layers, lowest first: a module may import its own layer and the ones below it, never
#: one above (README.md, "Layout"; docs are in the module docstrings). Keys are the name under
#: vfkit/ (a module or a package); every ``*/commands.py`` is in the command-line layer.
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("foundations", ("errors", "geometry", "quat", "fixedla", "layout", "numba_cache", "fileio", "daqp_abi",
                     "procs", "outdir", "plugins", "tlx", "anatomy",
                     "studyformat")),
    ("chains", ("chain", "robots", "distances", "ik")),
    ("rows", ("rowtypes", "kernel", "constraints", "objectives")),
    ("controller", ("controller",)),
    ("presets", ("presets", "workspace", "mjscene")),
    ("teleop", ("teleop", "safety", "web")),
    ("applications", ("sim", "userstudy", "viz", "ros2", "interop", "calibrate")),
    ("studies", ("experiments", "sweep")),
    ("cli", ("cli", "cliutil", "commands_core", "calibrate_commands", "fixtures", "scene")),
)
#: what is live (a person or a robot in the loop) never imports the simulator
LIVE = ("userstudy", "viz", "ros2")
LIVE_NEVER_IMPORTS = ("sim",)

#: today's known violations and their size (lines; for imports, how many module -> module
#: imports), as on main after the servo merge (c0aaf5f). Take an entry out when it is fixed;
#: never add one.
ALLOWED: dict[str, dict[str, int]] = {
    # source files over MAX_FILE_LINES lines
    "file": {},
    # functions over MAX_FUNCTION_LINES lines (file::qualified name)
    "function": {},
    # classes and functions defined in an __init__.py (how many)
    "init_definitions": {},
    # imports against the layers (importer -> imported: how many module -> module imports)
    "import": {},
}


def _sources() -> list[Path]:
    return sorted(SRC.rglob("*.py"))


def _rel(path: Path) -> str:
    return path.relative_to(SRC).as_posix()


def _module_name(path: Path) -> str:
    parts = ["vfkit", *path.relative_to(SRC).with_suffix("").parts]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_module(name: str) -> bool:
    rel = Path(*name.split(".")[1:])
    return (SRC / rel).with_suffix(".py").is_file() or (SRC / rel / "__init__.py").is_file()


def _imports(path: Path, tree: ast.AST) -> set[str]:
    """Every vfkit module ``path`` imports, anywhere in the file (a ``from X import name``
    counts as X, or as X.name when that is a module)."""
    me = _module_name(path)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            for a in node.names:
                sub = f"{mod}.{a.name}"
                found.add(sub if mod.startswith("vfkit") and _is_module(sub) else mod)
    return {m for m in found if m == "vfkit" or m.startswith("vfkit.")}


def _unit(module: str) -> str:
    """The name under vfkit/ a module's layer is looked up by ("cli" for any commands module)."""
    parts = module.split(".")
    if len(parts) == 1:
        return "errors"  # the package itself: its __init__ imports only foundations
    return "cli" if parts[-1] == "commands" else parts[1]


def _layer(unit: str) -> int:
    for i, (_, units) in enumerate(LAYERS):
        if unit in units:
            return i
    raise AssertionError(f"vfkit.{unit} has no layer: add it to LAYERS (and README.md's Layout)")


def _functions(tree: ast.AST) -> list[tuple[str, ast.AST]]:
    out: list[tuple[str, ast.AST]] = []

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                name = f"{prefix}{child.name}"
                if not isinstance(child, ast.ClassDef):
                    out.append((name, child))
                visit(child, name + ".")
            else:
                visit(child, prefix)

    visit(tree, "")
    return out


def measure() -> dict[str, dict[str, int]]:
    """Every violation in src/vfkit now, by kind (as ``ALLOWED``), and the lines of every module."""
    found: dict[str, dict[str, int]] = {k: {} for k in ALLOWED}
    found["module_lines"] = {}
    imports: dict[str, int] = defaultdict(int)
    for path in _sources():
        text = path.read_text(encoding="utf-8")
        tree = ast.parse(text, filename=str(path))
        rel, n = _rel(path), len(text.splitlines())
        found["module_lines"][rel] = n
        if n > MAX_FILE_LINES:
            found["file"][rel] = n
        for name, node in _functions(tree):
            size = node.end_lineno - node.lineno + 1  # type: ignore[attr-defined]
            if size > MAX_FUNCTION_LINES:
                found["function"][f"{rel}::{name}"] = size
        if path.name == "__init__.py":
            defs = [x for x in ast.walk(tree) if isinstance(x, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))]
            if defs:
                found["init_definitions"][rel] = len(defs)
        me = _module_name(path)
        mine = _unit(me)
        for target in _imports(path, tree):
            theirs = _unit(target)
            upward = _layer(theirs) > _layer(mine)
            live_sim = mine in LIVE and theirs in LIVE_NEVER_IMPORTS
            if upward or live_sim:
                imports[f"{mine} -> {theirs}"] += 1
    found["import"] = dict(imports)
    return found


@pytest.fixture(scope="module")
def found() -> dict[str, dict[str, int]]:
    return measure()


@pytest.mark.parametrize("kind", sorted(ALLOWED))
def test_no_new_violation_and_none_grew(found, kind):
    allowed, now = ALLOWED[kind], found[kind]
    new = {k: v for k, v in now.items() if k not in allowed}
    grew = {k: (allowed[k], v) for k, v in now.items() if k in allowed and v > allowed[k]}
    fixed = sorted(set(allowed) - set(now))
    shrunk = {k: (allowed[k], v) for k, v in now.items() if k in allowed and v < allowed[k]}
    listing = "; ".join(f"{k} {v}" for k, v in sorted(allowed.items())) or "empty"
    note = f"structure allowlist, {kind}: {len(allowed)} entries ({listing})"
    if fixed or shrunk:
        note += f"; fixed, take out: {fixed}; smaller now (allowed, now): {shrunk}"
    warnings.warn(note, UserWarning, stacklevel=1)
    assert not new, f"new {kind} violations (split them; never add them to ALLOWED): {new}"
    assert not grew, f"allowlisted {kind} entries grew (allowed, now): {grew}"


def test_median_module_is_small(found):
    lines = list(found["module_lines"].values())
    assert statistics.median(lines) <= MAX_MEDIAN_MODULE_LINES, statistics.median(lines)


def test_every_module_has_a_layer():
    units = {_unit(_module_name(p)) for p in _sources()}
    for unit in units:
        _layer(unit)
    # and every layer's units exist (a renamed module is renamed here too)
    known = {u for _, us in LAYERS for u in us}
    assert known - units == set(), known - units


def test_the_import_reader_sees_function_level_and_relative_imports():
    """The reader on a file of known imports: module level, inside a function, relative, and
    ``from vfkit import module``."""
    src = (
        "import numpy\nfrom vfkit.errors import ConfigError\nfrom vfkit import quat\n"
        "def f():\n    from vfkit.sim.loop import run_trial\n    from . import master\n"
        "    from ..presets import get_preset\n"
    )
    path = SRC / "teleop" / "probe_not_a_file.py"  # named inside the tree; only parsed, never written
    got = _imports(path, ast.parse(src))
    assert got == {"vfkit.errors", "vfkit.quat", "vfkit.sim.loop", "vfkit.teleop.master", "vfkit.presets"}


def test_readme_layout_table_matches_the_layers():
    text = (SRC.parents[1] / "README.md").read_text(encoding="utf-8")
    for name, units in LAYERS:
        row = next((ln for ln in text.splitlines() if ln.startswith(f"| {name} |")), None)
        assert row is not None, f"README.md's Layout table has no row for the {name} layer"
        for unit in units:
            assert f"`{unit}`" in row, f"README.md's {name} row does not list {unit}"
