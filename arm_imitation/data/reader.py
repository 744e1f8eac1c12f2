"""Read and validate demonstration MCAP files written by :mod:`arm_imitation.data.writer`.

The whole file is read sequentially (``mcap.stream_reader.StreamReader`` with CRC checks), so a
truncated or corrupt file still yields every record before the damage: complete chunks only, since a
chunk's messages are released after its CRC passes. Any problem raises :class:`McapReadError`
whose message names the file and the messages recovered per topic; ``err.recovered`` holds a
:class:`PartialDemo` with everything that could be read.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap_ros2.decoder import DecoderFactory

from arm_imitation.data.cdr import FixedLayout
from arm_imitation.data.demo import (
    ARRAY_FIELDS,
    REQUIRED_METADATA_KEYS,
    DemoRecord,
    canonical_json,
    time_grid,
)
from arm_imitation.data.scan import Scan, duplicate_topics, scan_file, topic_channels
from arm_imitation.data.schema import (
    FILE_INFO_KEYS,
    FILE_INFO_NAME,
    FORMAT_VERSION,
    MESSAGE_ENCODING,
    METADATA_NAME,
    MJCF_ATTACHMENT_NAME,
    POINT_STAMPED,
    PROFILE,
    SCHEMA_ENCODING,
    TOPIC_EE_MEASURED,
    TOPIC_EE_REFERENCE,
    TOPIC_EXPERT,
    TOPIC_JOINT_STATES,
    TOPIC_SCHEMAS,
    TOPICS,
    joint_state_layout,
    point_stamped_layout,
    schema_text,
    stamp_ns,
)
from arm_imitation.errors import ConfigError, McapReadError


@dataclass
class PartialDemo:
    """What could be read from a bad file. Arrays per topic have that topic's recovered length.

    arrays keys: "stamp_ns" (int64 (N,) from /joint_states), "q", "qd", "tau" (N, 2) from
    /joint_states, "tau_expert" from /expert/effort, "ee" from /ee/measured, "ee_ref" from
    /ee/reference. ``metadata`` is the decoded user metadata (None if unreadable).
    """

    path: Path
    counts: dict[str, int] = field(default_factory=dict)
    expected_steps: int | None = None
    metadata: dict[str, Any] | None = None
    file_info: dict[str, str] | None = None
    mjcf_xml: str | None = None
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    error: str | None = None


def _check_schemas(scan: Scan, path: Path) -> None:
    channels = topic_channels(scan)
    for topic, expected in TOPIC_SCHEMAS.items():
        ch = channels.get(topic)
        if ch is None:
            continue  # missing topics are reported with the counts
        schema = scan.schemas.get(ch.schema_id)
        found = (schema.name, schema.encoding) if schema else (None, None)
        if found != (expected, SCHEMA_ENCODING) or ch.message_encoding != MESSAGE_ENCODING:
            raise McapReadError(
                f"{path}: topic {topic} has schema {found[0]!r} ({found[1]!r}, message encoding "
                f"{ch.message_encoding!r}); expected {expected!r} ({SCHEMA_ENCODING!r}, {MESSAGE_ENCODING!r})"
            )


def _layouts(names: list[str]) -> dict[str, FixedLayout]:
    return {
        TOPIC_JOINT_STATES: joint_state_layout(names),
        TOPIC_EXPERT: joint_state_layout(names, with_state=False),
        TOPIC_EE_MEASURED: point_stamped_layout(),
        TOPIC_EE_REFERENCE: point_stamped_layout(),
    }


def _generic_columns(topic: str, decoded: list[Any]) -> dict[str, np.ndarray]:
    """Columns from messages decoded by mcap_ros2 (any valid encoding of the standard types)."""
    cols = {
        "sec": np.array([m.header.stamp.sec for m in decoded], dtype=np.int64),
        "nanosec": np.array([m.header.stamp.nanosec for m in decoded], dtype=np.int64),
    }
    if TOPIC_SCHEMAS[topic] == POINT_STAMPED:
        cols["point"] = np.array([(m.point.x, m.point.y, m.point.z) for m in decoded], dtype=np.float64).reshape(-1, 3)
        return cols
    keys = ("position", "velocity", "effort") if topic == TOPIC_JOINT_STATES else ("effort",)
    for key in keys:
        cols[key] = np.array([list(getattr(m, key)) for m in decoded], dtype=np.float64).reshape(-1, 2)
    cols["names"] = [list(m.name) for m in decoded]
    return cols


def _topic_columns(scan: Scan, topic: str, layout: FixedLayout | None) -> dict[str, np.ndarray]:
    """Decode one topic: the exact-layout fast path when the schema is ours, else mcap_ros2."""
    ch = topic_channels(scan).get(topic)
    messages = [m.data for m in scan.messages.get(ch.id, [])] if ch else []
    schema = scan.schemas.get(ch.schema_id) if ch else None
    if (
        layout is not None
        and schema is not None
        and schema.name == TOPIC_SCHEMAS[topic]
        and schema.data == schema_text(schema.name).encode()
    ):
        cols = layout.decode(messages)
        if cols is not None:
            return cols
    decode = DecoderFactory().decoder_for(ch.message_encoding, schema) if ch else None
    return _generic_columns(topic, [decode(m) for m in messages] if decode else [])


def _arrays(scan: Scan, names: list[str] | None) -> dict[str, Any]:
    """Arrays of every topic; "stamps" maps topic -> header stamps (ns), "names" the JointState names."""
    layouts = _layouts(names) if names else {}
    cols = {t: _topic_columns(scan, t, layouts.get(t)) for t in TOPICS}
    js = cols[TOPIC_JOINT_STATES]
    return {
        "stamp_ns": _stamps(js),
        "q": js["position"],
        "qd": js["velocity"],
        "tau": js["effort"],
        "tau_expert": cols[TOPIC_EXPERT]["effort"],
        "ee": np.ascontiguousarray(cols[TOPIC_EE_MEASURED]["point"][:, :2]),
        "ee_ref": np.ascontiguousarray(cols[TOPIC_EE_REFERENCE]["point"][:, :2]),
        "ee_z": [cols[t]["point"][:, 2] for t in (TOPIC_EE_MEASURED, TOPIC_EE_REFERENCE)],
        "stamps": {t: _stamps(c) for t, c in cols.items()},
        "names": [cols[t].get("names") for t in (TOPIC_JOINT_STATES, TOPIC_EXPERT)],
    }


def _stamps(cols: dict[str, np.ndarray]) -> np.ndarray:
    return cols["sec"].astype(np.int64) * 1_000_000_000 + cols["nanosec"].astype(np.int64)


_EXTRA_KEYS = ("ee_z", "stamps", "names")


def _check_content(scan: Scan, path: Path, arrays: dict[str, Any], names: list[str], t: np.ndarray) -> None:
    """Names, z = 0, and stamps and log times on the time grid, for every topic."""
    for found in arrays["names"]:
        if found is not None and any(n != names for n in found):
            raise McapReadError(f"{path}: JointState names differ from metadata joint_names {names}")
    if any(np.any(z != 0.0) for z in arrays["ee_z"]):
        raise McapReadError(f"{path}: end-effector points must have z = 0")
    grid = stamp_ns(t)
    channels = topic_channels(scan)
    for topic, stamps in arrays["stamps"].items():
        log_times = np.array([m.log_time for m in scan.messages[channels[topic].id]], dtype=np.int64)
        if not (np.array_equal(stamps, grid) and np.array_equal(log_times, grid)):
            raise McapReadError(
                f"{path}: {topic} header stamps or log times are not on the grid round(k * control_period * 1e9) ns"
            )


def _user_metadata(scan: Scan, path: Path) -> dict[str, Any]:
    raw = scan.metadata.get(METADATA_NAME)
    if raw is None:
        raise McapReadError(f"{path}: metadata record {METADATA_NAME!r} missing; found {sorted(scan.metadata)}")
    try:
        meta = {k: json.loads(v) for k, v in raw.items()}
    except json.JSONDecodeError as exc:
        raise McapReadError(f"{path}: metadata record {METADATA_NAME!r} is not valid JSON: {exc}") from exc
    missing = [k for k in REQUIRED_METADATA_KEYS if k not in meta]
    if missing:
        raise McapReadError(
            f"{path}: metadata is missing required keys {missing}; required: {list(REQUIRED_METADATA_KEYS)}"
        )
    return meta


def _file_info(scan: Scan, path: Path) -> dict[str, str]:
    info = scan.metadata.get(FILE_INFO_NAME)
    missing = [k for k in FILE_INFO_KEYS if info is None or k not in info]
    if missing:
        raise McapReadError(f"{path}: metadata record {FILE_INFO_NAME!r} lacks keys {missing}")
    if info["format_version"] != str(FORMAT_VERSION):
        raise McapReadError(f"{path}: format_version {info['format_version']!r}; this reader reads {FORMAT_VERSION}")
    if not (info["n_steps"].isdigit() and int(info["n_steps"]) >= 1):
        raise McapReadError(f"{path}: n_steps {info['n_steps']!r} is not a positive integer")
    return info


def _mjcf(scan: Scan, path: Path) -> str:
    att = scan.attachments.get(MJCF_ATTACHMENT_NAME)
    if att is None:
        raise McapReadError(f"{path}: attachment {MJCF_ATTACHMENT_NAME!r} missing; found {sorted(scan.attachments)}")
    try:
        return att.data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise McapReadError(f"{path}: attachment {MJCF_ATTACHMENT_NAME!r} is not UTF-8: {exc}") from exc


def _partial(path: Path, scan: Scan) -> PartialDemo:
    part = PartialDemo(path=path, error=scan.error, file_info=scan.metadata.get(FILE_INFO_NAME))
    channels = topic_channels(scan)
    part.counts = {t: len(scan.messages.get(channels[t].id, [])) if t in channels else 0 for t in TOPICS}
    try:
        part.expected_steps = int(part.file_info["n_steps"]) if part.file_info else None
    except (KeyError, ValueError):
        pass
    for getter, attr in ((_user_metadata, "metadata"), (_mjcf, "mjcf_xml")):
        try:
            setattr(part, attr, getter(scan, path))
        except McapReadError:
            pass
    try:
        _check_schemas(scan, path)
        arrays = _arrays(scan, part.metadata["joint_names"] if part.metadata else None)
        part.arrays = {k: v for k, v in arrays.items() if k not in _EXTRA_KEYS}
    except Exception:  # noqa: BLE001 - partial data is best effort
        pass
    return part


def _counts_text(part: PartialDemo) -> str:
    exp = f" of {part.expected_steps} expected" if part.expected_steps is not None else ""
    return ", ".join(f"{t} {n}" for t, n in part.counts.items()) + exp


def _fail(path: Path, scan: Scan, what: str) -> McapReadError:
    part = _partial(path, scan)
    err = McapReadError(f"{path}: {what}; recovered messages per topic: {_counts_text(part)}")
    err.recovered = part
    return err


def _check_integrity(scan: Scan, path: Path, info: dict[str, str], meta: dict, xml: str) -> int:
    if hashlib.sha256(canonical_json(meta).encode()).hexdigest() != info["metadata_sha256"]:
        raise McapReadError(f"{path}: metadata does not match its SHA-256 digest (corrupt metadata record)")
    if hashlib.sha256(xml.encode()).hexdigest() != info["mjcf_sha256"]:
        raise McapReadError(f"{path}: MJCF attachment does not match its SHA-256 digest (corrupt attachment)")
    n_steps = int(info["n_steps"])
    channels = topic_channels(scan)
    counts = {t: len(scan.messages.get(channels[t].id, [])) if t in channels else 0 for t in TOPICS}
    if any(n != n_steps for n in counts.values()):
        raise _fail(path, scan, f"message counts {counts} differ from n_steps {n_steps}")
    stats = scan.statistics
    if stats is not None and any(stats.channel_message_counts.get(channels[t].id, 0) != n_steps for t in TOPICS):
        raise _fail(path, scan, "summary statistics disagree with the messages read")
    return n_steps


def read_demo(path: str | Path) -> DemoRecord:
    """Read and validate one demonstration file; returns exactly what was written.

    Raises McapReadError for: a truncated or corrupt file (any CRC), wrong profile, wrong
    schema/encoding on a topic, a missing or duplicated topic, message counts that disagree,
    missing metadata keys, a missing or altered MJCF attachment, names or stamps that disagree with
    the metadata. Every such error carries ``.recovered``, a :class:`PartialDemo` of what was read.
    """
    path = Path(path)
    if not path.is_file():
        err = McapReadError(f"{path}: no such file")
        err.recovered = PartialDemo(path=path, error="no such file")
        raise err
    scan = scan_file(path)
    try:
        return _validated(path, scan)
    except McapReadError as err:
        if getattr(err, "recovered", None) is None:
            err.recovered = _partial(path, scan)
        raise


def _validated(path: Path, scan: Scan) -> DemoRecord:
    if not scan.complete:
        raise _fail(path, scan, f"truncated or corrupt file ({scan.error or 'no footer'})")
    profile = scan.header.profile if scan.header else None
    if profile != PROFILE:
        raise McapReadError(f"{path}: MCAP profile {profile!r}, expected {PROFILE!r}")
    _check_schemas(scan, path)
    if duplicate_topics(scan):
        raise McapReadError(f"{path}: topics {duplicate_topics(scan)} have more than one channel")
    missing = [t for t in TOPICS if t not in topic_channels(scan)]
    if missing:
        raise _fail(path, scan, f"topics {missing} missing; expected {list(TOPICS)}")
    meta, info, xml = _user_metadata(scan, path), _file_info(scan, path), _mjcf(scan, path)
    n_steps = _check_integrity(scan, path, info, meta, xml)
    try:
        arrays = _arrays(scan, meta["joint_names"])
    except Exception as exc:  # noqa: BLE001
        raise _fail(path, scan, f"messages do not decode: {type(exc).__name__}: {exc}") from exc
    t = time_grid(n_steps, meta["control_period"])
    _check_content(scan, path, arrays, meta["joint_names"], t)
    try:
        return DemoRecord(metadata=meta, t=t, mjcf_xml=xml, **{f: arrays[f] for f in ARRAY_FIELDS})
    except ConfigError as exc:
        raise McapReadError(f"{path}: invalid content: {exc}") from exc
