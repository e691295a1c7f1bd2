"""Fixture presets A1, A2, A3, B1, B2 and the Why-VFI plane, as data.

Parameters are the paper's Table I (docs/paper.md); geometry is given in mm at this edge
(``*_mm`` fields) and converted to SI when a controller is built. A preset can be overridden
from a TOML file (docs/toml.md); every value is checked, and a bad one is refused with an
error naming the field, the value and what is allowed.

The modules: ``preset`` (``Preset``, ``WhyVFIPreset``, ``validate``), ``loader`` (the TOML
files and ``PRESETS``), ``specs`` (a spec into its constraint or objective) and ``make``
(``named_specs``, ``expand_preset``, ``make_controller``). Every name is handed on here.
"""

from vfkit.presets.loader import (
    NON_PRESET_TABLES,
    PAPER_PRESETS_TOML,
    PRESETS,
    WHY_VFI,
    get_preset,
    load_presets,
    load_why_vfi,
    preset_from_dict,
    presets_from_tables,
    resolve_preset,
)
from vfkit.presets.make import expand_preset, make_controller, named_specs
from vfkit.presets.preset import DAMPING_READINGS, UNITS, Preset, WhyVFIPreset, validate
from vfkit.presets.specs import FAR_FROM_SUTURE_SITE_M, build_constraint, build_objective

__all__ = [
    "DAMPING_READINGS",
    "FAR_FROM_SUTURE_SITE_M",
    "NON_PRESET_TABLES",
    "PAPER_PRESETS_TOML",
    "PRESETS",
    "UNITS",
    "WHY_VFI",
    "Preset",
    "WhyVFIPreset",
    "build_constraint",
    "build_objective",
    "expand_preset",
    "get_preset",
    "load_presets",
    "load_why_vfi",
    "make_controller",
    "named_specs",
    "preset_from_dict",
    "presets_from_tables",
    "resolve_preset",
    "validate",
]
