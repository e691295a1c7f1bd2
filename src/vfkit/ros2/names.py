"""ROS 2's names on the DDS wire (the rules of rmw_cyclonedds_cpp and rmw_fastrtps_cpp).

A ROS 2 topic ``/a/b`` is the DDS topic ``rt/a/b``; a message type ``pkg/msg/T`` is the DDS
type ``pkg::msg::dds_::T_``. A topic name is absolute after remapping: it starts with ``/``
(a relative name is resolved against the node's namespace, here always ``/``), its tokens
are ``[A-Za-z_][A-Za-z0-9_]*`` (a token may start with a digit only after the first), it
has no ``//``, no ``__`` and no trailing ``/`` (docs/ros2.md, "Names").
"""

from __future__ import annotations

import re

from vfkit.errors import ConfigError

TOPIC_PREFIX = "rt"
_TOKEN = re.compile(r"^[A-Za-z0-9_]+$")
_TYPE = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)/msg/([A-Z][A-Za-z0-9]*)$")


def check_topic(name: str, field: str = "topic") -> str:
    """The absolute ROS 2 topic name of ``name`` ("a/b" becomes "/a/b"); ConfigError naming
    ``field`` when it breaks ROS 2's rules."""
    if not isinstance(name, str) or not name:
        raise ConfigError(field, name, "a ROS 2 topic name such as /r1/get/joint_states")
    full = name if name.startswith("/") else "/" + name
    why = None
    if full.endswith("/") or "//" in full:
        why = "no empty token (no '//' and no trailing '/')"
    elif "__" in full:
        why = "no '__' (reserved by ROS 2)"
    else:
        for i, tok in enumerate(full[1:].split("/")):
            if not _TOKEN.match(tok):
                why = f"tokens of letters, digits and '_' ({tok!r} is not)"
                break
            if tok[0].isdigit() and i == 0:
                why = f"a first token that does not start with a digit ({tok!r})"
                break
    if why:
        raise ConfigError(field, name, f"a ROS 2 topic name: {why}")
    return full


def dds_topic(ros_topic: str) -> str:
    """The DDS topic of a ROS 2 topic: "/a/b" -> "rt/a/b"."""
    return TOPIC_PREFIX + check_topic(ros_topic)


def dds_type(ros_type: str) -> str:
    """The DDS type name of a ROS 2 message type: "pkg/msg/T" -> "pkg::msg::dds_::T_"."""
    m = _TYPE.match(ros_type)
    if not m:
        raise ConfigError("type", ros_type, "a ROS 2 message type such as sensor_msgs/msg/JointState")
    return f"{m.group(1)}::msg::dds_::{m.group(2)}_"


def ros_type(dds_name: str) -> str:
    """The inverse of ``dds_type``."""
    m = re.match(r"^([A-Za-z][A-Za-z0-9_]*)::msg::dds_::([A-Z][A-Za-z0-9]*)_$", dds_name)
    if not m:
        raise ConfigError("type", dds_name, "a DDS type name such as sensor_msgs::msg::dds_::JointState_")
    return f"{m.group(1)}/msg/{m.group(2)}"
