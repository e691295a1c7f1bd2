"""vfkit in ROS 2's graph (vfkit.ros2.graph): the ``ros_discovery_info`` samples that make
``ros2 node list`` and ``ros2 topic info -v`` show vfkit's processes.

Wire format against an independent implementation: rosbags' rmw_dds_common types (Humble's
24-octet gid, Iron's and Jazzy's 16), themselves checked against the upstream .msg text
(ros2/rmw_dds_common, written out here); the same bytes and values both ways. On loopback:
a plain DDS reader of ``ros_discovery_info`` sees a vfkit process's node, and the gids it
lists are exactly the GUIDs DDS discovery reports for that participant's readers and
writers (what rmw's graph cache joins the two by). No ROS 2 here: a real ``ros2 node list``
was never run (docs/ros2.md)."""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cyclonedds")
from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: E402

from vfkit.errors import ConfigError  # noqa: E402
from vfkit.ros2 import msgs  # noqa: E402
from vfkit.ros2.config import Ros2Config, config_from_table  # noqa: E402
from vfkit.ros2.graph import TOPIC, discovery_qos, gid_of  # noqa: E402

PEI = "rmw_dds_common/msg/ParticipantEntitiesInfo"
#: ros2/rmw_dds_common's msg/*.msg (Gid.msg: char[24] on the humble branch, char[16] on iron,
#: jazzy and rolling)
UPSTREAM = {
    "rmw_dds_common/msg/Gid": "char[{n}] data\n",
    "rmw_dds_common/msg/NodeEntitiesInfo": (
        "string<=256 node_namespace\nstring<=256 node_name\nGid[] reader_gid_seq\nGid[] writer_gid_seq\n"
    ),
    PEI: "Gid gid\nNodeEntitiesInfo[] node_entities_info_seq\n",
}
STORES = {16: [Stores.ROS2_IRON, Stores.ROS2_JAZZY], 24: [Stores.ROS2_HUMBLE]}

LOOPBACK = """<CycloneDDS><Domain id="any"><General><Interfaces><NetworkInterface name="lo"/></Interfaces>
<AllowMulticast>false</AllowMulticast></General><Discovery><Peers><Peer address="127.0.0.1"/></Peers>
<ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>60</MaxAutoParticipantIndex></Discovery>
</Domain></CycloneDDS>"""
#: this run's DDS domains (by process id, as tests/test_ros2_live.py takes them; used one at
#: a time, after or before those tests, never with them)
DOMAIN0 = 1 + 5 * (os.getpid() % 46)


def _upstream_store(n: int, char_as: str = "char"):
    ts = get_typestore(Stores.EMPTY)
    types: dict = {}
    for name, text in UPSTREAM.items():
        types.update(get_types_from_msg(text.format(n=n).replace("char[", char_as + "["), name))
    ts.register(types)
    return ts


@pytest.mark.parametrize("n", [16, 24])
def test_rosbags_definitions_are_upstreams(n):
    up = _upstream_store(n)
    for store in STORES[n]:
        ts = get_typestore(store)
        for name in UPSTREAM:
            assert ts.fielddefs[name] == up.fielddefs[name], (store, name)


def _random(n: int, rng: np.random.Generator, ts):
    """(vfkit sample, rosbags sample) with the same random gids and names."""
    Gid, Node, Info, _ = msgs.GRAPH_TYPES[n]
    RG, RN, RI = (ts.types[k] for k in UPSTREAM)

    def gid():
        b = rng.integers(0, 256, n, dtype=np.uint8)
        return Gid(data=bytes(b)), RG(data=b)

    def name():
        return "".join(rng.choice(list("abcXYZ_/09"), size=int(rng.integers(0, 12))))

    nodes = []
    for _ in range(int(rng.integers(0, 4))):
        ns, nm = name(), name()
        rd = [gid() for _ in range(int(rng.integers(0, 5)))]
        wr = [gid() for _ in range(int(rng.integers(0, 5)))]
        nodes.append((
            Node(node_namespace=ns, node_name=nm, reader_gid_seq=[a for a, _ in rd], writer_gid_seq=[a for a, _ in wr]),
            RN(node_namespace=ns, node_name=nm, reader_gid_seq=[b for _, b in rd], writer_gid_seq=[b for _, b in wr]),
        ))
    pg = gid()
    return (
        Info(gid=pg[0], node_entities_info_seq=[a for a, _ in nodes]),
        RI(gid=pg[1], node_entities_info_seq=[b for _, b in nodes]),
    )


def _same(ours, theirs) -> None:
    assert bytes(ours.gid.data) == bytes(theirs.gid.data)
    assert len(ours.node_entities_info_seq) == len(theirs.node_entities_info_seq)
    for a, b in zip(ours.node_entities_info_seq, theirs.node_entities_info_seq):
        assert (a.node_namespace, a.node_name) == (b.node_namespace, b.node_name)
        for f in ("reader_gid_seq", "writer_gid_seq"):
            assert [bytes(g.data) for g in getattr(a, f)] == [bytes(g.data) for g in getattr(b, f)]


@pytest.mark.parametrize("n", [16, 24])
def test_same_bytes_and_values_as_rosbags(n):
    rng = np.random.default_rng(n)
    for store in STORES[n]:
        ts = get_typestore(store)
        for _ in range(30):
            ours, theirs = _random(n, rng, ts)
            b = ours.serialize()
            assert b == bytes(ts.serialize_cdr(theirs, PEI)), store
            assert b[:4] == b"\x00\x01\x00\x00"  # classic CDR, little endian (XCDR1)
            _same(ours, ts.deserialize_cdr(b, PEI))
            _same(type(ours).deserialize(bytes(ts.serialize_cdr(theirs, PEI))), theirs)


def test_names_fields_and_type_hash_are_ros2s():
    for n, (Gid, Node, Info, _) in msgs.GRAPH_TYPES.items():
        # the DDS rule (pkg::msg::dds_::T_), written out
        assert Info.__idl_typename__ == "rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_"
        assert Node.__idl_typename__ == "rmw_dds_common::msg::dds_::NodeEntitiesInfo_"
        assert Gid.__idl_typename__ == "rmw_dds_common::msg::dds_::Gid_"
        ts = get_typestore(STORES[n][0])
        for cls, name in zip((Gid, Node, Info), UPSTREAM):
            assert [f.name for f in dataclasses.fields(cls)] == [f for f, _ in ts.fielddefs[name][1]]
        assert len(Gid().data) == n
    # Iron and later: rosidl maps a .msg char to uint8 before hashing (rosidl_adapter), rosbags'
    # store hashes it as FIELD_TYPE_CHAR; with char as uint8 rosbags gives rosidl's hashes (the
    # Gid one is ab6f21cf..., as rosidl_generator_c writes it in gid__description.c)
    up = _upstream_store(16, char_as="uint8")
    assert up.hash_rihs01("rmw_dds_common/msg/Gid").startswith("RIHS01_ab6f21cfbb0a6dbb")
    assert msgs.GRAPH_TYPES[16][3] == up.hash_rihs01(PEI)
    assert msgs.GRAPH_TYPES[24][3] == ""  # Humble: no type hashes
    assert TOPIC == "ros_discovery_info"  # no rt/ prefix: rmw makes it with avoid_ros_namespace_conventions


def test_the_writer_qos_is_rmws():
    from cyclonedds.core import Policy

    q = discovery_qos(msgs.GRAPH_TYPES[16][3])
    assert isinstance(q[Policy.Reliability], Policy.Reliability.Reliable)
    assert q[Policy.Durability] == Policy.Durability.TransientLocal
    assert q[Policy.History] == Policy.History.KeepLast(1)
    assert q[Policy.WriterDataLifecycle] == Policy.WriterDataLifecycle(autodispose=False)
    assert q[Policy.Userdata].data == b"typehash=" + msgs.GRAPH_TYPES[16][3].encode() + b";"
    assert Policy.Userdata not in discovery_qos("")


def test_gid_size_is_a_checked_config_option():
    assert Ros2Config().gid_size == 16
    assert config_from_table({"gid_size": 24}).gid_size == 24
    for bad in (20, 0, True, "16"):
        with pytest.raises(ConfigError, match="gid_size"):
            config_from_table({"gid_size": bad})


@contextlib.contextmanager
def _loopback(tmp: Path, k: int):
    """This process (and the environment for its children) on loopback and domain k."""
    (tmp / "lo.xml").write_text(LOOPBACK)
    saved = dict(os.environ)
    os.environ.update(CYCLONEDDS_URI=f"file://{tmp / 'lo.xml'}", ROS_DOMAIN_ID=str(DOMAIN0 + k))
    try:
        yield DOMAIN0 + k
    finally:
        os.environ.clear()
        os.environ.update(saved)


class _Observer:
    """A plain DDS participant: the ros_discovery_info samples (the latest per participant)
    and the readers and writers DDS discovery reports, per participant."""

    def __init__(self, domain: int, n: int = 16) -> None:
        from cyclonedds.builtin import (
            BuiltinDataReader,
            BuiltinTopicDcpsPublication,
            BuiltinTopicDcpsSubscription,
        )
        from cyclonedds.core import Policy, Qos
        from cyclonedds.domain import DomainParticipant
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        self.n = n
        self.dp = DomainParticipant(domain)
        qos = Qos(
            Policy.Reliability.Reliable(0), Policy.Durability.TransientLocal, Policy.History.KeepAll,
            Policy.DataRepresentation(use_cdrv0_representation=True),
        )  # rmw's reader of the topic
        self.info_reader = DataReader(self.dp, Topic(self.dp, TOPIC, msgs.GRAPH_TYPES[n][2]), qos=qos)
        self.pub_reader = BuiltinDataReader(self.dp, BuiltinTopicDcpsPublication)
        self.sub_reader = BuiltinDataReader(self.dp, BuiltinTopicDcpsSubscription)
        self.info: dict[bytes, object] = {}
        self.most_readers: dict[str, int] = {}  # node name -> the most readers a sample listed
        self.writers: dict[bytes, dict[bytes, object]] = {}
        self.readers: dict[bytes, dict[bytes, object]] = {}

    def poll(self) -> None:
        from cyclonedds.core import InstanceState

        for s in self.info_reader.take(64):
            self.info[bytes(s.gid.data)] = s
            for node in s.node_entities_info_seq:
                self.most_readers[node.node_name] = max(
                    self.most_readers.get(node.node_name, 0), len(node.reader_gid_seq)
                )
        for rd, into in ((self.pub_reader, self.writers), (self.sub_reader, self.readers)):
            for s in rd.take(64):
                pp = s.participant_key.bytes + bytes(self.n - 16)
                gid = s.key.bytes + bytes(self.n - 16)
                if s.sample_info.instance_state != InstanceState.Alive:
                    into.get(pp, {}).pop(gid, None)
                else:
                    into.setdefault(pp, {})[gid] = s

    def node(self, name: str):
        """(participant gid, NodeEntitiesInfo) of the node ``name``, or None."""
        for pp, s in self.info.items():
            for node in s.node_entities_info_seq:
                if node.node_name == name:
                    return pp, node
        return None

    def endpoints(self, pp: bytes, kind: str) -> dict[bytes, object]:
        """The application endpoints of a participant (not the discovery topic itself)."""
        got = (self.readers if kind == "readers" else self.writers).get(pp, {})
        return {g: s for g, s in got.items() if s.topic_name != TOPIC}

    def matches(self, name: str) -> bool:
        found = self.node(name)
        if found is None:
            return False
        pp, node = found
        return {bytes(g.data) for g in node.reader_gid_seq} == set(self.endpoints(pp, "readers")) and {
            bytes(g.data) for g in node.writer_gid_seq
        } == set(self.endpoints(pp, "writers"))

    def wait(self, ok, timeout_s: float = 10.0) -> bool:
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            self.poll()
            if ok():
                return True
            time.sleep(0.02)
        return False


def test_a_node_lists_exactly_its_endpoints_and_follows_them(tmp_path):
    from vfkit.ros2.endpoint import Ros2Participant

    with _loopback(tmp_path, 0) as domain:
        part = Ros2Participant(node="graph_probe", namespace="/lab")
        w = part.publisher("/lab/out", "sensor_msgs/msg/JointState")
        r1 = part.subscription("/lab/in", "sensor_msgs/msg/Joy")
        r2 = part.subscription("/lab/in2", "geometry_msgs/msg/PoseStamped", depth=1)
        obs = _Observer(domain)  # a late joiner: transient local gives it the current sample
        assert obs.wait(lambda: obs.matches("graph_probe") and len(obs.endpoints(gid_of(part.dp), "readers")) == 2)
        pp, node = obs.node("graph_probe")
        assert pp == gid_of(part.dp) == part.dp.guid.bytes
        assert node.node_namespace == "/lab"
        assert [bytes(g.data) for g in node.writer_gid_seq] == [gid_of(w)]
        assert [bytes(g.data) for g in node.reader_gid_seq] == [gid_of(r1), gid_of(r2)]
        writers = obs.endpoints(pp, "writers")
        assert writers[gid_of(w)].topic_name == "rt/lab/out"
        assert writers[gid_of(w)].type_name == "sensor_msgs::msg::dds_::JointState_"
        # the discovery writer as ROS 2 makes it; the participant's enclave
        from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsParticipant
        from cyclonedds.core import Policy

        disc = [s for s in obs.writers[pp].values() if s.topic_name == TOPIC]
        assert len(disc) == 1 and disc[0].type_name == "rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_"
        assert disc[0].qos[Policy.Durability] == Policy.Durability.TransientLocal
        assert disc[0].qos[Policy.Userdata].data.startswith(b"typehash=RIHS01_91a0593b")
        pps = BuiltinDataReader(obs.dp, BuiltinTopicDcpsParticipant)
        assert obs.wait(lambda: any(
            s.key.bytes == pp and s.qos[Policy.Userdata].data == b"enclave=/;" for s in pps.read(64)
        ))
        # an endpoint deleted leaves the node; one added joins it
        del r1
        gc.collect()
        r3 = part.subscription("/lab/in3", "sensor_msgs/msg/Joy")
        assert obs.wait(lambda: obs.matches("graph_probe") and [
            bytes(g.data) for g in obs.node("graph_probe")[1].reader_gid_seq
        ] == [gid_of(r2), gid_of(r3)])
        # a participant without a node announces none
        plain = Ros2Participant()
        plain.publisher("/lab/plain", "sensor_msgs/msg/Joy")
        time.sleep(0.3)
        obs.poll()
        assert plain.graph is None and gid_of(plain.dp) not in obs.info
        assert len(obs.info) == 1 and obs.matches("graph_probe")


def test_humble_gids_are_24_octets(tmp_path):
    from vfkit.ros2.endpoint import Ros2Participant

    with _loopback(tmp_path, 1) as domain:
        part = Ros2Participant(node="graph_probe_humble", gid_size=24)
        w = part.publisher("/x", "sensor_msgs/msg/Joy")
        obs = _Observer(domain, n=24)
        assert obs.wait(lambda: obs.matches("graph_probe_humble"))
        pp, node = obs.node("graph_probe_humble")
        assert pp == part.dp.guid.bytes + bytes(8)
        assert [bytes(g.data) for g in node.writer_gid_seq] == [w.guid.bytes + bytes(8)]
        from cyclonedds.core import Policy

        disc = [s for s in obs.writers[pp].values() if s.topic_name == TOPIC]
        assert Policy.Userdata not in disc[0].qos or not disc[0].qos[Policy.Userdata].data


def test_a_fake_master_process_is_a_ros2_node_on_loopback(tmp_path):
    """Two processes: `vfkit ros2 fake-master` and this test's plain DDS participant."""
    from vfkit.ros2.config import Ros2Config
    from vfkit.ros2.fakes import MASTER_NODE_NAME

    csv = tmp_path / "m.csv"
    still = "0,0,0,1,0,0,0"
    csv.write_text(
        "t," + ",".join(f"m{i}_{c}" for i in (1, 2) for c in ("x", "y", "z", "qw", "qx", "qy", "qz")) + "\n"
        + "".join(f"{t},{still},{still}\n" for t in (0, 1))
    )
    with _loopback(tmp_path, 2) as domain:
        proc = subprocess.Popen(
            [sys.executable, "-m", "vfkit.cli", "ros2", "fake-master", "--master-csv", str(csv), "--wait", "60"],
            env=dict(os.environ), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        try:
            obs = _Observer(domain)
            ok = obs.wait(
                lambda: obs.matches(MASTER_NODE_NAME)
                and len(obs.endpoints(obs.node(MASTER_NODE_NAME)[0], "writers")) == 4
                and len(obs.endpoints(obs.node(MASTER_NODE_NAME)[0], "readers")) == 2,
                timeout_s=30.0,
            )
            assert ok, (obs.info, proc.poll())
            pp, node = obs.node(MASTER_NODE_NAME)
            assert node.node_namespace == "/"
            c = Ros2Config()
            assert {s.topic_name for s in obs.endpoints(pp, "writers").values()} == {
                "rt" + c.master_topic(m, role).name for m in range(2) for role in ("pose", "buttons")
            }
            assert {s.topic_name for s in obs.endpoints(pp, "readers").values()} == {
                "rt" + c.master_topic(m, "wrench").name for m in range(2)
            }
        finally:
            proc.terminate()
            proc.communicate(timeout=30)


@pytest.mark.slow  # the node builds its workspace first (about 10 s on a loaded 2-core machine)
def test_the_live_node_is_a_ros2_node_with_exactly_its_endpoints(tmp_path):
    """`vfkit ros2 run` waiting for its robots: node /vfkit with its 11 subscriptions (joint
    states, limits, poses, buttons, re-arm) and 3 publishers (wrenches, diagnostics), and never
    more: the start-up look for another commander reads Cyclone's local discovery data and
    makes no endpoint (docs/ros2.md), so no announcement ever lists a probe."""
    from vfkit.ros2.config import Ros2Config
    from vfkit.ros2.live import NODE_NAME

    with _loopback(tmp_path, 3) as domain:
        proc = subprocess.Popen(
            [sys.executable, "-m", "vfkit.cli", "ros2", "run", "--preset", "A3", "--ready-timeout", "60"],
            env=dict(os.environ), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        try:
            obs = _Observer(domain)

            def settled() -> bool:
                found = obs.node(NODE_NAME)
                return (
                    bool(found) and obs.matches(NODE_NAME)
                    and (len(found[1].reader_gid_seq), len(found[1].writer_gid_seq)) == (11, 3)
                )  # (the node makes its endpoints one by one: the samples in between list fewer)

            assert obs.wait(settled, timeout_s=60.0), (obs.info, obs.most_readers, proc.poll())
            time.sleep(1.0)  # past the start-up look (half a second): still no more than 11 readers
            assert obs.wait(settled, timeout_s=5.0) and obs.most_readers[NODE_NAME] == 11, (
                obs.info, obs.most_readers
            )
            pp, node = obs.node(NODE_NAME)
            c = Ros2Config()
            want_in = {"rt" + t.name for _, t, d in c.topics() if d == "in"}
            want_out = {"rt" + t.name for role, t, d in c.topics() if d == "out" and not role.endswith("command")}
            assert sorted(s.topic_name for s in obs.endpoints(pp, "readers").values()) == sorted(want_in)
            assert sorted(s.topic_name for s in obs.endpoints(pp, "writers").values()) == sorted(want_out)
            assert node.node_namespace == "/"
        finally:
            proc.terminate()
            proc.communicate(timeout=30)
