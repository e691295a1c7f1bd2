"""The documentation site against the code: docs/toml.md lists every preset field, every
why-vfi field and every registered constraint type with each of its parameters (in the
TOML spelling, with the code's defaults), its TOML examples load and build a controller
that solves its first step, every page is in the mkdocs.yml nav, and nothing cites notes
outside the repository. The registry is read at test time: a type registered later is
checked without a list to keep here."""

import dataclasses
import importlib
import inspect
import math
import pkgutil
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

import vfkit.constraints
from vfkit.objectives import Pose
from vfkit.presets import (
    PRESETS,
    WHY_VFI,
    Preset,
    WhyVFIPreset,
    load_presets,
    load_why_vfi,
    make_controller,
)

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
TOML_MD = DOCS / "toml.md"
BUILT_IN = ("A1", "A2", "A3", "B1", "B2")


# -- reading markdown -------------------------------------------------------------------------


def _lines_outside_code(text):
    """(line, inside a fenced code block) for every line."""
    fence = False
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            fence = not fence
            yield line, True
            continue
        yield line, fence


def _section(text, heading):
    """The lines under ``heading`` (e.g. "## Presets") up to the next heading of its level or
    above (headings inside code blocks do not count)."""
    level = len(heading) - len(heading.lstrip("#"))
    out, inside = [], False
    for line, code in _lines_outside_code(text):
        is_heading = not code and re.match(r"#{1,6} ", line)
        if inside and is_heading and len(line) - len(line.lstrip("#")) <= level:
            break
        if inside:
            out.append(line)
        elif is_heading and line.strip() == heading:
            inside = True
    assert inside, f"docs/toml.md has no section {heading!r}"
    return "\n".join(out)


def _cells(line):
    return [c.strip() for c in line.strip().strip("|").split("|")]


def _tables(section):
    """Each markdown table of a section as a list of rows, a row a dict by column header;
    a cell written as `code` is given without its backticks when it is the first column."""
    tables, rows, header = [], None, None
    for line, code in [*_lines_outside_code(section), ("", False)]:
        if not code and line.lstrip().startswith("|"):
            cells = _cells(line)
            if header is None:
                header, rows = [c.strip("`") for c in cells], []
            elif not all(set(c) <= set("-: ") for c in cells):
                row = dict(zip(header, cells))
                row[header[0]] = row[header[0]].strip("`")
                rows.append(row)
        elif header is not None:
            tables.append(rows)
            header = None
    return tables


def _value(cell):
    """A documented value: a number, true/false, a "string", or the cell's text."""
    word = cell.split()[0] if cell.split() else ""
    if word in ("true", "false"):
        return word == "true"
    m = re.match(r'"([^"]*)"', cell)
    if m:
        return m.group(1)
    try:
        return float(word.rstrip(",:;"))
    except ValueError:
        return cell


def _same(documented, actual):
    if isinstance(actual, bool) or isinstance(documented, bool):
        return documented is actual
    if isinstance(actual, (int, float)) and isinstance(documented, float):
        return math.isclose(documented, actual, rel_tol=1e-12, abs_tol=1e-15)
    return documented == actual


# -- the registry -----------------------------------------------------------------------------


def _registered_types():
    """Every constraint type vfkit itself registers (each module of vfkit.constraints imported,
    so a type in a module the package does not import yet counts too); types that tests or
    examples register in this process are not vfkit's and have no page."""
    for info in pkgutil.walk_packages(vfkit.constraints.__path__, "vfkit.constraints."):
        importlib.import_module(info.name)
    return {
        name: cls
        for name, cls in sorted(vfkit.constraints.CONSTRAINT_TYPES.items())
        if cls.__module__.startswith("vfkit.")
    }


def _toml_key(param):
    """How a constructor parameter is written in a [[NAME.constraints]] table."""
    return param[:-2] + "_mm" if param.endswith("_m") else param


def _params(cls):
    return {n: p for n, p in inspect.signature(cls.__init__).parameters.items()
            if n != "self" and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)}


# -- docs/toml.md: presets ----------------------------------------------------------------------


def test_every_preset_field_is_in_toml_md_with_the_built_in_values():
    text = TOML_MD.read_text(encoding="utf-8")
    tables = _tables(_section(text, "## Presets"))
    rows = {r[next(iter(r))]: r for t in tables for r in t}
    missing = [f.name for f in dataclasses.fields(Preset) if f.name not in rows]
    assert not missing, f"Preset fields missing from docs/toml.md (## Presets): {missing}"

    fields = {f.name for f in dataclasses.fields(Preset)}
    switches = next(t for t in tables if t and "A1" in t[0])
    params = next(t for t in tables if t and "default" in t[0] and "unit" in t[0])
    for row in switches + params:
        assert row["key"] in fields, f"docs/toml.md documents {row['key']!r}, which Preset does not have"
    for row in switches:  # one column per built-in preset
        for name in BUILT_IN:
            actual = getattr(PRESETS[name], row["key"])
            assert _same(_value(row[name]), actual), f"{name}.{row['key']}: docs say {row[name]}, code {actual!r}"
    for row in params:  # one default, the same in every built-in preset
        for name in BUILT_IN:
            actual = getattr(PRESETS[name], row["key"])
            doc = _value(row["default"])
            assert _same(doc, actual), f"{name}.{row['key']}: docs say {row['default']}, code {actual!r}"
    descriptions = next(t for t in tables if t and "preset" in t[0])
    assert {r["preset"]: _value(r["description"]) for r in descriptions} == {
        n: PRESETS[n].description for n in BUILT_IN
    }


def test_every_why_vfi_field_is_in_toml_md_with_its_default():
    text = TOML_MD.read_text(encoding="utf-8")
    (rows,) = _tables(_section(text, "## The why-vfi parameters"))
    documented = {r["key"]: r for r in rows}
    names = [f.name for f in dataclasses.fields(WhyVFIPreset)]
    assert sorted(documented) == sorted(names), "docs/toml.md's why-vfi table and WhyVFIPreset differ"
    for name in names:
        doc, actual = _value(documented[name]["default"]), getattr(WHY_VFI, name)
        assert _same(doc, actual), f"why_vfi.{name}: docs say {documented[name]['default']}, code {actual!r}"


# -- docs/toml.md: constraint types --------------------------------------------------------------


def test_registry_reading_sees_every_built_in_type():
    """The helper below is not vacuous: it finds the types the presets build."""
    found = {cls.__name__ for cls in _registered_types().values()}
    assert {"EntrySphere", "ShaftShaft", "LVFCylinder", "LVFPlane", "TooltipPlane"} <= found


@pytest.mark.parametrize("type_name", sorted(_registered_types()))
def test_every_registered_constraint_type_is_in_toml_md_with_its_parameters(type_name):
    cls = _registered_types()[type_name]
    text = _section(TOML_MD.read_text(encoding="utf-8"), "## Constraint types")
    section = _section(text, f"### `{type_name}`")
    assert cls.__name__ in section, f"the section of {type_name!r} does not name its class {cls.__name__}"
    tables = [t for t in _tables(section) if t and "key" in t[0]]
    assert tables, f"docs/toml.md: no parameter table under ### `{type_name}`"
    rows = {r["key"]: r for r in tables[0]}
    params = _params(cls)
    expected = {_toml_key(n): p for n, p in params.items()}
    missing = sorted(set(expected) - set(rows))
    stale = sorted(set(rows) - set(expected))
    assert not missing, f"{type_name}: parameters missing from docs/toml.md (TOML spelling): {missing}"
    assert not stale, f"{type_name}: docs/toml.md lists keys {cls.__name__} does not take: {stale}"
    for key, p in expected.items():
        cell = rows[key]["default"]
        if p.default is inspect.Parameter.empty:
            assert cell.startswith("required"), f"{type_name}.{key} has no default; docs say {cell!r}"
            continue
        assert not cell.startswith("required"), f"{type_name}.{key} defaults to {p.default!r}; docs say required"
        doc = _value(cell)
        if key.endswith("_mm") and isinstance(doc, float):
            doc *= 1e-3
        if p.default is None:
            assert cell.startswith("none"), f"{type_name}.{key} defaults to None; docs say {cell!r}"
        elif isinstance(p.default, (bool, int, float, str)):
            assert _same(doc, p.default), f"{type_name}.{key}: docs say {cell!r}, code {p.default!r}"


def test_toml_md_documents_no_type_that_is_not_registered():
    text = _section(TOML_MD.read_text(encoding="utf-8"), "## Constraint types")
    documented = re.findall(r"^### `([a-z0-9_]+)`\s*$", text, flags=re.M)
    assert documented
    stale = sorted(set(documented) - set(_registered_types()))
    assert not stale, f"docs/toml.md documents constraint types that are not registered: {stale}"


def test_the_api_reference_documents_every_constraint_module():
    page = (DOCS / "api" / "constraints.md").read_text(encoding="utf-8")
    for name, cls in _registered_types().items():
        assert f"::: {cls.__module__}\n" in page, f"docs/api/constraints.md has no '::: {cls.__module__}' ({name})"


def _toml_examples():
    """The TOML blocks of docs/toml.md above the workspace table (presets and constraints)."""
    text = TOML_MD.read_text(encoding="utf-8").split("\n## The workspace table", 1)[0]
    return re.findall(r"^```toml\n(.*?)^```", text, flags=re.S | re.M)


def test_toml_md_has_examples():
    assert len(_toml_examples()) >= 4


@pytest.mark.parametrize("i", range(len(_toml_examples())))
def test_each_toml_example_loads_and_its_presets_solve_a_step(i, tmp_path, workspace):
    import tomllib

    source = _toml_examples()[i]
    cfg = tmp_path / "example.toml"
    cfg.write_text(source, encoding="utf-8")
    presets = load_presets(cfg)
    data = tomllib.loads(source)
    names = [n for n in data if n not in ("workspace", "why_vfi")]
    assert names or "why_vfi" in data, f"example {i + 1} sets nothing"
    if "why_vfi" in data:
        why = load_why_vfi(cfg)
        for key, value in data["why_vfi"].items():
            assert getattr(why, key) == value
        untouched = [f.name for f in dataclasses.fields(WhyVFIPreset) if f.name not in data["why_vfi"]]
        assert all(getattr(why, k) == getattr(WHY_VFI, k) for k in untouched)
    for name in names:
        preset = presets[name]
        ctrl = make_controller(preset, workspace, backend="reference")
        states = ctrl.states(workspace.q0)
        result = ctrl.step(workspace.q0, 0.0, [Pose(s.t, s.r) for s in states])
        assert result.ok, f"example {i + 1}, preset {name}: {result.status} {result.message}"
        assert np.all(np.isfinite(result.q_dot))
    # every [[NAME.constraints]] table of the example became a constraint spec of NAME
    for name in names:
        base = data[name].get("base", name)
        inherited = PRESETS[base] if base == name else presets[base]
        added = len(presets[name].constraints) - len(inherited.constraints)
        assert added == len(data[name].get("constraints", [])), name


# -- the site as a whole -----------------------------------------------------------------------------

CITATION = re.compile(r"DESIGN\.md|REFERENCE\.md|\.\./shared")


def test_nothing_cites_notes_outside_the_repository():
    files = [ROOT / "README.md"]
    for top in ("src", "docs", "examples"):
        files += [p for p in (ROOT / top).rglob("*") if p.is_file() and "__pycache__" not in p.parts]
    assert len(files) > 20
    bad = []
    for path in files:
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue  # a binary file
        for n, line in enumerate(text.splitlines(), 1):
            if CITATION.search(line):
                bad.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()}")
    assert not bad, "cite docs/ pages instead:\n" + "\n".join(bad)


class _Loader(yaml.SafeLoader):
    """mkdocs.yml may hold tags such as !!python/name: (plugins' options); ignore them."""


_Loader.add_multi_constructor("", lambda loader, suffix, node: None)


def _nav_pages(node):
    if isinstance(node, str):
        yield node
    elif isinstance(node, list):
        for item in node:
            yield from _nav_pages(item)
    elif isinstance(node, dict):
        for v in node.values():
            yield from _nav_pages(v)


def test_every_docs_page_is_in_the_nav():
    config = yaml.load((ROOT / "mkdocs.yml").read_text(encoding="utf-8"), Loader=_Loader)
    nav = [p for p in _nav_pages(config["nav"]) if not re.match(r"[a-z]+://", p)]
    pages = sorted(p.relative_to(DOCS).as_posix() for p in DOCS.rglob("*.md"))
    assert "toml.md" in pages and "api/index.md" in pages
    missing = [p for p in pages if p not in nav]
    assert not missing, f"docs pages not in the mkdocs.yml nav: {missing}"
    dangling = [p for p in nav if not (DOCS / p).is_file()]
    assert not dangling, f"mkdocs.yml nav entries without a page: {dangling}"


def test_toml_md_documents_the_default_base_yaw():
    text = (ROOT / "docs" / "toml.md").read_text()
    row = next(line for line in text.splitlines() if line.startswith("| `base_yaw_deg`"))
    assert "16.7" in row and "163.3" in row and "absolute" in row


def test_toml_md_links_its_objectives_section_and_strict_builds_check_anchors():
    text = (ROOT / "docs" / "toml.md").read_text()
    assert "#objectives-namesobjectives" not in text and "(#objectives-nameobjectives)" in text
    cfg = (ROOT / "mkdocs.yml").read_text()
    assert re.search(r"^validation:\n(\s+\w+: \w+\n)*\s+anchors: warn$", cfg, re.M)
