"""A DDS participant that speaks ROS 2: publishers and subscriptions by ROS 2 topic and type.

The domain is ``ROS_DOMAIN_ID`` (default 0), as ROS 2 takes it. Cyclone DDS's configuration
is vfkit's interoperability fragment (``INTEROP_XML``: Fast DDS's type information ignored,
matching by type name as ROS 2 does) followed by whatever ``CYCLONEDDS_URI`` names (later
entries win; docs/ros2.md has one for a single machine and one for a lab network).

Given a ``node`` name, the participant is also a ROS 2 node in ROS 2's graph
(``vfkit.ros2.graph``): every publisher and subscription made here is announced as one of
that node's on ``ros_discovery_info``, so ``ros2 node list`` and ``ros2 topic info -v`` show
it.
"""

from __future__ import annotations

import os
from typing import Any

from vfkit.errors import ConfigError
from vfkit.ros2 import fastcdr, msgs
from vfkit.ros2.graph import PARTICIPANT_USER_DATA, NodeGraph, check_node_name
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


#: what vfkit adds in front of the user's Cyclone configuration. Fast DDS 3 (rmw_fastrtps_cpp,
#: ROS 2's default middleware) announces XTypes type objects that Cyclone 11 cannot resolve
#: ("invalid type object"), and Cyclone then matches none of its endpoints; ROS 2 matches
#: by type name and hash (USER_DATA), so Cyclone is told to ignore the type information of
#: vendor 1.15 (eProsima), as rmw_cyclonedds_cpp users do (docs/ros2.md, "Fast DDS").
INTEROP_XML = (
    '<CycloneDDS><Domain id="any"><Compatibility>'
    "<IgnoreTypeInformation>1.15</IgnoreTypeInformation></Compatibility></Domain></CycloneDDS>"
)
_DOMAINS: dict[int, Any] = {}  # one configured Cyclone domain per domain id and process


def cyclone_config(env: dict[str, str] | None = None) -> str:
    """The configuration string vfkit gives Cyclone: INTEROP_XML, then CYCLONEDDS_URI's."""
    user = (os.environ if env is None else env).get("CYCLONEDDS_URI", "").strip()
    return INTEROP_XML + ("," + user if user else "")


def _domain(d: int) -> None:
    """Create (once per process) Cyclone domain ``d`` with ``cyclone_config()``; participants
    on ``d`` made after it share it. A domain another part of the process made first (a
    plain ``DomainParticipant``) is left as it is."""
    if d in _DOMAINS:
        return
    from cyclonedds.core import DDSException
    from cyclonedds.domain import Domain

    try:
        _DOMAINS[d] = Domain(d, cyclone_config())
    except DDSException as e:
        if e.code == -4:  # DDS_RETCODE_PRECONDITION_NOT_MET: the domain exists already
            _DOMAINS[d] = None
            return
        raise ConfigError(
            "CYCLONEDDS_URI", os.environ.get("CYCLONEDDS_URI", ""), f"a valid Cyclone DDS configuration ({e})"
        ) from None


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

        if node is not None:
            check_node_name(node, namespace)  # before a participant exists
        self.domain = domain_id() if domain is None else int(domain)
        _domain(self.domain)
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

    def publisher(self, ros_topic: str, ros_type: str, qos: str = "default", depth: int | None = None) -> Any:
        from cyclonedds.pub import DataWriter

        topic, h = self._topic(ros_topic, ros_type)
        w = DataWriter(self.dp, topic, qos=endpoint_qos(qos, h, depth))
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
    into the C library: the fake robot asks every cycle; another transport's reader, a
    ``fastcdr.RawEndpoint``, counts them itself)."""
    if isinstance(reader, fastcdr.RawEndpoint):
        return reader.publication_count()
    return int(reader.get_subscription_matched_status().current_count)
