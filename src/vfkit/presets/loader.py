"""The presets from TOML: the package's own (``paper.toml``: ``PRESETS``, ``WHY_VFI``), a
user's --config file (``load_presets``, ``load_why_vfi``), the tables of a sweep spec
(``presets_from_tables``) and a recorded preset (``preset_from_dict``). Every table and key
is checked; an error names the file, the table, the field and what is allowed (docs/toml.md).
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import fields
from pathlib import Path
from typing import Any

from vfkit.constraints import CONSTRAINT_TYPES
from vfkit.constraints.mesh.loading import mesh_file_from
from vfkit.errors import ConfigError, did_you_mean
from vfkit.fileio import read_toml
from vfkit.objectives import OBJECTIVE_TYPES
from vfkit.plugins import import_plugins, load_entry_points
from vfkit.presets.preset import Preset, WhyVFIPreset
from vfkit.presets.specs import build_constraint, build_objective

#: top-level tables of a config file that are not presets
NON_PRESET_TABLES = ("workspace", "why_vfi", "ros2")


#: where the paper's presets live (loaded as a user's TOML file is, ``load_presets``)
PAPER_PRESETS_TOML = "presets/paper.toml"


def _builtin() -> tuple[dict[str, Preset], WhyVFIPreset]:
    from importlib.resources import files

    res = files("vfkit").joinpath(PAPER_PRESETS_TOML)
    where = f"vfkit/{PAPER_PRESETS_TOML}"
    data = tomllib.loads(res.read_text(encoding="utf-8"))
    why = data.pop("why_vfi", {})
    presets = _apply_tables(where, data, {}, default_base=None)
    known = {f.name for f in fields(WhyVFIPreset)}
    for k in why:
        if k not in known:
            raise ConfigError(f"{where}: [why_vfi].{k}", why[k], f"a known key{did_you_mean(k, known)}")
    return presets, WhyVFIPreset(**why)




def get_preset(name: str) -> Preset:
    """A built-in preset (A1, A2, A3, B1, B2) by name; ``resolve_preset`` also looks in a
    --config file."""
    if name not in PRESETS:
        raise ConfigError("preset", name, f"one of {sorted(PRESETS)}")
    return PRESETS[name]


def load_presets(path: str | Path, *, import_plugins: bool = True) -> dict[str, Preset]:
    """Presets with the overrides of a TOML file: one table per preset name, e.g.

    [A3]
    r_max_mm = 25.0

    A table with a new name needs ``base = "A3"`` (the preset it starts from).
    With ``import_plugins=False`` (a command that only lists, ``vfkit presets --config``)
    the modules ``plugins = [...]`` names are not imported (importing runs them: docs/toml.md),
    and a constraint of a type only they would register is kept unchecked.
    """
    p = Path(path)
    data = read_toml(p, 'a readable file')
    return _apply_tables(str(p), data, PRESETS, run_plugins=import_plugins)


def _apply_tables(
    where: str, data: dict[str, Any], presets: dict[str, Preset], *, default_base: str | None = "",
    table_prefix: str = "", run_plugins: bool = True,
) -> dict[str, Preset]:
    """``presets`` with the tables of a parsed TOML file applied in order: a table of a
    known name overrides it, a new name needs ``base``; with ``default_base=None`` (the
    package's own file) a table without ``base`` starts from the ``Preset`` defaults."""
    out = dict(presets)
    known = {f.name for f in fields(Preset)} - {"name"}
    unchecked = "plugins" in data and not table_prefix and not run_plugins
    if "plugins" in data and not table_prefix and run_plugins:  # modules that register types

        import_plugins(data["plugins"], base=Path(where).parent, where=where)
    for name, table in data.items():
        if name == "plugins" and not table_prefix:
            continue
        if name in NON_PRESET_TABLES and not table_prefix:
            continue  # [workspace] is read by vfkit.workspace.resolve_workspace
        if not isinstance(table, dict):
            raise ConfigError(f"{where}: [{table_prefix}{name}]", table, "a table [NAME] of preset overrides")
        table = dict(table)
        base_name = table.pop("base", name if default_base is not None else None)
        if base_name is not None and (not isinstance(base_name, str) or base_name not in out):
            raise ConfigError(f"{where}: [{table_prefix}{name}].base", base_name, f"one of {sorted(out)}")
        specs = table.pop("constraints", None)
        ospecs = table.pop("objectives", None)
        for k in table:
            if k not in known:
                hint = did_you_mean(k, known)
                raise ConfigError(
                    f"{where}: [{table_prefix}{name}].{k}", table[k], f"a known key{hint}: {sorted(known)}"
                )
        base = out[base_name] if base_name is not None else None
        if specs is not None:
            prior = base.constraints if base is not None else ()
            table["constraints"] = prior + _constraint_specs(Path(where), name, specs, unchecked=unchecked)
        if ospecs is not None:  # a preset's objective is replaced whole, not appended to
            table["objectives"] = _constraint_specs(Path(where), name, ospecs, kind="objectives",
                                                    unchecked=unchecked)
        try:
            if base is None:
                out[name] = Preset(name=name, **{"description": "", **table})
            else:
                out[name] = dataclasses.replace(base, name=name, **table)
        except ConfigError as exc:
            field = f"{where}: [{table_prefix}{name}].{exc.field}"
            raise ConfigError(field, exc.value, exc.allowed) from None
        except TypeError as exc:
            raise ConfigError(f"{where}: [{table_prefix}{name}]", table, f"preset fields ({exc})") from None
    return out


def presets_from_tables(
    data: Any, *, where: str, base: dict[str, Preset] | None = None, table_prefix: str = ""
) -> dict[str, Preset]:
    """``base`` (default: the built-in presets) with preset tables of the same form as a
    --config file's applied (``{NAME: {base = ..., field = value, constraints = [...]}}``),
    e.g. a sweep spec's ``[presets.NAME]`` tables (``table_prefix="presets."``); errors name
    ``where``, the table and the field."""
    if not isinstance(data, dict):
        raise ConfigError(where, data, "tables [NAME] of preset overrides")
    return _apply_tables(where, data, PRESETS if base is None else base, table_prefix=table_prefix)


def preset_from_dict(d: Any, *, where: str = "preset") -> Preset:
    """The preset ``dataclasses.asdict`` recorded (a trial log's ``meta["preset"]``)."""
    if not isinstance(d, dict) or not isinstance(d.get("name"), str):
        raise ConfigError(where, d, "a recorded preset (a table with name and the Preset fields)")
    known = {f.name for f in fields(Preset)}
    kw = {k: v for k, v in d.items() if k in known}
    for key in ("constraints", "objectives"):
        if key in kw:
            kw[key] = tuple(
                tuple((str(k), _freeze(v)) for k, v in (spec.items() if isinstance(spec, dict) else spec))
                for spec in kw[key]
            )
    try:
        return Preset(**kw)
    except ConfigError as exc:
        raise ConfigError(f"{where}.{exc.field}", exc.value, exc.allowed) from None
    except TypeError as exc:
        raise ConfigError(where, d, f"the Preset fields ({exc})") from None


def load_why_vfi(path: str | Path) -> WhyVFIPreset:
    """The why-vfi plane with the ``[why_vfi]`` overrides of a TOML file (the package's
    values for the keys it does not give)."""
    p = Path(path)
    data = read_toml(p)
    table = data.get("why_vfi", {})
    if not isinstance(table, dict):
        raise ConfigError(f"{p}: why_vfi", table, "a table [why_vfi]")
    known = {f.name for f in fields(WhyVFIPreset)}
    for k in table:
        if k not in known:
            hint = did_you_mean(k, known)
            raise ConfigError(f"{p}: [why_vfi].{k}", table[k], f"a known key{hint}: {sorted(known)}")
    try:
        return dataclasses.replace(WHY_VFI, **table)
    except ConfigError as exc:
        raise ConfigError(f"{p}: [{exc.field}]", exc.value, exc.allowed) from None


def resolve_preset(name: str, config_path: str | Path | None = None) -> Preset:
    """Preset ``name``, from the built-in ones or those a TOML ``config_path`` defines."""
    presets = load_presets(config_path) if config_path else PRESETS
    if name not in presets:
        where = f"built in or defined in {config_path}" if config_path else "built in"
        raise ConfigError("preset", name, f"one of {sorted(presets)} ({where})")
    return presets[name]


def _freeze(v: Any) -> Any:
    return tuple(_freeze(x) for x in v) if isinstance(v, list) else v


def _constraint_specs(
    path: Path, preset: str, specs: Any, *, kind: str = "constraints", unchecked: bool = False
) -> tuple[tuple[tuple[str, Any], ...], ...]:
    """``[[NAME.constraints]]`` (or ``[[NAME.objectives]]``) tables as frozen specs, each
    checked by building it (``unchecked``: a spec of a type not registered is kept as it is,
    the file's plugins not imported)."""
    types: dict[str, Any] = CONSTRAINT_TYPES if kind == "constraints" else OBJECTIVE_TYPES
    build = build_constraint if kind == "constraints" else build_objective
    what = "constraint" if kind == "constraints" else "objective"
    if not isinstance(specs, list) or not all(isinstance(s, dict) for s in specs):
        raise ConfigError(f"{path}: [{preset}].{kind}", specs, f"an array of tables [[NAME.{kind}]]")
    out = []
    for i, spec in enumerate(specs):
        where = f"{path}: [[{preset}.{kind}]] #{i + 1}"
        t = spec.get("type")
        if t not in types and kind == "constraints":
            load_entry_points()  # an installed package's types (entry points vfkit.constraints)
        if t not in types and unchecked and isinstance(t, str):
            out.append(tuple(sorted((k, _freeze(v)) for k, v in spec.items())))
            continue
        if t not in types:
            hint = did_you_mean(str(t), types)
            raise ConfigError(f"{where}.type", t, f"a registered {what} type{hint}: {sorted(types)}")
        if kind == "constraints" and t == "mesh":
            spec = mesh_file_from(path, spec)
        frozen = tuple(sorted((k, _freeze(v)) for k, v in spec.items()))
        build(frozen, None, where=where)  # refuse a bad spec now, naming the field
        out.append(frozen)
    return tuple(out)



#: the paper's presets A1, A2, A3, B1, B2 and the why-vfi plane, from the package's TOML file
PRESETS, WHY_VFI = _builtin()
