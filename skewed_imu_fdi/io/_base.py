"""What every bag module shares: the Jazzy type store, the message types, the default QoS
and the one-line errors."""

from __future__ import annotations

from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

#: The ROS 2 Jazzy message classes and CDR (de)serializers.
TYPESTORE: Typestore = get_typestore(Stores.ROS2_JAZZY)

JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"
IMU_TYPE = "sensor_msgs/msg/Imu"
DIAGNOSTIC_ARRAY_TYPE = "diagnostic_msgs/msg/DiagnosticArray"

_INFINITE = QosTime(sec=9223372036, nsec=854775807)

#: What `ros2 bag record` stores for a default publisher: reliable, volatile.
DEFAULT_QOS = Qos(
    history=QosHistory.UNKNOWN,
    depth=0,
    reliability=QosReliability.RELIABLE,
    durability=QosDurability.VOLATILE,
    deadline=_INFINITE,
    lifespan=_INFINITE,
    liveliness=QosLiveliness.AUTOMATIC,
    liveliness_lease_duration=_INFINITE,
    avoid_ros_namespace_conventions=False,
)

BAG_SUFFIXES = (".mcap", ".db3", ".bag")


class BagError(Exception):
    """A bag cannot be written or read; the message is one human-readable line."""


class BagTruncated(BagError):
    """Raised after the last message of a bag that ends mid-file: what came before was read.

    ``messages`` is how many messages of the topic were read before the break.
    """

    def __init__(self, message: str, messages: int) -> None:
        super().__init__(message)
        self.messages = messages


def error_line(err: BaseException, limit: int = 300) -> str:
    text = " ".join(str(err).split()) or type(err).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def norm_topic(name: str) -> str:
    """Topic names compare with or without their leading slash."""
    return "/" + name.strip().lstrip("/")
