"""The few standard ROS 2 message types vfkit exports, as ``ros2msg`` text and CDR bytes.

Definitions are those of the ROS 2 interface packages (std_msgs, geometry_msgs,
sensor_msgs, tf2_msgs, builtin_interfaces) without their comments, laid out as rosbag2
embeds them in an MCAP schema: the type's own fields, then each type it uses after a line
of 80 ``=`` and ``MSG: package/Type``.

Messages are serialised as ROS 2 does (classic little-endian CDR, XCDR1): a 4-byte
encapsulation header ``00 01 00 00``, then the fields in order, each primitive aligned to
its own size (8 for float64) counted from the end of that header; a string is a uint32
length that counts its terminating NUL, the bytes and the NUL; a sequence is a uint32
count then its elements (no padding before the elements of an empty sequence).
See docs/export.md.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from typing import Any

from vfkit.errors import ConfigError

#: CDR, little endian (the representation identifier of ROS 2's default serialisation)
ENCAPSULATION = b"\x00\x01\x00\x00"

_SEP = "=" * 80

_TIME = "int32 sec\nuint32 nanosec\n"
_HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
_VECTOR3 = "float64 x\nfloat64 y\nfloat64 z\n"
_POINT = "float64 x\nfloat64 y\nfloat64 z\n"
_QUATERNION = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
_POSE = "Point position\nQuaternion orientation\n"
_WRENCH = "Vector3 force\nVector3 torque\n"
_TRANSFORM = "Vector3 translation\nQuaternion rotation\n"
_TRANSFORM_STAMPED = "std_msgs/Header header\nstring child_frame_id\nTransform transform\n"

_DEPENDENCIES = {
    "std_msgs/Header": _HEADER,
    "builtin_interfaces/Time": _TIME,
    "geometry_msgs/Pose": _POSE,
    "geometry_msgs/Point": _POINT,
    "geometry_msgs/Quaternion": _QUATERNION,
    "geometry_msgs/Wrench": _WRENCH,
    "geometry_msgs/Vector3": _VECTOR3,
    "geometry_msgs/Transform": _TRANSFORM,
    "geometry_msgs/TransformStamped": _TRANSFORM_STAMPED,
}


def _full_text(own: str, deps: Sequence[str]) -> str:
    parts = [own]
    for name in deps:
        parts.append(f"{_SEP}\nMSG: {name}\n{_DEPENDENCIES[name]}")
    return "".join(p if p.endswith("\n") else p + "\n" for p in parts)


#: schema name -> ros2msg text (with its dependencies), what an MCAP Schema record holds
DEFINITIONS: dict[str, str] = {
    "std_msgs/msg/Float64": "float64 data\n",
    "std_msgs/msg/String": "string data\n",
    "geometry_msgs/msg/PoseStamped": _full_text(
        "std_msgs/Header header\nPose pose\n",
        ("std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Pose", "geometry_msgs/Point",
         "geometry_msgs/Quaternion"),
    ),
    "geometry_msgs/msg/WrenchStamped": _full_text(
        "std_msgs/Header header\nWrench wrench\n",
        ("std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Wrench", "geometry_msgs/Vector3"),
    ),
    "sensor_msgs/msg/JointState": _full_text(
        "std_msgs/Header header\n\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
        ("std_msgs/Header", "builtin_interfaces/Time"),
    ),
    "tf2_msgs/msg/TFMessage": _full_text(
        "geometry_msgs/TransformStamped[] transforms\n",
        ("geometry_msgs/TransformStamped", "std_msgs/Header", "builtin_interfaces/Time",
         "geometry_msgs/Transform", "geometry_msgs/Vector3", "geometry_msgs/Quaternion"),
    ),
}

#: the RIHS01 type-description hash of each type (what Jazzy's rosbag2 records as a
#: channel's ``topic_type_hash``); the same in Humble, Jazzy and later (checked by the tests)
TYPE_HASHES: dict[str, str] = {
    "std_msgs/msg/Float64":
        "RIHS01_705ba9c3d1a09df43737eb67095534de36fd426c0587779bda2bc51fe790182a",
    "std_msgs/msg/String":
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
    "geometry_msgs/msg/PoseStamped":
        "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
    "geometry_msgs/msg/WrenchStamped":
        "RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77",
    "sensor_msgs/msg/JointState":
        "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
    "tf2_msgs/msg/TFMessage":
        "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
}


class CdrWriter:
    """One CDR-encoded message, built field by field (little endian)."""

    def __init__(self) -> None:
        self.buf = bytearray(ENCAPSULATION)

    def _align(self, n: int) -> None:
        pad = -(len(self.buf) - 4) % n
        if pad:
            self.buf.extend(b"\x00" * pad)

    def int32(self, v: int) -> None:
        self._align(4)
        self.buf.extend(struct.pack("<i", v))

    def uint32(self, v: int) -> None:
        self._align(4)
        self.buf.extend(struct.pack("<I", v))

    def float64(self, *v: float) -> None:
        self._align(8)
        self.buf.extend(struct.pack(f"<{len(v)}d", *v))

    def string(self, s: str) -> None:
        b = s.encode("utf-8")
        self.uint32(len(b) + 1)
        self.buf.extend(b)
        self.buf.append(0)

    def string_seq(self, items: Sequence[str]) -> None:
        self.uint32(len(items))
        for s in items:
            self.string(s)

    def float64_seq(self, values: Sequence[float]) -> None:
        self.uint32(len(values))
        if len(values):
            self.float64(*values)

    def header(self, stamp_ns: int, frame_id: str) -> None:
        sec, nanosec = stamp(stamp_ns)
        self.int32(sec)
        self.uint32(nanosec)
        self.string(frame_id)

    def bytes(self) -> bytes:
        return bytes(self.buf)


def stamp(t_ns: int) -> tuple[int, int]:
    """builtin_interfaces/Time (sec, nanosec) of a time in ns (sec must fit an int32)."""
    sec, nanosec = divmod(int(t_ns), 1_000_000_000)
    if not -(2**31) <= sec < 2**31:
        raise ConfigError("stamp", t_ns, "a time whose seconds fit builtin_interfaces/Time's int32")
    return sec, nanosec


def float64_msg(v: float) -> bytes:
    """std_msgs/msg/Float64."""
    return ENCAPSULATION + struct.pack("<d", v)


def string_msg(s: str) -> bytes:
    """std_msgs/msg/String."""
    w = CdrWriter()
    w.string(s)
    return w.bytes()


class PoseStampedEncoder:
    """geometry_msgs/msg/PoseStamped with a fixed frame_id (one struct for the layout)."""

    def __init__(self, frame_id: str) -> None:
        w = CdrWriter()
        w.header(0, frame_id)
        w._align(8)
        self._frame = bytes(w.buf[12:])  # frame_id and the padding after sec, nanosec
        self._s = struct.Struct(f"<4siI{len(self._frame)}s7d")

    def __call__(self, stamp_ns: int, p: Sequence[float], q_xyzw: Sequence[float]) -> bytes:
        sec, nanosec = stamp(stamp_ns)
        return self._s.pack(ENCAPSULATION, sec, nanosec, self._frame, *p, *q_xyzw)


class WrenchStampedEncoder:
    """geometry_msgs/msg/WrenchStamped with a fixed frame_id."""

    def __init__(self, frame_id: str) -> None:
        w = CdrWriter()
        w.header(0, frame_id)
        w._align(8)
        self._frame = bytes(w.buf[12:])
        self._s = struct.Struct(f"<4siI{len(self._frame)}s6d")

    def __call__(self, stamp_ns: int, force: Sequence[float], torque: Sequence[float]) -> bytes:
        sec, nanosec = stamp(stamp_ns)
        return self._s.pack(ENCAPSULATION, sec, nanosec, self._frame, *force, *torque)


class JointStateEncoder:
    """sensor_msgs/msg/JointState with fixed names and frame_id; effort left empty."""

    def __init__(self, names: Sequence[str], frame_id: str = "") -> None:
        self.names = tuple(names)
        self.frame_id = frame_id

    def __call__(self, stamp_ns: int, position: Sequence[float], velocity: Sequence[float]) -> bytes:
        w = CdrWriter()
        w.header(stamp_ns, self.frame_id)
        w.string_seq(self.names)
        w.float64_seq(position)
        w.float64_seq(velocity)
        w.float64_seq(())
        return w.bytes()


def tf_message(
    stamp_ns: int, transforms: Sequence[tuple[str, str, Sequence[float], Sequence[float]]]
) -> bytes:
    """tf2_msgs/msg/TFMessage of (parent frame, child frame, translation m, rotation x y z w)."""
    w = CdrWriter()
    w.uint32(len(transforms))
    for parent, child, p, q in transforms:
        w.header(stamp_ns, parent)
        w.string(child)
        w.float64(*p)
        w.float64(*q)
    return w.bytes()


def quaternion_xyzw(r_wxyz: Any) -> tuple[float, float, float, float]:
    """ROS order (x, y, z, w) of a vfkit quaternion (w, x, y, z), normalised, w >= 0."""
    w, x, y, z = (float(v) for v in r_wxyz)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if w < 0:
        n = -n
    return x / n, y / n, z / n, w / n
