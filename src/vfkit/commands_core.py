"""Core sub-commands: `vfkit presets`."""

from __future__ import annotations

import argparse
import json
from dataclasses import fields
from typing import Any

from vfkit.errors import ConfigError
from vfkit.presets import PRESETS, UNITS, WHY_VFI, Preset, expand_preset, load_presets


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (tuple, list)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(float(v)) if isinstance(v, float) else str(v)


def expanded_toml(preset: Preset) -> str:
    """The preset as a TOML table of nothing but specs (``expand_preset``): every row and
    term listed, the switches off; loading it gives the same controller."""
    e = expand_preset(preset)
    name = preset.name
    lines = [f"# {name} as specs: the same controller as the preset (vfkit presets --expand {name})",
             f"[{name}]", f"description = {_toml_value(e.description)}"]
    if preset.constraints:
        # a file's [[constraints]] are appended to its base's: start from a built-in preset
        # with none of its own (every field is given below), not from this one
        # imported here, not at the top: `vfkit --help` and other commands start fast
        from vfkit.presets import PRESETS

        plain = next(n for n, p in PRESETS.items() if not p.constraints)
        lines.append(f"base = {_toml_value(plain)}  # every field is given: the base only starts the lists")
    for f in fields(e):
        if f.name in ("name", "description", "constraints", "objectives"):
            continue
        lines.append(f"{f.name} = {_toml_value(getattr(e, f.name))}")
    for kind in ("constraints", "objectives"):
        for spec in getattr(e, kind):
            lines.append(f"\n[[{name}.{kind}]]")
            d = dict(spec)
            lines.append(f"type = {_toml_value(d.pop('type'))}")
            lines.extend(f"{k} = {_toml_value(v)}" for k, v in d.items())
    return "\n".join(lines) + "\n"


def _label(key: str) -> str:
    """A preset field and its unit: ``eta [1/s]``; a key that says its unit in its name
    (``r_min_mm``, ``rcm_speed_max_mm_s``, ``force_limit_n``) as it is."""
    unit = UNITS.get(key)
    suffix = {"mm": "_mm", "mm/s": "_mm_s", "N": "_n"}.get(unit or "")
    return key if unit is None or (suffix and key.endswith(suffix)) else f"{key} [{unit}]"


def _presets(args: argparse.Namespace) -> int:
    # listing only: the file's plugins are not imported (that would run them, docs/toml.md)
    presets = load_presets(args.config, import_plugins=False) if args.config else PRESETS
    if args.expand:
        if args.expand not in presets:
            raise ConfigError("--expand", args.expand, f"one of {sorted(presets)}")
        print(expanded_toml(presets[args.expand]), end="")
        return 0
    names = list(presets)
    keys = [
        f.name for f in fields(next(iter(presets.values())))
        if f.name not in ("name", "description", "constraints", "objectives")
    ]
    labels = {k: _label(k) for k in keys}
    width = max(len(v) for v in labels.values()) + 1
    cells = {(n, k): (("yes" if v else "no") if isinstance(v, bool) else str(v))
             for n in names for k in keys for v in [getattr(presets[n], k)]}
    # a column as wide as its name or its widest value and two spaces (A3_ANATOMY keeps a gap)
    cols = [max(10, len(n) + 2, *(len(cells[n, k]) + 2 for k in keys)) for n in names]
    print(" " * width + "".join(f"{n:>{c}}" for n, c in zip(names, cols)))
    for k in keys:
        print(f"{labels[k]:<{width}}" + "".join(f"{cells[n, k]:>{c}}" for n, c in zip(names, cols)))
    print()
    for n in names:
        print(f"{n}: {presets[n].description}")
        for spec in presets[n].constraints:
            print("    + " + ", ".join(f"{k} = {v}" for k, v in spec))
    print("\nwhy-vfi (moving plane):")
    for f in fields(WHY_VFI):
        print(f"  {f.name} = {getattr(WHY_VFI, f.name)}")
    print()
    print(describe_workspace(args.workspace, args.config))
    return 0


def describe_workspace(workspace_path: str | None = None, config_path: str | None = None) -> str:
    """The workspace the presets run in, as the ``[workspace]`` keys would place it (mm, deg):
    the suture site and, per arm, its base position, its base yaw (absolute, about world z)
    and its start tooltip, shaft direction and entry point."""
    import math

    import numpy as np

    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.workspace import named_workspace

    ws = named_workspace(workspace_path, config_path)
    source = workspace_path or (config_path if ws is not None else None)
    if ws is None:
        from vfkit.workspace import build_workspace

        ws = build_workspace()

    def mm(v: Any) -> str:
        return "[" + ", ".join(f"{round(x * 1e3, 1) + 0.0:.1f}" for x in np.asarray(v, dtype=float)) + "]"

    origin = f"the [workspace] of {source}" if source else "the paper's infant-thorax set-up"
    lines = [
        f"workspace ({origin}; docs/toml.md, the workspace table):",
        f"  suture_site_mm = {mm(ws.suture_site)}",
    ]
    for i, r in enumerate(ws.robots):
        w, _, _, z = (float(x) for x in r.base_rotation)
        yaw = math.degrees(2.0 * math.atan2(z, w))
        yaw = (yaw + 180.0) % 360.0 - 180.0
        st = r.state(ws.q0[sum(x.n for x in ws.robots[:i]) :][: r.n])
        lines.append(
            f"  {r.name}: base_position_mm = {mm(r.base_position)}, base_yaw_deg = {yaw:.1f} "
            "(absolute, about world z; by default facing the entry point)\n"
            f"      tip_mm = {mm(st.t)}, direction = [{', '.join(f'{x:.3f}' for x in st.l)}], "
            f"entry_point_mm = {mm(ws.entry_points[i])}"
        )
    return "\n".join(lines)


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("presets", help="list the fixture presets and their parameters (with units)")
    p.add_argument(
        "--config", default=None, metavar="FILE",
        help="a TOML file of preset overrides and new presets (docs/toml.md); "
        "default: none, the built-in ones",
    )
    p.add_argument(
        "--expand", default=None, metavar="NAME",
        help="print preset NAME as TOML with every constraint and objective term as a spec "
        "(the switches off; loading it gives the same controller); default: list all presets",
    )
    p.add_argument(
        "--workspace", default=None, metavar="FILE",
        help="a TOML file whose [workspace] table places the arms, for the workspace printed "
        "after the presets (docs/toml.md); default: the [workspace] of --config, else the paper's "
        "infant-thorax set-up",
    )
    p.set_defaults(func=_presets)
