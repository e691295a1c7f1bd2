"""The workspace as data: a trial in a workspace with R2's base moved 5 cm records that
workspace, and the log's reader, `vfkit render` and the scene use it, so R2's shaft is
drawn through its port (the rendered scene's tooltip equals the logged one)."""

import dataclasses

import numpy as np

from vfkit.ik import solve_tip_direction
from vfkit.mjscene import build_scene
from vfkit.presets import get_preset
from vfkit.robots import Robot
from vfkit.sim.loop import TrialSpec, run_trial
from vfkit.sim.operators import naive_profiles
from vfkit.viz.trial_log import load_trial_log
from vfkit.workspace import build_workspace, workspace_from_dict, workspace_to_dict


def _moved(ws, dx=(0.05, 0.0, 0.0)):
    dx = np.asarray(dx)
    r = ws.robots[1]
    moved = Robot(r.name, r.base_position + dx, r.base_rotation, r.instrument)
    s = r.state(ws.q0[6:])
    q2 = solve_tip_direction(moved, tip=s.t, direction=s.l, q0=ws.q0[6:])
    return dataclasses.replace(ws, robots=(ws.robots[0], moved), q0=np.concatenate([ws.q0[:6], q2]))


def test_round_trip():
    ws = build_workspace()
    w2 = workspace_from_dict(workspace_to_dict(ws))
    assert np.array_equal(w2.q0, ws.q0) and np.array_equal(w2.robots[1].base_position, ws.robots[1].base_position)


def test_moved_base_trial_renders_with_its_own_workspace(tmp_path):
    ws = _moved(build_workspace())
    spec = TrialSpec(preset=get_preset("A3"), profile=naive_profiles()[0], seed=1, timeout_s=0.4,
                     log_path=str(tmp_path / "moved"))
    r = run_trial(spec, ws=ws)
    assert r["meta"]["qp_failures"] == 0
    log = load_trial_log(tmp_path / "moved.npz")
    assert log.workspace is not None
    assert np.allclose(log.workspace.robots[1].base_position, ws.robots[1].base_position)
    scene = build_scene(log.workspace)
    default = build_scene(build_workspace())
    tip2 = np.load(tmp_path / "moved.npz")["tip2"]
    for k in (0, len(log.t) // 2, len(log.t) - 1):
        drawn = scene.tooltips(log.q[k])[1]
        assert np.linalg.norm(drawn - tip2[k]) < 1e-9  # drawn where the trial put it
        # the default workspace would have drawn R2's tooltip centimetres away (the old bug)
        assert np.linalg.norm(default.tooltips(log.q[k])[1] - tip2[k]) > 0.01
