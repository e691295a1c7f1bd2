"""The old-name modules ``vfkit.fixtures`` (now ``vfkit.presets``), ``vfkit.scene`` and
``vfkit.sim.scene`` (both now ``vfkit.mjscene``): each is the new module itself, warns on import naming the new module, and
nothing inside vfkit imports through it."""

from __future__ import annotations

import ast
import importlib
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "vfkit"
ALIASES = {"vfkit.fixtures": "vfkit.presets", "vfkit.scene": "vfkit.mjscene", "vfkit.sim.scene": "vfkit.mjscene"}


@pytest.mark.parametrize("old, new", sorted(ALIASES.items()))
def test_old_name_warns_and_is_the_new_module(old, new, monkeypatch):
    monkeypatch.delitem(sys.modules, old, raising=False)  # a fresh import runs the module body
    parent_name, _, attr = old.rpartition(".")
    parent = importlib.import_module(parent_name)
    monkeypatch.delattr(parent, attr, raising=False)
    with pytest.warns(DeprecationWarning, match=rf"{old} is deprecated: import {new} instead") as seen:
        __import__(old)  # the builtin: no Python frame between this test and the import
    module = sys.modules[old]
    assert module is importlib.import_module(new)
    assert getattr(parent, attr) is module
    # the warning points at the importer (this file), not at the alias module
    assert {Path(w.filename).name for w in seen if w.category is DeprecationWarning} == {Path(__file__).name}


def test_nothing_inside_vfkit_imports_an_old_name():
    users = []
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC.parent).with_suffix("")
        if ".".join(rel.parts) in ALIASES:
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            users += [f"{path.relative_to(SRC)}:{node.lineno} {n}" for n in names if n in ALIASES]
    assert users == []
