"""Parameter sweeps: a design over preset and workspace parameters, a population of simulated
operators, trials on this machine or a Ray cluster, one table and a report (docs/sweep.md).

``run_sweep(spec_or_path, out, ...)`` runs one; ``small_spec()`` is a small one (a few minutes
on 2 cores) and ``report_section(out)`` a markdown summary of a finished one for another
report. The names are imported lazily (vfkit.sweep.names), so ``vfkit --help`` stays fast.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from vfkit.sweep.names import lazy_name as __getattr__  # noqa: F401 - the lazy names
from vfkit.sweep.names import small_spec

if TYPE_CHECKING:  # the lazy names, for type checkers
    from vfkit.sweep.report import render_report, report_section
    from vfkit.sweep.run import run_sweep
    from vfkit.sweep.spec import load_spec
    from vfkit.sweep.table import read_table

__all__ = ["load_spec", "read_table", "render_report", "report_section", "run_sweep", "small_spec"]
