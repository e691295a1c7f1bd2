"""The names ``vfkit.sweep`` hands on: ``small_spec`` and, imported when first used (so
``vfkit --help`` stays fast), ``run_sweep``, ``load_spec``, ``render_report``,
``report_section`` and ``read_table`` (``lazy_name`` is the package's module ``__getattr__``)."""

from __future__ import annotations

import importlib
from typing import Any

#: each lazily handed-on name -> the module that defines it
LAZY_NAMES = {
    "run_sweep": "vfkit.sweep.run",
    "load_spec": "vfkit.sweep.spec",
    "render_report": "vfkit.sweep.report",
    "report_section": "vfkit.sweep.report",
    "read_table": "vfkit.sweep.table",
}


def small_spec() -> dict[str, Any]:
    """A small sweep (3 x 2 grid over r_guide_mm x gamma, 16 operators, A2 and A3, one trial,
    the same operator noise at every point: 192 trials, about 75 s with 2 jobs), as the dict
    ``run_sweep`` takes."""
    return {
        "name": "small_rguide_gamma",
        "seed": 0,
        "conditions": ["A2", "A3"],
        "trials": 1,
        "common_random_numbers": True,
        "design": {"kind": "grid", "parameters": {"r_guide_mm": [8.0, 10.0, 12.0], "gamma": [0.003, 0.01]}},
        "operators": {"n": 16},
    }


def lazy_name(name: str) -> Any:
    """``vfkit.sweep.<name>`` for a name of ``LAZY_NAMES``, its module imported on first use."""
    if name not in LAZY_NAMES:
        raise AttributeError(name)
    return getattr(importlib.import_module(LAZY_NAMES[name]), name)
