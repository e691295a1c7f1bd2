"""The sweep spec: a design over preset and workspace parameters, the conditions, an operator
population, and the seed of every trial (docs/sweep.md, "The spec").

A spec is a TOML file (or the same structure as a dict). ``load_spec`` checks every field
and refuses a bad one with a ``ConfigError`` naming the file, the table and the field, the
value and what is allowed (with a "did you mean" for an unknown name). ``build_plan`` then
builds every design point's presets and workspace, draws the operators and lists the trials.

Seeds (numpy ``SeedSequence``), so that the table depends on nothing but the spec:

* operator ``o``'s parameter ``f`` is drawn from ``SeedSequence([seed, OPERATOR_TAG, o,
  crc32(f)])``: adding operators or changing one parameter's distribution keeps the others;
* a random design's sample ``i``, parameter ``f``: ``SeedSequence([seed, DESIGN_TAG, i, crc32(f)])``;
* a trial: ``SeedSequence([seed, TRIAL_TAG, *point_words, o, crc32(condition), trial])``,
  where ``point_words`` are 128 bits of the SHA-256 of the design point's values (for a
  random design, with its sample index), so a point's trials are the same whichever other
  points the design has, and whatever engine, ``--jobs`` or order runs them. With
  ``common_random_numbers = true`` the point is left out: every design point sees the same
  operator noise, and differences between points are not blurred by it.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import inspect
import itertools
import json
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from vfkit.errors import ConfigError, did_you_mean
from vfkit.experiments.study import Task, williams_sequences
from vfkit.fileio import read_toml
from vfkit.presets import PRESETS, Preset, load_presets, presets_from_tables
from vfkit.sim import operators
from vfkit.sim.operators import OperatorProfile
from vfkit.sweep.dists import DISTRIBUTIONS, Dist, _is_num, parse_dist  # noqa: F401 - DISTRIBUTIONS handed on
from vfkit.workspace import workspace_from_table, workspace_to_dict

OPERATOR_TAG = 0x5E1EC7
DESIGN_TAG = 0xDE5196
TRIAL_TAG = 0x7121A1

TOP_KEYS = (
    "name",
    "seed",
    "conditions",
    "trials",
    "timeout_s",
    "operator_model",
    "presets",
    "common_random_numbers",
    "design",
    "operators",
    "workspace",
)
DESIGN_KEYS = ("kind", "samples", "parameters")
DESIGN_KINDS = ("grid", "random")
#: Preset fields a design may not change (identity and the constraint list)
_NOT_SWEPT = ("name", "description", "constraints")
PRESET_PARAMETERS = tuple(f.name for f in fields(Preset) if f.name not in _NOT_SWEPT)
_PRESET_TYPES = {f.name: str(f.type) for f in fields(Preset)}

# ---------------------------------------------------------------------------------------
# operators
# ---------------------------------------------------------------------------------------
def _operator_fields() -> dict[str, tuple[str, float]]:
    """Spec name -> (OperatorProfile field, factor to SI): ``*_m`` fields are given in mm."""
    out = {}
    for f in fields(OperatorProfile):
        if f.name in ("name", "model"):
            continue
        if f.name.endswith("_m") and not f.name.endswith("_per_m"):  # a length in m
            out[f.name[:-2] + "_mm"] = (f.name, 1e-3)
        else:
            out[f.name] = (f.name, 1.0)
    return out


OPERATOR_PARAMETERS = _operator_fields()

#: the default population: the ranges ``vfkit.sim.operators.naive_profiles`` draws from
#: (uniform ranges; the biases normal about 0); other fields keep the profile's default
DEFAULT_OPERATOR_DISTS: dict[str, Dist] = {
    "hand_stiffness_n_per_m": Dist("uniform", (("low", 250.0), ("high", 450.0))),
    "reaction_delay_s": Dist("uniform", (("low", 0.18), ("high", 0.25))),
    "tremor_freq_hz": Dist("uniform", (("low", 8.0), ("high", 12.0))),
    "tremor_rms_mm": Dist("uniform", (("low", 0.15), ("high", 0.35))),
    "drift_sigma_mm": Dist("uniform", (("low", 1.2), ("high", 2.0))),
    "drift_tau_s": Dist("uniform", (("low", 1.5), ("high", 3.0))),
    "radius_bias_mm": Dist("normal", (("mean", 0.0), ("sd", 0.8))),
    "axial_bias_mm": Dist("normal", (("mean", 0.0), ("sd", 1.5))),
    "depth_perception": Dist("uniform", (("low", 0.3), ("high", 0.5))),
    "loop_time_s": Dist("uniform", (("low", 11.0), ("high", 15.0))),
}


def operator_models() -> tuple[str, ...] | None:
    """The operator models this vfkit's ``OperatorProfile.model`` takes (None: no such field)."""
    names = {f.name: f for f in fields(OperatorProfile)}
    if "model" not in names:
        return None

    for attr in ("OPERATOR_MODELS", "MODELS"):
        v = getattr(operators, attr, None)
        if isinstance(v, (tuple, list, dict, set, frozenset)) and v:
            return tuple(v)
    return ("paced", "reactive")


# ---------------------------------------------------------------------------------------
# the spec
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Parameter:
    """A design parameter. ``name`` is its table column: a Preset field (``r_guide_mm``,
    applied to every condition's preset) or ``workspace.KEY[.KEY]`` (a key of the
    ``[workspace]`` table, docs/toml.md)."""

    name: str
    kind: str  # "preset" | "workspace"
    path: tuple[str, ...]
    values: tuple[Any, ...] | None = None  # grid
    dist: Dist | None = None  # random

    @property
    def numeric(self) -> bool:
        vals = (
            self.values
            if self.values is not None
            else (self.dist.arg("values") if self.dist and self.dist.kind == "choice" else None)
        )
        if vals is None:
            return True
        return all(_is_num(v) for v in vals)


@dataclass(frozen=True)
class SweepSpec:
    """A checked spec (``load_spec``). ``source`` names it in errors (the file, or "spec")."""

    name: str
    source: str
    base_dir: str
    seed: int
    conditions: tuple[str, ...]
    trials: int
    timeout_s: float | None
    operator_model: str | None
    common_random_numbers: bool
    kind: str
    samples: int
    parameters: tuple[Parameter, ...]
    n_operators: int
    operator_dists: tuple[tuple[str, Dist], ...]
    presets: Mapping[str, Preset] = field(repr=False)
    workspace_table: Mapping[str, Any] | None = None
    data: Mapping[str, Any] = field(default_factory=dict, repr=False)

    @property
    def n_points(self) -> int:
        if self.kind == "grid":
            return int(np.prod([len(p.values or ()) for p in self.parameters])) if self.parameters else 1
        return self.samples

    @property
    def n_trials(self) -> int:
        return self.n_points * self.n_operators * len(self.conditions) * self.trials

    def describe(self) -> dict[str, Any]:
        """The spec as plain data (for sweep.json and the report)."""
        return {
            "name": self.name,
            "source": self.source,
            "seed": self.seed,
            "conditions": list(self.conditions),
            "trials": self.trials,
            "timeout_s": self.timeout_s,
            "operator_model": self.operator_model,
            "common_random_numbers": self.common_random_numbers,
            "design": {
                "kind": self.kind,
                "points": self.n_points,
                "parameters": {
                    p.name: (
                        list(p.values) if p.values is not None else (p.dist.describe() if p.dist else None)
                    )
                    for p in self.parameters
                },
            },
            "operators": {"n": self.n_operators, **{k: d.describe() for k, d in self.operator_dists}},
            "total_trials": self.n_trials,
        }


def _where(src: str, table: str, key: str | None = None) -> str:
    return f"{src}: [{table}]" + (f".{key}" if key is not None else "")


def load_spec(spec: SweepSpec | Mapping[str, Any] | str | Path, *, source: str | None = None) -> SweepSpec:
    """A checked ``SweepSpec`` from a TOML file, a dict of the same structure or a spec.
    ``source`` names a dict in errors and the report (default "spec"; a file is named by
    its path)."""
    if isinstance(spec, SweepSpec):
        return spec
    if isinstance(spec, Mapping):
        return parse_spec(spec, source=source or "spec", base_dir=Path.cwd())
    p = Path(spec)
    data = read_toml(p, 'a readable sweep spec file')
    return parse_spec(data, source=str(p), base_dir=p.parent, default_name=p.stem)


def _int(v: Any, where: str, lo: int, what: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        raise ConfigError(where, v, what)
    return int(v)


def _presets(data: Mapping[str, Any], src: str, base_dir: Path) -> dict[str, Preset]:
    """Built-in presets, with ``presets = "FILE.toml"`` (vfkit.presets.load_presets) or
    inline ``[presets.NAME]`` tables of the same form (docs/toml.md)."""
    v = data.get("presets")
    if v is None:
        return dict(PRESETS)
    if isinstance(v, str):
        p = Path(v) if Path(v).is_absolute() else base_dir / v
        if not p.is_file():
            raise ConfigError(f"{src}: presets", v, f"a preset TOML file (looked for {p})")
        return load_presets(p)
    if not isinstance(v, Mapping):
        raise ConfigError(f"{src}: presets", v, "a preset TOML file name or [presets.NAME] tables")

    return presets_from_tables(dict(v), where=src, table_prefix="presets.")


def _coerce_preset_value(name: str, v: Any, where: str) -> Any:
    t = _PRESET_TYPES[name]
    if t in ("float", "<class 'float'>"):
        if not _is_num(v):
            raise ConfigError(where, v, f"finite numbers ({name} is a number)")
        return float(v)
    if t in ("bool", "<class 'bool'>"):
        if not isinstance(v, bool):
            raise ConfigError(where, v, f"true or false ({name} is a switch)")
        return v
    if not isinstance(v, str):
        raise ConfigError(where, v, f"strings ({name} is a string)")
    return v


def _flatten_params(tbl: Mapping[str, Any], src: str, kind: str) -> list[tuple[str, Any]]:
    """``[design.parameters]`` as (column name, leaf): a nested ``workspace`` table is walked
    down to its leaves (a list for a grid, a distribution table or a number for random)."""
    out: list[tuple[str, Any]] = []

    def leaf(v: Any) -> bool:
        if kind == "grid":
            return not isinstance(v, Mapping)
        return not isinstance(v, Mapping) or "dist" in v

    def walk(prefix: str, v: Any) -> None:
        if leaf(v):
            out.append((prefix, v))
            return
        if not v:
            raise ConfigError(_where(src, "design.parameters", prefix), v, "a non-empty table")
        for k, x in v.items():
            walk(f"{prefix}.{k}", x)

    for k, v in tbl.items():
        if k == "workspace" and isinstance(v, Mapping) and not (kind == "random" and "dist" in v):
            for kk, x in v.items():
                walk(f"workspace.{kk}", x)
        else:
            out.append((k, v))
    return out


def _canon(v: Any) -> Any:
    if isinstance(v, bool) or v is None or isinstance(v, str):
        return v
    if isinstance(v, (int, float)):
        return float(v)
    if isinstance(v, (list, tuple)):
        return [_canon(x) for x in v]
    if isinstance(v, Mapping):
        return {str(k): _canon(x) for k, x in v.items()}
    return str(v)


def parse_spec(
    data: Mapping[str, Any], *, source: str = "spec", base_dir: str | Path = ".", default_name: str = "sweep"
) -> SweepSpec:
    """Check the structure of a spec (every name and value; presets of every design point and
    condition are built, so a bad combination is refused before anything runs)."""
    src = source
    base_dir = Path(base_dir)
    _check_keys(data, src)
    name, seed, trials, timeout, crn = _scalars(data, src, default_name)
    presets = _presets(data, src, base_dir)
    conds = _conditions(data, src, presets)
    model = _operator_model(data, src)
    kind, samples, ptab = _design(data, src)
    ws_fn = _workspace_fn()
    params = [
        _parameter(pname, v, _where(src, "design.parameters", pname), kind, ws_fn)
        for pname, v in _flatten_params(ptab, src, kind)
    ]
    n_ops, dists = _operators(data, src)
    ws_table = _workspace_table(data, src, ws_fn)
    spec = SweepSpec(
        name=name,
        source=src,
        base_dir=str(base_dir),
        seed=seed,
        conditions=tuple(conds),
        trials=trials,
        timeout_s=float(timeout) if timeout is not None else None,
        operator_model=model,
        common_random_numbers=crn,
        kind=kind,
        samples=samples,
        parameters=tuple(params),
        n_operators=n_ops,
        operator_dists=tuple(sorted(dists.items())),
        presets=presets,
        workspace_table=copy.deepcopy(dict(ws_table)) if ws_table is not None else None,
        data=copy.deepcopy(dict(data)),
    )
    # every design point's presets now (cheap), so a bad value is refused before anything runs
    for i, values in enumerate(design_values(spec)):
        point_presets(spec, i, values)
    population(spec)  # the draws are checked too
    return spec




def _check_keys(data: Any, src: str) -> None:
    """A table whose every key is a spec key."""
    if not isinstance(data, Mapping):
        raise ConfigError(src, data, "a table of sweep settings")
    for k in data:
        if k not in TOP_KEYS:
            raise ConfigError(
                f"{src}: {k}", data[k], f"a sweep spec key{did_you_mean(k, TOP_KEYS)}: {list(TOP_KEYS)}"
            )


def _scalars(data: Mapping[str, Any], src: str, default_name: str) -> tuple[str, int, int, Any, bool]:
    """(name, seed, trials, timeout_s or None, common_random_numbers), each checked."""
    name = data.get("name", default_name)
    if not isinstance(name, str) or not name:
        raise ConfigError(f"{src}: name", name, "a non-empty string")
    seed = _int(data.get("seed", 0), f"{src}: seed", 0, "an integer >= 0")
    trials = _int(
        data.get("trials", 1),
        f"{src}: trials",
        1,
        "an integer >= 1 (trials per operator, condition and design point)",
    )
    timeout = data.get("timeout_s")
    if timeout is not None and (not _is_num(timeout) or timeout <= 0):
        raise ConfigError(
            f"{src}: timeout_s", timeout, "a simulated time limit > 0 s per trial (omit it for the default)"
        )
    crn = data.get("common_random_numbers", False)
    if not isinstance(crn, bool):
        raise ConfigError(f"{src}: common_random_numbers", crn, "true or false")
    return name, seed, trials, timeout, crn


def _conditions(data: Mapping[str, Any], src: str, presets: Mapping[str, Any]) -> list[str]:
    """The conditions: distinct names of built-in or spec-defined presets."""
    conds = data.get("conditions")
    if not isinstance(conds, list) or not conds or not all(isinstance(c, str) for c in conds):
        raise ConfigError(
            f"{src}: conditions",
            conds,
            f'a non-empty list of preset names, e.g. ["A2", "A3"]: {sorted(presets)}',
        )
    if len(set(conds)) != len(conds):
        raise ConfigError(f"{src}: conditions", conds, "each preset once")
    for c in conds:
        if c not in presets:
            raise ConfigError(
                f"{src}: conditions",
                c,
                f"a preset name{did_you_mean(c, presets)}: {sorted(presets)} (built in, or defined under "
                "presets)",
            )
    return conds


def _operator_model(data: Mapping[str, Any], src: str) -> Any:
    """The operator model's name (or None), one of this vfkit's models."""
    model = data.get("operator_model")
    models = operator_models()
    if model is not None:
        if models is None:
            raise ConfigError(
                f"{src}: operator_model",
                model,
                "nothing: this vfkit's OperatorProfile has no model field (omit operator_model)",
            )
        if model not in models:
            raise ConfigError(
                f"{src}: operator_model", model, f"one of {list(models)}{did_you_mean(str(model), models)}"
            )
    return model


def _design(data: Mapping[str, Any], src: str) -> tuple[str, int, Mapping[str, Any]]:
    """(kind, samples, the [design.parameters] table) of the [design] table."""
    design = data.get("design", {})
    if not isinstance(design, Mapping):
        raise ConfigError(f"{src}: design", design, "a table [design] with kind and [design.parameters]")
    for k in design:
        if k not in DESIGN_KEYS:
            raise ConfigError(
                _where(src, "design", k),
                design[k],
                f"a key of [design]{did_you_mean(k, DESIGN_KEYS)}: {list(DESIGN_KEYS)}",
            )
    kind = design.get("kind", "grid")
    if kind not in DESIGN_KINDS:
        raise ConfigError(
            _where(src, "design", "kind"),
            kind,
            f"one of {list(DESIGN_KINDS)}{did_you_mean(str(kind), DESIGN_KINDS)}",
        )
    samples = 0
    if kind == "random":
        samples = _int(
            design.get("samples"),
            _where(src, "design", "samples"),
            1,
            "an integer >= 1 (the design points a random design draws)",
        )
    elif "samples" in design:
        raise ConfigError(
            _where(src, "design", "samples"),
            design["samples"],
            'nothing for a grid (samples is for kind = "random")',
        )
    ptab = design.get("parameters", {})
    if not isinstance(ptab, Mapping):
        raise ConfigError(
            _where(src, "design", "parameters"),
            ptab,
            "a table NAME = [values] (grid) or NAME = {dist = ...} (random)",
        )
    return kind, samples, ptab


def _parameter(pname: str, v: Any, where: str, kind: str, ws_fn: Any) -> Parameter:
    """One design parameter: a preset field or workspace.KEY, with a grid's values or a random
    design's distribution."""
    if pname.startswith("workspace."):
        if ws_fn is None:
            raise ConfigError(
                where, v, "a preset parameter: this vfkit has no vfkit.workspace.workspace_from_table"
            )
        pk, path = "workspace", tuple(pname.split(".")[1:])
    elif pname in PRESET_PARAMETERS:
        pk, path = "preset", (pname,)
    else:
        known = list(PRESET_PARAMETERS) + ["workspace.KEY"]
        raise ConfigError(
            where, v, f"a Preset field or workspace.KEY{did_you_mean(pname, PRESET_PARAMETERS)}: {known}"
        )
    if kind == "grid":
        if not isinstance(v, list) or not v:
            raise ConfigError(where, v, "a non-empty list of values (a grid takes every combination)")
        vals = tuple(_coerce_preset_value(pname, x, where) if pk == "preset" else x for x in v)
        canon = [json.dumps(_canon(x), sort_keys=True) for x in vals]
        if len(set(canon)) != len(canon):
            raise ConfigError(where, list(v), "each value once")
        return Parameter(pname, pk, path, values=vals)
    else:
        numeric = pk == "workspace" or _PRESET_TYPES[pname] in ("float", "<class 'float'>")
        d = parse_dist(v, where, numeric=numeric)
        if not numeric and d.kind not in ("fixed", "choice"):
            raise ConfigError(f"{where}.dist", d.kind, f'"choice" or "fixed" ({pname} is not a number)')
        if d.kind == "choice" and pk == "preset":
            d = Dist(
                "choice",
                (("values", tuple(_coerce_preset_value(pname, x, where) for x in d.arg("values"))),),
            )
        return Parameter(pname, pk, path, dist=d)


def _operators(data: Mapping[str, Any], src: str) -> tuple[int, dict[str, Any]]:
    """(how many operators, each operator parameter's distribution) of [operators]."""
    ops = data.get("operators")
    if not isinstance(ops, Mapping):
        raise ConfigError(
            f"{src}: operators", ops, "a table [operators] with n (how many simulated operators)"
        )
    n_ops = _int(
        ops.get("n"), _where(src, "operators", "n"), 1, "an integer >= 1 (how many simulated operators)"
    )
    dists = dict(DEFAULT_OPERATOR_DISTS)
    for k, v in ops.items():
        if k == "n":
            continue
        if k not in OPERATOR_PARAMETERS:
            raise ConfigError(
                _where(src, "operators", k),
                v,
                f"an operator parameter{did_you_mean(k, OPERATOR_PARAMETERS)} (lengths in mm): "
                f"{sorted(OPERATOR_PARAMETERS)}",
            )
        dists[k] = parse_dist(v, _where(src, "operators", k))
    return n_ops, dists


def _workspace_table(data: Mapping[str, Any], src: str, ws_fn: Any) -> Any:
    """The spec's [workspace] table, or None."""
    ws_table = data.get("workspace")
    if ws_table is not None:
        if not isinstance(ws_table, Mapping):
            raise ConfigError(f"{src}: workspace", ws_table, "a [workspace] table (docs/toml.md)")
        if ws_fn is None:
            raise ConfigError(
                f"{src}: workspace",
                dict(ws_table),
                "nothing: this vfkit has no vfkit.workspace.workspace_from_table",
            )
    return ws_table


# ---------------------------------------------------------------------------------------
# design points, operators and the plan
# ---------------------------------------------------------------------------------------
def design_values(spec: SweepSpec) -> list[dict[str, Any]]:
    """The design points' parameter values, in design order (a grid: the cartesian product
    in the order the parameters are given, the last varying fastest)."""
    if spec.kind == "grid":
        names = [p.name for p in spec.parameters]
        return [
            dict(zip(names, combo)) for combo in itertools.product(*[p.values or () for p in spec.parameters])
        ]
    out = []
    for i in range(spec.samples):
        pt = {}
        for p in spec.parameters:
            assert p.dist is not None
            rng = np.random.default_rng(
                np.random.SeedSequence([spec.seed, DESIGN_TAG, i, zlib.crc32(p.name.encode())])
            )
            pt[p.name] = p.dist.sample(rng)
        out.append(pt)
    return out


def point_id(spec: SweepSpec, index: int, values: Mapping[str, Any]) -> str:
    """32 hex digits naming a design point by its values (and, in a random design, its index)."""
    key: dict[str, Any] = {k: _canon(v) for k, v in values.items()}
    if spec.kind == "random":
        key = {"#sample": index, **key}
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:32]


def point_presets(spec: SweepSpec, index: int, values: Mapping[str, Any]) -> dict[str, Preset]:
    changes = {k: v for k, v in values.items() if k in PRESET_PARAMETERS}
    out = {}
    for c in spec.conditions:
        try:
            out[c] = dataclasses.replace(spec.presets[c], **changes)
        except ConfigError as exc:
            raise ConfigError(
                f"{spec.source}: design point {index + 1} {_show(values)}, condition {c}: {exc.field}",
                exc.value,
                exc.allowed,
            ) from None
    return out


def _show(values: Mapping[str, Any]) -> str:
    return "(" + ", ".join(f"{k} = {v}" for k, v in values.items()) + ")"


def _workspace_fn() -> Any:
    """The workspace's table reader (what a design point's workspace is built with)."""
    return workspace_from_table


def point_workspace(spec: SweepSpec, index: int, values: Mapping[str, Any]) -> Any:
    """The workspace of a design point (None: the default infant thorax)."""
    ws_params = {k: v for k, v in values.items() if k.startswith("workspace.")}
    if spec.workspace_table is None and not ws_params:
        return None
    fn = _workspace_fn()
    table: dict[str, Any] = copy.deepcopy(dict(spec.workspace_table or {}))
    for k, v in ws_params.items():
        path = k.split(".")[1:]
        t = table
        for part in path[:-1]:
            nxt = t.setdefault(part, {})
            if not isinstance(nxt, dict):
                raise ConfigError(
                    _where(spec.source, "design.parameters", k),
                    v,
                    f"a key inside a table ({part} is not one)",
                )
            t = nxt
        t[path[-1]] = copy.deepcopy(v)
    where = (
        f"{spec.source}: design point {index + 1} [workspace]" if ws_params else f"{spec.source}: [workspace]"
    )
    kw: dict[str, Any] = {"where": where}
    if "base_dir" in inspect.signature(fn).parameters:
        kw["base_dir"] = spec.base_dir
    return fn(table, **kw)


def population(spec: SweepSpec) -> list[OperatorProfile]:
    """The ``n`` operators, each parameter drawn from its own seeded stream."""
    out = []
    dists = dict(spec.operator_dists)
    has_model = operator_models() is not None
    for o in range(spec.n_operators):
        kw: dict[str, Any] = {"name": f"op{o + 1}"}
        for k, d in sorted(dists.items()):
            fname, scale = OPERATOR_PARAMETERS[k]
            rng = np.random.default_rng(
                np.random.SeedSequence([spec.seed, OPERATOR_TAG, o, zlib.crc32(k.encode())])
            )
            kw[fname] = float(d.sample(rng)) * scale
        if has_model and spec.operator_model is not None:
            kw["model"] = spec.operator_model
        try:
            out.append(OperatorProfile(**kw))
        except ConfigError as exc:
            fname = exc.field.split(".")[-1]
            spec_name = next((s for s, (f, _) in OPERATOR_PARAMETERS.items() if f == fname), fname)
            dist = dists.get(spec_name)
            value: Any = exc.value
            if spec_name.endswith("_mm") and _is_num(value):
                value = float(value) * 1e3
            raise ConfigError(
                _where(spec.source, "operators", spec_name),
                value,
                f"{exc.allowed} (operator {o + 1} drew it from {dist.describe() if dist else 'the default'}; "
                "bound the distribution with low/high inside what is allowed)",
            ) from None
    return out


def trial_seed(spec: SweepSpec, pid: str, operator: int, condition: str, trial: int) -> int:
    """The seed of one trial (``trial`` 0-based): see the module docstring."""
    words = [] if spec.common_random_numbers else [int(pid[i : i + 8], 16) for i in range(0, 32, 8)]
    ss = np.random.SeedSequence(
        [spec.seed, TRIAL_TAG, *words, operator, zlib.crc32(condition.encode()), trial]
    )
    return int(ss.generate_state(1)[0])


@dataclass(frozen=True)
class Planned:
    """One trial of the plan: its key (point, operator, condition index, trial), the task and
    the table columns known before it runs."""

    key: tuple[int, int, int, int]
    task: Task
    base: dict[str, Any]
    fingerprint: str


def fingerprint(task: Task) -> str:
    """Everything that decides a trial's outcome (resume keeps a saved row only if it matches)."""
    key = dataclasses.replace(task, log_path=None, workspace=None)
    ws = (
        json.dumps(workspace_to_dict(task.workspace), sort_keys=True, default=str)
        if task.workspace
        else "default"
    )
    return hashlib.sha256((repr(key) + ws).encode()).hexdigest()[:20]


def operator_columns(prof: OperatorProfile) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for spec_name, (fname, scale) in sorted(OPERATOR_PARAMETERS.items()):
        out[f"operator.{spec_name}"] = float(getattr(prof, fname)) / scale
    return out


def build_plan(spec: SweepSpec) -> tuple[list[dict[str, Any]], list[Planned]]:
    """(the design points, the trials in table order). Builds every workspace (IK)."""
    profiles = population(spec)
    seqs = williams_sequences(len(spec.conditions))
    points = []
    plan = []
    for i, values in enumerate(design_values(spec)):
        pid = point_id(spec, i, values)
        presets = point_presets(spec, i, values)
        ws = point_workspace(spec, i, values)
        points.append({"point": i, "point_id": pid, "values": values})
        cols_point = {"point": i, "point_id": pid, **{k: _column_value(v) for k, v in values.items()}}
        for o, prof in enumerate(profiles):
            cols_op = {"operator": o, "operator_name": prof.name, **operator_columns(prof)}
            if hasattr(prof, "model"):
                cols_op["operator_model"] = prof.model
            k = 0
            for b in range(spec.trials):
                for ci in seqs[(o + b) % len(seqs)]:
                    cond = spec.conditions[ci]
                    seed = trial_seed(spec, pid, o, cond, b)
                    task = Task(
                        o,
                        prof,
                        cond,
                        ci,
                        b + 1,
                        k,
                        seed,
                        presets[cond],
                        None,
                        timeout_s=spec.timeout_s,
                        workspace=ws,
                    )
                    base = {
                        **cols_point,
                        **cols_op,
                        "condition": cond,
                        "trial": b + 1,
                        "practice_index": k,
                        "seed": seed,
                    }
                    plan.append(Planned((i, o, ci, b + 1), task, base, fingerprint(task)))
                    k += 1
    plan.sort(key=lambda p: p.key)
    return points, plan


def _column_value(v: Any) -> Any:
    """A design value as a table cell: numbers as float, switches as bool, anything else as JSON."""
    if isinstance(v, bool) or isinstance(v, str):
        return v
    if _is_num(v):
        return float(v)
    return json.dumps(_canon(v))
