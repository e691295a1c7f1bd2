"""vfkit.ros2.fastcdr, the hot path's own CDR: every encoder gives the bytes Cyclone DDS's
serialiser and rosbags' give for the same message (up to the padding to 4 octets that
DataWriter.write adds anyway, vfkit.ros2.fastcdr.padded), and every decoder reads back
what rosbags wrote."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("cyclonedds")
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from vfkit.ros2 import (
    fastcdr,  # noqa: E402
    msgs,  # noqa: E402
)

JAZZY = get_typestore(Stores.ROS2_JAZZY)
FRAMES = ("", "master", "R1", "a_longer_frame/é")


def _same(ours: bytes, cy, name: str) -> None:
    theirs = cy.serialize()
    assert fastcdr.padded(ours) == fastcdr.padded(theirs), name
    JAZZY.deserialize_cdr(fastcdr.padded(ours), name)  # rosbags reads it


def _hdr(sec, nsec, frame):
    return msgs.Header(msgs.Time(sec=sec, nanosec=nsec), frame)


def _outcome(f, data):
    try:
        return f(data)
    except (ValueError, UnicodeDecodeError) as exc:
        return type(exc)
    except Exception as exc:  # noqa: BLE001 - struct.error
        return type(exc).__name__


def test_pose_decoder_reads_as_the_cursor_does_malformed_samples_too():
    """``pose_stamped`` at fixed offsets against its field-by-field reference: the values of
    every sample, the error of every truncated or damaged one (the node counts those bad)."""
    rng = np.random.default_rng(7)
    for frame in FRAMES + ("\u00e9\u00e9\u00e9",):
        b = fastcdr.PoseStampedEncoder(frame)(3, 4, rng.normal(size=3).tolist(), rng.normal(size=4).tolist())
        cases = [b, b[:3], b[:15], b[:-1], b[: len(b) // 2], b"\x00\x00" + b[2:]]
        for _ in range(40):
            d = bytearray(b)
            d[int(rng.integers(0, len(d)))] = int(rng.integers(0, 256))
            cases.append(bytes(d))
        for d in cases:
            assert repr(_outcome(fastcdr.pose_stamped, d)) == repr(_outcome(fastcdr._pose_stamped_cursor, d))


@pytest.mark.parametrize("frame", FRAMES)
def test_pose_wrench_joy_encoders(frame):
    rng = np.random.default_rng(len(frame))
    for _ in range(20):
        sec, nsec = int(rng.integers(0, 2**31)), int(rng.integers(0, 10**9))
        p, q = rng.normal(size=3).tolist(), rng.normal(size=4).tolist()  # q as w, x, y, z
        b = fastcdr.PoseStampedEncoder(frame)(sec, nsec, p, q)
        cy = msgs.PoseStamped(
            header=_hdr(sec, nsec, frame),
            pose=msgs.Pose(msgs.Point(*p), msgs.Quaternion(x=q[1], y=q[2], z=q[3], w=q[0])),
        )
        _same(b, cy, "geometry_msgs/msg/PoseStamped")
        assert fastcdr.pose_stamped(b) == (tuple(p), tuple(q), sec + 1e-9 * nsec)
        assert b == fastcdr.pose_stamped_bytes(sec, nsec, frame, p, q)
        f, t = rng.normal(size=3).tolist(), rng.normal(size=3).tolist()
        b = fastcdr.WrenchStampedEncoder(frame)(sec, nsec, f, t)
        cy = msgs.WrenchStamped(header=_hdr(sec, nsec, frame), wrench=msgs.Wrench(msgs.Vector3(*f), msgs.Vector3(*t)))
        _same(b, cy, "geometry_msgs/msg/WrenchStamped")
        assert b == fastcdr.wrench_stamped(sec, nsec, frame, f, t)
        assert fastcdr.wrench_force(b) == tuple(f)
        buttons = rng.integers(-5, 5, size=int(rng.integers(0, 4))).tolist()
        b = fastcdr.JoyEncoder(frame, len(buttons))(sec, nsec, buttons)
        _same(b, msgs.Joy(header=_hdr(sec, nsec, frame), axes=[], buttons=buttons), "sensor_msgs/msg/Joy")
        assert b == fastcdr.joy_bytes(sec, nsec, frame, (), buttons)
        assert fastcdr.joy_buttons(b) == tuple(buttons)


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("n", [0, 1, 6, 7])
def test_joint_state_encoder(frame, n):
    rng = np.random.default_rng(n)
    names = [f"R1_joint{j + 1}" * (1 + j % 3) for j in range(n)]
    enc = fastcdr.JointStateEncoder(frame, names)
    for _ in range(10):
        sec, nsec = int(rng.integers(0, 2**31)), int(rng.integers(0, 10**9))
        q = rng.normal(size=n).tolist()
        b = enc(sec, nsec, q)
        cy = msgs.JointState(header=_hdr(sec, nsec, frame), name=names, position=q, velocity=[], effort=[])
        _same(b, cy, "sensor_msgs/msg/JointState")
        assert b == fastcdr.joint_state_bytes(sec, nsec, frame, names, q)
        assert fastcdr.joint_state(b) == (sec, nsec, tuple(q))
    with pytest.raises(ValueError):
        enc(0, 0, [0.0] * (n + 1))


def test_diagnostic_array():
    rng = np.random.default_rng(3)
    for _ in range(30):
        statuses = []
        for _ in range(int(rng.integers(0, 3))):
            kv = [(f"k{i}" * int(rng.integers(0, 4)), f"{rng.normal():.{int(rng.integers(0, 6))}f}")
                  for i in range(int(rng.integers(0, 5)))]
            statuses.append((int(rng.integers(0, 4)), "vfkit" * int(rng.integers(0, 3)), "stopped: é" * int(rng.integers(0, 2)),
                             "hw", kv))
        sec, nsec = int(rng.integers(0, 2**31)), int(rng.integers(0, 10**9))
        frame = FRAMES[int(rng.integers(0, len(FRAMES)))]
        b = fastcdr.diagnostic_array(sec, nsec, frame, statuses)
        cy = msgs.DiagnosticArray(
            header=_hdr(sec, nsec, frame),
            status=[
                msgs.DiagnosticStatus(level=lv, name=n, message=m, hardware_id=h, values=[msgs.KeyValue(k, v) for k, v in kv])
                for lv, n, m, h, kv in statuses
            ],
        )
        _same(b, cy, "diagnostic_msgs/msg/DiagnosticArray")


def test_joint_state_encoder_without_names():  # a CRTK servo_jp command
    q = [0.1, -0.2, 0.3, 0.4, 0.5, 0.6]
    b = fastcdr.JointStateEncoder("", (), 6)(12, 34, q)
    _same(b, msgs.JointState(header=_hdr(12, 34, ""), position=q), "sensor_msgs/msg/JointState")
    assert fastcdr.joint_state(b) == (12, 34, tuple(q))


def test_joint_state_decoder_remembers_a_layout_and_follows_a_change():
    dec = fastcdr.JointStateDecoder()
    rng = np.random.default_rng(5)
    for names, frame in [(["a", "bb", "ccc"], "R1"), (["a", "bb", "ccc"], "R1"), (["x"] * 6, ""), (["a", "bb", "ccc"], "R1")]:
        for _ in range(3):
            q = rng.normal(size=len(names)).tolist()
            b = fastcdr.JointStateEncoder(frame, names)(7, 8, q)
            assert dec(b) == fastcdr.joint_state(b) == (7, 8, tuple(q))
    b = fastcdr.joint_state_bytes(1, 2, "R1", ["a", "bb", "ccc"], [1.0, 2.0])  # fewer positions, same names
    assert dec(b) == (1, 2, (1.0, 2.0))
    with pytest.raises((ValueError, Exception)):
        dec(b[:20])
