"""vfkit.ros2 on the wire, against an independent implementation: every message type vfkit
sends or receives gives the same CDR bytes as ``rosbags`` (its own CDR serialiser and its
ROS 2 Jazzy and Humble type definitions) and reads back to the same values both ways; the
field names, order and types match those definitions; the RIHS01 hashes are what rosbags
computes; topic and type names follow ROS 2's DDS naming rule (written out here from the
rule, not taken from vfkit)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("cyclonedds")
from rosbags.typesys import Stores, get_typestore  # noqa: E402
from rosbags.typesys.store import Nodetype  # noqa: E402

from vfkit.errors import ConfigError  # noqa: E402
from vfkit.ros2 import msgs  # noqa: E402
from vfkit.ros2.names import check_topic, dds_topic, dds_type, ros_type  # noqa: E402
from vfkit.ros2.qos import endpoint_qos, user_data  # noqa: E402

JAZZY = get_typestore(Stores.ROS2_JAZZY)
HUMBLE = get_typestore(Stores.ROS2_HUMBLE)
NUMPY_OF = {"float64": np.float64, "float32": np.float32, "int32": np.int32, "uint32": np.uint32, "byte": np.uint8}


def _rule(ros_name: str) -> str:
    """ROS 2's rule (rmw_cyclonedds_cpp / rmw_fastrtps_cpp create_type_name):
    package::msg::dds_::Name_ for the message package/msg/Name."""
    package, kind, name = ros_name.split("/")
    return package + "::" + kind + "::dds_::" + name + "_"


def _sample(ros_name: str, rng: np.random.Generator, ts=JAZZY):
    """(cyclone sample, rosbags sample) with the same random values, built from rosbags'
    field definitions (so a field vfkit lacks or misnames fails here)."""
    cls, _ = msgs.TYPES[ros_name]
    _, fields = ts.fielddefs[ros_name]
    cy, rb = {}, {}
    for fname, (node, desc) in fields:
        if node == Nodetype.NAME:
            cy[fname], rb[fname] = _sample(desc, rng, ts)
        elif node == Nodetype.BASE:
            cy[fname], rb[fname] = _base(desc[0], rng)
        elif node == Nodetype.SEQUENCE:
            (inner_node, inner), _bound = desc
            n = int(rng.integers(0, 4))
            if inner_node == Nodetype.NAME:
                pairs = [_sample(inner, rng, ts) for _ in range(n)]
                cy[fname], rb[fname] = [p[0] for p in pairs], [p[1] for p in pairs]
            elif inner[0] == "string":
                vals = [_base("string", rng)[0] for _ in range(n)]
                cy[fname], rb[fname] = vals, list(vals)
            else:
                vals = [_base(inner[0], rng)[0] for _ in range(n)]
                cy[fname], rb[fname] = vals, np.array(vals, dtype=NUMPY_OF[inner[0]])
        else:  # pragma: no cover - no fixed arrays in these types
            raise AssertionError((ros_name, fname, node))
    return cls(**cy), ts.types[ros_name](**rb)


def _base(kind: str, rng: np.random.Generator):
    if kind == "float64":
        v = float(rng.normal())
    elif kind == "float32":
        v = float(np.float32(rng.normal()))
    elif kind == "int32":
        v = int(rng.integers(-(2**31), 2**31))
    elif kind == "uint32":
        v = int(rng.integers(0, 2**32))
    elif kind == "byte":  # an octet; rosbags packs it as a signed char, so keep to 0..127
        v = int(rng.integers(0, 128))
    elif kind == "string":
        v = "".join(rng.choice(list("abcXYZ_/ é"), size=int(rng.integers(0, 9))))
    else:  # pragma: no cover
        raise AssertionError(kind)
    return v, v


def _same(cy, rb) -> None:
    """A cyclone sample and a rosbags one hold the same values, field by field."""
    for f in dataclasses.fields(cy):
        a, b = getattr(cy, f.name), getattr(rb, f.name)
        if dataclasses.is_dataclass(a):
            _same(a, b)
        elif isinstance(a, list) and a and dataclasses.is_dataclass(a[0]):
            assert len(a) == len(b)
            for x, y in zip(a, b):
                _same(x, y)
        elif isinstance(a, list):
            assert list(a) == list(b), f.name
        else:
            assert a == b, (f.name, a, b)


TYPE_NAMES = sorted(msgs.TYPES)


@pytest.mark.parametrize("name", TYPE_NAMES)
def test_same_bytes_and_values_as_rosbags(name):
    rng = np.random.default_rng(abs(hash(name)) % 2**32)
    for _ in range(20):
        cy, rb = _sample(name, rng)
        ours = cy.serialize()
        theirs = bytes(JAZZY.serialize_cdr(rb, name))
        assert ours == theirs, name
        assert ours[:4] == b"\x00\x01\x00\x00"  # classic CDR, little endian (XCDR1)
        _same(cy, JAZZY.deserialize_cdr(ours, name))
        _same(type(cy).deserialize(theirs), rb)


@pytest.mark.parametrize("name", TYPE_NAMES)
def test_fields_and_names_follow_the_ros2_definitions_and_rules(name):
    cls, type_hash = msgs.TYPES[name]
    assert cls.__idl_typename__ == _rule(name)
    assert dds_type(name) == _rule(name) and ros_type(_rule(name)) == name
    _, fields = JAZZY.fielddefs[name]
    assert [f.name for f in dataclasses.fields(cls)] == [f for f, _ in fields]
    # the same definition in Humble, and the RIHS01 hash both stores compute from it
    assert HUMBLE.fielddefs[name] == JAZZY.fielddefs[name]
    assert type_hash == JAZZY.hash_rihs01(name) == HUMBLE.hash_rihs01(name)


def test_every_message_type_the_issue_names_is_there():
    need = {
        "sensor_msgs/msg/JointState", "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TwistStamped",
        "geometry_msgs/msg/WrenchStamped", "std_msgs/msg/Float64MultiArray", "sensor_msgs/msg/Joy",
        "diagnostic_msgs/msg/DiagnosticArray", "builtin_interfaces/msg/Time",
    }
    assert need <= set(msgs.TYPES)


@pytest.mark.parametrize(
    ("ros", "dds"),
    [("/r1/get/joint_states", "rt/r1/get/joint_states"), ("chatter", "rt/chatter"),
     ("/PSM1/measured_js", "rt/PSM1/measured_js"), ("/a_1/b2", "rt/a_1/b2")],
)
def test_topic_names_on_the_wire(ros, dds):
    assert dds_topic(ros) == dds  # ROS 2: "rt" + the fully qualified name


@pytest.mark.parametrize("bad", ["", "/", "/a//b", "/a/", "/a b", "/1a", "/a/__b", "/a-b", "/a/é"])
def test_bad_topic_names_are_refused_with_the_rule(bad):
    with pytest.raises(ConfigError, match="topic"):
        check_topic(bad, "topic")


def test_qos_profiles_are_ros2s_with_the_type_hash_in_the_user_data():
    from cyclonedds.core import Policy
    from cyclonedds.util import duration

    h = msgs.TYPES["sensor_msgs/msg/JointState"][1]
    d = endpoint_qos("default", h)
    s = endpoint_qos("sensor_data", h)
    assert d[Policy.Reliability] == Policy.Reliability.Reliable(duration(milliseconds=100))
    assert s[Policy.Reliability] == Policy.Reliability.BestEffort
    assert d[Policy.History] == Policy.History.KeepLast(10)
    assert s[Policy.History] == Policy.History.KeepLast(5)
    assert d[Policy.Durability] == Policy.Durability.Volatile
    assert d[Policy.Userdata].data == b"typehash=" + h.encode() + b";"
    assert user_data(h).decode().startswith("typehash=RIHS01_")
    with pytest.raises(ConfigError, match="qos"):
        endpoint_qos("fast", h)


def test_ros_domain_id_is_read_as_ros2_reads_it():
    from vfkit.ros2.endpoint import domain_id

    assert domain_id({}) == 0 and domain_id({"ROS_DOMAIN_ID": ""}) == 0
    assert domain_id({"ROS_DOMAIN_ID": "42"}) == 42
    for bad in ("-1", "233", "x"):
        with pytest.raises(ConfigError, match="ROS_DOMAIN_ID"):
            domain_id({"ROS_DOMAIN_ID": bad})
