"""A constraint or objective spec (a ``[[NAME.constraints]]`` / ``[[NAME.objectives]]`` table,
frozen) into the object it describes: ``build_constraint``, ``build_objective``. Units are
converted at this edge (``*_mm`` to metres, ``*_deg`` to radians), arms are 1-based, named
points come from the workspace, and geometry far from the suture site is refused as a unit
slip; errors name the key the user wrote, in the user's unit.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vfkit import fixedla as fla
from vfkit.constraints import CONSTRAINT_TYPES
from vfkit.errors import ConfigError, did_you_mean
from vfkit.objectives import OBJECTIVE_TYPES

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

    d = dict(spec)
    cls: Any = OBJECTIVE_TYPES[d.pop("type")]
    kwargs = _spec_kwargs(cls, d, workspace, where)
    takes_joints = "joints" in inspect.signature(cls.__init__).parameters
    if takes_joints and "joints" not in kwargs and workspace is not None:
        kwargs["joints"] = [r.n for r in workspace.robots]
    return _construct(cls, kwargs, spec, where)

