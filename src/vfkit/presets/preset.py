"""A fixture preset (``Preset``) and the Why-VFI plane (``WhyVFIPreset``) as checked data.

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
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from vfkit.errors import ConfigError

DAMPING_READINGS = ("tracking", "literal")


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
