"""Bag input and output for simulate, replay and record, through `rosbags` only (no rclpy).

Writing: :class:`BagWriter` makes a rosbag2 bag (metadata version 9, MCAP storage) and
serializes messages with the ROS 2 Jazzy type store of `rosbags`. A bag appears at its path
only when it is complete: it is written into a hidden sibling folder and renamed into place on
a clean exit; an exception leaves nothing behind.

Reading: a rosbag2 folder (with ``metadata.yaml``), a bare ``.mcap`` (or ``.db3``) file, or a
ROS 1 ``.bag`` file. Every failure, from a missing path to a corrupt file, is a
:class:`BagError` with a one-line message.

A bag truncated mid-file (a recorder killed, a copy cut short: an MCAP file without its
closing magic) is not refused: :func:`read_rates` then reads it sequentially up to the last
complete record, including the complete records of a cut uncompressed chunk, and raises
:class:`BagTruncated` after the last message it could read, so that the caller keeps what
came before the break. The records are walked with the ``mcap`` library's ``StreamReader``
(`truncated`), which also parses them.

Two things `rosbags` 0.11 does on its own that this module works around:

* Its folder reader matches each topic of ``metadata.yaml`` to the storage's channels by QoS
  as well as by name and type; when they disagree (the mcap Go tool's ``talker`` bag in
  rosbag2's own tests does), it yields no message at all, silently. For an uncompressed MCAP
  folder this module therefore reads the storage files themselves, as rosbag2 does, after
  the folder's metadata has been validated.
* Its high-level ``AnyReader`` parses the embedded definitions of every topic and fails on the
  whole bag if one of them does not parse (service event types, for instance). Here only the
  definitions of the topics actually read are parsed, with the Jazzy store as the fallback.

The hot message types have specialised little-endian CDR codecs here, because rosbags'
generic (de)serializers dominate replay's time: :func:`decode_joint_state` (used by
:func:`read_rates`), :func:`encode_imu` (used by :meth:`BagWriter.write_imu`) and
:func:`encode_diagnostic_array` (fdi/statistics at every epoch). They
produce exactly what rosbags produces, byte for byte and value for value, and anything they
do not handle (big-endian or other encapsulations, a bag whose definition of the type is not
the Jazzy one, ROS 1 bags, malformed data) goes to rosbags. The bag container stays rosbags':
its MCAP reader yields a raw message in about 4 us, the ``mcap`` library's in 9 to 16 us
(measured on a 20,000-epoch bag).

The work is split by job, and this module is the one to import from: `messages` (builders
and the rates epochs, the one `Status` type), `cdr` (the fast codecs), `writer` (BagWriter),
`reader` (every
kind of bag), `truncated` (bags cut short); `_base` holds the type store and the errors.
"""

from ..topics import RATES_TOPIC
from ._base import (
    DEFAULT_QOS,
    DIAGNOSTIC_ARRAY_TYPE,
    IMU_TYPE,
    JOINT_STATE_TYPE,
    TYPESTORE,
    BagError,
    BagTruncated,
)
from .cdr import (
    FAST_CODECS,
    JointStateDecoder,
    decode_joint_state,
    encode_diagnostic_array,
    encode_imu,
)
from .messages import (
    RatesMsg,
    diagnostic_array,
    header,
    imu,
    joint_state,
    stamp_to_ns,
    time_msg,
)
from .reader import (
    count_messages,
    list_topics,
    read_imu_angular_velocity,
    read_messages,
    read_rates,
    read_rates_blocks,
)
from .writer import BagWriter

__all__ = [
    "DEFAULT_QOS",
    "DIAGNOSTIC_ARRAY_TYPE",
    "FAST_CODECS",
    "IMU_TYPE",
    "JOINT_STATE_TYPE",
    "JointStateDecoder",
    "RATES_TOPIC",
    "TYPESTORE",
    "BagError",
    "BagTruncated",
    "BagWriter",
    "RatesMsg",
    "count_messages",
    "decode_joint_state",
    "diagnostic_array",
    "encode_diagnostic_array",
    "encode_imu",
    "header",
    "imu",
    "joint_state",
    "list_topics",
    "read_imu_angular_velocity",
    "read_messages",
    "read_rates",
    "read_rates_blocks",
    "stamp_to_ns",
    "time_msg",
]
