"""One MCAP file per demonstration: ROS 2 profile, CDR-encoded standard messages, exact round trip.

File layout (written in this order, so a truncated file still carries its context):

* header: profile ``ros2``;
* attachment ``two_link_arm.xml`` (media type ``application/xml``): the exact MJCF used;
* metadata record ``arm_imitation``: every key of :attr:`DemoRecord.metadata`, value JSON-encoded
  (:func:`~arm_imitation.data.demo.canonical_json`);
* metadata record ``arm_imitation.file``: format version, step count, time scheme, SHA-256 digests
  of the metadata and the MJCF, writer version;
* zstd chunks of ~4 KiB (about 9 control steps) holding, per control step k, four messages with
  log time = publish time = header stamp, sequence = k:

  ============== =============================== ==============================================
  topic          type                            content
  ============== =============================== ==============================================
  /joint_states  sensor_msgs/msg/JointState      name, position = q, velocity = qd, effort = tau
                                                 (the torque actually applied)
  /expert/effort sensor_msgs/msg/JointState      name, effort = tau_expert (the expert's
                                                 noise-free label); position, velocity empty
  /ee/measured   geometry_msgs/msg/PointStamped  measured end effector (x, y, 0) m, frame world
  /ee/reference  geometry_msgs/msg/PointStamped  reference end effector (x, y, 0) m, frame world
  ============== =============================== ==============================================

* and the viewer topics (:mod:`arm_imitation.data.viewer_topics`), derived from the above and not
  read back: ``/robot_description`` (std_msgs/msg/String, the arm's URDF) and ``/tf_static``
  (tf2_msgs/msg/TFMessage) once at t = 0; per step ``/tf`` (the link frames),
  ``/ee/measured/pose`` and ``/ee/reference/pose`` (geometry_msgs/msg/PoseStamped).

Every channel carries ``offered_qos_profiles`` metadata (:func:`~arm_imitation.data.schema.qos_profile`).

Schemas are the standard ``ros2msg`` definitions (:mod:`arm_imitation.data.schema`), so ROS 2
tools, Foxglove and Rerun (``rerun mcap convert demo_0.mcap -o demo_0.rrd --timeline-type duration``)
open the files as they are and draw the arm. Stamps are simulated time since the episode start (as a
simulator's ``/clock`` counts it), hence the duration timeline.
Payloads are encoded by :mod:`arm_imitation.data.cdr`, byte-identical to ``mcap_ros2``'s encoder.

Integrity: chunk CRCs, the data-section CRC and the summary CRC are all written and checked by
:func:`read_demo`, so any damaged byte is detected; the SHA-256 digests cross-check the metadata
and the MJCF.

Time scheme (exact): ``t[k] = k * control_period`` in float64, enforced by DemoRecord. Stamps and
log times hold ``round(t[k] * 1e9)`` ns since the start of the episode; the reader checks them and
returns ``t`` recomputed from the grid, so ``t`` round-trips bitwise. All float64 arrays go through
CDR float64 fields and round-trip bitwise.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import re
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from arm_imitation.atomic import atomic_write
from arm_imitation.data.demo import (  # noqa: F401  (re-exported API)
    REQUIRED_METADATA_KEYS,
    DemoRecord,
    canonical_json,
    time_grid,
)
from arm_imitation.data.reader import PartialDemo, read_demo  # noqa: F401  (re-exported API)
from arm_imitation.data.schema import (  # noqa: F401  (re-exported API)
    CHUNK_SIZE,
    FILE_INFO_NAME,
    FORMAT_VERSION,
    MESSAGE_ENCODING,
    METADATA_NAME,
    MJCF_ATTACHMENT_NAME,
    MJCF_MEDIA_TYPE,
    PROFILE,
    SCHEMA_ENCODING,
    TIME_SCHEME,
    TOPIC_EE_MEASURED,
    TOPIC_EE_REFERENCE,
    TOPIC_EXPERT,
    TOPIC_JOINT_STATES,
    TOPIC_SCHEMAS,
    TOPICS,
    VIEWER_TOPICS,
    WORLD_FRAME,
    joint_state_layout,
    point_stamped_layout,
    qos_profile,
    schema_text,
    stamp_ns,
)
from arm_imitation.data.viewer_topics import viewer_messages
from arm_imitation.errors import ConfigError, McapReadError  # noqa: F401  (McapReadError re-exported)

_MCAP_VERSION = importlib.metadata.version("mcap")


@functools.lru_cache(maxsize=1)
def _installed_version() -> str:
    try:
        return importlib.metadata.version("arm_imitation")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def _file_info(record: DemoRecord) -> dict[str, str]:
    return {
        "format_version": str(FORMAT_VERSION),
        "n_steps": str(record.n_steps),
        "time_scheme": TIME_SCHEME,
        "metadata_sha256": hashlib.sha256(canonical_json(record.metadata).encode()).hexdigest(),
        "mjcf_sha256": hashlib.sha256(record.mjcf_xml.encode()).hexdigest(),
        "writer": f"arm_imitation {_installed_version()}",
    }


def encode_topics(record: DemoRecord) -> dict[str, list[bytes]]:
    """CDR payloads of every message, per topic, T each (vectorised, byte-identical to mcap_ros2)."""
    ns = stamp_ns(record.t)
    stamp = {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}
    names = record.joint_names
    zeros = np.zeros((record.n_steps, 1))
    return {
        TOPIC_JOINT_STATES: joint_state_layout(names).encode(
            **stamp, position=record.q, velocity=record.qd, effort=record.tau
        ),
        TOPIC_EXPERT: joint_state_layout(names, with_state=False).encode(**stamp, effort=record.tau_expert),
        TOPIC_EE_MEASURED: point_stamped_layout().encode(**stamp, point=np.hstack([record.ee, zeros])),
        TOPIC_EE_REFERENCE: point_stamped_layout().encode(**stamp, point=np.hstack([record.ee_ref, zeros])),
    }


def _write_stream(stream: BinaryIO, record: DemoRecord, chunk_size: int) -> None:
    writer = McapWriter(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD, enable_data_crcs=True)
    writer.start(profile=PROFILE, library=f"arm_imitation {_installed_version()} (mcap {_MCAP_VERSION})")
    writer.add_attachment(
        create_time=0,
        log_time=0,
        name=MJCF_ATTACHMENT_NAME,
        media_type=MJCF_MEDIA_TYPE,
        data=record.mjcf_xml.encode("utf-8"),
    )
    writer.add_metadata(METADATA_NAME, {k: canonical_json(v) for k, v in record.metadata.items()})
    writer.add_metadata(FILE_INFO_NAME, _file_info(record))
    once, per_step = viewer_messages(record)
    topics = {**TOPIC_SCHEMAS, **{t: n for t, n in VIEWER_TOPICS.items() if t in once or t in per_step}}
    schema_ids = {
        name: writer.register_schema(name, SCHEMA_ENCODING, schema_text(name).encode())
        for name in dict.fromkeys(topics.values())
    }
    channels = {
        t: writer.register_channel(
            t, MESSAGE_ENCODING, schema_ids[n], metadata={"offered_qos_profiles": qos_profile(t)}
        )
        for t, n in topics.items()
    }
    for topic, data in once.items():
        writer.add_message(channels[topic], log_time=0, data=data, publish_time=0, sequence=0)
    payloads = {**encode_topics(record), **per_step}
    for k, ns in enumerate(stamp_ns(record.t).tolist()):
        for topic, messages in payloads.items():
            writer.add_message(channels[topic], log_time=ns, data=messages[k], publish_time=ns, sequence=k)
    writer.finish()


def write_demo(path: str | Path, record: DemoRecord, chunk_size: int = CHUNK_SIZE) -> Path:
    """Write ``record`` to ``path`` atomically (temp file in the same folder, fsync, os.replace).

    The record is re-validated first (it is mutable). The parent folder is created if needed. On
    any failure the temp file is removed and an existing file at ``path`` is left untouched.
    Returns the final path.
    """
    if not isinstance(record, DemoRecord):
        raise TypeError(f"record must be a DemoRecord, got {type(record).__name__}")
    if not isinstance(chunk_size, int) or chunk_size < 256:
        raise ConfigError(f"chunk_size must be an int >= 256 bytes, got {chunk_size!r}")
    record.validate()
    return atomic_write(Path(path), lambda stream: _write_stream(stream, record, chunk_size))


def _natural_key(path: Path) -> list[Any]:
    return [int(tok) if tok.isdigit() else tok for tok in re.split(r"(\d+)", path.name)]


def demo_paths(directory: str | Path, pattern: str = "demo_*.mcap") -> list[Path]:
    """Files in ``directory`` matching ``pattern``, in natural order of their names.

    Natural order compares digit runs as integers: ``demo_0.mcap``, ``demo_0_noise0.mcap``,
    ``demo_0_noise1.mcap``, ..., ``demo_1.mcap``, ..., ``demo_10.mcap`` (a clean demo precedes its
    augmentations because ``.`` sorts before ``_``).
    """
    folder = Path(directory)
    if not folder.is_dir():
        raise FileNotFoundError(f"demo directory not found: {folder}")
    return sorted((p for p in folder.glob(pattern) if p.is_file()), key=_natural_key)


def read_demo_dir(directory: str | Path, pattern: str = "demo_*.mcap") -> list[DemoRecord]:
    """Read every file of :func:`demo_paths` (same order). Raises McapReadError on the first bad file."""
    paths = demo_paths(directory, pattern)
    if not paths:
        raise FileNotFoundError(f"no files matching {pattern!r} in {directory}")
    return [read_demo(p) for p in paths]
