"""A DDS participant that speaks ROS 2: publishers and subscriptions by ROS 2 topic and type.

The domain is ``ROS_DOMAIN_ID`` (default 0), as ROS 2 takes it; Cyclone DDS reads its own
configuration from ``CYCLONEDDS_URI`` (docs/ros2.md has one for a single machine and one
for a lab network).

Given a ``node`` name, the participant is also a ROS 2 node in ROS 2's graph
(``vfkit.ros2.graph``): every publisher and subscription made here is announced as one of
that node's on ``ros_discovery_info``, so ``ros2 node list`` and ``ros2 topic info -v`` show
it.
"""

from __future__ import annotations

import os
from typing import Any

from vfkit.errors import ConfigError
from vfkit.ros2 import msgs
from vfkit.ros2.names import check_topic, dds_topic
from vfkit.ros2.qos import endpoint_qos


def domain_id(env: dict[str, str] | None = None) -> int:
    """ROS_DOMAIN_ID as ROS 2 reads it: unset or empty is 0; else an integer 0..232."""
    raw = (os.environ if env is None else env).get("ROS_DOMAIN_ID", "").strip()
    if not raw:
        return 0
    try:
        d = int(raw)
    except ValueError:
        d = -1
    if not 0 <= d <= 232:
        raise ConfigError("ROS_DOMAIN_ID", raw, "an integer from 0 to 232 (ROS 2's range)")
    return d


def type_of(ros_type: str) -> tuple[Any, str]:
    """(IDL class, RIHS01 hash) of a ROS 2 type vfkit knows."""
    try:
        return msgs.TYPES[ros_type]
    except KeyError:
        raise ConfigError("type", ros_type, f"one of {sorted(msgs.TYPES)}") from None


class Ros2Participant:
    """One DDS participant; ``publisher`` / ``subscription`` make ROS 2 endpoints on it."""

    def __init__(
        self,
        domain: int | None = None,
        *,
        node: str | None = None,
        namespace: str = "/",
        gid_size: int = 16,
    ) -> None:
        from cyclonedds.core import Policy, Qos
        from cyclonedds.domain import DomainParticipant

        from vfkit.ros2.graph import PARTICIPANT_USER_DATA, NodeGraph, check_node_name

        if node is not None:
            check_node_name(node, namespace)  # before a participant exists
        self.domain = domain_id() if domain is None else int(domain)
        self.dp = DomainParticipant(self.domain, qos=Qos(Policy.Userdata(PARTICIPANT_USER_DATA)))
        self._topics: dict[str, Any] = {}
        #: the ROS 2 node this participant announces (None: a plain participant, no node)
        self.graph = NodeGraph(self.dp, node, namespace, gid_size) if node is not None else None

    def _topic(self, ros_topic: str, ros_type: str) -> tuple[Any, str]:
        from cyclonedds.topic import Topic

        name = check_topic(ros_topic)
        cls, h = type_of(ros_type)
        key = dds_topic(name)
        if key not in self._topics:
            self._topics[key] = Topic(self.dp, key, cls)
        return self._topics[key], h

    def publisher(self, ros_topic: str, ros_type: str, qos: str = "default") -> Any:
        from cyclonedds.pub import DataWriter

        topic, h = self._topic(ros_topic, ros_type)
        w = DataWriter(self.dp, topic, qos=endpoint_qos(qos, h))
        return self.graph.add_writer(w) if self.graph else w

    def subscription(
        self, ros_topic: str, ros_type: str, qos: str = "default", depth: int | None = None
    ) -> Any:
        from cyclonedds.sub import DataReader

        topic, h = self._topic(ros_topic, ros_type)
        r = DataReader(self.dp, topic, qos=endpoint_qos(qos, h, depth))
        return self.graph.add_reader(r) if self.graph else r


def matched_publications(reader: Any) -> int:
    """How many publications a reader is matched with. Cyclone's Python binding counts them
    and then lists them, and a publication that goes away in between raises IndexError in
    the binding: count again then."""
    for _ in range(5):
        try:
            return len(reader.get_matched_publications())
        except IndexError:
            continue
    return int(reader.get_subscription_matched_status().current_count)


def publication_count(reader: Any) -> int:
    """How many publications a reader is matched with now, from its matched status (one call
    into the C library: the fake robot asks every cycle)."""
    return int(reader.get_subscription_matched_status().current_count)
