"""Constraint types from outside vfkit, usable by name from a TOML file (``vfkit simulate
--config``, ``study``, ``sweep``...).

Two ways, both importing the module that registers the type (``register_constraint``):

* an installed package declares an entry point in the group ``vfkit.constraints``
  (``[project.entry-points."vfkit.constraints"] my_fixture = "my_package.fixtures"``, the
  ecosystem's plugin convention, found with ``importlib.metadata``); vfkit loads the group
  when a TOML file names a type it does not know;
* a TOML file names modules to import at its top level: ``plugins = ["my_fixture.py",
  "my_package.fixtures"]``, a ``.py`` file relative to the TOML file's folder or a module
  importable from ``sys.path`` (the TOML file's folder is searched first).

A plugin that fails to import is a ``ConfigError`` naming it and the import's error.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import importlib.util
import sys
from pathlib import Path
from typing import Any

from vfkit.errors import ConfigError

#: the entry-point group of constraint types
ENTRY_POINT_GROUP = "vfkit.constraints"
_LOADED: set[str] = set()


def load_entry_points() -> list[str]:
    """Import every module of the ``vfkit.constraints`` entry-point group not imported yet;
    returns the entry points' names."""
    eps = list(importlib.metadata.entry_points(group=ENTRY_POINT_GROUP))
    for ep in eps:
        if ep.value in _LOADED:
            continue
        try:
            ep.load()
        except Exception as exc:  # noqa: BLE001 - any import failure is the plugin's
            raise ConfigError(
                f"entry point {ENTRY_POINT_GROUP}:{ep.name}", ep.value,
                f"an importable module ({type(exc).__name__}: {exc})",
            ) from exc
        _LOADED.add(ep.value)
    return [ep.name for ep in eps]


def import_plugins(names: Any, *, base: Path | None, where: str) -> list[str]:
    """Import the modules a TOML file's ``plugins = [...]`` names (see the module
    docstring); returns the imported modules' names."""
    if not isinstance(names, list) or not all(isinstance(n, str) and n for n in names):
        raise ConfigError(f"{where}: plugins", names, "a list of module names or .py files")
    out = []
    for name in names:
        try:
            out.append(_import_one(name, base))
        except ConfigError:
            raise
        except Exception as exc:  # noqa: BLE001 - any import failure is the plugin's
            raise ConfigError(
                f"{where}: plugins", name,
                f"an importable module or .py file ({type(exc).__name__}: {exc})",
            ) from exc
    return out


def _import_one(name: str, base: Path | None) -> str:
    if name.endswith(".py") or "/" in name:
        path = Path(name) if Path(name).is_absolute() or base is None else base / name
        path = path.resolve()
        if not path.is_file():
            raise FileNotFoundError(f"no file {path}")
        mod_name = f"vfkit_plugin_{path.stem}"
        loaded = sys.modules.get(mod_name)
        if loaded is not None and Path(getattr(loaded, "__file__", "")).resolve() == path:
            return mod_name
        spec = importlib.util.spec_from_file_location(mod_name, path)
        if spec is None or spec.loader is None:
            raise ImportError(f"cannot load {path}")
        mod = importlib.util.module_from_spec(spec)
        sys.modules[mod_name] = mod
        try:
            spec.loader.exec_module(mod)
        except BaseException:
            sys.modules.pop(mod_name, None)
            raise
        return mod_name
    if base is not None and str(base) not in sys.path:
        sys.path.insert(0, str(base))
    importlib.import_module(name)
    return name
