"""A preset is a list of constraint and objective specs: every built-in preset expanded into
specs (switches off) builds the same controller (the same rows, bounds and objective, on both
backends), and the expanded TOML of `vfkit presets --expand` loads back to it. Objective
specs in TOML replace the objective; bad ones are refused naming the field."""

from __future__ import annotations

import zlib

import numpy as np
import pytest

from vfkit.cli import main
from vfkit.commands_core import expanded_toml
from vfkit.errors import ConfigError
from vfkit.objectives import OBJECTIVE_TYPES, Pose
from vfkit.presets import PRESETS, expand_preset, load_presets, make_controller
from vfkit.workspace import build_workspace

WS = build_workspace()


def _step_data(preset, backend, seed):
    rng = np.random.default_rng(seed)
    ctrl = make_controller(preset, WS, backend=backend)
    q = WS.q0 + rng.normal(scale=0.02, size=WS.q0.shape)
    st = ctrl.states(WS.q0)
    targets = [Pose(s.t + rng.normal(scale=0.003, size=3), s.r) for s in st]
    res = ctrl.step(q, 0.37, targets)
    return ctrl, res


@pytest.mark.parametrize("name", sorted(PRESETS))
@pytest.mark.parametrize("backend", ["compiled", "reference"])
def test_expanded_preset_builds_the_same_controller(name, backend):
    p = PRESETS[name]
    e = expand_preset(p)
    assert not (e.entry_spheres or e.shaft_shaft or e.lvf or e.tgc) and e.objectives
    assert (e.has_guidance, e.has_lvf, e.has_shaft_avoidance) == (p.has_guidance, p.has_lvf, p.has_shaft_avoidance)
    for k in range(3):
        seed = zlib.crc32(f"{name}{k}".encode())
        c1, r1 = _step_data(p, backend, seed)
        c2, r2 = _step_data(e, backend, seed)
        assert c1.labels == c2.labels
        assert r1.status == r2.status
        assert np.array_equal(r1.q_dot, r2.q_dot)  # same QP, bit for bit
        d1, d2 = r1.diagnostics(), r2.diagnostics()
        assert d1.keys() == d2.keys()
        for lab in d1:
            a, b = d1[lab], d2[lab]
            assert (np.isnan(a.distance_m) and np.isnan(b.distance_m)) or a == b


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_expanded_toml_loads_back(tmp_path, name):
    f = tmp_path / "x.toml"
    f.write_text(expanded_toml(PRESETS[name]))
    back = load_presets(f)[name]
    e = expand_preset(PRESETS[name])
    assert back.constraints == e.constraints and back.objectives == e.objectives
    c1, r1 = _step_data(PRESETS[name], "compiled", 7)
    c2, r2 = _step_data(back, "compiled", 7)
    assert np.array_equal(r1.q_dot, r2.q_dot)


def test_cli_expand(capsys):
    assert main(["presets", "--expand", "A3"]) == 0
    out = capsys.readouterr().out
    assert "[[A3.objectives]]" in out and 'type = "guidance_cylinder"' in out and 'type = "lvf_plane"' in out
    assert main(["presets", "--expand", "Z9"]) == 2


def test_objectives_in_toml_replace_the_objective(tmp_path):
    """A preset whose objective is only R2's pose tracking: R1 is not driven by its target."""
    f = tmp_path / "o.toml"
    f.write_text(
        '[SOLO]\nbase = "A1"\n\n[[SOLO.objectives]]\ntype = "pose_tracking"\narm = 2\nweight = 1.0\n'
        'alpha = 0.999\neta = 50.0\n\n[[SOLO.objectives]]\ntype = "damping"\narms = [1, 2]\nweight = 1.0\n'
        "lam = 0.02\n"
    )
    p = load_presets(f)["SOLO"]
    assert [dict(s)["type"] for s in p.objectives] == ["pose_tracking", "damping"]
    ctrl = make_controller(p, WS)
    st = ctrl.states(WS.q0)
    targets = [Pose(st[0].t + [0.004, 0, 0], st[0].r), Pose(st[1].t + [0, 0, 0.002], st[1].r)]
    res = ctrl.step(WS.q0, 0.0, targets)
    assert res.ok
    assert np.allclose(res.q_dot[:6], 0.0, atol=1e-9)  # R1 only damped: no reason to move
    assert np.linalg.norm(res.q_dot[6:]) > 1e-3


@pytest.mark.parametrize(
    "body, field, words",
    [
        ('type = "pose_trackin"\narm = 1\nweight = 1\nalpha = 1\neta = 1', ".type", 'did you mean "pose_tracking"'),
        ('type = "damping"\narms = [3]\nweight = 1\nlam = 0.1', ".arms", "a list of arms"),
        ('type = "pose_tracking"\narm = 1\nweight = 1\nalpha = 1\netta = 1', ".etta", 'did you mean "eta"'),
    ],
)
def test_bad_objective_specs_name_the_field(tmp_path, body, field, words):
    f = tmp_path / "bad.toml"
    f.write_text(f'[X]\nbase = "A3"\n\n[[X.objectives]]\n{body}\n')
    with pytest.raises(ConfigError) as e:
        load_presets(f)
    assert "[[X.objectives]] #1" in e.value.field and e.value.field.endswith(field)
    assert words in str(e.value)


def test_objective_registry():
    assert {"pose_tracking", "damping", "guidance_cylinder", "joint_tracking"} <= set(OBJECTIVE_TYPES)


def test_damping_columns_follow_the_joint_counts():
    from vfkit.objectives import Damping

    d = Damping(arms=[1], weight=1.0, lam=0.1, joints=[7, 6])
    assert d.idx.tolist() == list(range(7, 13))
    assert Damping(arms=[0, 1], weight=1.0, lam=0.1).idx.tolist() == list(range(12))
