"""examples/sweeps/anatomy.toml: a sweep with the mesh keep-out preset parses and
expands (its design points' A3_ANATOMY presets keep the thorax on both tooltips)."""

from pathlib import Path

from vfkit.constraints import MeshKeepOut
from vfkit.presets import make_controller
from vfkit.sweep.spec import design_values, load_spec, point_presets
from vfkit.workspace import build_workspace

SPEC = Path(__file__).resolve().parents[1] / "examples" / "sweeps" / "anatomy.toml"


def test_the_anatomy_sweep_parses_and_expands():
    spec = load_spec(SPEC)
    assert spec.conditions == ("A3", "A3_ANATOMY")
    assert spec.n_points == 2 and spec.n_trials == 8
    values = design_values(spec)
    assert [v["eta_rcm"] for v in values] == [20.0, 40.0]
    ws = build_workspace()
    for i, v in enumerate(values):
        presets = point_presets(spec, i, v)
        assert presets["A3_ANATOMY"].eta_rcm == v["eta_rcm"]
        ctrl = make_controller(presets["A3_ANATOMY"], ws)
        mesh = [c for c in ctrl.constraints if isinstance(c, MeshKeepOut)]
        assert [(c.arm, c.file) for c in mesh] == [(0, "thorax"), (1, "thorax")]
        assert not [c for c in make_controller(presets["A3"], ws).constraints if isinstance(c, MeshKeepOut)]
