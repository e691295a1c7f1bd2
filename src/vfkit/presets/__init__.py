"""Fixture presets A1, A2, A3, B1, B2 and the Why-VFI plane, as data.

Parameters are the paper's Table I (docs/paper.md); geometry is given in mm at
this edge (``*_mm`` fields) and converted to SI when a controller is built. A preset can be
overridden from a TOML file; every value is checked, and a bad one is refused with an
error naming the field, the value and what is allowed.

Objective (docs/controller.md), with beta entering as in Eq. (1):

    A1, A2, B1 (no TGC):  beta F_1 + (1 - beta) F_2
    A3, B2 (TGC):         gamma (beta F_1 + (1 - beta) F_2) + (1 - gamma)(G_1 + G_2) + damping

where F_i = alpha f_t,i + (1 - alpha) f_r,i. ``damping_reading`` says how the damping enters:

- "tracking" (default): f_Lambda inside F_i, so weighted with the tracking (gamma beta ...);
- "literal": the paper's Eq. (12) read literally, f_Lambda,1 + f_Lambda,2 at full weight
  (plus the copy inside F_i), which makes damping as strong as tracking when gamma = 0.01.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from vfkit import fixedla as fla
from vfkit.errors import ConfigError, did_you_mean
from vfkit.fileio import read_toml

DAMPING_READINGS = ("tracking", "literal")
#: top-level tables of a config file that are not presets
NON_PRESET_TABLES = ("workspace", "why_vfi", "ros2")


@dataclass(frozen=True)
class Preset:
    """One fixture preset: which fixtures are on, the paper's Table I parameters, vfkit's
    own choices and extra constraint specs. Geometry in mm at this edge (``*_mm``; the
    ``*_m`` properties give SI); every value is checked (``validate``) when it is built.
    Fields, units and allowed values: docs/toml.md."""

    name: str
    description: str
    entry_spheres: bool = True
    shaft_shaft: bool = False
    lvf: bool = False
    tgc: bool = False
    # control parameters (paper Table I)
    alpha: float = 0.999
    beta: float = 0.6
    gamma: float = 0.01
    eta: float = 150.0
    eta_d: float = 30.0
    eta_rcm: float = 30.0
    eta_guide: float = 1.0
    damping: float = 0.02
    eta_f: float = 50.0
    eta_v: float = 0.5
    motion_scaling: float = 0.5
    # fixture geometry (mm, paper Table I)
    r_min_mm: float = 3.5
    r_max_mm: float = 20.0
    r_guide_mm: float = 10.0
    d_safe_rcm_mm: float = 2.5
    d_pi_min_mm: float = -8.0
    d_pi_max_mm: float = 10.0
    # vfkit's own choices
    margin_mm: float = 0.01
    joint_limit_gain: float = 10.0
    q_dot_max: float = 1.5
    rcm_speed_max_mm_s: float = 100.0
    force_limit_n: float = 3.3
    damping_reading: str = "tracking"
    #: extra constraints as specs (TOML ``[[NAME.constraints]]`` tables): each a tuple of
    #: (key, value) pairs with ``type`` (a registered constraint type) and its parameters
    constraints: tuple[tuple[tuple[str, Any], ...], ...] = ()
    #: the objective as specs (TOML ``[[NAME.objectives]]``: ``type`` a registered objective
    #: type); empty: the paper's objective from the switches and Table I values above
    objectives: tuple[tuple[tuple[str, Any], ...], ...] = ()

    def __post_init__(self) -> None:
        validate(self)

    # SI views -------------------------------------------------------------------------
    @property
    def r_min_m(self) -> float:
        return self.r_min_mm * 1e-3

    @property
    def r_max_m(self) -> float:
        return self.r_max_mm * 1e-3

    @property
    def r_guide_m(self) -> float:
        return self.r_guide_mm * 1e-3

    @property
    def d_safe_rcm_m(self) -> float:
        return self.d_safe_rcm_mm * 1e-3

    @property
    def d_pi_min_m(self) -> float:
        return self.d_pi_min_mm * 1e-3

    @property
    def d_pi_max_m(self) -> float:
        return self.d_pi_max_mm * 1e-3

    @property
    def margin_m(self) -> float:
        return self.margin_mm * 1e-3

    # what the preset has, whether by a switch or as specs (the master-side guidance force,
    # the overlays and the sweep report ask these) -----------------------------------------
    def _has(self, kind: str, type_name: str) -> bool:
        return any(dict(s).get("type") == type_name for s in getattr(self, kind))

    @property
    def has_guidance(self) -> bool:
        """A trajectory guidance cylinder: ``tgc``, or a ``guidance_cylinder`` objective spec."""
        return self.tgc or self._has("objectives", "guidance_cylinder")

    @property
    def has_lvf(self) -> bool:
        """The LVF cylinder: ``lvf``, or an ``lvf_cylinder`` constraint spec."""
        return self.lvf or self._has("constraints", "lvf_cylinder")

    @property
    def has_shaft_avoidance(self) -> bool:
        """Shaft-shaft avoidance: ``shaft_shaft`` or ``lvf``, or a ``shaft_shaft`` spec."""
        return self.shaft_shaft or self.lvf or self._has("constraints", "shaft_shaft")

    def replace(self, **changes: Any) -> Preset:
        return dataclasses.replace(self, **changes)


_UNIT_INTERVAL = ("alpha", "beta", "gamma")
_NONNEG_GAINS = ("eta", "eta_d", "eta_rcm", "eta_guide", "damping", "eta_f", "eta_v")
_POSITIVE = ("motion_scaling", "joint_limit_gain", "q_dot_max", "force_limit_n", "rcm_speed_max_mm_s")
_POS_LENGTHS = ("r_min_mm", "r_max_mm", "r_guide_mm", "d_safe_rcm_mm")

UNITS = {
    "r_min_mm": "mm", "r_max_mm": "mm", "r_guide_mm": "mm", "d_safe_rcm_mm": "mm",
    "d_pi_min_mm": "mm", "d_pi_max_mm": "mm", "margin_mm": "mm", "eta": "1/s", "eta_d": "1/s",
    "eta_rcm": "1/s", "eta_guide": "1/s", "eta_f": "N/m", "eta_v": "N s/m",
    "joint_limit_gain": "1/s", "q_dot_max": "rad/s", "force_limit_n": "N",
    "motion_scaling": "slave/master", "rcm_speed_max_mm_s": "mm/s",
}


def validate(p: Preset) -> None:
    """Refuse a preset with a bad value: ``ConfigError`` naming the field, the value and
    what is allowed (types, ranges, and the relations r_min < r_guide < r_max, d_pi_min <
    d_pi_max)."""
    for f in fields(p):
        v = getattr(p, f.name)
        if f.type in ("float", float):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(f.name, v, "a number")
            if not np.isfinite(v):
                raise ConfigError(f.name, v, "a finite number")
        elif f.type in ("bool", bool) and not isinstance(v, bool):
            raise ConfigError(f.name, v, "true or false")
        elif f.type in ("str", str) and not isinstance(v, str):
            raise ConfigError(f.name, v, "a string")
    for k in _UNIT_INTERVAL:
        v = getattr(p, k)
        if not 0.0 <= v <= 1.0:
            raise ConfigError(k, v, "a weight in [0, 1]")
    for k in _NONNEG_GAINS:
        if getattr(p, k) < 0:
            raise ConfigError(k, getattr(p, k), "a gain >= 0")
    for k in _POSITIVE:
        if getattr(p, k) <= 0:
            raise ConfigError(k, getattr(p, k), "a value > 0")
    for k in _POS_LENGTHS:
        if getattr(p, k) <= 0:
            raise ConfigError(k, getattr(p, k), "a length > 0 mm")
    if p.margin_mm < 0 or p.margin_mm > 0.5:
        raise ConfigError("margin_mm", p.margin_mm, "0 <= margin_mm <= 0.5")
    if p.r_guide_mm >= p.r_max_mm:
        raise ConfigError("r_guide_mm", p.r_guide_mm, f"less than r_max_mm ({p.r_max_mm})")
    if p.r_guide_mm <= p.r_min_mm:
        raise ConfigError("r_guide_mm", p.r_guide_mm, f"greater than r_min_mm ({p.r_min_mm})")
    if p.d_pi_min_mm >= p.d_pi_max_mm:
        raise ConfigError("d_pi_min_mm", p.d_pi_min_mm, f"less than d_pi_max_mm ({p.d_pi_max_mm})")
    if p.damping_reading not in DAMPING_READINGS:
        raise ConfigError("damping_reading", p.damping_reading, f"one of {DAMPING_READINGS}")
    if p.joint_limit_gain * 1e-3 > 1.0:
        raise ConfigError("joint_limit_gain", p.joint_limit_gain, "at most 1000 1/s (1/dt at 1 ms)")


@dataclass(frozen=True)
class WhyVFIPreset:
    """The moving-plane comparison (paper Section III, docs/paper.md)."""

    eta: float = 150.0
    eta_d: float = 30.0
    alpha: float = 0.999
    damping: float = 0.02
    d_amplitude_mm: float = 10.0
    d_frequency_hz: float = 0.1
    start_distance_mm: float = 30.0
    circle_radius_mm: float = 10.0
    circle_period_s: float = 8.0
    duration_s: float = 30.0
    q_dot_max: float = 4.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
                raise ConfigError(f"why_vfi.{f.name}", v, "a finite number")
            if f.name != "start_distance_mm" and v <= 0:
                raise ConfigError(f"why_vfi.{f.name}", v, "a value > 0")
        if self.alpha > 1.0:
            raise ConfigError("why_vfi.alpha", self.alpha, "a weight in (0, 1]")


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
        from vfkit.plugins import import_plugins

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
    from vfkit.constraints import CONSTRAINT_TYPES
    from vfkit.constraints.mesh.loading import mesh_file_from
    from vfkit.objectives import OBJECTIVE_TYPES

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
            from vfkit.plugins import load_entry_points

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


_NAMED_POINTS = ("entry1", "entry2", "suture_site")
_ARM_NAMES = {1: 0, 2: 1, "R1": 0, "R2": 1}


def _spec_kwargs(cls: Any, d: dict[str, Any], workspace: Any, where: str) -> dict[str, Any]:
    """Constructor arguments of ``cls`` from a spec's keys (see ``build_constraint``)."""
    import inspect

    params = inspect.signature(cls.__init__).parameters
    kwargs: dict[str, Any] = {}
    given: dict[str, str] = {}  # constructor key -> the key the user wrote
    for k, v in d.items():
        key, val = k, v
        if k.endswith(("_mm", "_mm_s", "_deg")):
            # millimetres (per second) and degrees at this edge: KEY_mm -> KEY_m (or KEY for a
            # point/vector parameter without a unit in its name), KEY_mm_s -> KEY_m_s,
            # KEY_deg -> KEY_rad (or KEY)
            unit = "mm/s" if k.endswith("_mm_s") else "deg" if k.endswith("_deg") else "mm"
            a = np.asarray(v if isinstance(v, tuple) else [v], dtype=object)
            if not all(isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x) for x in a):
                raise ConfigError(f"{where}.{k}", v, f"a finite number or a list of them ({unit})")
            arr = np.asarray(v, dtype=float) if isinstance(v, tuple) else float(v)
            if unit == "deg":
                val, stem, key = np.deg2rad(arr), k[:-4], k[:-4] + "_rad"
            else:
                val = arr * 1e-3
                stem = k[:-5] if unit == "mm/s" else k[:-3]
                key = stem + ("_m_s" if unit == "mm/s" else "_m")
            if key not in params and stem in params:
                key = stem
        elif k in ("arm", "other_arm"):
            # 1-based in TOML (1 = R1, 2 = R2) or the arm's name; 0-based for the constructor
            if isinstance(v, bool) or v not in _ARM_NAMES:
                raise ConfigError(f"{where}.{k}", v, '1 or "R1" (R1), 2 or "R2" (R2)')
            val = _ARM_NAMES[v]
        elif k == "arms":
            ok = isinstance(v, tuple) and bool(v)
            if not ok or any(isinstance(x, bool) or x not in _ARM_NAMES for x in v):
                raise ConfigError(f"{where}.arms", v, 'a list of arms: 1 or "R1", 2 or "R2"')
            val = [_ARM_NAMES[a] for a in v]
        elif isinstance(v, tuple):
            val = np.asarray(v, dtype=float)
        elif isinstance(v, str) and v in _NAMED_POINTS:
            if workspace is None:
                val = np.zeros(3)
            else:
                val = workspace.suture_site if v == "suture_site" else workspace.entry_points[int(v[-1]) - 1]
        if key not in params:
            allowed = sorted(n[:-2] + "_mm" if n.endswith("_m") else n for n in params if n != "self")
            hint = did_you_mean(k, allowed)
            raise ConfigError(f"{where}.{k}", v, f"a parameter of {cls.__name__}{hint}: {allowed}")
        kwargs[key] = val
        given[key] = k
    _refuse_far_geometry(kwargs, given, d, workspace, where)
    return kwargs


#: geometry further than this from the suture site (m) is taken for a unit slip and refused
FAR_FROM_SUTURE_SITE_M = 1.0
#: constructor parameters that are workspace points (m)
_POINT_PARAMS = ("point", "center")


def _refuse_far_geometry(
    kwargs: dict[str, Any], given: dict[str, str], d: dict[str, Any], workspace: Any, where: str
) -> None:
    """Refuse a point, plane or length more than ``FAR_FROM_SUTURE_SITE_M`` from the suture
    site (``workspace``'s, else the origin): in a thorax that is a unit slip (millimetres
    written where metres are read: ``point = [7.87, 5.07, 13.88]`` is 16 m away). The error
    names the key, its value, how far it is and the key in millimetres to use instead."""
    site = np.zeros(3) if workspace is None else np.asarray(workspace.suture_site, dtype=float)
    limit = FAR_FROM_SUTURE_SITE_M
    for key, k in given.items():
        v, user = kwargs[key], d[k]
        if isinstance(user, str) or key.endswith("_m_s"):
            continue  # a named workspace point; a speed
        arr = np.asarray(v, dtype=float) if isinstance(v, (int, float, np.ndarray)) else None
        if arr is None:
            continue
        if key in _POINT_PARAMS and arr.shape == (3,):
            far = float(fla.norm(arr - site))
            what = f"a point within {limit:g} m of the suture site; this one is {far:.3g} m from it"
        elif key == "offset_m" and arr.ndim == 0 and "normal" in kwargs:
            n = np.asarray(kwargs["normal"], dtype=float)
            nn = float(fla.norm(n))
            if nn < 1e-9:
                continue
            far = abs(float(arr) - float(fla.dot(site, n)) / nn)
            what = f"a plane within {limit:g} m of the suture site; this one passes {far:.3g} m from it"
        elif key.endswith("_m") and arr.ndim == 0:
            far = abs(float(arr))
            what = f"a length of at most {limit:g} m; this one is {far:.3g} m"
        else:
            continue
        if far <= limit:
            continue
        user = list(user) if isinstance(user, tuple) else user
        if k.endswith("_mm"):
            hint = f" ({k} is in millimetres: {user!r} mm is {far:.3g} m)"
        else:
            stem = k[:-2] if k.endswith("_m") else k
            hint = f": did you mean millimetres? use {stem}_mm = {user!r} (mm), or give it in metres"
        raise ConfigError(f"{where}.{k}", user, f"{what}, outside any workspace{hint}")


#: a constructor's parameter that holds the boundary under another name (VFIConstraint's)
_BOUND_ALIASES = ("radius_m", "r_max_m", "r_min_m", "offset_m")


def _user_field(param: str, d: dict[str, Any]) -> tuple[str, str] | None:
    """(the key the user wrote, its unit "mm", "mm/s" or "deg") for constructor parameter
    ``param`` of a spec ``d`` whose key had a unit converted at this edge, else None."""
    candidates = [param] if param != "bound_m" else list(_BOUND_ALIASES)
    for p in candidates:
        if p.endswith("_m_s"):
            keys = [(p[:-4] + "_mm_s", "mm/s")]
        elif p.endswith("_m"):
            keys = [(p[:-2] + "_mm", "mm")]
        elif p.endswith("_rad"):
            keys = [(p[:-4] + "_deg", "deg")]
        else:
            keys = [(p + "_mm", "mm"), (p + "_mm_s", "mm/s"), (p + "_deg", "deg")]
        for key, unit in keys:
            if key in d:
                return key, unit
    return None


def _in_user_unit(value: Any, unit: str) -> Any:
    """A value in SI (m, m/s, rad) back in the user's ``unit`` (mm, mm/s, deg)."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return value
    a = np.rad2deg(a) if unit == "deg" else a * 1e3
    out = np.round(a, 9)
    return out.tolist() if out.ndim else float(out)


def _allowed_in_user_unit(allowed: str, unit: str) -> str:
    """``allowed`` with its numbers in m, m/s or rad restated in mm, mm/s or deg."""
    import re

    si = {"mm": "m", "mm/s": "m/s", "deg": "rad"}[unit]

    def sub(m: re.Match[str]) -> str:
        x = float(m.group(1))
        return f"{_in_user_unit(x, unit):g} {unit}"

    return re.sub(r"(-?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?) " + re.escape(si) + r"(?![\w/])", sub, allowed)


def _construct(cls: Any, kwargs: dict[str, Any], spec: Any, where: str) -> Any:
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        # name the key the user wrote, in the user's unit (radius_mm = -2.0, not radius_m = -0.002)
        user = _user_field(exc.field.rsplit(".", 1)[-1], dict(spec))
        if user is not None:
            key, unit = user
            raise ConfigError(
                f"{where}.{key}", _in_user_unit(exc.value, unit), _allowed_in_user_unit(exc.allowed, unit)
            ) from None
        raise ConfigError(f"{where}.{exc.field}", exc.value, exc.allowed) from None
    except TypeError as exc:
        raise ConfigError(where, dict(spec), f"the parameters of {cls.__name__} ({exc})") from None


def build_constraint(spec: tuple[tuple[str, Any], ...], workspace: Any, *, where: str = "constraint") -> Any:
    """A constraint from its spec: ``type`` names a registered type; ``arm`` / ``other_arm``
    are 1-based (R1, R2); a ``*_mm`` value is given to the constructor as ``*_m`` in metres
    (``*_mm_s`` as ``*_m_s``, ``*_deg`` as ``*_rad``); lists become arrays. A point named
    ``center = "entry1"`` / ``"entry2"`` / ``"suture_site"`` is taken from the workspace.
    Errors name the spec, the field and what is allowed."""
    import inspect

    from vfkit.constraints import CONSTRAINT_TYPES

    d = dict(spec)
    cls = CONSTRAINT_TYPES[d.pop("type")]
    kwargs = _spec_kwargs(cls, d, workspace, where)
    if workspace is not None and "workspace" in inspect.signature(cls.__init__).parameters:
        kwargs["workspace"] = workspace  # a type that reads it (the thorax of type "mesh")
    return _construct(cls, kwargs, spec, where)


def build_objective(spec: tuple[tuple[str, Any], ...], workspace: Any, *, where: str = "objective") -> Any:
    """An objective term from its spec (``[[NAME.objectives]]``, docs/toml.md): ``type`` names
    a registered objective type (``vfkit.objectives.OBJECTIVE_TYPES``); keys convert as in
    ``build_constraint``; ``arms = [1, 2]`` lists arms. A term with per-arm joint columns
    (``damping``) gets the workspace's joint counts."""
    import inspect

    from vfkit.objectives import OBJECTIVE_TYPES

    d = dict(spec)
    cls: Any = OBJECTIVE_TYPES[d.pop("type")]
    kwargs = _spec_kwargs(cls, d, workspace, where)
    takes_joints = "joints" in inspect.signature(cls.__init__).parameters
    if takes_joints and "joints" not in kwargs and workspace is not None:
        kwargs["joints"] = [r.n for r in workspace.robots]
    return _construct(cls, kwargs, spec, where)


def _spec(**kv: Any) -> tuple[tuple[str, Any], ...]:
    return tuple(sorted(kv.items()))


def named_specs(preset: Preset) -> tuple[tuple[Any, ...], tuple[Any, ...]]:
    """The constraint and objective specs the preset's named fixtures stand for (its
    ``entry_spheres``, ``shaft_shaft``, ``lvf`` and ``tgc`` switches and Table I values),
    in the controller's row order, then its own ``constraints``; the objective specs unless
    the preset gives its own ``objectives``. ``make_controller`` builds the controller from
    exactly these (``vfkit presets --expand NAME`` prints them as TOML)."""
    p = preset
    m = p.margin_mm
    cons: list[Any] = []
    if p.entry_spheres:
        for arm, port in ((1, "entry1"), (2, "entry2")):
            cons.append(_spec(type="entry_sphere", arm=arm, center=port, radius_mm=p.d_safe_rcm_mm,
                              eta=p.eta_rcm, margin_mm=m))
        for arm, port in ((1, "entry1"), (2, "entry2")):
            cons.append(
                _spec(type="entry_point_speed", arm=arm, center=port, speed_max_mm_s=p.rcm_speed_max_mm_s)
            )
    if p.shaft_shaft or p.lvf:
        cons.append(_spec(type="shaft_shaft", r_min_mm=p.r_min_mm, eta=p.eta_d, margin_mm=m))
    if p.lvf:
        cons.append(_spec(type="lvf_cylinder", r_max_mm=p.r_max_mm, eta=p.eta_d, margin_mm=m))
        cons.append(_spec(type="lvf_plane", side="min", offset_mm=p.d_pi_min_mm, eta=p.eta_d, margin_mm=m))
        cons.append(_spec(type="lvf_plane", side="max", offset_mm=p.d_pi_max_mm, eta=p.eta_d, margin_mm=m))
    cons.extend(p.constraints)
    if p.objectives:
        return tuple(cons), p.objectives
    g = p.gamma if p.tgc else 1.0
    w1, w2 = g * p.beta, g * (1.0 - p.beta)
    extra = 1.0 if (p.tgc and p.damping_reading == "literal") else 0.0
    objs = [
        _spec(type="pose_tracking", arm=1, weight=w1, alpha=p.alpha, eta=p.eta),
        _spec(type="pose_tracking", arm=2, weight=w2, alpha=p.alpha, eta=p.eta),
        _spec(type="damping", arms=(1,), weight=w1 + extra, lam=p.damping),
        _spec(type="damping", arms=(2,), weight=w2 + extra, lam=p.damping),
    ]
    if p.tgc:
        objs.append(
            _spec(type="guidance_cylinder", weight=1.0 - g, r_guide_mm=p.r_guide_mm, eta_guide=p.eta_guide)
        )
    return tuple(cons), tuple(objs)


def expand_preset(preset: Preset) -> Preset:
    """The same preset as nothing but specs: its switches off, every row and term listed in
    ``constraints`` and ``objectives`` (the controller it makes is the same)."""
    cons, objs = named_specs(preset)
    return dataclasses.replace(
        preset, entry_spheres=False, shaft_shaft=False, lvf=False, tgc=False, constraints=cons,
        objectives=objs,
    )


def make_controller(
    preset: Preset, workspace: Any, *, backend: str | None = None, extra_constraints: Any = ()
) -> Any:
    """The two-arm controller of a preset in a workspace (``vfkit.workspace.Workspace``),
    with ``extra_constraints`` (a user's ``RowConstraint`` s, docs/extending.md) appended.

    ``backend``: "compiled" (the numba kernel) or "reference" (dqrobotics); by default the
    ``VFKIT_BACKEND`` environment variable, else "compiled" (see ``Controller``)."""
    import os

    from vfkit.constraints import JointLimits
    from vfkit.controller import Controller

    robots = workspace.robots
    cspecs, ospecs = named_specs(preset)
    ports = getattr(workspace, "ports", (True, True))
    if not all(ports):  # an arm without a port (a mechanical remote centre) has no entry rows
        entry = ("entry_sphere", "entry_point_speed")
        cspecs = tuple(
            sp for sp in cspecs if not (dict(sp).get("type") in entry and not ports[dict(sp)["arm"] - 1])
        )
    cons: list[Any] = [build_constraint(sp, workspace, where=f"{preset.name}.constraints") for sp in cspecs]
    objs: list[Any] = [build_objective(sp, workspace, where=f"{preset.name}.objectives") for sp in ospecs]
    cons.extend(extra_constraints)
    ctrl = Controller(
        robots=robots,
        constraints=cons,
        objectives=objs,
        joint_limits=JointLimits(robots, eta=preset.joint_limit_gain, q_dot_max=preset.q_dot_max),
        backend=backend or os.environ.get("VFKIT_BACKEND", "compiled"),
    )
    servos = getattr(workspace, "servos", None)
    if servos is not None and not all(m is None or m.is_ideal for m in servos):
        from vfkit.controller.servo import SERVO_PRESETS

        ctrl.set_servo(tuple(m or SERVO_PRESETS["ideal"] for m in servos))
    return ctrl


#: the paper's presets A1, A2, A3, B1, B2 and the why-vfi plane, from the package's TOML file
PRESETS, WHY_VFI = _builtin()
