"""vfkit's processes in ROS 2's graph: the ``ros_discovery_info`` topic.

ROS 2's DDS middlewares (rmw_cyclonedds_cpp, rmw_fastrtps_cpp, through rmw_dds_common) learn
which *nodes* a DDS participant holds, and which of its readers and writers belong to which
node, from one DDS topic, ``ros_discovery_info`` (no ``rt/`` prefix), of type
``rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_``: the participant's gid and, per node,
its namespace, name and the gids of its readers and writers. Without it ``ros2 node list``
shows nothing for a plain DDS participant and ``ros2 topic info -v`` gives its endpoints no
node name.

A gid is the DDS GUID of the entity (12-octet prefix and 4-octet entity id, as
``dds_get_guid`` gives them; rmw_cyclonedds_cpp's ``convert_guid_to_gid`` copies those 16
octets), followed by zeros up to the gid size: 16 octets from Iron on, 24 in Humble
(``Ros2Config.gid_size``).

The writer's QoS is rmw's for that topic: reliable, transient local, keep last 1 (so a
ROS 2 process started later gets the current sample), no autodispose, XCDR1, and the type
hash in the user data as every Iron+ endpoint has it. The participant itself carries
``enclave=/;`` in its user data, as rmw_cyclonedds_cpp gives its participants.

The sample is written when the node is made and again whenever one of its endpoints is
added or goes away (a DataReader or DataWriter deleted by Python's garbage collector), as
rmw_dds_common's context does on each create and destroy.
"""

from __future__ import annotations

import re
import threading
import weakref
from typing import Any

from vfkit.errors import ConfigError
from vfkit.ros2.names import check_topic

TOPIC = "ros_discovery_info"
GID_SIZES = (16, 24)
#: what rmw_cyclonedds_cpp puts in a participant's USER_DATA (the default enclave)
PARTICIPANT_USER_DATA = b"enclave=/;"
_SIZES_ARE = "16 (ROS 2 Iron, Jazzy and later) or 24 (Humble)"
_NODE_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def check_node_name(name: str, namespace: str = "/") -> tuple[str, str]:
    """(name, namespace) as ROS 2 accepts them: a name of letters, digits and '_' not
    starting with a digit; an absolute namespace ("/" or "/a/b"). ConfigError otherwise."""
    if not isinstance(name, str) or not _NODE_NAME.match(name) or len(name) > 255:
        raise ConfigError("node name", name, "letters, digits and '_', not starting with a digit")
    if namespace != "/":
        namespace = check_topic(namespace, "node namespace")
    return name, namespace


def gid_of(entity: Any, size: int = 16) -> bytes:
    """The ROS 2 gid of a Cyclone entity: its 16-octet GUID, zero-padded to ``size``."""
    if size not in GID_SIZES:
        raise ConfigError("gid_size", size, _SIZES_ARE)
    return entity.guid.bytes + bytes(size - 16)


def discovery_qos(type_hash: str) -> Any:
    """rmw's QoS of the ros_discovery_info writer (rmw_cyclonedds_cpp rmw_context_impl_s::init)."""
    from cyclonedds.core import Policy, Qos
    from cyclonedds.util import duration

    # imported here, not at the top: the ros2 extra (Cyclone DDS) loads only when used
    from vfkit.ros2.qos import user_data

    pol = [
        Policy.Reliability.Reliable(duration(milliseconds=100)),
        Policy.Durability.TransientLocal,
        Policy.History.KeepLast(1),
        Policy.DurabilityService(0, Policy.History.KeepLast(1), -1, -1, -1),
        Policy.WriterDataLifecycle(autodispose=False),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    ]
    ud = user_data(type_hash)
    if ud:
        pol.append(Policy.Userdata(ud))
    return Qos(*pol)


class NodeGraph:
    """One ROS 2 node on a Cyclone participant, announced on ``ros_discovery_info``.

    ``add_reader`` / ``add_writer`` register an endpoint of the node (and re-announce); an
    endpoint that is deleted is dropped from the announcement by itself."""

    def __init__(self, dp: Any, name: str, namespace: str = "/", gid_size: int = 16) -> None:
        from cyclonedds.pub import DataWriter
        from cyclonedds.topic import Topic

        # imported here, not at the top: the ros2 extra (Cyclone DDS) loads only when used
        from vfkit.ros2 import msgs

        self.name, self.namespace = check_node_name(name, namespace)
        if gid_size not in msgs.GRAPH_TYPES:
            raise ConfigError("gid_size", gid_size, _SIZES_ARE)
        self.gid_size = gid_size
        types: Any = msgs.GRAPH_TYPES[gid_size]  # IDL classes: field types mypy does not know
        self._gid_cls, self._node_cls, self._info_cls, type_hash = types
        self.gid = gid_of(dp, gid_size)
        self.readers: dict[bytes, None] = {}  # gid -> None, in the order they were made
        self.writers: dict[bytes, None] = {}
        self._lock = threading.RLock()  # publish holds it while it reads the gids and writes
        self._closed = False
        self.samples = 0  # how many samples were written
        self.topic = Topic(dp, TOPIC, self._info_cls)
        self.writer = DataWriter(dp, self.topic, qos=discovery_qos(type_hash))
        self.publish()

    def add_reader(self, reader: Any) -> Any:
        return self._add(reader, self.readers)

    def add_writer(self, writer: Any) -> Any:
        return self._add(writer, self.writers)

    def _add(self, entity: Any, into: dict[bytes, None]) -> Any:
        gid = gid_of(entity, self.gid_size)
        with self._lock:
            into[gid] = None
        fin = weakref.finalize(entity, self._drop, gid, into)
        fin.atexit = False  # nothing to announce while the interpreter exits
        self.publish()
        return entity

    def _drop(self, gid: bytes, into: dict[bytes, None]) -> None:
        with self._lock:
            into.pop(gid, None)
        try:
            self.publish()
        except Exception:  # noqa: BLE001 - the participant may be going away with it
            pass

    def sample(self) -> Any:
        """The ParticipantEntitiesInfo this node announces now."""
        G = self._gid_cls
        with self._lock:
            readers, writers = list(self.readers), list(self.writers)
        node = self._node_cls(
            node_namespace=self.namespace,
            node_name=self.name,
            reader_gid_seq=[G(data=g) for g in readers],
            writer_gid_seq=[G(data=g) for g in writers],
        )
        return self._info_cls(gid=G(data=self.gid), node_entities_info_seq=[node])

    def publish(self) -> None:
        with self._lock:  # one write at a time, so the last sample written is the newest
            if self._closed:
                return
            self.writer.write(self.sample())
            self.samples += 1

    def close(self) -> None:
        """Announce nothing more (the participant's end removes it from ROS 2's graph)."""
        with self._lock:
            self._closed = True
