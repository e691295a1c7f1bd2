"""Offscreen rendering of a short logged trial (headless EGL)."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="module")
def trial_log(tmp_path_factory):
    from vfkit.objectives import Pose
    from vfkit.presets import get_preset, make_controller
    from vfkit.viz.trial_log import save_trial_log
    from vfkit.workspace import build_workspace

    ws = build_workspace()
    ctrl = make_controller(get_preset("A3"), ws)
    q = ws.q0.copy()
    s = ctrl.states(q)
    targets = [Pose(s[0].t.copy(), s[0].r.copy()), Pose(s[1].t.copy(), s[1].r.copy())]
    ts, qs = [], []
    for k in range(120):
        t = k * 1e-3
        targets[1] = Pose(s[1].t + np.array([0.0, 0.0, 0.02]) * t, s[1].r)
        q = q + 1e-3 * ctrl.step(q, t, targets).q_dot
        ts.append(t)
        qs.append(q.copy())
    path = tmp_path_factory.mktemp("log") / "trial.npz"
    save_trial_log(path, t=np.array(ts), q=np.array(qs), preset="A3")
    return path


def test_render_frames_not_blank(trial_log, tmp_path):
    import imageio.v3 as iio

    from vfkit.viz.render import render_trial
    from vfkit.viz.trial_log import load_trial_log

    log = load_trial_log(trial_log)
    out = tmp_path / "trial.gif"
    info = render_trial(log, out, fps=25, width=240, height=176, progress=False)
    assert info["frames"] == 3
    frames = iio.imread(out, index=None)
    assert frames.shape[0] == 3 and frames.shape[2] == 480
    for fr in frames:
        left, right = fr[:, :240].astype(float), fr[:, 240:].astype(float)
        assert left.std() > 10.0 and right.std() > 10.0  # both views show something
        assert not np.array_equal(left, right)


def test_cli_render_and_bad_inputs(trial_log, tmp_path):
    from vfkit.cli import main

    out = tmp_path / "v.gif"
    assert main(["render", str(trial_log), "--out", str(out), "--width", "160", "--height", "128",
                 "--max-frames", "2", "--quiet"]) == 0
    assert out.stat().st_size > 1000
    assert main(["render", str(trial_log), "--out", str(tmp_path / "v.avi"), "--quiet"]) == 2
    bad = tmp_path / "bad.npz"
    np.savez(bad, t=np.zeros(3))
    assert main(["render", str(bad), "--out", str(tmp_path / "v2.gif"), "--quiet"]) == 2
