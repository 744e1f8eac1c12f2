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
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
STRING = "std_msgs/msg/String"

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

TOPIC_ROBOT_DESCRIPTION = "/robot_description"
TOPIC_TF_STATIC = "/tf_static"
TOPIC_TF = "/tf"
TOPIC_EE_MEASURED_POSE = "/ee/measured/pose"
TOPIC_EE_REFERENCE_POSE = "/ee/reference/pose"
VIEWER_TOPICS: dict[str, str] = {
    TOPIC_ROBOT_DESCRIPTION: STRING,
    TOPIC_TF_STATIC: TF_MESSAGE,
    TOPIC_TF: TF_MESSAGE,
    TOPIC_EE_MEASURED_POSE: POSE_STAMPED,
    TOPIC_EE_REFERENCE_POSE: POSE_STAMPED,
}
"""Topics for viewers (written once per file or per step; not read back: they follow from the data)."""
LATCHED_TOPICS = (TOPIC_ROBOT_DESCRIPTION, TOPIC_TF_STATIC)

_FOREVER = "    sec: 9223372036\n    nsec: 854775807\n"  # rmw's infinite duration


def qos_profile(topic: str) -> str:
    """The ``offered_qos_profiles`` channel metadata (rosbag2's YAML, numeric enums) of ``topic``:
    history keep-last (1) depth 1, reliable (1), transient local (1) for :data:`LATCHED_TOPICS`,
    else history unknown (3) depth 0, reliable, volatile (2); automatic liveliness (1)."""
    history, depth, durability = (1, 1, 1) if topic in LATCHED_TOPICS else (3, 0, 2)
    return (
        f"- history: {history}\n  depth: {depth}\n  reliability: 1\n  durability: {durability}\n"
        f"  deadline:\n{_FOREVER}  lifespan:\n{_FOREVER}  liveliness: 1\n"
        f"  liveliness_lease_duration:\n{_FOREVER}  avoid_ros_namespace_conventions: false"
    )


_SEP = "=" * 80
_TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
_HEADER = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
_POINT = "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n"
_QUAT = "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
_VECTOR3 = "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
_POSE = "MSG: geometry_msgs/Pose\nPoint position\nQuaternion orientation\n"
_TRANSFORM = "MSG: geometry_msgs/Transform\nVector3 translation\nQuaternion rotation\n"
_TRANSFORM_STAMPED = (
    "MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\nTransform transform\n"
)


def _concat(main: str, *deps: str) -> str:
    return "\n".join([main] + [f"{_SEP}\n{d}" for d in deps])


_DEFINITIONS: dict[str, str] = {
    JOINT_STATE: _concat(
        "std_msgs/Header header\n\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
        _HEADER,
        _TIME,
    ),
    POINT_STAMPED: _concat("std_msgs/Header header\ngeometry_msgs/Point point\n", _HEADER, _TIME, _POINT),
    POSE_STAMPED: _concat("std_msgs/Header header\ngeometry_msgs/Pose pose\n", _HEADER, _TIME, _POSE, _POINT, _QUAT),
    TF_MESSAGE: _concat(
        "geometry_msgs/TransformStamped[] transforms\n", _TRANSFORM_STAMPED, _HEADER, _TIME, _TRANSFORM, _VECTOR3, _QUAT
    ),
    STRING: "string data\n",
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


def pose_stamped_layout(frame_id: str = WORLD_FRAME) -> FixedLayout:
    """geometry_msgs/msg/PoseStamped with a fixed frame_id. Variables: sec, nanosec, position (3,),
    orientation (4,) x y z w."""
    layout = FixedLayout().var("sec", "<i4").var("nanosec", "<u4").const_string(frame_id)
    return layout.var("position", "<f8", 3).var("orientation", "<f8", 4)


def tf_message_layout(pairs: list[tuple[str, str]]) -> FixedLayout:
    """tf2_msgs/msg/TFMessage of the fixed (parent, child) frame pairs. Variables per transform j:
    sec{j}, nanosec{j}, translation{j} (3,) m, rotation{j} (4,) x y z w."""
    layout = FixedLayout().const_uint32(len(pairs))
    for j, (parent, child) in enumerate(pairs):
        layout.var(f"sec{j}", "<i4").var(f"nanosec{j}", "<u4").const_string(parent).const_string(child)
        layout.var(f"translation{j}", "<f8", 3).var(f"rotation{j}", "<f8", 4)
    return layout


def string_message(text: str) -> bytes:
    """One std_msgs/msg/String message holding ``text``."""
    return FixedLayout().const_string(text).encode()[0]
