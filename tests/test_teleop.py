"""Master side: camera frame, relative mapping with clutch, force feedback signs."""

from __future__ import annotations

import numpy as np
import pytest

from vfkit.errors import ConfigError
from vfkit.quat import axis_angle, qmul
from vfkit.teleop import ForceFeedback, MasterDevice, RelativeMapping, default_camera, guide_error
from vfkit.teleop.master import look_at, rotation_between


def _mapping(scale: float = 0.5) -> tuple[RelativeMapping, MasterDevice]:
    cam = default_camera()
    m = MasterDevice(position=np.array([0.1, 0.0, 0.0]))
    mp = RelativeMapping(
        camera=cam,
        motion_scaling=scale,
        slave_position=np.array([0.0, 0.0, 0.0]),
        slave_rotation=np.array([1.0, 0.0, 0.0, 0.0]),
        master_position=m.position,
        master_orientation=m.orientation,
    )
    return mp, m


def test_camera_looks_at_the_suture_site() -> None:
    cam = default_camera()
    view = -cam.R[:, 2]
    to_site = -cam.position / np.linalg.norm(cam.position)
    assert np.allclose(view, to_site)
    assert np.allclose(cam.R.T @ cam.R, np.eye(3))
    assert np.linalg.det(cam.R) == pytest.approx(1.0)
    assert cam.R[2, 1] > 0  # image up has a world +z component


def test_relative_motion_is_scaled_by_half_in_the_camera_frame() -> None:
    mp, m = _mapping()
    m.position = m.position + np.array([0.02, 0.0, 0.0])  # 20 mm to the image right
    t, _ = mp.update(m)
    assert np.allclose(t, 0.5 * 0.02 * mp.camera.R[:, 0])
    assert np.allclose(mp.master_position_for(t), m.position)


def test_rotation_mapping_and_its_inverse() -> None:
    mp, m = _mapping()
    m.orientation = axis_angle([0, 1, 0], 0.3)
    _, r = mp.update(m)
    # the master rotation about the camera y axis is a slave rotation about R_cam y
    assert np.allclose(r, axis_angle(mp.camera.R[:, 1], 0.3))
    assert np.allclose(mp.master_orientation_for(r), m.orientation)


def test_clutch_decouples_and_reanchors_without_a_jump() -> None:
    mp, m = _mapping()
    m.position = m.position + np.array([0.01, 0, 0])
    t1, _ = mp.update(m)
    m.clutch = True
    m.position = m.position + np.array([0.05, 0.02, 0.0])
    t2, _ = mp.update(m)
    assert np.allclose(t2, t1)
    m.clutch = False
    t3, _ = mp.update(m)
    assert np.allclose(t3, t1)  # re-anchored: no jump on release
    m.position = m.position + np.array([0.0, 0.01, 0.0])
    t4, _ = mp.update(m)
    assert np.allclose(t4 - t3, 0.5 * 0.01 * mp.camera.R[:, 1])


def test_bad_scaling_and_camera_refused() -> None:
    with pytest.raises(ConfigError):
        RelativeMapping(
            camera=default_camera(),
            motion_scaling=0.0,
            slave_position=np.zeros(3),
            slave_rotation=np.array([1.0, 0, 0, 0]),
            master_position=np.zeros(3),
            master_orientation=np.array([1.0, 0, 0, 0]),
        )
    with pytest.raises(ConfigError):
        look_at(position=[0, 0, 1], target=[0, 0, 0], up=[0, 0, 1])


def test_rotation_between() -> None:
    a, b = np.array([1.0, 0, 0]), np.array([0.0, 1.0, 1.0]) / np.sqrt(2)
    r = rotation_between(a, b)
    v = qmul(qmul(r, np.r_[0.0, a]), r * np.array([1, -1, -1, -1]))[1:]
    assert np.allclose(v, b)


def _feedback(guidance: bool = True) -> ForceFeedback:
    return ForceFeedback(
        eta_f=50.0, eta_v=0.5, gamma=0.01, guidance=guidance, r_guide_m=0.01, force_limit_n=3.3
    )


def _two_mappings() -> tuple[RelativeMapping, RelativeMapping]:
    cam = default_camera()
    out = []
    for p in ([0.0, 0.0, 0.0], [0.014, 0.0, 0.003]):
        out.append(
            RelativeMapping(
                camera=cam,
                motion_scaling=0.5,
                slave_position=np.array(p),
                slave_rotation=np.array([1.0, 0, 0, 0]),
                master_position=np.zeros(3),
                master_orientation=np.array([1.0, 0, 0, 0]),
            )
        )
    return out[0], out[1]


def test_guidance_force_reduces_the_guide_error_on_both_masters() -> None:
    """Master 2's force moves R2's tip toward the cylinder; master 1's moves R1's cylinder toward t2."""
    m1, m2 = _two_mappings()
    t1 = np.zeros(3)
    l1 = np.array([0.0, 0.0, 1.0])
    t2 = np.array([0.014, 0.0, 0.003])  # 14 mm from the axis: 4 mm outside the 10 mm guide
    fb = _feedback()
    F1, F2 = fb.forces(mappings=(m1, m2), tips=(t1, t2), l1=l1, master_velocities=(np.zeros(3), np.zeros(3)))
    _, e0 = guide_error(t1, l1, t2, 0.01)
    assert e0 == pytest.approx(0.004)
    # the slave displacement that a small master yield along the force commands
    step = 1e-4
    d2 = 0.5 * m2.camera.R @ (step * F2 / np.linalg.norm(F2))
    d1 = 0.5 * m1.camera.R @ (step * F1 / np.linalg.norm(F1))
    assert abs(guide_error(t1, l1, t2 + d2, 0.01)[1]) < abs(e0)
    assert abs(guide_error(t1 + d1, l1, t2, 0.01)[1]) < abs(e0)
    # inside the guide the force pushes outward
    t2_in = np.array([0.006, 0.0, 0.003])
    _, F2_in = fb.forces(
        mappings=(m1, m2), tips=(t1, t2_in), l1=l1, master_velocities=(np.zeros(3), np.zeros(3))
    )
    assert (m2.camera.R @ F2_in) @ np.array([1.0, 0, 0]) > 0
    # magnitude: eta_f (1 - gamma) * 4 mm slave = 8 mm master -> 0.396 N (tracking error is zero here)
    assert np.linalg.norm(F2) == pytest.approx(50 * 0.99 * 0.008, rel=1e-6)


def test_tracking_force_pulls_the_master_toward_the_slave_and_saturates() -> None:
    m1, m2 = _two_mappings()
    fb = _feedback(guidance=False)  # A1/A2: plain impedance, gamma = 1
    tips = (m1.target_position - np.array([0.0, 0.0, 0.002]), m2.target_position)
    F1, F2 = fb.forces(
        mappings=(m1, m2), tips=tips, l1=np.array([0, 0, 1.0]), master_velocities=(np.zeros(3),) * 2
    )
    moved = 0.5 * m1.camera.R @ F1  # slave direction the force asks for
    assert moved @ (tips[0] - m1.target_position) > 0
    assert np.allclose(F2, 0.0)
    far = (m1.target_position - np.array([0.0, 0.0, 0.5]), m2.target_position)
    F1, _ = fb.forces(
        mappings=(m1, m2), tips=far, l1=np.array([0, 0, 1.0]), master_velocities=(np.zeros(3),) * 2
    )
    assert np.linalg.norm(F1) == pytest.approx(3.3)
    # viscosity opposes the master velocity
    _, Fv = fb.forces(
        mappings=(m1, m2),
        tips=(m1.target_position, m2.target_position),
        l1=np.array([0, 0, 1.0]),
        master_velocities=(np.zeros(3), np.array([0.1, 0.0, 0.0])),
    )
    assert Fv[0] == pytest.approx(-0.05)


def test_feedback_refuses_negative_gains() -> None:
    with pytest.raises(ConfigError):
        ForceFeedback(eta_f=-1.0, eta_v=0.5, gamma=0.01, guidance=True, r_guide_m=0.01, force_limit_n=3.3)
