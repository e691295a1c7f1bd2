"""The workspace as a TOML table (docs/toml.md, "The workspace table"): R2's base moved 5 cm
through a workspace file runs a study trial and renders with R2's shaft through its port;
bad tables are refused naming the field; an unreachable start pose names the arm."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vfkit.errors import ConfigError
from vfkit.experiments.study import latin_square_tasks, run_tasks
from vfkit.mjscene import build_scene
from vfkit.presets import load_presets
from vfkit.sim.operators import naive_profiles
from vfkit.viz.trial_log import load_trial_log
from vfkit.workspace import (
    build_workspace,
    load_workspace,
    resolve_workspace,
    workspace_from_dict,
    workspace_from_table,
    workspace_to_dict,
)

MOVED = """
[workspace.R2]
base_offset_mm = [0.0, 50.0, 0.0]
"""


def test_empty_table_is_the_default_workspace():
    a, b = build_workspace(), workspace_from_table({})
    assert np.array_equal(a.q0, b.q0)
    for x, y in zip(a.robots, b.robots):
        assert np.array_equal(x.base_position, y.base_position)


def test_moved_base_keeps_tip_and_port(tmp_path):
    f = tmp_path / "ws.toml"
    f.write_text(MOVED)
    ws, d = load_workspace(f), build_workspace()
    assert np.allclose(ws.robots[1].base_position - d.robots[1].base_position, [0, 0.05, 0])
    assert not np.allclose(ws.q0[6:], d.q0[6:])  # a new start configuration by IK ...
    s = ws.robots[1].state(ws.q0[6:])
    s0 = d.robots[1].state(d.q0[6:])
    assert np.linalg.norm(s.t - s0.t) < 1e-9 and np.linalg.norm(s.l - s0.l) < 1e-9  # ... same pose
    e = ws.entry_points[1]
    assert np.linalg.norm(np.cross(e - s.t, s.l)) < 1e-9  # the shaft passes through its port


def test_fields_in_mm_and_deg(tmp_path):
    ws = workspace_from_table({
        "instrument": {"length_mm": 300.0},
        "thorax": {"semi_axes_mm": [50, 40, 30]},
        "R1": {"direction": [1.0, 0.2, -0.7], "tip_mm": [2.0, 0.0, 0.0]},
        "R2": {"entry_point_mm": [40.0, 5.0, 25.0], "tip_mm": [5.0, 3.0, 2.0]},
    })
    s1 = ws.robots[0].state(ws.q0[:6])
    assert np.allclose(s1.t, [0.002, 0, 0], atol=1e-9) and ws.robots[0].instrument.length_m == 0.3
    assert np.allclose(s1.l, np.array([1.0, 0.2, -0.7]) / np.linalg.norm([1.0, 0.2, -0.7]), atol=1e-9)
    s2 = ws.robots[1].state(ws.q0[6:])
    assert np.allclose(ws.entry_points[1], [0.040, 0.005, 0.025])
    assert np.linalg.norm(np.cross(ws.entry_points[1] - s2.t, s2.l)) < 1e-9


def test_dh_table_as_data():
    """An arm given by its own DH table (here the VS050's with a 20 mm longer forearm)."""
    from vfkit.robots import VS050_DH

    dh = VS050_DH.copy()
    dh[1, 3] += 0.020
    table = {"R1": {"dh": {
        "theta_rad": dh[0].tolist(), "d_mm": (dh[1] * 1e3).tolist(), "a_mm": (dh[2] * 1e3).tolist(),
        "alpha_rad": dh[3].tolist(),
    }}}
    ws = workspace_from_table(table)
    assert np.allclose(ws.robots[0].dh, dh)
    s = ws.robots[0].state(ws.q0[:6])
    assert np.linalg.norm(s.t - ws.suture_site) < 1e-9
    # recorded and read back
    w2 = workspace_from_dict(json.loads(json.dumps(workspace_to_dict(ws))))
    assert np.allclose(w2.robots[0].dh, dh) and np.array_equal(w2.q0, ws.q0)


@pytest.mark.parametrize(
    "table, field, words",
    [
        ({"R2": {"base_ofset_mm": [0, 1, 0]}}, "workspace.R2.base_ofset_mm", 'did you mean "base_offset_mm"'),
        ({"R3": {}}, "workspace.R3", "a known key"),
        ({"R1": {"tip_mm": [0, 0]}}, "workspace.R1.tip_mm", "3 finite numbers"),
        ({"R1": {"direction": [0, 0, 0]}}, "workspace.R1.direction", "nonzero"),
        ({"instrument": {"length_mm": 5}}, "workspace.instrument.length_mm", "length"),
        ({"thorax": {"semi_axes_mm": [10, -1, 3]}}, "workspace.thorax.semi_axes_mm", "> 0"),
        ({"R1": {"dh": {"theta_rad": [0, 0], "d_mm": [1]}}}, "workspace.R1.dh.d_mm", "2 finite numbers"),
        ({"R1": {"dh": {"theta_rad": [0], "theta_deg": [0]}}}, "workspace.R1.dh.theta", "exactly one of"),
        ({"R1": {"q_min_deg": [0, 0]}}, "workspace.R1.q_min_deg", "6 values"),
        ({"anatomy_mesh": "nope.stl"}, "workspace.anatomy_mesh", "an existing .stl or .obj"),
        ({"R2": {"entry_point_mm": [100, 0, 0], "direction": [0, 0, 1]}}, "workspace.R2.entry_point_mm",
         "on the start shaft line"),
    ],
)
def test_bad_tables_name_the_field(table, field, words):
    with pytest.raises(ConfigError) as e:
        workspace_from_table(table)
    assert e.value.field.startswith(field), e.value.field
    assert words in str(e.value), str(e.value)


def test_unreachable_start_pose_names_the_arm_and_the_miss():
    with pytest.raises(ConfigError) as e:
        workspace_from_table({"R2": {"base_offset_mm": [0.0, 900.0, 0.0]}})
    msg = str(e.value)
    assert e.value.field == "workspace.R2" and "misses the tip by" in msg and "mm" in msg
    assert "base_position_mm" in msg  # where the base ended up, in the user's units


def test_config_file_carries_a_workspace_and_presets(tmp_path):
    f = tmp_path / "mine.toml"
    f.write_text('[MINE]\nbase = "A3"\nr_max_mm = 25\n' + MOVED)
    assert load_presets(f)["MINE"].r_max_mm == 25  # [workspace] is not a preset
    ws = resolve_workspace(None, f)
    assert np.allclose(ws.robots[1].base_position - build_workspace().robots[1].base_position, [0, 0.05, 0])
    assert resolve_workspace(None, None).robots[1].base_position.tolist() == \
        build_workspace().robots[1].base_position.tolist()


def test_study_trial_in_a_workspace_file_renders_through_its_port(tmp_path):
    """Must-show: R2's base moved 5 cm through a workspace file; a study trial runs, the log
    records the workspace, and `vfkit render` of it draws R2's tooltip where it was logged."""
    f = tmp_path / "ws.toml"
    f.write_text(MOVED)
    ws = load_workspace(f)
    task = next(t for t in latin_square_tasks(
        profiles=naive_profiles(1), conditions=("A1", "A2", "A3"), trials=1, seed=0,
        log_dir=tmp_path / "logs", workspace=ws,
    ) if t.condition == "A3")
    import dataclasses

    task = dataclasses.replace(task, timeout_s=0.6)
    rows = run_tasks([task])
    assert rows[0]["qp_failures"] == 0 and rows[0]["max_rcm_distance_mm"] < 2.5 + 0.05
    npz = Path(f"{task.log_path}.npz")
    log = load_trial_log(npz)
    assert np.allclose(log.workspace.robots[1].base_position, ws.robots[1].base_position)
    tip2 = np.load(npz)["tip2"]
    scene, default = build_scene(log.workspace), build_scene(build_workspace())
    for k in (0, len(log.t) - 1):
        assert np.linalg.norm(scene.tooltips(log.q[k])[1] - tip2[k]) < 1e-9
        assert np.linalg.norm(default.tooltips(log.q[k])[1] - tip2[k]) > 0.01
    # the command line renders it (two frames), in the recorded workspace
    out = tmp_path / "v.gif"
    p = subprocess.run(
        [sys.executable, "-m", "vfkit.cli", "render", str(npz), "--out", str(out), "--max-frames", "2",
         "--width", "160", "--height", "128", "--quiet"],
        capture_output=True, text=True, timeout=300, env={"MUJOCO_GL": "egl", **_env()},
    )
    assert p.returncode == 0, p.stderr
    assert out.stat().st_size > 0


def test_cli_workspace_option_errors(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("[workspace.R2]\nbase_offset_mm = [0, 900, 0]\n")
    p = subprocess.run(
        [sys.executable, "-m", "vfkit.cli", "why-vfi", "--out", str(tmp_path / "o"), "--workspace", str(f)],
        capture_output=True, text=True, timeout=300, env=_env(),
    )
    assert p.returncode == 2 and "[workspace].R2" in p.stderr and "Traceback" not in p.stderr, p.stderr
    g = tmp_path / "none.toml"
    g.write_text("[A3]\nr_max_mm = 25\n")
    p = subprocess.run(
        [sys.executable, "-m", "vfkit.cli", "why-vfi", "--out", str(tmp_path / "o"), "--workspace", str(g)],
        capture_output=True, text=True, timeout=300, env=_env(),
    )
    assert p.returncode == 2 and "[workspace] table" in p.stderr, p.stderr


def test_render_size_must_be_a_multiple_of_16(tmp_path):
    from vfkit.viz.render import render_trial
    from vfkit.viz.trial_log import TrialLog

    log = TrialLog(t=np.array([0.0, 1.0]), q=np.tile(build_workspace().q0, (2, 1)))
    for kw, name in (({"width": 250}, "--width"), ({"height": 100}, "--height")):
        with pytest.raises(ConfigError) as e:
            render_trial(log, tmp_path / "x.gif", progress=False, **kw)
        assert e.value.field == name and "multiple of 16" in str(e.value)


def _env():
    import os

    return {k: v for k, v in os.environ.items()}


def test_log_records_its_preset_and_render_uses_it(tmp_path):
    """A trial with a preset defined in a config file (not built in) is read back with every
    field of that preset, and the demo's replay takes both the recorded preset and workspace."""
    import dataclasses

    from vfkit.viz.demo import DemoServer

    cfg = tmp_path / "c.toml"
    cfg.write_text('[WIDE]\nbase = "A3"\nr_max_mm = 25.0\n' + MOVED)
    preset = load_presets(cfg)["WIDE"]
    ws = resolve_workspace(None, cfg)
    task = next(t for t in latin_square_tasks(
        profiles=naive_profiles(1), conditions=("A1", "A2", "A3"), trials=1, seed=0,
        log_dir=tmp_path / "logs", workspace=ws,
    ) if t.condition == "A3")
    task = dataclasses.replace(task, preset=preset, timeout_s=0.3)
    run_tasks([task])
    log = load_trial_log(f"{task.log_path}.npz")
    assert log.preset == "WIDE" and log.preset_used.r_max_mm == 25.0 and log.preset_used.lvf
    server = DemoServer(port=0, replay=f"{task.log_path}.npz")
    assert server.preset.name == "WIDE" and server.preset.r_max_mm == 25.0
    assert np.allclose(server.ws.robots[1].base_position, ws.robots[1].base_position)


def test_a_seven_joint_arm_from_toml_runs_a_study_trial(tmp_path):
    """examples/seven_joint_arm.toml: R1 is a 7-joint arm given by DH; the start pose is
    solved by IK, an A3 study trial runs on it (13 joints) and its log reads back."""
    import dataclasses

    ex = Path(__file__).resolve().parents[1] / "examples" / "seven_joint_arm.toml"
    ws = load_workspace(ex)
    assert [r.n for r in ws.robots] == [7, 6] and ws.q0.shape == (13,)
    s = ws.robots[0].state(ws.q0[:7])
    assert np.linalg.norm(s.t - ws.suture_site) < 1e-7  # the IK's acceptance (0.1 um)
    task = next(t for t in latin_square_tasks(
        profiles=naive_profiles(1), conditions=("A1", "A2", "A3"), trials=1, seed=0,
        log_dir=tmp_path / "logs", workspace=ws,
    ) if t.condition == "A3")
    rows = run_tasks([dataclasses.replace(task, timeout_s=0.5)])
    assert rows[0]["qp_failures"] == 0 and rows[0]["max_rcm_distance_mm"] < 2.5 + 0.05
    log = load_trial_log(f"{task.log_path}.npz")
    assert log.q.shape[1] == 13 and log.workspace.robots[0].n == 7
    # from the VS050's base position the same arm cannot reach its start pose: a clear error
    import tomllib

    r1 = tomllib.loads(ex.read_text())["workspace"]["R1"]
    with pytest.raises(ConfigError) as e:
        workspace_from_table({"R1": {k: v for k, v in r1.items() if k != "base_offset_mm"}})
    assert e.value.field == "workspace.R1" and "misses the tip by" in str(e.value)
    # and it exports to a ROS 2 bag with 13 named joints
    from vfkit.interop.mcap_export import export_mcap

    export_mcap(f"{task.log_path}.npz", tmp_path / "seven.mcap")
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(tmp_path / "seven.mcap", "rb") as fh:
        for _, _channel, _, msg in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
            topics=["/vfkit/joint_states"]
        ):
            assert len(msg.name) == 13 and msg.name[6] == "R1_joint7" and msg.name[7] == "R2_joint1"
            assert np.allclose(msg.position, log.q[0])
            break
