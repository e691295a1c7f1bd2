"""Presets (vfkit.presets): the paper's parameters, TOML overrides, and refusals that name the field
(the key the user wrote, in the user's unit); `vfkit presets` prints each arm's base yaw."""

import numpy as np
import pytest

from vfkit.cli import main
from vfkit.errors import ConfigError
from vfkit.presets import PRESETS, get_preset, load_presets, make_controller


def test_paper_parameters():
    p = get_preset("A3")
    assert (p.alpha, p.beta, p.gamma, p.eta, p.eta_d, p.eta_rcm, p.eta_guide) == (0.999, 0.6, 0.01, 150, 30, 30, 1)
    assert (p.damping, p.eta_f, p.eta_v, p.motion_scaling) == (0.02, 50, 0.5, 0.5)
    assert (p.r_min_mm, p.r_max_mm, p.r_guide_mm, p.d_safe_rcm_mm) == (3.5, 20, 10, 2.5)
    assert (p.d_pi_min_mm, p.d_pi_max_mm) == (-8, 10)
    assert p.r_max_m == pytest.approx(0.020)


def test_conditions(workspace):
    rows = {n: set(make_controller(p, workspace).labels) for n, p in PRESETS.items()}
    speed = {f"entry_speed.R{i}.{d}" for i in (1, 2) for d in ("u+", "u-", "v+", "v-")}
    assert rows["A1"] == {"entry_sphere.R1", "entry_sphere.R2"} | speed
    assert rows["A2"] == rows["A1"] | {"shaft_shaft"}
    assert rows["A3"] == rows["A2"] | {"lvf.cylinder", "lvf.plane_min", "lvf.plane_max"}
    assert rows["B1"] == rows["A2"] and rows["B2"] == rows["A3"]


@pytest.mark.parametrize(
    "text, field",
    [
        ("[A3]\nr_max_mm = -1.0\n", "[A3].r_max_mm"),
        ("[A3]\nr_guide_mm = 25.0\n", "[A3].r_guide_mm"),
        ("[A3]\nd_pi_min_mm = 12.0\n", "[A3].d_pi_min_mm"),
        ("[A3]\nwhatever = 1\n", "[A3].whatever"),
        ('[A3]\neta = "fast"\n', "[A3].eta"),
        ("[A3]\ngamma = 1.5\n", "[A3].gamma"),
        ("[A3]\nlvf = 3\n", "[A3].lvf"),
        ('[MINE]\nbase = "Z9"\n', "[MINE].base"),
        ("[A3]\nr_min_mm = nan\n", "[A3].r_min_mm"),
        ("[A3]\nbase = [1]\n", "[A3].base"),
        ("[A3]\nbase = { x = 1 }\n", "[A3].base"),
    ],
)
def test_bad_toml_refused_naming_the_field(tmp_path, text, field):
    f = tmp_path / "p.toml"
    f.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_presets(f)
    # the file, the table and the field
    assert e.value.field == f"{f}: {field}"
    assert field in str(e.value) and "allowed" in str(e.value)


def test_toml_override_and_new_preset(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text('[A3]\nr_max_mm = 25\n[WIDE]\nbase = "A3"\nr_guide_mm = 12.5\n')
    p = load_presets(f)
    assert p["A3"].r_max_mm == 25 and p["WIDE"].r_guide_mm == 12.5 and p["WIDE"].lvf
    assert get_preset("A3").r_max_mm == 20  # the built-in preset is untouched


def test_unknown_preset():
    with pytest.raises(ConfigError, match="preset"):
        get_preset("A4")


def test_cli_presets_lists_units(capsys, tmp_path):
    assert main(["presets"]) == 0
    out = capsys.readouterr().out
    assert "r_guide_mm" in out and "r_guide_mm [mm]" not in out and "A3" in out and "B2" in out and "why-vfi" in out
    bad = tmp_path / "bad.toml"
    bad.write_text("[A3]\nr_max_mm = -3\n")
    assert main(["presets", "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "[A3].r_max_mm" in err and "Traceback" not in err
    assert np.isfinite(get_preset("B2").r_max_m)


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
