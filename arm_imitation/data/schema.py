"""Names, topics and ROS 2 message definitions of the demonstration MCAP format (no mcap import).

Message definitions follow the ROS 2 concatenated ``.msg`` format (``ros2msg`` schema encoding):
the main type, then each dependency after a ``====`` line and ``MSG: pkg/Type``. They are the
standard ROS 2 (Humble+) definitions without comments, so ROS 2 tools, Foxglove and Rerun decode
the files with no code of ours.
"""

from __future__ import annotations

import numpy as np

from arm_imitation.data.cdr import FixedLayout

FORMAT_VERSION = 1
PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
METADATA_NAME = "arm_imitation"
FILE_INFO_NAME = "arm_imitation.file"
FILE_INFO_KEYS = ("format_version", "n_steps", "time_scheme", "metadata_sha256", "mjcf_sha256", "writer")
MJCF_ATTACHMENT_NAME = "two_link_arm.xml"
MJCF_MEDIA_TYPE = "application/xml"
TIME_SCHEME = "t[k] = k * control_period (float64); stamp = round(t[k] * 1e9) ns from episode start"
WORLD_FRAME = "world"
CHUNK_SIZE = 4096
"""Bytes of uncompressed messages per chunk (~10 control steps), so a crash or cut loses little."""

JOINT_STATE = "sensor_msgs/msg/JointState"
POINT_STAMPED = "geometry_msgs/msg/PointStamped"

TOPIC_JOINT_STATES = "/joint_states"
TOPIC_EXPERT = "/expert/effort"
TOPIC_EE_MEASURED = "/ee/measured"
TOPIC_EE_REFERENCE = "/ee/reference"
TOPIC_SCHEMAS: dict[str, str] = {
    TOPIC_JOINT_STATES: JOINT_STATE,
    TOPIC_EXPERT: JOINT_STATE,
    TOPIC_EE_MEASURED: POINT_STAMPED,
    TOPIC_EE_REFERENCE: POINT_STAMPED,
}
TOPICS: tuple[str, ...] = tuple(TOPIC_SCHEMAS)

_SEP = "=" * 80
_TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
_HEADER = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
_POINT = "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n"


def _concat(main: str, *deps: str) -> str:
    return "\n".join([main] + [f"{_SEP}\n{d}" for d in deps])


_DEFINITIONS: dict[str, str] = {
    JOINT_STATE: _concat(
        "std_msgs/Header header\n\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
        _HEADER,
        _TIME,
    ),
    POINT_STAMPED: _concat("std_msgs/Header header\ngeometry_msgs/Point point\n", _HEADER, _TIME, _POINT),
}


def schema_text(name: str) -> str:
    """The concatenated ROS 2 message definition for ``name`` (one of TOPIC_SCHEMAS' values)."""
    try:
        return _DEFINITIONS[name]
    except KeyError:
        raise KeyError(f"no message definition for {name!r}; known: {sorted(_DEFINITIONS)}") from None


def stamp_ns(t: np.ndarray) -> np.ndarray:
    """Integer nanoseconds ``round(t * 1e9)`` for times ``t`` (T,) s >= 0, as int64 (T,)."""
    ns = np.rint(np.asarray(t, dtype=np.float64) * 1e9)
    if np.any(ns < 0) or np.any(ns >= 2**31 * 1e9):
        raise ValueError("times must be within [0, 2**31) s (int32 seconds in builtin_interfaces/Time)")
    return ns.astype(np.int64)


def joint_state_layout(names: list[str], with_state: bool = True) -> FixedLayout:
    """sensor_msgs/msg/JointState with frame_id "", fixed ``names``; position/velocity of len(names)
    when ``with_state`` else empty; effort of len(names). Variables: sec, nanosec, [position,
    velocity,] effort."""
    n = len(names)
    layout = FixedLayout().var("sec", "<i4").var("nanosec", "<u4").const_string("").const_string_seq(names)
    layout.float64_seq("position" if with_state else None, n if with_state else 0)
    layout.float64_seq("velocity" if with_state else None, n if with_state else 0)
    return layout.float64_seq("effort", n)


def point_stamped_layout(frame_id: str = WORLD_FRAME) -> FixedLayout:
    """geometry_msgs/msg/PointStamped with a fixed frame_id. Variables: sec, nanosec, point (3,)."""
    return FixedLayout().var("sec", "<i4").var("nanosec", "<u4").const_string(frame_id).var("point", "<f8", 3)
