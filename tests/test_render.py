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


@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_a_video_is_written_as_its_frames_come_and_appears_whole(tmp_path, monkeypatch, suffix):
    """An .mp4 holds at most a couple of RGB frames at a time whatever the trial's length (a
    GIF its palette frames); the file appears only once written (no partial file left)."""
    import weakref

    from PIL import Image

    from vfkit.viz import render

    alive: set[int] = set()
    peak = [0]
    n = int(np.random.default_rng(7).integers(25, 60))

    def frames(*_args, **_kwargs):
        for i in range(n):
            fr = np.full((32, 48, 3), (5 * i) % 256, dtype=np.uint8)
            alive.add(i)
            weakref.finalize(fr, alive.discard, i)
            peak[0] = max(peak[0], len(alive))
            yield fr
            del fr

    monkeypatch.setattr(render, "render_frames", frames)
    out = tmp_path / f"v{suffix}"
    info = render.render_trial(object(), out, fps=10.0, width=48, height=32)  # type: ignore[arg-type]
    assert info["frames"] == n and out.stat().st_size > 0
    assert [p.name for p in tmp_path.iterdir()] == [out.name]
    if suffix == ".mp4":
        assert peak[0] <= 2, peak
    else:
        assert Image.open(out).n_frames == n
