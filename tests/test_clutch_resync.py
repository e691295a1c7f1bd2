"""A rejected jump, then a clutch: the re-anchored mapping continues from the target the
guard holds (InputGuard.resync), so teleoperation resumes instead of being rejected forever."""

import numpy as np

from vfkit.objectives import Pose
from vfkit.safety import GuardConfig, InputGuard, SafetySupervisor
from vfkit.teleop import MasterDevice, RelativeMapping, default_camera


class _NoController:
    class joint_limits:  # noqa: N801 - attribute bag
        q_dot_max = np.ones(12)


def _setup():
    cam = default_camera()
    masters = [MasterDevice(position=np.array([-0.1, 0, 0])), MasterDevice(position=np.array([0.1, 0, 0]))]
    start = [Pose(np.array([0.0, 0.0, 0.0]), np.array([1.0, 0, 0, 0])), Pose(np.array([0.02, 0.0, 0.0]), np.array([1.0, 0, 0, 0]))]
    maps = [
        RelativeMapping(camera=cam, motion_scaling=0.5, slave_position=s.t, slave_rotation=s.r,
                        master_position=m.position, master_orientation=m.orientation)
        for s, m in zip(start, masters)
    ]
    return cam, masters, start, maps


def _drive(masters, maps, update, steps_glitch=5):
    """The hand jumps 60 mm (30 mm at the slave) and stays; then clutch, hand back to where
    it was, release, and a small move. Returns the guard's held target of arm 2 after."""
    t = 0.0
    for _ in range(steps_glitch):  # the glitch: rejected, the hand stays there
        masters[1].position = np.array([0.16, 0.0, 0.0])
        update(t)
        t += 1e-3
    masters[1].clutch = True
    update(t)
    t += 1e-3
    masters[1].position = np.array([0.05, 0.0, 0.0])  # repositioned while clutched
    update(t)
    t += 1e-3
    masters[1].clutch = False
    update(t)
    t += 1e-3
    for _ in range(10):  # a slow 1 mm (master) move after the release
        masters[1].position = masters[1].position + np.array([0.0001, 0.0, 0.0])
        update(t)
        t += 1e-3
    return t


def test_clutch_after_a_rejected_jump_resumes_with_resync():
    cam, masters, start, maps = _setup()
    sup = SafetySupervisor(_NoController(), start, config=GuardConfig())
    held_before = sup.guard.targets[1].t.copy()

    def update(t):
        sup.guard.update(t, sup.follow_mappings(maps, masters, t))

    _drive(masters, maps, update)
    assert sup.counts["position_jump"] >= 1 and sup.counts["resync"] == 1
    # the slave target moved on from where it was held: 1 mm master = 0.5 mm slave
    moved = sup.guard.targets[1].t - held_before
    assert 0.4e-3 < np.linalg.norm(moved) < 0.6e-3, moved
    # and the last packet was accepted (no rejection after the release)
    out = sup.guard.update(1.0, sup.follow_mappings(maps, masters, 1.0))
    assert out.rejected == (None, None)


def test_without_resync_the_same_session_stays_rejected():
    """What happened before: mapping and guard drift apart and every packet is a 'jump'."""
    cam, masters, start, maps = _setup()
    guard = InputGuard(start, config=GuardConfig())

    def update(t):
        guard.update(t, [Pose(*mp.update(m)) for mp, m in zip(maps, masters)])

    t = _drive(masters, maps, update)
    out = guard.update(t, [Pose(*mp.update(m)) for mp, m in zip(maps, masters)])
    assert out.rejected[1] == "position_jump"


def test_demo_warns_when_listening_beyond_loopback():
    from vfkit.viz.commands import host_warning

    assert host_warning("127.0.0.1") is None and host_warning("localhost") is None
    w = host_warning("0.0.0.0")
    assert w and "token" in w and "not encrypted" in w and "0.0.0.0" in w
