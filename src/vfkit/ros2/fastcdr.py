"""The live loop's hot messages as CDR bytes without Cyclone's Python serialiser.

Cyclone DDS's Python binding serialises and deserialises a sample field by field in Python
(tens of microseconds for a JointState); at 1 kHz with six subscriptions and four
publications that is most of the millisecond. The node and the stand-ins therefore write
every message they send each cycle from ``struct`` layouts (the ``*Encoder`` classes fix a
message's layout once, for a frame_id and joint names; the same bytes as Cyclone's and
rosbags' serialisers, tested in tests/test_ros2_fastcdr.py) and, of all the samples that
arrived on a topic since the last cycle, decode only the newest.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import Any, NoReturn

import numpy as np
from cyclonedds.core import InstanceState, SampleState, ViewState

from vfkit.interop.ros2_messages import CdrWriter

try:  # the binding's C entry points (cyclonedds 11)
    from cyclonedds._clayer import ddspy_take, ddspy_write
except ImportError:  # pragma: no cover - another binding version: the slow, safe path
    ddspy_take = ddspy_write = None

HEADER = b"\x00\x01\x00\x00"  # XCDR1, little endian
_MASK = SampleState.Any | ViewState.Any | InstanceState.Any


class RawEndpoint:
    """An endpoint of another transport (``vfkit.ros2.transport``: rclpy) that takes and
    writes CDR bytes itself: the take and write functions here hand such an endpoint on to
    these methods, so the live node's code is the same on either transport."""

    __slots__ = ()

    def write_bytes(self, data: bytes) -> None:
        raise TypeError(f"{type(self).__name__} is not a writer")

    def take_newest(self, n: int = 64) -> tuple[bytes | None, int, int]:
        raise TypeError(f"{type(self).__name__} is not a reader")

    def take_with_info(self, n: int = 64) -> list[tuple[bytes, Any]]:
        raise TypeError(f"{type(self).__name__} is not a reader")

    def publication_count(self) -> int:
        raise TypeError(f"{type(self).__name__} is not a reader")


def _failed(ret: int, doing: str) -> NoReturn:
    """Cyclone's return code ``ret`` (< 0) of ``doing`` as its DDSException."""
    from cyclonedds.core import DDSException

    raise DDSException(ret, doing)


def _string(s: str, offset: int) -> tuple[bytes, int]:
    b = s.encode() + b"\x00"
    pad = -offset % 4
    out = b"\x00" * pad + struct.pack("<I", len(b)) + b
    return out, offset + len(out)


def float64_multiarray(values: Sequence[float]) -> bytes:
    """std_msgs/msg/Float64MultiArray with an empty layout."""
    n = len(values)
    # dim count, data_offset, data count at 0, 4, 8; doubles from 12, aligned to 16
    body = struct.pack("<III", 0, 0, n)
    if n:
        body += b"\x00" * 4 + struct.pack(f"<{n}d", *values)
    return HEADER + body


def wrench_stamped(
    sec: int, nanosec: int, frame_id: str, force: Sequence[float], torque: Sequence[float]
) -> bytes:
    """geometry_msgs/msg/WrenchStamped."""
    body = struct.pack("<iI", sec, nanosec)
    s, off = _string(frame_id, len(body))
    body += s
    body += b"\x00" * (-off % 8)
    body += struct.pack("<6d", *force, *torque)
    return HEADER + body


def padded(data: bytes) -> bytes:
    """What DataWriter.write hands the C layer: the bytes padded to a multiple of 4."""
    return data.ljust((len(data) + 3) & ~3, b"\x00")


def write_raw(writer: Any, data: bytes) -> None:
    """Write pre-serialised CDR bytes on a Cyclone DataWriter (or a ``RawEndpoint``)."""
    if isinstance(writer, RawEndpoint):
        writer.write_bytes(data)
        return
    if ddspy_write is None:  # pragma: no cover
        writer.write(type(writer.data_type).deserialize(data))
        return
    ret = ddspy_write(writer._ref, padded(data))  # noqa: SLF001
    if ret < 0:
        _failed(ret, f"writing on {writer!r}")


class Frame:
    """One message's CDR bytes in a buffer that the live loop updates in place and writes as
    it is: its ``n`` doubles (``values``, a float64 view, 8-byte aligned in memory so that
    compiled code writes them directly) and, for a stamped message, its stamp (``stamp``:
    sec, nanosec). Made from the encoded bytes of one sample whose doubles are ``probe``
    (found in the bytes, once); everything else of the message (frame_id, names, the empty
    sequences) stays as encoded. ``write_frame`` hands the buffer to Cyclone, which copies
    it: the buffer can be changed again right after (tests/test_ros2_cycle.py)."""

    __slots__ = ("buf", "values", "stamp")

    def __init__(self, data: bytes, probe: Sequence[float], *, stamped: bool) -> None:
        data = padded(data)
        packed = struct.pack(f"<{len(probe)}d", *probe)
        at = data.find(packed)
        if at < 0 or data.find(packed, at + 1) >= 0 or (at - 4) % 8:
            raise ValueError("the probe values are not found once, 8-aligned, in the encoded message")
        # float64 storage (8-byte aligned), 4 bytes ahead of the message: its body starts 8-aligned
        back = np.zeros((len(data) + 4 + 7) // 8, dtype=np.float64).view(np.uint8)
        self.buf = back[4 : 4 + len(data)]
        self.buf[:] = np.frombuffer(data, dtype=np.uint8)
        self.values = self.buf[at : at + len(packed)].view("<f8")
        self.stamp = self.buf[4:12].view("<u4") if stamped else None

    @classmethod
    def float64_multiarray(cls, n: int) -> Frame:
        probe = _probe(n)
        return cls(float64_multiarray(probe), probe, stamped=False)

    @classmethod
    def wrench_stamped(cls, frame_id: str) -> Frame:
        """The force's three doubles as ``values`` (the torque stays zero)."""
        probe = _probe(3)
        return cls(WrenchStampedEncoder(frame_id)(0, 0, probe, (0.0, 0.0, 0.0)), probe, stamped=True)

    @classmethod
    def joint_state(cls, frame_id: str, names: Sequence[str], n: int | None = None) -> Frame:
        enc = JointStateEncoder(frame_id, names, n)
        probe = _probe(enc.n)
        return cls(enc(0, 0, probe), probe, stamped=True)

    def bytes(self) -> bytes:
        return self.buf.tobytes()


def _probe(n: int) -> tuple[float, ...]:
    """n doubles whose bytes occur nowhere else in a small message."""
    return tuple(-1.2345678901234567e-300 * (i + 3) for i in range(n))


def write_frame(writer: Any, frame: Frame) -> None:
    """Write a ``Frame``'s buffer (already a multiple of 4 bytes) on a Cyclone DataWriter
    (or a ``RawEndpoint``: a copy of the buffer as bytes)."""
    if isinstance(writer, RawEndpoint):
        writer.write_bytes(frame.buf.tobytes())
        return
    if ddspy_write is None:  # pragma: no cover
        write_raw(writer, frame.bytes())
        return
    ret = ddspy_write(writer._ref, frame.buf)  # noqa: SLF001
    if ret < 0:
        _failed(ret, f"writing on {writer!r}")


def take_newest_bytes(reader: Any, n: int = 64) -> tuple[bytes | None, int]:
    """(the newest valid sample's CDR bytes, how many arrived) without deserialising."""
    if isinstance(reader, RawEndpoint):
        return reader.take_newest(n)[:2]  # type: ignore[return-value]
    if ddspy_take is None:  # pragma: no cover
        got = [x for x in reader.take(N=n) if getattr(getattr(x, "sample_info", None), "valid_data", True)]
        return (got[-1].serialize() if got else None), len(got)
    ret = ddspy_take(reader._ref, _MASK, n)  # noqa: SLF001
    if isinstance(ret, int):
        _failed(ret, f"taking from {reader!r}")
    valid = [data for data, info in ret if info.valid_data]
    return (valid[-1] if valid else None), len(valid)


class _Cursor:
    """Reads CDR fields in order, aligning each to its size from the end of the 4-byte header."""

    __slots__ = ("b", "o")

    def __init__(self, b: bytes) -> None:
        if len(b) < 4 or b[1] != 1:
            raise ValueError("not little-endian XCDR1 data")
        self.b = b
        self.o = 4

    def _al(self, n: int) -> None:
        self.o += -(self.o - 4) % n

    def u32(self) -> int:
        self._al(4)
        (v,) = struct.unpack_from("<I", self.b, self.o)
        self.o += 4
        return int(v)

    def i32(self) -> int:
        self._al(4)
        (v,) = struct.unpack_from("<i", self.b, self.o)
        self.o += 4
        return int(v)

    def string(self) -> str:
        n = self.u32()
        s = self.b[self.o : self.o + n - 1].decode()
        self.o += n
        return s

    def f64s(self, n: int) -> tuple[float, ...]:
        if n == 0:
            return ()
        self._al(8)
        v = struct.unpack_from(f"<{n}d", self.b, self.o)
        self.o += 8 * n
        return v

    def i32s(self, n: int) -> tuple[int, ...]:
        if n == 0:
            return ()
        self._al(4)
        v = struct.unpack_from(f"<{n}i", self.b, self.o)
        self.o += 4 * n
        return v


def joint_state(data: bytes) -> tuple[int, int, tuple[float, ...]]:
    """(stamp sec, nanosec, positions) of a sensor_msgs/msg/JointState."""
    c = _Cursor(data)
    sec, nsec = c.i32(), c.u32()
    c.string()
    for _ in range(c.u32()):
        c.string()
    pos = c.f64s(c.u32())
    return sec, nsec, pos


class JointStateDecoder:
    """``joint_state`` for one topic's samples: a driver sends the same frame_id and names
    each time, so the layout up to the positions is remembered and a sample with the same
    bytes there is read with one ``struct.unpack_from`` (anything else: the full decode)."""

    __slots__ = ("_mid", "_off", "_end", "_s")

    def __init__(self) -> None:
        self._mid = b""
        self._off = self._end = 0
        self._s: struct.Struct | None = None

    def __call__(self, data: bytes) -> tuple[int, int, tuple[float, ...]]:
        s = self._s
        if s is not None and len(data) >= self._end and data[1] == 1 and data[12 : self._off] == self._mid:
            sec, nsec = _STAMP.unpack_from(data, 4)
            return sec, nsec, s.unpack_from(data, self._off)
        out = joint_state(data)
        c = _Cursor(data)  # where the positions start, for the next sample
        c.i32()
        c.u32()
        c.string()
        for _ in range(c.u32()):
            c.string()
        n = c.u32()
        if n:
            c._al(8)  # noqa: SLF001
        self._off, self._mid = c.o, bytes(data[12 : c.o])
        self._s = struct.Struct(f"<{n}d")
        self._end = c.o + 8 * n
        return out


_STAMP = struct.Struct("<iI")


_POSE_HEAD = struct.Struct("<iII")  # sec, nanosec, the frame_id's length (from byte 4)
_POSE_7D = struct.Struct("<7d")


def pose_stamped(data: bytes) -> tuple[tuple[float, float, float], tuple[float, float, float, float], float]:
    """(position, orientation as w, x, y, z, stamp s) of a geometry_msgs/msg/PoseStamped.

    The fields at their offsets (two ``unpack_from``), as ``_Cursor`` reads them in order: the
    same values and the same errors for a malformed sample (a master's pose arrives every
    cycle; the cursor took 3 us of the cycle's CPU for it, this about a fifth of that)."""
    if len(data) < 4 or data[1] != 1:
        raise ValueError("not little-endian XCDR1 data")
    sec, nsec, n = _POSE_HEAD.unpack_from(data, 4)
    o = 16 + n
    data[16 : o - 1].decode()  # the frame_id (as _Cursor.string: a bad one is an error)
    o += -(o - 4) % 8
    x, y, z, qx, qy, qz, qw = _POSE_7D.unpack_from(data, o)
    return (x, y, z), (qw, qx, qy, qz), sec + 1e-9 * nsec


def _pose_stamped_cursor(data: bytes) -> tuple[tuple[float, ...], tuple[float, ...], float]:
    """``pose_stamped`` field by field (its reference, tests/test_ros2_fastcdr.py)."""
    c = _Cursor(data)
    sec = c.i32()
    nsec = c.u32()
    c.string()
    x, y, z, qx, qy, qz, qw = c.f64s(7)
    return (x, y, z), (qw, qx, qy, qz), sec + 1e-9 * nsec


def joy_buttons(data: bytes) -> tuple[int, ...]:
    """The buttons of a sensor_msgs/msg/Joy."""
    c = _Cursor(data)
    c.i32()
    c.u32()
    c.string()
    n_axes = c.u32()
    if n_axes:
        c._al(4)  # noqa: SLF001
        c.o += 4 * n_axes
    return c.i32s(c.u32())


def float64_data(data: bytes) -> tuple[float, ...]:
    """The data of a std_msgs/msg/Float64MultiArray."""
    c = _Cursor(data)
    for _ in range(c.u32()):
        c.string()
        c.u32()
        c.u32()
    c.u32()  # data_offset
    return c.f64s(c.u32())


def _writer(sec: int, nanosec: int, frame_id: str) -> Any:
    w = CdrWriter()
    w.int32(sec)
    w.uint32(nanosec)
    w.string(frame_id)
    return w


def joint_state_bytes(
    sec: int, nanosec: int, frame_id: str, names: Sequence[str], positions: Sequence[float]
) -> bytes:
    """sensor_msgs/msg/JointState with positions only (empty velocity and effort)."""
    w = _writer(sec, nanosec, frame_id)
    w.string_seq(names)
    w.float64_seq(positions)
    w.float64_seq(())
    w.float64_seq(())
    return w.bytes()  # type: ignore[no-any-return]


def pose_stamped_bytes(
    sec: int, nanosec: int, frame_id: str, position: Sequence[float], wxyz: Sequence[float]
) -> bytes:
    """geometry_msgs/msg/PoseStamped from a position and a (w, x, y, z) quaternion."""
    w = _writer(sec, nanosec, frame_id)
    w.float64(*position, wxyz[1], wxyz[2], wxyz[3], wxyz[0])
    return w.bytes()  # type: ignore[no-any-return]


def joy_bytes(sec: int, nanosec: int, frame_id: str, axes: Sequence[float], buttons: Sequence[int]) -> bytes:
    """sensor_msgs/msg/Joy."""
    w = _writer(sec, nanosec, frame_id)
    w.uint32(len(axes))
    if axes:
        w.buf.extend(struct.pack(f"<{len(axes)}f", *axes))
    w.uint32(len(buttons))
    if buttons:
        w.buf.extend(struct.pack(f"<{len(buttons)}i", *buttons))
    return w.bytes()  # type: ignore[no-any-return]


# -- the stand-ins' and the node's hot encoders: the layout fixed once, one struct.pack a sample


def _prefix(frame_id: str) -> Any:
    """A CdrWriter holding a header with stamp 0 and ``frame_id`` (to lay out what follows)."""
    return _writer(0, 0, frame_id)


class PoseStampedEncoder:
    """geometry_msgs/msg/PoseStamped with a fixed frame_id: ``(sec, nanosec, position, wxyz)``."""

    def __init__(self, frame_id: str) -> None:
        w = _prefix(frame_id)
        w._align(8)  # noqa: SLF001
        mid = bytes(w.buf[12:])  # frame_id and the padding after sec, nanosec
        self._s = struct.Struct(f"<4siI{len(mid)}s7d")
        self._mid = mid

    def __call__(self, sec: int, nanosec: int, position: Sequence[float], wxyz: Sequence[float]) -> bytes:
        x, y, z = position
        w, qx, qy, qz = wxyz
        return self._s.pack(HEADER, sec, nanosec, self._mid, x, y, z, qx, qy, qz, w)


class WrenchStampedEncoder:
    """geometry_msgs/msg/WrenchStamped with a fixed frame_id: ``(sec, nanosec, force, torque)``."""

    def __init__(self, frame_id: str) -> None:
        w = _prefix(frame_id)
        w._align(8)  # noqa: SLF001
        self._mid = bytes(w.buf[12:])
        self._s = struct.Struct(f"<4siI{len(self._mid)}s6d")

    def __call__(self, sec: int, nanosec: int, force: Sequence[float], torque: Sequence[float]) -> bytes:
        return self._s.pack(HEADER, sec, nanosec, self._mid, *force, *torque)


class JointStateEncoder:
    """sensor_msgs/msg/JointState with fixed frame_id and names, positions only (empty
    velocity and effort): ``(sec, nanosec, positions)`` with ``n`` positions (default: one
    a name; a CRTK ``servo_jp`` command has no names)."""

    def __init__(self, frame_id: str, names: Sequence[str], n: int | None = None) -> None:
        w = _prefix(frame_id)
        w.string_seq(names)
        self.n = n = len(names) if n is None else n
        w.uint32(n)
        if n:
            w._align(8)  # noqa: SLF001
        self._mid = bytes(w.buf[12:])
        self._s = struct.Struct(f"<4siI{len(self._mid)}s{n}dII")  # then velocity, effort: 0 each

    def __call__(self, sec: int, nanosec: int, positions: Sequence[float]) -> bytes:
        if len(positions) != self.n:
            raise ValueError(f"{len(positions)} positions for {self.n} joint names")
        return self._s.pack(HEADER, sec, nanosec, self._mid, *positions, 0, 0)


class JoyEncoder:
    """sensor_msgs/msg/Joy with a fixed frame_id, no axes and ``n_buttons`` buttons:
    ``(sec, nanosec, buttons)``."""

    def __init__(self, frame_id: str, n_buttons: int) -> None:
        w = _prefix(frame_id)
        w.uint32(0)  # axes
        w.uint32(n_buttons)
        self.n = n_buttons
        self._mid = bytes(w.buf[12:])
        self._s = struct.Struct(f"<4siI{len(self._mid)}s{n_buttons}i")

    def __call__(self, sec: int, nanosec: int, buttons: Sequence[int]) -> bytes:
        return self._s.pack(HEADER, sec, nanosec, self._mid, *buttons)


def wrench_force(data: bytes) -> tuple[float, float, float]:
    """The force of a geometry_msgs/msg/WrenchStamped."""
    c = _Cursor(data)
    c.i32()
    c.u32()
    c.string()
    fx, fy, fz, _, _, _ = c.f64s(6)
    return fx, fy, fz


def take_newest_from(reader: Any, n: int = 64) -> tuple[bytes | None, int, int]:
    """``take_newest_bytes`` and the instance handle of the writer of the newest sample (its
    ``publication_handle``; 0 when nothing arrived)."""
    if isinstance(reader, RawEndpoint):
        return reader.take_newest(n)
    if ddspy_take is None:  # pragma: no cover
        got = [x for x in reader.take(N=n) if getattr(getattr(x, "sample_info", None), "valid_data", True)]
        if not got:
            return None, 0, 0
        return got[-1].serialize(), len(got), int(got[-1].sample_info.publication_handle)
    ret = ddspy_take(reader._ref, _MASK, n)  # noqa: SLF001
    if isinstance(ret, int):
        _failed(ret, f"taking from {reader!r}")
    if len(ret) < 2:  # the usual cycle: nothing, or the one sample since the last
        if not ret or not ret[0][1].valid_data:
            return None, 0, 0
        return ret[0][0], 1, int(ret[0][1].publication_handle)
    valid = [(data, info) for data, info in ret if info.valid_data]
    if not valid:
        return None, 0, 0
    return valid[-1][0], len(valid), int(valid[-1][1].publication_handle)


def take_with_info(reader: Any, n: int = 64) -> list[tuple[bytes, Any]]:
    """(CDR bytes, SampleInfo) of every valid sample waiting, oldest first (the info names
    the writer: ``publication_handle``)."""
    if isinstance(reader, RawEndpoint):
        return reader.take_with_info(n)
    if ddspy_take is None:  # pragma: no cover
        return [(x.serialize(), x.sample_info) for x in reader.take(N=n) if hasattr(x, "serialize")]
    ret = ddspy_take(reader._ref, _MASK, n)  # noqa: SLF001
    if isinstance(ret, int):
        _failed(ret, f"taking from {reader!r}")
    return [(data, info) for data, info in ret if info.valid_data]


def take_all_bytes(reader: Any, n: int = 64) -> list[bytes]:
    """The CDR bytes of every valid sample waiting (oldest first), without deserialising."""
    if isinstance(reader, RawEndpoint):
        return [data for data, _ in reader.take_with_info(n)]
    if ddspy_take is None:  # pragma: no cover
        return [x.serialize() for x in reader.take(N=n) if hasattr(x, "serialize")]
    ret = ddspy_take(reader._ref, _MASK, n)  # noqa: SLF001
    if isinstance(ret, int):
        _failed(ret, f"taking from {reader!r}")
    return [data for data, info in ret if info.valid_data]


def diagnostic_array(
    sec: int,
    nanosec: int,
    frame_id: str,
    statuses: Sequence[tuple[int, str, str, str, Sequence[tuple[str, str]]]],
) -> bytes:
    """diagnostic_msgs/msg/DiagnosticArray of (level, name, message, hardware_id, [(key,
    value)]) statuses."""
    parts = [HEADER, struct.pack("<iI", sec, nanosec)]
    off = 8  # from the end of the encapsulation header

    def string(s: str) -> None:
        nonlocal off
        b = s.encode() + b"\x00"
        pad = -off % 4
        parts.append(b"\x00" * pad + struct.pack("<I", len(b)) + b)
        off += pad + 4 + len(b)

    def u32(v: int) -> None:
        nonlocal off
        pad = -off % 4
        parts.append(b"\x00" * pad + struct.pack("<I", v))
        off += pad + 4

    string(frame_id)
    u32(len(statuses))
    for level, name, message, hardware_id, values in statuses:
        parts.append(struct.pack("<B", level))  # byte: an octet, no alignment
        off += 1
        string(name)
        string(message)
        string(hardware_id)
        u32(len(values))
        for k, v in values:
            string(k)
            string(v)
    return b"".join(parts)
