"""ROS 2's QoS profiles as Cyclone DDS QoS, with the type hash in the user data.

``default``: reliable, volatile, keep last 10 (rmw_qos_profile_default);
``sensor_data``: best effort, volatile, keep last 5 (rmw_qos_profile_sensor_data).
Every endpoint also carries ``typehash=RIHS01_...;`` in its USER_DATA (ROS 2 Iron and
later) and asks for XCDR1, the data representation ROS 2's middlewares use.
"""

from __future__ import annotations

from cyclonedds.core import Policy, Qos
from cyclonedds.util import duration

from vfkit.errors import ConfigError

PROFILES = ("default", "sensor_data")


def user_data(type_hash: str) -> bytes:
    """The USER_DATA value ROS 2 (Iron and later) gives an endpoint of a type."""
    return f"typehash={type_hash};".encode() if type_hash else b""


def endpoint_qos(profile: str, type_hash: str = "", depth: int | None = None) -> Qos:
    """The Cyclone QoS of a ROS 2 profile (``PROFILES``) for an endpoint of a type."""
    if profile == "default":
        pol = [Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.History.KeepLast(depth or 10)]
    elif profile == "sensor_data":
        pol = [Policy.Reliability.BestEffort, Policy.History.KeepLast(depth or 5)]
    else:
        raise ConfigError("qos", profile, f"one of {list(PROFILES)}")
    pol += [Policy.Durability.Volatile, Policy.DataRepresentation(use_cdrv0_representation=True)]
    ud = user_data(type_hash)
    if ud:
        pol.append(Policy.Userdata(ud))
    return Qos(*pol)
