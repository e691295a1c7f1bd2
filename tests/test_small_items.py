"""Issue 20, point 9: errors in the user's key and unit, the workspace's base yaw printed,
a readable row table, the API reference's RowDiagnostic and ControlResult fields, the
toml.md anchor and strict anchor checks, the export's margin description."""

import re
from pathlib import Path

import pytest

from vfkit.errors import ConfigError
from vfkit.objectives import Pose
from vfkit.presets import get_preset, load_presets, make_controller

ROOT = Path(__file__).resolve().parents[1]


def _refused(tmp_path, body):
    p = tmp_path / "p.toml"
    p.write_text('[P]\nbase = "A3"\n\n[[P.constraints]]\n' + body)
    with pytest.raises(ConfigError) as exc:
        load_presets(p)
    return str(exc.value)


@pytest.mark.parametrize("body, said", [
    ('type = "point_point"\narm = 2\npoint = "suture_site"\nradius_mm = -2.0\nzone = "restricted"\n',
     "#1.radius_mm = -2.0 is not allowed: a finite distance > 0 mm"),
    ('type = "point_point"\narm = 2\npoint = "suture_site"\nradius_mm = 2.0\nmargin_mm = -0.5\nzone = "safe"\n',
     "#1.margin_mm = -0.5 is not allowed: a finite margin >= 0 mm"),
    ('type = "entry_sphere"\narm = 1\ncenter = "entry1"\neta = 30.0\nradius_mm = -3.0\n',
     "#1.radius_mm = -3.0 is not allowed: a finite distance > 0 mm"),
])
def test_errors_name_the_key_the_user_wrote_in_the_users_unit(tmp_path, body, said):
    msg = _refused(tmp_path, body)
    assert said in msg, msg
    assert "radius_m =" not in msg and "margin_m =" not in msg and "bound_m" not in msg


def test_presets_prints_each_arms_absolute_base_yaw(tmp_path, capsys):
    from vfkit.cli import main

    assert main(["presets"]) == 0
    out = capsys.readouterr().out
    assert "base_yaw_deg = 16.7 (absolute, about world z" in out  # R1's default, facing its port
    assert "base_yaw_deg = 163.3" in out
    ws = tmp_path / "ws.toml"
    ws.write_text("[workspace.R2]\nbase_yaw_deg = 150.0\n")
    assert main(["presets", "--workspace", str(ws)]) == 0
    out = capsys.readouterr().out
    assert f"the [workspace] of {ws}" in out
    assert "base_yaw_deg = 16.7" in out and "base_yaw_deg = 150.0" in out  # absolute, as given
    assert "tip_mm = [0.0, 0.0, 0.0]" in out  # no -0.0


def test_toml_md_documents_the_default_base_yaw():
    text = (ROOT / "docs" / "toml.md").read_text()
    row = next(line for line in text.splitlines() if line.startswith("| `base_yaw_deg`"))
    assert "16.7" in row and "163.3" in row and "absolute" in row


def test_the_row_table_prints_readably(workspace):
    ctrl = make_controller(get_preset("A3"), workspace)
    st = ctrl.states(workspace.q0)
    res = ctrl.step(workspace.q0, 0.0, [Pose(s.t, s.r) for s in st])
    text = repr(res.row_table)
    assert " object at 0x" not in text
    assert text.startswith(f"<row table: {len(ctrl.labels)} rows") and "entry_sphere.R1" in text
    assert "lvf.plane_max" in text and "computed by the kernel" in text


def test_the_api_reference_shows_rowdiagnostic_and_every_controlresult_field():
    griffe = pytest.importorskip("griffe")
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


def test_toml_md_links_its_objectives_section_and_strict_builds_check_anchors():
    text = (ROOT / "docs" / "toml.md").read_text()
    assert "#objectives-namesobjectives" not in text and "(#objectives-nameobjectives)" in text
    cfg = (ROOT / "mkdocs.yml").read_text()
    assert re.search(r"^validation:\n(\s+\w+: \w+\n)*\s+anchors: warn$", cfg, re.M)


def test_the_exports_margin_topics_have_their_own_description(tmp_path):
    from vfkit.interop.mcap_export import export_mcap
    from vfkit.sim.loop import TrialSpec, run_trial
    from vfkit.sim.operators import naive_profiles

    spec = TrialSpec(preset=get_preset("A3"), profile=naive_profiles(1)[0], seed=5, timeout_s=0.05,
                     log_path=str(tmp_path / "a3"))
    run_trial(spec)
    topics = export_mcap(tmp_path / "a3.npz", tmp_path / "a3.mcap")["topics"]
    bases = sorted({t.rsplit("/", 1)[0] for t in topics if t.startswith("/vfkit/constraints/")})
    assert "/vfkit/constraints/shaft_shaft" in bases
    for base in bases:
        d, m = topics[base + "/distance"]["source"], topics[base + "/margin"]["source"]
        assert d != m
        assert "distance (m)" in d and "margin (m): the signed room to its boundary" in m
