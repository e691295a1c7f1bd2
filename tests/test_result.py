"""The controller's result (vfkit.controller.result): the row table prints readably, and the
API reference shows RowDiagnostic and every ControlResult field."""

import re
from pathlib import Path

import pytest

from vfkit.objectives import Pose
from vfkit.presets import get_preset, make_controller

ROOT = Path(__file__).resolve().parents[1]


def test_the_row_table_prints_readably(workspace):
    ctrl = make_controller(get_preset("A3"), workspace)
    st = ctrl.states(workspace.q0)
    res = ctrl.step(workspace.q0, 0.0, [Pose(s.t, s.r) for s in st])
    text = repr(res.row_table)
    assert " object at 0x" not in text
    assert text.startswith(f"<row table: {len(ctrl.labels)} rows") and "entry_sphere.R1" in text
    assert "lvf.plane_max" in text and "computed by the kernel" in text


def test_the_api_reference_shows_rowdiagnostic_and_every_controlresult_field():
    griffe = pytest.importorskip("griffe", reason="griffe is not installed (pip install -e '.[docs]')")
    import vfkit.controller as vc

    mod = griffe.load("vfkit.controller", search_paths=[str(ROOT / "src")])
    for cls, fields in (("ControlResult", None), ("RowDiagnostic", ("distance_m", "bound_m", "slack_m", "active"))):
        c = mod[cls]
        names = fields or vc.ControlResult._fields
        assert len(names) >= 4
        for name in names:
            assert c.members[name].docstring is not None, f"{cls}.{name} has no docstring"
    members = (ROOT / "docs" / "api" / "controller.md").read_text()
    assert re.search(r"^\s+- RowDiagnostic$", members, re.M)
