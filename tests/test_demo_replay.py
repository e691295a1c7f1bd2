"""`vfkit demo --replay`: the time slider drives the scene from the logged q (no browser
needed: the slider is set on the server, as a page would set it)."""

import socket
import time

import numpy as np
import pytest

from vfkit.errors import InputFormatError
from vfkit.viz.demo import DemoServer
from vfkit.viz.trial_log import load_trial_log, save_trial_log
from vfkit.workspace import build_workspace


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture()
def short_log(tmp_path):
    ws = build_workspace()
    t = np.linspace(0.0, 2.0, 201)
    q = np.tile(ws.q0, (t.size, 1))
    q[:, 6] += 0.05 * t  # R2's first joint turns by 0.1 rad over the log
    path = tmp_path / "trial.npz"
    save_trial_log(path, t=t, q=q, preset="A3")
    return path, ws, t, q


def test_replay_slider_moves_the_scene(short_log):
    path, ws, t, q = short_log
    srv = DemoServer(host="127.0.0.1", port=_free_port(), preset="A3", replay=path)
    srv.start()
    try:
        srv._play.value = False
        tips = {}
        for time_s in (0.0, 2.0, 1.0):
            srv._time_slider.value = time_s
            deadline = time.time() + 5.0
            want = ws.robots[1].state(load_trial_log(path).q_at(time_s)[6:]).t
            while time.time() < deadline:
                with srv.lock:
                    got = srv.readout.tips[1].copy()
                if np.allclose(got, want, atol=1e-9):
                    break
                time.sleep(0.05)
            np.testing.assert_allclose(got, want, atol=1e-9)
            tips[time_s] = got
        # the slider really moved R2's tooltip, and t = 1 s is between the ends (interpolated)
        assert np.linalg.norm(tips[2.0] - tips[0.0]) > 1e-3
        mid = ws.robots[1].state(0.5 * (q[0, 6:] + q[-1, 6:])).t
        np.testing.assert_allclose(tips[1.0], mid, atol=1e-9)
        # no controller thread runs in replay mode
        assert all(th.name != "vfkit-ctrl" for th in srv._threads)
    finally:
        srv.stop()


def test_replay_refuses_a_bad_log(tmp_path):
    bad = tmp_path / "bad.npz"
    np.savez(bad, t=np.array([0.0, 1.0]), q=np.zeros((2, 5)))
    with pytest.raises(InputFormatError, match="q has shape"):
        DemoServer(host="127.0.0.1", port=_free_port(), preset="A3", replay=bad)
