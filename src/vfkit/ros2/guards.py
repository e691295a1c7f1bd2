"""Who may talk to the live node (docs/ros2.md, "Security"): joint states by joint name, one
publisher per input topic, re-arm only from an allowed source, and a start-up look for other
commanders that leaves nothing in other vendors' graphs.

None of this authenticates anyone: on a DDS domain without DDS Security any participant can
claim any name. It keeps a stray participant (a second driver, a test script, a replayed
bag, a wrong domain id) from silently driving the arms.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Sequence
from typing import Any

from vfkit.ros2 import fastcdr


def default_joint_names(arm: int, n: int) -> tuple[str, ...]:
    """The joint names an arm's JointState carries unless ``[ros2].joint_names`` says
    otherwise: ``R1_joint1`` ... (as ``vfkit ros2 fake-robot`` names them)."""
    return tuple(f"R{arm + 1}_joint{j + 1}" for j in range(n))


class NamedJointStates:
    """A JointState topic's samples as (stamp s, positions in the configured joint order,
    problem or None). A sample with names is mapped by name (any order); one without names
    is taken in the configured order; missing or unknown names are a problem naming them.
    The permutation is worked out once per layout of names (a driver sends the same names
    every time; ``fastcdr.JointStateDecoder``'s fast path)."""

    def __init__(self, names: Sequence[str]) -> None:
        self.names = tuple(names)
        self._index = {n: i for i, n in enumerate(self.names)}
        self._layout = b""
        self._perm: tuple[int, ...] | None = None
        self._problem: str | None = None
        self._fast = fastcdr.JointStateDecoder()

    def __call__(self, data: bytes) -> tuple[float, tuple[float, ...], str | None]:
        sec, nsec, pos = self._fast(data)
        layout = self._fast._mid  # noqa: SLF001 - the bytes from frame_id to the positions
        if layout != self._layout:
            self._layout = bytes(layout)
            self._perm, self._problem = self._map(_names(data), len(pos))
        if self._problem is not None:
            return sec + 1e-9 * nsec, pos, self._problem
        p = self._perm
        if p is not None:
            pos = tuple(pos[i] for i in p)
        return sec + 1e-9 * nsec, pos, None

    def _map(self, names: tuple[str, ...], n_pos: int) -> tuple[tuple[int, ...] | None, str | None]:
        """(the permutation from the message's order to ours, or None for ours; a problem)."""
        if not names:
            return None, None  # unnamed: the configured order (the positions' count is checked after)
        if len(names) != n_pos:
            return None, f"{len(names)} joint names for {n_pos} positions"
        missing = [n for n in self.names if n not in names]
        unknown = [n for n in names if n not in self._index]
        if missing or unknown or len(set(names)) != len(names):
            parts = []
            if missing:
                parts.append(f"missing {missing}")
            if unknown:
                parts.append(f"unknown {unknown}")
            if not parts:
                parts.append(f"repeated names in {list(names)}")
            return None, f"joint names {', '.join(parts)} (expected {list(self.names)}: [ros2].joint_names)"
        at = {n: i for i, n in enumerate(names)}
        perm = tuple(at[n] for n in self.names)
        return (None if perm == tuple(range(len(perm))) else perm), None


def _names(data: bytes) -> tuple[str, ...]:
    c = fastcdr._Cursor(data)  # noqa: SLF001
    c.i32()
    c.u32()
    c.string()
    return tuple(c.string() for _ in range(c.u32()))


def other_publishers(part: Any, dds_topics: Sequence[str], wait_s: float = 0.5) -> dict[str, int]:
    """Other participants' writers on ``dds_topics`` ("rt/..."), by topic, seen within
    ``wait_s`` from DDS discovery's built-in publication topic: a local view of discovery
    data, so (unlike a probe subscription) it announces nothing to anyone."""
    if hasattr(part, "other_publishers"):  # another transport's graph (vfkit.ros2.transport)
        return dict(part.other_publishers(dds_topics, wait_s))
    from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsPublication
    from cyclonedds.core import InstanceState

    reader = BuiltinDataReader(part.dp, BuiltinTopicDcpsPublication)
    own = part.dp.guid
    want = set(dds_topics)
    seen: dict[str, set[Any]] = {}
    t_end = time.monotonic() + wait_s
    while True:
        for s in reader.take(N=256):
            info = getattr(s, "sample_info", None)
            if info is None or not info.valid_data or s.topic_name not in want or s.participant_key == own:
                continue
            keys = seen.setdefault(s.topic_name, set())
            if info.instance_state == InstanceState.Alive:
                keys.add(s.key)
            else:
                keys.discard(s.key)
        if time.monotonic() >= t_end:
            break
        time.sleep(0.02)
    return {t: len(k) for t, k in seen.items() if k}


#: how long a re-arm message from a writer whose node is not known yet waits for it (s)
UNKNOWN_GRACE_S = 1.0


class RearmSources:
    """Who may re-arm: a line ``rearm`` typed on the node's own terminal (stdin), and
    messages on the re-arm topic from writers of the ROS 2 nodes ``allowed`` names (fully
    qualified, e.g. ``/operator_console``), learned from ``ros_discovery_info``. Messages from
    any other writer are refused, and counted."""

    def __init__(self, part: Any, reader: Any, allowed: Sequence[str], *, stdin: Any = None) -> None:
        self.part = part
        self.reader = reader
        self.allowed = tuple(allowed)
        self.refused: dict[str, int] = {}  # who was refused, how many times (at most 100 sources)
        self.last_refused = ""
        self.n_refused = 0
        self._pending: list[tuple[int, float]] = []  # (writer handle, first seen) of undecided messages
        self._typed = threading.Event()
        self._writer_node: dict[bytes, str] = {}  # writer GUID (16 octets) -> node, per discovery info
        self._by_participant: dict[bytes, dict[bytes, str]] = {}
        self._info = None
        if self.allowed:
            from cyclonedds.core import Policy, Qos
            from cyclonedds.sub import DataReader
            from cyclonedds.util import duration

            g = part.graph
            if g is not None:  # every participant's sample kept (keyless: one history for all)
                qos = Qos(
                    Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.Durability.TransientLocal,
                    Policy.History.KeepLast(256), Policy.DataRepresentation(use_cdrv0_representation=True),
                )
                self._info = DataReader(part.dp, g.topic, qos=qos)
        src = sys.stdin if stdin is None else stdin
        if src is not None:
            t = threading.Thread(target=self._read_terminal, args=(src,), daemon=True, name="vfkit-stdin")
            t.start()

    def _read_terminal(self, src: Any) -> None:
        try:
            for line in src:
                if line.strip().lower() == "rearm":
                    self._typed.set()
        except (OSError, ValueError):  # a closed or unreadable stdin: no terminal re-arm
            return

    def _refresh(self) -> None:
        if self._info is None:
            return
        for s in self._info.take(N=256):
            if not getattr(getattr(s, "sample_info", None), "valid_data", True) or not hasattr(s, "gid"):
                continue
            nodes: dict[bytes, str] = {}
            for n in s.node_entities_info_seq:
                fq = (n.node_namespace.rstrip("/") + "/" + n.node_name) if n.node_name else ""
                for g in n.writer_gid_seq:
                    nodes[bytes(g.data)[:16]] = fq
            self._by_participant[bytes(s.gid.data)[:16]] = nodes
        self._writer_node = {k: v for d in self._by_participant.values() for k, v in d.items()}

    def poll(self) -> str | None:
        """Who asked for a re-arm since the last poll (allowed ones only), or None. A message
        whose writer's node is not known yet (its ``ros_discovery_info`` may come a moment
        after its first message) is decided within UNKNOWN_GRACE_S, then refused."""
        if self._typed.is_set():
            self._typed.clear()
            return "the node's terminal"
        now = time.monotonic()
        for _, info in fastcdr.take_with_info(self.reader):
            if len(self._pending) >= 256:  # a flood: the oldest is refused unread
                self._refuse("a writer of no ROS 2 node")
                self._pending.pop(0)
            self._pending.append((int(info.publication_handle), now))
        if not self._pending:
            return None
        self._refresh()
        who, keep = None, []
        for handle, t0 in self._pending:
            node = self._node_of(handle) if self.allowed else None
            if node is not None and node in self.allowed:
                who = who or f"node {node}"
            elif node is not None or not self.allowed or now - t0 > UNKNOWN_GRACE_S:
                unknown = "a writer of no ROS 2 node" if self.allowed else "a writer on the topic"
                self._refuse(node or unknown)
            else:
                keep.append((handle, t0))
        self._pending = keep
        return who

    def _refuse(self, src: str) -> None:
        self.n_refused += 1
        self.last_refused = src
        if src in self.refused or len(self.refused) < 100:
            self.refused[src] = self.refused.get(src, 0) + 1

    def _node_of(self, handle: int) -> str | None:
        if isinstance(self.reader, fastcdr.RawEndpoint):  # rclpy's reader: rmw's graph names it
            return self.reader.node_of(handle)  # type: ignore[attr-defined,no-any-return]
        try:
            ep = self.reader.get_matched_publication_data(handle)
        except Exception:  # noqa: BLE001 - gone since (the binding raises several kinds)
            return None
        if ep is None:
            return None
        return self._writer_node.get(ep.key.bytes)
