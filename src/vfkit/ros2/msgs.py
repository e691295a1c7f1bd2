"""The standard ROS 2 message types vfkit sends and receives, as Cyclone DDS IDL types.

Each class is the DDS form of a ROS 2 interface (the ``.msg`` definitions of
builtin_interfaces, std_msgs, geometry_msgs, sensor_msgs and diagnostic_msgs, Humble to
Jazzy, which agree for these types): DDS type name ``pkg::msg::dds_::T_``, final
extensibility, keyless, serialised as classic CDR (XCDR1), the fields in the order and with
the types of the definition (``float64`` -> double, ``byte`` -> octet, ``T[]`` -> an
unbounded sequence). ``ROS_TYPE`` names the ROS 2 type; ``TYPE_HASH`` is its RIHS01
type-description hash, which ROS 2 Iron and later put in each endpoint's user data
(``typehash=RIHS01_...;``). Both are checked against ``rosbags`` (an independent
implementation) in tests/test_ros2_wire.py.
"""

from dataclasses import dataclass, field

import cyclonedds.idl.types as t
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.annotations import final


@dataclass
@final
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: t.int32 = 0
    nanosec: t.uint32 = 0


@dataclass
@final
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
@final
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0


@dataclass
@final
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0


@dataclass
@final
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0
    w: t.float64 = 1.0


@dataclass
@final
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
@final
class PoseStamped(IdlStruct, typename="geometry_msgs::msg::dds_::PoseStamped_"):
    header: Header = field(default_factory=Header)
    pose: Pose = field(default_factory=Pose)


@dataclass
@final
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass
@final
class TwistStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TwistStamped_"):
    header: Header = field(default_factory=Header)
    twist: Twist = field(default_factory=Twist)


@dataclass
@final
class Wrench(IdlStruct, typename="geometry_msgs::msg::dds_::Wrench_"):
    force: Vector3 = field(default_factory=Vector3)
    torque: Vector3 = field(default_factory=Vector3)


@dataclass
@final
class WrenchStamped(IdlStruct, typename="geometry_msgs::msg::dds_::WrenchStamped_"):
    header: Header = field(default_factory=Header)
    wrench: Wrench = field(default_factory=Wrench)


@dataclass
@final
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header = field(default_factory=Header)
    name: t.sequence[str] = field(default_factory=list)
    position: t.sequence[t.float64] = field(default_factory=list)
    velocity: t.sequence[t.float64] = field(default_factory=list)
    effort: t.sequence[t.float64] = field(default_factory=list)


@dataclass
@final
class Joy(IdlStruct, typename="sensor_msgs::msg::dds_::Joy_"):
    header: Header = field(default_factory=Header)
    axes: t.sequence[t.float32] = field(default_factory=list)
    buttons: t.sequence[t.int32] = field(default_factory=list)


@dataclass
@final
class MultiArrayDimension(IdlStruct, typename="std_msgs::msg::dds_::MultiArrayDimension_"):
    label: str = ""
    size: t.uint32 = 0
    stride: t.uint32 = 0


@dataclass
@final
class MultiArrayLayout(IdlStruct, typename="std_msgs::msg::dds_::MultiArrayLayout_"):
    dim: t.sequence[MultiArrayDimension] = field(default_factory=list)
    data_offset: t.uint32 = 0


@dataclass
@final
class Float64MultiArray(IdlStruct, typename="std_msgs::msg::dds_::Float64MultiArray_"):
    layout: MultiArrayLayout = field(default_factory=MultiArrayLayout)
    data: t.sequence[t.float64] = field(default_factory=list)


@dataclass
@final
class KeyValue(IdlStruct, typename="diagnostic_msgs::msg::dds_::KeyValue_"):
    key: str = ""
    value: str = ""


@dataclass
@final
class DiagnosticStatus(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticStatus_"):
    level: t.byte = 0  # OK = 0, WARN = 1, ERROR = 2, STALE = 3
    name: str = ""
    message: str = ""
    hardware_id: str = ""
    values: t.sequence[KeyValue] = field(default_factory=list)


@dataclass
@final
class DiagnosticArray(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticArray_"):
    header: Header = field(default_factory=Header)
    status: t.sequence[DiagnosticStatus] = field(default_factory=list)


#: DiagnosticStatus levels
OK, WARN, ERROR, STALE = 0, 1, 2, 3

#: ROS 2 type name -> (class, RIHS01 type hash); the hashes are those of ROS 2 Iron and later
#: (equal to what rosbags computes from the same definitions: tests/test_ros2_wire.py)
TYPES: dict[str, tuple[type[IdlStruct], str]] = {
    "builtin_interfaces/msg/Time": (Time, "RIHS01_b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197"),
    "std_msgs/msg/Header": (Header, "RIHS01_f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01"),
    "geometry_msgs/msg/Point": (Point, "RIHS01_6963084842a9b04494d6b2941d11444708d892da2f4b09843b9c43f42a7f6881"),
    "geometry_msgs/msg/Vector3": (Vector3, "RIHS01_cc12fe83e4c02719f1ce8070bfd14aecd40f75a96696a67a2a1f37f7dbb0765d"),
    "geometry_msgs/msg/Quaternion": (Quaternion, "RIHS01_8a765f66778c8ff7c8ab94afcc590a2ed5325a1d9a076ffff38fbce36f458684"),
    "geometry_msgs/msg/Pose": (Pose, "RIHS01_d501954e9476cea2996984e812054b68026ae0bfae789d9a10b23daf35cc90fa"),
    "geometry_msgs/msg/PoseStamped": (PoseStamped, "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8"),
    "geometry_msgs/msg/Twist": (Twist, "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"),
    "geometry_msgs/msg/TwistStamped": (TwistStamped, "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64"),
    "geometry_msgs/msg/Wrench": (Wrench, "RIHS01_018e8519d57c16adbe97c9fe1460ef21fec7e31bc541de3d653a35895677ce52"),
    "geometry_msgs/msg/WrenchStamped": (WrenchStamped, "RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77"),
    "sensor_msgs/msg/JointState": (JointState, "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e"),
    "sensor_msgs/msg/Joy": (Joy, "RIHS01_0d356c79cad3401e35ffeb75a96a96e08be3ef896b8b83841d73e890989372c5"),
    "std_msgs/msg/MultiArrayDimension": (MultiArrayDimension, "RIHS01_5e773a60a4c7fc8a54985f307c7837aa2994252a126c301957a24e31282c9cbe"),
    "std_msgs/msg/MultiArrayLayout": (MultiArrayLayout, "RIHS01_4c66e6f78e740ac103a94cf63259f968e48c617e7699e829b63c21a5cb50dac6"),
    "std_msgs/msg/Float64MultiArray": (Float64MultiArray, "RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f"),
    "diagnostic_msgs/msg/KeyValue": (KeyValue, "RIHS01_d68081eaa540288c5440753baecef0c4e16e81a5f78ad68902ded5100413bb42"),
    "diagnostic_msgs/msg/DiagnosticStatus": (DiagnosticStatus, "RIHS01_b0e3e692ea2d54a8af2f4ef1930e81556a2db55216b771f8a7d2724ed47bf0e4"),
    "diagnostic_msgs/msg/DiagnosticArray": (DiagnosticArray, "RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e"),
}


# -- ROS 2's graph: rmw_dds_common (vfkit.ros2.graph publishes these) -------------------------
# rmw_dds_common/msg/Gid is ``char[16] data`` from Iron on and ``char[24] data`` in Humble (the
# size of rmw_gid_t); rosidl maps a .msg ``char`` to IDL uint8, so the array is 16 or 24 octets
# on the wire, a Cyclone GUID in the first 16 and zeros after. The names are
# ``string<=256`` (bounded, the same bytes as a string in CDR). Not in TYPES: they are not
# topics of the live node, and their hashes are rosidl's (char as uint8), not rosbags' store
# (which hashes char as its own type): tests/test_ros2_graph.py.


@dataclass
@final
class Gid(IdlStruct, typename="rmw_dds_common::msg::dds_::Gid_"):
    data: t.array[t.uint8, 16] = field(default_factory=lambda: bytes(16))


@dataclass
@final
class NodeEntitiesInfo(IdlStruct, typename="rmw_dds_common::msg::dds_::NodeEntitiesInfo_"):
    node_namespace: t.bounded_str[256] = "/"
    node_name: t.bounded_str[256] = ""
    reader_gid_seq: t.sequence[Gid] = field(default_factory=list)
    writer_gid_seq: t.sequence[Gid] = field(default_factory=list)


@dataclass
@final
class ParticipantEntitiesInfo(IdlStruct, typename="rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_"):
    gid: Gid = field(default_factory=Gid)
    node_entities_info_seq: t.sequence[NodeEntitiesInfo] = field(default_factory=list)


@dataclass
@final
class GidHumble(IdlStruct, typename="rmw_dds_common::msg::dds_::Gid_"):
    data: t.array[t.uint8, 24] = field(default_factory=lambda: bytes(24))


@dataclass
@final
class NodeEntitiesInfoHumble(IdlStruct, typename="rmw_dds_common::msg::dds_::NodeEntitiesInfo_"):
    node_namespace: t.bounded_str[256] = "/"
    node_name: t.bounded_str[256] = ""
    reader_gid_seq: t.sequence[GidHumble] = field(default_factory=list)
    writer_gid_seq: t.sequence[GidHumble] = field(default_factory=list)


@dataclass
@final
class ParticipantEntitiesInfoHumble(
    IdlStruct, typename="rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_"
):
    gid: GidHumble = field(default_factory=GidHumble)
    node_entities_info_seq: t.sequence[NodeEntitiesInfoHumble] = field(default_factory=list)


#: Gid size (octets) -> (Gid, NodeEntitiesInfo, ParticipantEntitiesInfo, RIHS01 hash of
#: ParticipantEntitiesInfo or "" where ROS 2 has none: Humble has no type hashes)
GRAPH_TYPES: dict[int, tuple[type[IdlStruct], type[IdlStruct], type[IdlStruct], str]] = {
    16: (Gid, NodeEntitiesInfo, ParticipantEntitiesInfo,
         "RIHS01_91a0593bacdcc50ea9bdcf849a938b128412cc1ea821245c663bcd26f83c295e"),
    24: (GidHumble, NodeEntitiesInfoHumble, ParticipantEntitiesInfoHumble, ""),
}
