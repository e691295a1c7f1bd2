"""The live node's transport (``[ros2] transport``; docs/ros2.md, "Transports").

``cyclone`` (the default): the node is a Cyclone DDS participant (``vfkit.ros2.endpoint``)
that announces itself on ``ros_discovery_info`` (``vfkit.ros2.graph``). ``rclpy``: the node
is an rclpy node of the same name, on the ROS 2 middleware rclpy is set up with
(rmw_fastrtps_cpp unless ``RMW_IMPLEMENTATION`` says otherwise), with the same topics, types
and QoS; rclpy announces it itself, so every graph query names it, per endpoint too
(``ros2 topic info -v``), which a Cyclone participant's endpoints are not in Fast DDS's graph.

The rclpy node is never spun: no executor, no callback. Each cycle the node takes its
samples straight from the subscriptions' handles as CDR bytes (``raw``), decoded by vfkit's
own code (``vfkit.ros2.fastcdr``), and publishes the bytes its frames hold (``publish_raw``):
the endpoints here are ``fastcdr.RawEndpoint``s, which fastcdr's take and write functions
hand on to.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Sequence
from typing import Any, NamedTuple

from vfkit.errors import ConfigError
from vfkit.ros2 import fastcdr
from vfkit.ros2.config import TRANSPORTS
from vfkit.ros2.endpoint import Ros2Participant, domain_id, type_of
from vfkit.ros2.graph import check_node_name
from vfkit.ros2.names import TOPIC_PREFIX, check_topic

#: what rmw_dds_common names an endpoint whose participant it cannot tie to a node
BARE_DDS = "_CREATED_BY_BARE_DDS_APP_"
NEEDS_RCLPY = (
    "'cyclone', or rclpy installed for 'rclpy': pip install -e '.[rclpy]' (docs/ros2.md, \"Transports\")"
)


def participant(transport: str, node: str, *, gid_size: int = 16, namespace: str = "/") -> Any:
    """The node's participant on ``transport`` (``TRANSPORTS``): a Cyclone ``Ros2Participant``
    or an ``RclpyParticipant``; ConfigError naming ``[ros2].transport`` otherwise."""
    if transport == "cyclone":
        return Ros2Participant(node=node, namespace=namespace, gid_size=gid_size)
    if transport == "rclpy":
        return RclpyParticipant(node, namespace)
    raise ConfigError("[ros2].transport", transport, f"one of {list(TRANSPORTS)}")


def close(part: Any) -> None:
    """Leave the graph now (an rclpy node is destroyed, which its peers are told at once);
    a Cyclone participant is left as it is (the process's end removes it)."""
    if isinstance(part, RclpyParticipant):
        try:
            part.close()
        except Exception:  # noqa: BLE001 - best effort at the end of a run: its peers' lease ends it too
            pass


def _rclpy() -> Any:
    try:
        import rclpy
    except ImportError:
        raise ConfigError("[ros2].transport", "rclpy", NEEDS_RCLPY) from None
    return rclpy


def _qos(profile: str, depth: int | None) -> Any:
    """rclpy's QoS of a vfkit profile (``vfkit.ros2.qos``): the same reliability, volatile
    durability and keep-last depth as the Cyclone endpoints'."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    if profile == "default":
        rel, d = ReliabilityPolicy.RELIABLE, depth or 10
    elif profile == "sensor_data":
        rel, d = ReliabilityPolicy.BEST_EFFORT, depth or 5
    else:
        raise ConfigError("qos", profile, "one of ['default', 'sensor_data']")
    return QoSProfile(
        depth=d, reliability=rel, durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST
    )


def message_class(ros_type: str) -> Any:
    """rclpy's message class of a ROS 2 type vfkit knows ("sensor_msgs/msg/JointState")."""
    type_of(ros_type)  # one of vfkit's types, else ConfigError
    pkg, _, name = ros_type.split("/")
    try:
        return getattr(importlib.import_module(f"{pkg}.msg"), name)
    except (ImportError, AttributeError):
        why = f"a type whose rclpy package ({pkg}) is installed: pip install -e '.[rclpy]'"
        raise ConfigError("type", ros_type, why) from None


class _Info(NamedTuple):
    """What ``fastcdr.take_with_info`` gives for a sample: its writer (a number)."""

    publication_handle: int
    valid_data: bool = True


def _writer_id(info: Any) -> int:
    """A number for the writer of a taken sample: its gid (rmw's message info), 1 if none."""
    gid = info.get("publisher_gid") if info else None
    return int.from_bytes(bytes(gid["data"])[:16], "big") if gid else 1


class RclpyReader(fastcdr.RawEndpoint):
    """An rclpy subscription taken from directly (CDR bytes, never a callback)."""

    __slots__ = ("sub", "topic", "_take", "_cls", "_one", "_node")

    def __init__(self, node: Any, sub: Any, topic: str, cls: Any, depth: int) -> None:
        self.sub, self.topic, self._cls, self._node = sub, topic, cls, node
        self._take = sub.handle.take_message
        #: a reader that keeps one sample has at most one waiting: one take a poll
        self._one = depth == 1

    def take_newest(self, n: int = 64) -> tuple[bytes | None, int, int]:
        take, cls = self._take, self._cls
        got = None
        count = 0
        while count < n:
            r = take(cls, True)
            if r is None:
                break
            got, count = r, count + 1
            if self._one:
                break
        if got is None:
            return None, 0, 0
        return got[0], count, _writer_id(got[1])

    def take_with_info(self, n: int = 64) -> list[tuple[bytes, Any]]:
        out = []
        for _ in range(n):
            r = self._take(self._cls, True)
            if r is None:
                break
            out.append((r[0], _Info(_writer_id(r[1]))))
        return out

    def publication_count(self) -> int:
        return int(self.sub.handle.get_publisher_count())

    def node_of(self, writer: int) -> str | None:
        """The fully qualified node of a writer (a ``take_with_info`` handle), as rmw's graph
        names it; None for an unknown writer or one of no node (``BARE_DDS``)."""
        for i in self._node.get_publishers_info_by_topic(self.topic):
            if int.from_bytes(bytes(i.endpoint_gid)[:16], "big") == writer:
                if i.node_name == BARE_DDS or not i.node_name:
                    return None
                return f"{i.node_namespace.rstrip('/')}/{i.node_name}"
        return None


class RclpyWriter(fastcdr.RawEndpoint):
    """An rclpy publisher written to with CDR bytes (``publish_raw``)."""

    __slots__ = ("pub", "topic", "_publish")

    def __init__(self, pub: Any, topic: str) -> None:
        self.pub, self.topic = pub, topic
        self._publish = pub.handle.publish_raw

    def write_bytes(self, data: bytes) -> None:
        self._publish(data)

    def subscription_count(self) -> int:
        return int(self.pub.get_subscription_count())


class RclpyParticipant:
    """The live node as an rclpy node: ``publisher`` / ``subscription`` as
    ``Ros2Participant``'s, on a context of its own (``ROS_DOMAIN_ID`` as vfkit reads it), with
    no parameter services, no type-description service and no rosout (the node serves
    nothing; its graph is its topics). ``graph`` is None: rclpy announces the node."""

    graph = None

    def __init__(self, node: str, namespace: str = "/", domain: int | None = None) -> None:
        self.name, self.namespace = check_node_name(node, namespace)
        self.domain = domain_id() if domain is None else int(domain)
        rclpy = _rclpy()
        from rclpy.parameter import Parameter
        from rclpy.signals import SignalHandlerOptions

        self.context = rclpy.Context()
        # vfkit's handlers stay in place (SIGINT and SIGTERM stop the loop with its summary)
        rclpy.init(args=[], context=self.context, domain_id=self.domain,
                   signal_handler_options=SignalHandlerOptions.NO)
        try:
            self.node = rclpy.create_node(
                self.name, namespace=self.namespace, context=self.context, use_global_arguments=False,
                enable_rosout=False, start_parameter_services=False,
                parameter_overrides=[Parameter("start_type_description_service", value=False)],
            )
        except Exception:
            self.context.try_shutdown()
            raise
        self._closed = False

    def publisher(
        self, ros_topic: str, ros_type: str, qos: str = "default", depth: int | None = None
    ) -> RclpyWriter:
        name = check_topic(ros_topic)
        return RclpyWriter(self.node.create_publisher(message_class(ros_type), name, _qos(qos, depth)), name)

    def subscription(
        self, ros_topic: str, ros_type: str, qos: str = "default", depth: int | None = None
    ) -> RclpyReader:
        name = check_topic(ros_topic)
        cls = message_class(ros_type)
        q = _qos(qos, depth)
        sub = self.node.create_subscription(cls, name, _never, q, raw=True)
        return RclpyReader(self.node, sub, name, cls, q.depth)

    def other_publishers(self, dds_topics: Sequence[str], wait_s: float = 0.5) -> dict[str, int]:
        """``guards.other_publishers`` from rmw's graph: the other nodes' (and bare DDS
        participants') publishers on ``dds_topics`` ("rt/..."), as seen after ``wait_s``."""
        topics = {t: t[len(TOPIC_PREFIX):] for t in dds_topics}
        t_end = time.monotonic() + wait_s
        seen: dict[str, int] = {}
        while True:
            seen = {}
            for dds, name in topics.items():
                n = sum(1 for i in self.node.get_publishers_info_by_topic(name)
                        if (i.node_name, i.node_namespace) != (self.name, self.namespace))
                if n:
                    seen[dds] = n
            if time.monotonic() >= t_end:
                return seen
            time.sleep(0.02)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self.node.destroy_node()
        finally:
            self.context.try_shutdown()


def _never(msg: Any) -> None:  # the subscriptions' callback: never called (the node is never spun)
    return None
