"""VS050 kinematics: FK against an independent DH model, every Jacobian by finite differences."""

import numpy as np
import pytest
from dqrobotics import DQ
from dqrobotics.robot_modeling import DQ_Kinematics

from conftest import random_q
from vfkit.errors import ConfigError, NonFiniteInputError
from vfkit.quat import axis_angle, rotation_matrix
from vfkit.robots import VS050_DH, Instrument, Robot

N_CONFIGS = 50
FD_STEP = 1e-7
FD_TOL = 1e-6  # central differences at h = 1e-7: truncation ~1e-14, rounding ~1e-9


def dh_fk_numpy(q, base_p, base_r, length):
    """Independent standard-DH homogeneous-transform model (no dqrobotics)."""
    T = np.eye(4)
    T[:3, :3] = rotation_matrix(base_r)
    T[:3, 3] = base_p
    for j in range(6):
        th = VS050_DH[0, j] + q[j]
        d, a, al = VS050_DH[1, j], VS050_DH[2, j], VS050_DH[3, j]
        A = np.array(
            [
                [np.cos(th), -np.sin(th) * np.cos(al), np.sin(th) * np.sin(al), a * np.cos(th)],
                [np.sin(th), np.cos(th) * np.cos(al), -np.cos(th) * np.sin(al), a * np.sin(th)],
                [0, np.sin(al), np.cos(al), d],
                [0, 0, 0, 1],
            ]
        )
        T = T @ A
    tip = T[:3, 3] + length * T[:3, 2]
    return tip, T[:3, 2]


@pytest.fixture(scope="module")
def robot():
    return Robot("R", np.array([0.1, -0.2, 0.3]), axis_angle([0.3, 0.2, 1.0], 0.7), Instrument(0.25))


def test_flange_at_zero_matches_reference():
    r = Robot("R", instrument=Instrument(length_m=0.25))
    s = r.state(np.zeros(6))
    # docs/paper.md (robot): at q = 0 the flange is at (-0.01, 0, 0.92) m; the shaft points up
    np.testing.assert_allclose(s.shaft_start, [-0.01, 0.0, 0.92], atol=1e-12)
    np.testing.assert_allclose(s.t, [-0.01, 0.0, 1.17], atol=1e-12)


def test_fk_matches_independent_dh_model(robot):
    rng = np.random.default_rng(1)
    for _ in range(N_CONFIGS):
        q = random_q(rng, robot)
        s = robot.state(q)
        tip, z = dh_fk_numpy(q, robot.base_position, robot.base_rotation, 0.25)
        np.testing.assert_allclose(s.t, tip, atol=1e-12)
        np.testing.assert_allclose(s.l, z, atol=1e-12)
        np.testing.assert_allclose(s.m, np.cross(s.t, s.l), atol=1e-12)
        np.testing.assert_allclose(s.shaft_start, s.t - 0.25 * s.l, atol=1e-12)


@pytest.mark.parametrize("name", ["t", "l", "m", "shaft_start", "r"])
def test_jacobians_finite_differences(robot, name):
    jac = {"t": "J_t", "l": "J_l", "m": "J_m", "shaft_start": "J_shaft_start", "r": "J_r"}[name]
    rng = np.random.default_rng(2)
    for _ in range(N_CONFIGS):
        q = random_q(rng, robot)
        J = getattr(robot.state(q), jac)
        fd = np.zeros_like(J)
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = FD_STEP
            fd[:, j] = (getattr(robot.state(q + dq), name) - getattr(robot.state(q - dq), name)) / (
                2 * FD_STEP
            )
        np.testing.assert_allclose(J, fd, atol=FD_TOL)


def test_angular_velocity_jacobian_integrates_rotation(robot):
    rng = np.random.default_rng(3)
    for _ in range(N_CONFIGS):
        q = random_q(rng, robot)
        s = robot.state(q)
        qd = rng.normal(size=6)
        h = 1e-7
        R0 = rotation_matrix(robot.state(q - h * qd).r)
        R1 = rotation_matrix(robot.state(q + h * qd).r)
        Omega = (R1 - R0) / (2 * h) @ rotation_matrix(s.r).T
        w = np.array([Omega[2, 1], Omega[0, 2], Omega[1, 0]])
        np.testing.assert_allclose(robot.angular_velocity_jacobian(s) @ qd, w, atol=1e-6)


def test_translation_and_line_jacobians_match_dqrobotics(robot):
    """Our 3-vector Jacobians equal dqrobotics' translation/line Jacobians (rows 1:4)."""
    rng = np.random.default_rng(4)
    kin = robot.kinematics
    for _ in range(N_CONFIGS):
        q = random_q(rng, robot)
        s = robot.state(q)
        x = kin.fkm(q)
        J = kin.pose_jacobian(q)
        Jt = DQ_Kinematics.translation_jacobian(J, x)
        np.testing.assert_allclose(s.J_t, Jt[1:4], atol=1e-12)
        Jline = DQ_Kinematics.line_jacobian(J, x, DQ([0, 0, 0, 1]))
        np.testing.assert_allclose(s.J_l, Jline[1:4], atol=1e-12)
        np.testing.assert_allclose(s.J_m, Jline[5:8], atol=1e-12)


def test_bad_inputs_refused(robot):
    with pytest.raises(NonFiniteInputError, match="q"):
        robot.state(np.array([0, 0, np.nan, 0, 0, 0.0]))
    with pytest.raises(ConfigError, match="shape"):
        robot.state(np.zeros(5))
    with pytest.raises(ConfigError, match="base_rotation"):
        Robot("X", base_rotation=np.array([1.0, 1.0, 0, 0]))
    with pytest.raises(ConfigError, match="length_m"):
        Instrument(length_m=-1.0)
