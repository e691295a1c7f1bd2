"""A constraint type in a user's module outside the package, used by name from a TOML file
through the plugin mechanism (vfkit.plugins): named by the file's ``plugins = [...]``, or
found as an installed package's entry point (group ``vfkit.constraints``). Through
``vfkit simulate --config`` the user's compiled type runs in the compiled step and holds its
boundary to 0.05 mm; a plugin that does not import is an error naming it."""

import csv
import json
import math
import sys

import pytest

from vfkit.cli import main
from vfkit.constraints import CONSTRAINT_TYPES
from vfkit.errors import ConfigError
from vfkit.presets import load_presets, make_controller
from vfkit.rowtypes import ROW_TYPES

PLUGIN = '''\
"""A user's compiled keep-out ball (outside vfkit)."""
from numba import njit

from vfkit.constraints import CompiledConstraint, KernelSpec, Zone, register_constraint
from vfkit.geometry import G_T
from vfkit.rowtypes import Param, offsets

PARAMS = (Param("center", 3),)
(P_CENTER,) = offsets(PARAMS)


@njit(cache=True)
def ball(ga, gb, La, Lb, p, flag, t, ca, cb):
    ex = ga[G_T] - p[P_CENTER]
    ey = ga[G_T + 1] - p[P_CENTER + 1]
    ez = ga[G_T + 2] - p[P_CENTER + 2]
    ca[0], ca[1], ca[2] = 2.0 * ex, 2.0 * ey, 2.0 * ez
    return ex * ex + ey * ey + ez * ez, 0.0


@register_constraint("TYPE", geometry=ball, params=PARAMS)
class KeepOutBall(CompiledConstraint):
    def __init__(self, *, arm, center, radius_m, eta=10.0, name="plugin_ball"):
        super().__init__(name=name, zone=Zone.RESTRICTED, eta=eta, bound_m=radius_m, margin_m=1e-5)
        self.arm = arm
        self.center = tuple(float(x) for x in center)

    @classmethod
    def example(cls, workspace):
        return cls(arm=1, center=workspace.suture_site, radius_m=0.002)

    def kernel_spec(self):
        return KernelSpec(self.row_type, (self.arm,), {"center": self.center})
'''


def _master_csv(path, seconds=1.0):
    """Master 2 draws part of a 10 mm circle (as tests/test_simulate_rows.py)."""
    cols = ["t"] + [f"m{i}_{k}" for i in (1, 2) for k in ("x", "y", "z", "qw", "qx", "qy", "qz")]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for k in range(int(seconds * 1000) + 1):
            t = k * 1e-3
            a = 2 * math.pi * t / 4.0
            m2 = (0.10 + 0.01 * (math.cos(a) - 1.0), 0.01 * math.sin(a), 0.0)
            w.writerow([f"{t:.3f}", -0.10, 0.0, 0.0, 1, 0, 0, 0, *m2, 1, 0, 0, 0])
    return path


@pytest.fixture
def clean_registry():
    """Forget the types and modules a test's plugin registered."""
    before_c, before_r, before_m = set(CONSTRAINT_TYPES), set(ROW_TYPES), set(sys.modules)
    yield
    for name in set(CONSTRAINT_TYPES) - before_c:
        del CONSTRAINT_TYPES[name]
    for name in set(ROW_TYPES) - before_r:
        del ROW_TYPES[name]
    for name in set(sys.modules) - before_m:
        if name.startswith(("vfkit_plugin_", "my_ep_plugin")):
            del sys.modules[name]


def _ball_toml(cfg, type_name, center, plugins=None):
    center = [float(c) for c in center]
    head = f"plugins = {json.dumps(plugins)}\n\n" if plugins is not None else ""
    cfg.write_text(
        head + f'[BALL]\nbase = "A3"\n\n[[BALL.constraints]]\ntype = "{type_name}"\narm = 2\n'
        f"center = [{center[0]!r}, {center[1]!r}, {center[2]!r}]\nradius_mm = 4.0\n"
    )
    return cfg


def test_a_plugin_named_in_the_toml_file_holds_its_boundary_in_vfkit_simulate(tmp_path, workspace, clean_registry):
    (tmp_path / "my_ball.py").write_text(PLUGIN.replace("TYPE", "plugin_keep_out_ball"))
    # the ball is in R2's tooltip path (which passes 3.6 mm from its centre), so the row works
    t2 = workspace.robots[1].state(workspace.q0[6:]).t
    center = [float(t2[0]) - 0.004, float(t2[1]) + 0.003, float(t2[2])]
    cfg = _ball_toml(tmp_path / "ball.toml", "plugin_keep_out_ball", center, plugins=["my_ball.py"])
    assert "plugin_keep_out_ball" not in CONSTRAINT_TYPES
    ctrl = make_controller(load_presets(cfg)["BALL"], workspace)
    assert "plugin_ball" in ctrl.labels and not ctrl.python_blocks  # compiled, by its C entry point
    out = tmp_path / "out"
    assert main(["simulate", "--preset", "BALL", "--config", str(cfg), "--master-csv",
                 str(_master_csv(tmp_path / "m.csv")), "--out", str(out)]) == 0
    row = json.loads((out / "metrics.json").read_text())["rows"]["plugin_ball"]
    assert row["bound_mm"] == 4.0
    assert row["min_margin_mm"] >= -0.05, row  # held to 0.05 mm
    assert row["min_margin_mm"] <= 0.05, row  # and the tooltip did come up to it (3.6 mm without the row)


def test_a_plugin_found_as_an_installed_entry_point(tmp_path, workspace, clean_registry, monkeypatch):
    (tmp_path / "my_ep_plugin.py").write_text(PLUGIN.replace("TYPE", "ep_keep_out_ball"))
    dist = tmp_path / "my_ep_plugin-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: my-ep-plugin\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[vfkit.constraints]\nball = my_ep_plugin\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    cfg = _ball_toml(tmp_path / "ep.toml", "ep_keep_out_ball", list(workspace.suture_site))
    ctrl = make_controller(load_presets(cfg)["BALL"], workspace)
    assert "plugin_ball" in ctrl.labels and not ctrl.python_blocks


@pytest.mark.parametrize(
    "plugins, says",
    [(["no_such_file.py"], "no file"), (["no_such_module_xyz"], "No module named"), ("x.py", "a list")],
)
def test_a_plugin_that_does_not_import_is_named(tmp_path, plugins, says, clean_registry):
    cfg = _ball_toml(tmp_path / "bad.toml", "point_point", [0.0, 0.0, 0.0], plugins=plugins)
    with pytest.raises(ConfigError, match=says) as e:
        load_presets(cfg)
    assert "plugins" in str(e.value.field)


def test_a_plugin_that_raises_on_import_is_named(tmp_path, clean_registry):
    (tmp_path / "broken.py").write_text("raise RuntimeError('the plugin is broken')\n")
    cfg = _ball_toml(tmp_path / "bad.toml", "point_point", [0.0, 0.0, 0.0], plugins=["broken.py"])
    with pytest.raises(ConfigError, match="RuntimeError: the plugin is broken") as e:
        load_presets(cfg)
    assert e.value.value == "broken.py"
