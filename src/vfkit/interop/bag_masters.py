"""Master poses from a ROS 2 bag, for ``vfkit simulate --master-bag`` (docs/ros2.md, "A
lab's recordings").

A bag is a rosbag2 folder (``metadata.yaml`` and its ``.mcap`` or ``.db3`` files, as
``ros2 bag record`` writes), or a single ``.mcap`` or ``.db3`` file. Each master's poses come
from one topic named on the command line, of type ``geometry_msgs/msg/PoseStamped`` (CRTK
``measured_cp``) or ``geometry_msgs/msg/TransformStamped``; its clutch, optionally, from a
``sensor_msgs/msg/Joy`` topic (button 0, as a CRTK device's ``buttons``). Times are the
bag's receive times (log times), t = 0 when both masters have sent a pose; each master's
pose is interpolated at every time either master sent one, and the clutch is the last Joy
before it. The result is a ``MasterRecording``: what ``read_master_csv`` gives for a CSV of
the same poses. Non-finite values and non-unit quaternions are refused, naming the topic
and the message, as the CSV reader does.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vfkit.errors import ConfigError, InputFormatError
from vfkit.sim.master_csv import QUAT_TOL, MasterRecording

POSE_TYPES = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TransformStamped")
BUTTON_TYPES = ("sensor_msgs/msg/Joy",)


def _messages(path: Path, topics: set[str]) -> tuple[dict[str, str], Iterator[tuple[str, int, bytes]]]:
    """(every topic of the bag -> its type; (topic, log time ns, CDR bytes) of ``topics``)."""
    if path.is_dir():
        return _rosbag2(path, topics)
    if path.suffix == ".mcap":
        return _mcap(path, topics)
    if path.suffix == ".db3":
        return _sqlite(path, topics)
    raise InputFormatError(str(path), 0, "a rosbag2 folder, or a .mcap or .db3 file")


def _rosbag2(path: Path, topics: set[str]) -> tuple[dict[str, str], Iterator[tuple[str, int, bytes]]]:
    from rosbags.rosbag2 import Reader

    try:
        reader = Reader(path)
        reader.open()
    except Exception as e:  # noqa: BLE001 - rosbags raises its own kinds for a damaged bag
        raise InputFormatError(str(path), 0, f"not a readable rosbag2 folder ({e})") from None
    types = {c.topic: c.msgtype for c in reader.connections}

    def gen() -> Iterator[tuple[str, int, bytes]]:
        try:
            conns = [c for c in reader.connections if c.topic in topics]
            for c, t, raw in reader.messages(connections=conns):
                yield c.topic, int(t), bytes(raw)
        finally:
            reader.close()

    return types, gen()


def _mcap(path: Path, topics: set[str]) -> tuple[dict[str, str], Iterator[tuple[str, int, bytes]]]:
    from mcap.reader import make_reader

    f = open(path, "rb")  # noqa: SIM115 - closed by the generator
    try:
        r = make_reader(f)
        summary = r.get_summary()
    except Exception as e:  # noqa: BLE001 - the mcap package's errors for a damaged file
        f.close()
        raise InputFormatError(str(path), 0, f"not a readable MCAP file ({e})") from None
    types = {}
    if summary is not None:
        for ch in summary.channels.values():
            sc = summary.schemas.get(ch.schema_id)
            types[ch.topic] = sc.name if sc is not None else ""

    def gen() -> Iterator[tuple[str, int, bytes]]:
        try:
            for _, ch, m in r.iter_messages(topics=sorted(topics), log_time_order=True):
                yield ch.topic, int(m.log_time), bytes(m.data)
        finally:
            f.close()

    return types, gen()


def _sqlite(path: Path, topics: set[str]) -> tuple[dict[str, str], Iterator[tuple[str, int, bytes]]]:
    try:
        db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        rows = db.execute("SELECT id, name, type FROM topics").fetchall()
    except sqlite3.Error as e:
        raise InputFormatError(str(path), 0, f"not a rosbag2 sqlite3 file ({e})") from None
    types = {name: typ for _, name, typ in rows}
    ids = {i: name for i, name, _ in rows if name in topics}

    def gen() -> Iterator[tuple[str, int, bytes]]:
        try:
            marks = ",".join("?" * len(ids))
            q = (f"SELECT topic_id, timestamp, data FROM messages WHERE topic_id IN ({marks}) "
                 "ORDER BY timestamp")
            for tid, t, data in db.execute(q, list(ids)):
                yield ids[tid], int(t), bytes(data)
        finally:
            db.close()

    return types, gen()


def read_master_bag(
    path: str | Path, *, pose_topics: Sequence[str], button_topics: Sequence[str] | None = None
) -> MasterRecording:
    """The two masters' poses (``pose_topics``) and clutches (``button_topics``) of a bag."""
    from rosbags.typesys import Stores, get_typestore

    p = Path(path)
    if not p.exists():
        raise InputFormatError(str(p), 0, "no such bag (a rosbag2 folder, or a .mcap or .db3 file)")
    poses, buttons = list(pose_topics), list(button_topics or [])
    if len(poses) != 2 or len(buttons) not in (0, 2):
        raise InputFormatError(str(p), 0, "two pose topics (M1, M2) and none or two button topics")
    types, msgs = _messages(p, set(poses + buttons))
    for t, allowed in [(t, POSE_TYPES) for t in poses] + [(t, BUTTON_TYPES) for t in buttons]:
        if t not in types:
            have = ", ".join(f"{k} ({v})" for k, v in sorted(types.items())) or "none"
            raise InputFormatError(str(p), 0, f"no topic {t} in the bag (it has: {have})")
        if types[t] not in allowed:
            raise InputFormatError(str(p), 0, f"topic {t} is {types[t]}, not one of {list(allowed)}")
    ts = get_typestore(Stores.LATEST)
    seen: list[list[tuple[int, list[float]]]] = [[], []]
    clicks: list[list[tuple[int, bool]]] = [[], []]
    for k, (topic, t_ns, raw) in enumerate(msgs):
        try:
            m: Any = ts.deserialize_cdr(raw, types[topic])
        except Exception as e:  # noqa: BLE001 - a damaged message
            raise InputFormatError(str(p), 0, f"message {k + 1} on {topic} does not decode ({e})") from None
        if topic in buttons:
            b = list(m.buttons)
            clicks[buttons.index(topic)].append((t_ns, bool(b and b[0])))
        if topic in poses:
            seen[poses.index(topic)].append((t_ns, _pose(m, str(p), k + 1, topic)))
    return _recording(seen, clicks, str(p), poses)


def _pose(m: Any, where: str, k: int, topic: str) -> list[float]:
    if hasattr(m, "pose"):
        pp, q = m.pose.position, m.pose.orientation
    else:
        pp, q = m.transform.translation, m.transform.rotation
    v = [pp.x, pp.y, pp.z, q.w, q.x, q.y, q.z]
    if not np.isfinite(v).all():
        raise InputFormatError(where, 0, f"message {k} on {topic}: pose {v} is not finite (NaN or inf)")
    n = float(np.linalg.norm(v[3:]))
    if abs(n - 1.0) > QUAT_TOL:
        why = f"quaternion norm {n:.6g}, must be a unit quaternion (+-{QUAT_TOL})"
        raise InputFormatError(where, 0, f"message {k} on {topic}: {why}")
    return v


def _recording(
    seen: list[list[tuple[int, list[float]]]], clicks: list[list[tuple[int, bool]]], where: str,
    topics: list[str],
) -> MasterRecording:
    for i in range(2):
        if not seen[i]:
            raise InputFormatError(where, 0, f"no message on {topics[i]}")
    t0 = max(seen[0][0][0], seen[1][0][0])
    grid = np.unique(np.array([t for s in seen for t, _ in s if t >= t0], dtype=np.int64))
    pos, ori, clutch = [], [], []
    for i in range(2):
        t = np.array([x[0] for x in seen[i]], dtype=np.int64)
        v = np.array([x[1] for x in seen[i]])
        t, first = np.unique(t, return_index=True)  # one pose per time: the first
        v = v[first]
        cols = [np.interp(grid, t, v[:, c]) for c in range(7)]
        pos.append(np.stack(cols[:3], axis=1))
        q = np.stack(cols[3:], axis=1)
        ori.append(q / np.linalg.norm(q, axis=1, keepdims=True))
        c_t = np.array([x[0] for x in clicks[i]], dtype=np.int64)
        c_v = np.array([x[1] for x in clicks[i]], dtype=bool)
        j = np.searchsorted(c_t, grid, side="right") - 1
        clutch.append(np.where(j >= 0, c_v[np.maximum(j, 0)] if c_v.size else False, False))
    return MasterRecording((grid - grid[0]) / 1e9, np.stack(pos), np.stack(ori), np.stack(clutch))


def recording_from_cli(
    master_csv: str | None, master_bag: str | None, pose_topics: str | None, button_topics: str | None
) -> MasterRecording | None:
    """``vfkit simulate``'s ``--master-bag BAG --pose-topics M1,M2 [--button-topics M1,M2]``:
    the bag's recording, or None when ``--master-csv`` is given instead (one of the two)."""
    if (master_csv is None) == (master_bag is None):
        raise ConfigError("--master-csv/--master-bag", master_csv or master_bag, "exactly one of the two")
    if master_bag is None:
        return None
    poses = [t.strip() for t in (pose_topics or "").split(",") if t.strip()]
    buttons = [t.strip() for t in (button_topics or "").split(",") if t.strip()]
    if len(poses) != 2:
        why = "two topics, M1's and M2's: /MTML/measured_cp,/MTMR/measured_cp"
        raise ConfigError("--pose-topics", pose_topics, why)
    if len(buttons) not in (0, 2):
        raise ConfigError("--button-topics", button_topics, "two Joy topics, M1's and M2's, or none")
    return read_master_bag(master_bag, pose_topics=poses, button_topics=buttons)
