"""Geometry far outside the workspace (more than 1 m from the suture site) is refused as a unit
slip, naming the field, its value, how far it is and the key to use."""

import pytest

from vfkit.errors import ConfigError
from vfkit.presets import load_presets
from vfkit.workspace import load_workspace


def _preset_file(tmp_path, body):
    p = tmp_path / "p.toml"
    p.write_text('[P]\nbase = "A3"\n\n[[P.constraints]]\n' + body)
    return p


def _refused(path, loader=load_presets):
    with pytest.raises(ConfigError) as exc:
        loader(path)
    return str(exc.value)


def test_a_point_in_mm_read_as_metres_is_refused_naming_point_mm(tmp_path):
    msg = _refused(_preset_file(
        tmp_path, 'type = "point_point"\narm = 2\npoint = [7.87, 5.07, 13.88]\nradius_mm = 2.0\nzone = "restricted"\n'
    ))
    assert "#1.point = [7.87, 5.07, 13.88]" in msg
    assert "16.7 m from" in msg and "suture site" in msg
    assert "did you mean millimetres? use point_mm = [7.87, 5.07, 13.88]" in msg


def test_the_same_point_in_mm_is_accepted(tmp_path):
    p = _preset_file(
        tmp_path, 'type = "point_point"\narm = 2\npoint_mm = [7.87, 5.07, 13.88]\nradius_mm = 2.0\nzone = "restricted"\n'
    )
    assert "P" in load_presets(p)


@pytest.mark.parametrize("body, field, words", [
    ('type = "point_line"\narm = 2\npoint = [0.0, 0.0, 3.0]\naxis = [0, 0, 1]\nradius_mm = 2.0\nzone = "safe"\n',
     "point = [0.0, 0.0, 3.0]", "use point_mm"),
    ('type = "entry_sphere"\narm = 1\ncenter = [2.5, 0.0, 0.0]\nradius_mm = 2.0\n', "center = [2.5, 0.0, 0.0]",
     "use center_mm"),
    ('type = "point_plane"\narm = 2\nnormal = [0, 0, 1]\noffset_m = 5.0\nzone = "restricted"\n',
     "offset_m = 5.0", "a plane within 1 m of the suture site; this one passes 5 m from it"),
    ('type = "tooltip_plane"\narm = 2\nnormal = [0, 0, 1]\noffset_mm = 1500.0\nside = "above"\n',
     "offset_mm = 1500.0", "offset_mm is in millimetres"),
    ('type = "point_point"\narm = 2\npoint = "suture_site"\nradius_m = 2.0\nzone = "safe"\n',
     "radius_m = 2.0", "use radius_mm"),
])
def test_far_points_planes_and_lengths_are_refused(tmp_path, body, field, words):
    msg = _refused(_preset_file(tmp_path, body))
    assert field in msg and words in msg, msg
    assert "outside any workspace" in msg


def test_a_near_plane_is_accepted_whatever_the_length_of_its_normal(tmp_path):
    # the normal is normalised: the plane passes 5 mm from the suture site, not 10 mm
    p = _preset_file(
        tmp_path, 'type = "point_plane"\narm = 2\nnormal = [0, 0, 2]\noffset_mm = 5.0\nzone = "restricted"\n'
    )
    assert "P" in load_presets(p)


@pytest.mark.parametrize("table, field", [
    ("[workspace.R2]\ntip_mm = [7870.0, 5070.0, 13880.0]\n", "[workspace].R2.tip_mm = [7870.0, 5070.0, 13880.0]"),
    ("[workspace.R1]\nentry_point_mm = [0.0, -1500.0, 0.0]\n", "[workspace].R1.entry_point_mm"),
    ("[workspace]\nr2_offset_mm = [2000.0, 0.0, 0.0]\n", "[workspace].r2_offset_mm"),
    ("[workspace.R1]\nbase_position_mm = [0.0, 5000.0, 0.0]\n", "[workspace].R1.base_position_mm"),
])
def test_far_workspace_points_are_refused_naming_the_field(tmp_path, table, field):
    p = tmp_path / "ws.toml"
    p.write_text(table)
    msg = _refused(p, load_workspace)
    assert str(p) in msg and field in msg, msg
    assert "of the suture site" in msg and "millimetres" in msg
