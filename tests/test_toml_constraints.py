"""Constraints as data: a preset's [[NAME.constraints]] in TOML, of any registered type, a
user's own type (defined and registered in this file alone) included, run through
`vfkit simulate --config`, and each boundary holds in closed loop to 0.05 mm."""

import csv
import json

import numpy as np
import pytest

from vfkit import cli
from vfkit.constraints import VFIConstraint, Zone, register_constraint
from vfkit.errors import ConfigError
from vfkit.presets import get_preset, load_presets, make_controller
from vfkit.teleop import default_camera

TOL_M = 5e-5


@register_constraint("test_keep_in_sphere")
class KeepInSphere(VFIConstraint):
    """A user's type: ||t_arm - c||^2 <= r^2 (safe zone)."""

    def __init__(self, *, arm, center, radius_m, eta=10.0):
        super().__init__(name=f"keep_in.R{arm + 1}", zone=Zone.SAFE, eta=eta, bound_m=radius_m, margin_m=1e-5)
        self.arm = arm
        self.center = tuple(float(x) for x in center)

    @classmethod
    def example(cls, workspace):
        return cls(arm=1, center=workspace.entry_points[1], radius_m=0.2)

    def coefficients(self, states, t):
        tx, ty, tz = states[self.arm].geom.t
        e = (tx - self.center[0], ty - self.center[1], tz - self.center[2])
        return e[0] ** 2 + e[1] ** 2 + e[2] ** 2, ((self.arm, (2 * e[0], 2 * e[1], 2 * e[2], 0, 0, 0, 0, 0, 0)),), 0.0


def _master_csv(path, ws, slave_move_m, seconds=3.0):
    """Master 2 moves so that R2's target goes by ``slave_move_m`` (world) over 2 s, then holds."""
    R = default_camera(ws.suture_site).R
    dm = R.T @ np.asarray(slave_move_m) / get_preset("A3").motion_scaling
    cols = ["t"] + [f"m{i}_{k}" for i in (1, 2) for k in ("x", "y", "z", "qw", "qx", "qy", "qz")]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for k in range(int(seconds * 1000) + 1):
            a = min(k / 2000.0, 1.0)
            m2 = np.array([0.10, 0.0, 0.0]) + a * dm
            w.writerow([f"{k * 1e-3:.3f}", -0.10, 0.0, 0.0, 1, 0, 0, 0, *m2.tolist(), 1, 0, 0, 0])


def _tips(out):
    log = np.load(out / "trial.npz")
    return log["tip2"]


def test_keep_out_floor_in_toml_only(tmp_path, workspace):
    z0 = float(make_controller(get_preset("A3"), workspace).states(workspace.q0)[1].t[2]) - 0.002
    cfg = tmp_path / "floor.toml"
    cfg.write_text(
        '[FLOOR]\nbase = "A3"\n\n[[FLOOR.constraints]]\ntype = "tooltip_plane"\narm = 2\n'
        f"normal = [0.0, 0.0, 1.0]\noffset_mm = {z0 * 1e3!r}\nside = \"above\"\neta = 10.0\n"
    )
    csv_path = tmp_path / "m.csv"
    _master_csv(csv_path, workspace, [0.0, 0.0, -0.012])  # 10 mm beyond the floor
    out = tmp_path / "out"
    assert cli.main(["simulate", "--preset", "FLOOR", "--config", str(cfg), "--master-csv", str(csv_path),
                     "--out", str(out)]) == 0
    z = _tips(out)[:, 2]
    assert z.min() >= z0 - TOL_M
    assert z.min() < z0 + 0.5e-3  # the target really pushed it onto the floor
    meta = json.loads((out / "trial.json").read_text())
    assert meta["preset"]["constraints"]  # the log records the preset it ran with


def test_user_type_from_the_test_file_in_a_toml_preset(tmp_path, workspace):
    t0 = make_controller(get_preset("A2"), workspace).states(workspace.q0)[1].t
    cfg = tmp_path / "mine.toml"
    cfg.write_text(
        '[MINE]\nbase = "A2"\n\n[[MINE.constraints]]\ntype = "test_keep_in_sphere"\narm = 2\n'
        f"center = {list(map(float, t0))!r}\nradius_mm = 4.0\neta = 10.0\n"
    )
    csv_path = tmp_path / "m.csv"
    _master_csv(csv_path, workspace, [0.012, 0.0, 0.0])  # 12 mm out of a 4 mm keep-in sphere
    out = tmp_path / "out"
    assert cli.main(["simulate", "--preset", "MINE", "--config", str(cfg), "--master-csv", str(csv_path),
                     "--out", str(out)]) == 0
    d = np.linalg.norm(_tips(out) - t0, axis=1)
    assert d.max() <= 0.004 + TOL_M
    assert d.max() > 0.0035  # pushed against the boundary


def test_bad_constraint_specs_name_the_file_the_table_and_the_field(tmp_path):
    cfg = tmp_path / "bad.toml"
    cfg.write_text('[X]\nbase = "A3"\n\n[[X.constraints]]\ntype = "tooltip_plnae"\narm = 2\n')
    with pytest.raises(ConfigError, match=r'did you mean "tooltip_plane"'):
        load_presets(cfg)
    cfg.write_text('[X]\nbase = "A3"\n\n[[X.constraints]]\ntype = "tooltip_plane"\narm = 2\nnormal = [0, 0, 1]\noffset = 1\n')
    with pytest.raises(ConfigError) as e:
        load_presets(cfg)
    assert "bad.toml" in e.value.field and "[[X.constraints]] #1.offset" in e.value.field
    assert "offset_mm" in e.value.allowed
    cfg.write_text('[X]\nbase = "A3"\n\n[[X.constraints]]\ntype = "tooltip_plane"\narm = 3\nnormal = [0, 0, 1]\noffset_mm = 1\n')
    with pytest.raises(ConfigError, match=r'1 or "R1" \(R1\), 2 or "R2" \(R2\)'):
        load_presets(cfg)


def test_plane_sides_and_offsets_are_checked(tmp_path):
    """A misspelt side is refused (it used to build the other kind of plane), and a moving
    plane from TOML, whose offset must be a Python object, is refused when the file is read."""
    cfg = tmp_path / "s.toml"
    cfg.write_text('[X]\nbase = "A3"\n\n[[X.constraints]]\ntype = "lvf_plane"\nside = "mni"\noffset_mm = 1\neta = 1\n')
    with pytest.raises(ConfigError, match="lvf_plane.side"):
        load_presets(cfg)
    cfg.write_text(
        '[X]\nbase = "A3"\n\n[[X.constraints]]\ntype = "moving_plane"\narm = 1\nnormal = [0, 0, 1]\n'
        'side = "above"\neta = 1\n\n[X.constraints.offset]\nd0_m = 0\n'
    )
    with pytest.raises(ConfigError, match="SinusoidalOffset"):
        load_presets(cfg)
