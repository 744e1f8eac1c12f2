"""MCAP demonstration files: exact round trip, third-party readers, damage recovery, atomic writes.

Real files in tmp_path, read back with our reader, the plain ``mcap`` + ``mcap_ros2`` readers, and
Rerun's own MCAP import (``rerun mcap convert`` -> .rrd -> ``rerun.chunk.RrdReader``).
"""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.writer import Writer

from arm_imitation import atomic
from arm_imitation.data import writer as mcap_io
from arm_imitation.data.demo import ARRAY_FIELDS
from arm_imitation.data.writer import (
    REQUIRED_METADATA_KEYS,
    DemoRecord,
    demo_paths,
    read_demo,
    read_demo_dir,
    time_grid,
    write_demo,
)
from arm_imitation.errors import ConfigError, McapReadError

MJCF = '<mujoco model="two_link_arm">\n  <compiler angle="radian"/>\n  <!-- ünïcode -->\n</mujoco>\n'


def make_metadata(**over):
    meta = dict(
        shape="Angle",
        demo_index=3,
        episode="clean",
        control_period=0.05,
        physics_timestep=0.002,
        workspace_origin=[0.30, 0.15],
        workspace_scale=0.003,
        goal_xy=[0.30, 0.15],
        q_goal=[0.1, 2.0],
        variant="vertical",
        expert_gains={"kp": 100.0, "kd": 20.0},
        joint_names=["shoulder", "elbow"],
        torque_limits=[8.0, 3.0],
        package_version="0.1.0",
        seed=12345,
        noise_std=[0.0, 0.0],
    )
    meta.update(over)
    return meta


def make_record(n_steps=60, seed=0, dt=0.05, **meta_over):
    rng = np.random.default_rng(seed)
    arrays = {f: rng.standard_normal((n_steps, 2)) * 10.0 ** rng.integers(-8, 4) for f in ARRAY_FIELDS}
    # awkward float64 values that a lossy path would change
    arrays["q"][0] = [-0.0, 5e-324]
    arrays["qd"][1] = [1.0 / 3.0, np.nextafter(1.0, 2.0)]
    arrays["tau"][2] = [1.7976931348623157e308, -2.2250738585072014e-308]
    return DemoRecord(
        metadata=make_metadata(control_period=dt, **meta_over), t=time_grid(n_steps, dt), mjcf_xml=MJCF, **arrays
    )


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    path = tmp_path_factory.mktemp("demos") / "demo_3.mcap"
    record = make_record(n_steps=80)
    write_demo(path, record)
    return path, record


def assert_exact(a: DemoRecord, b: DemoRecord):
    assert a.metadata == b.metadata and a.mjcf_xml == b.mjcf_xml
    for f in ("t",) + ARRAY_FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        assert x.dtype == y.dtype == np.float64 and x.shape == y.shape
        assert x.tobytes() == y.tobytes(), f  # bitwise, incl. -0.0 and subnormals
    assert a.equals(b)


# --------------------------------------------------------------------------------- round trip
def test_round_trip_is_exact(written):
    path, record = written
    back = read_demo(path)
    assert_exact(record, back)
    np.testing.assert_array_equal(back.t, np.arange(80) * 0.05)
    assert np.signbit(back.q[0, 0]) and back.q[0, 1] == 5e-324


def test_metadata_is_normalised_and_extra_keys_survive(tmp_path):
    rec = make_record(
        n_steps=5, extra={"nested": (1, 2.5, None), "txt": "äß"}, seed=np.int64(7), goal_xy=np.array([0.3, 0.15])
    )
    assert rec.metadata["extra"]["nested"] == [1, 2.5, None] and type(rec.metadata["seed"]) is int
    back = read_demo(write_demo(tmp_path / "demo_0.mcap", rec))
    assert back.metadata == rec.metadata and back.metadata["goal_xy"] == [0.3, 0.15]


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(n_steps=st.integers(1, 40), dt=st.sampled_from([0.05, 0.01, 0.002, 1 / 3, 0.1]), data=st.data())
def test_round_trip_property(tmp_path, n_steps, dt, data):
    floats = st.floats(allow_nan=False, allow_infinity=False, width=64)
    arrays = {
        f: np.array(data.draw(st.lists(floats, min_size=2 * n_steps, max_size=2 * n_steps)), dtype=np.float64).reshape(
            n_steps, 2
        )
        for f in ARRAY_FIELDS
    }
    rec = DemoRecord(metadata=make_metadata(control_period=dt), t=time_grid(n_steps, dt), mjcf_xml=MJCF, **arrays)
    path = tmp_path / f"demo_{n_steps}.mcap"
    write_demo(path, rec, chunk_size=512)
    assert_exact(rec, read_demo(path))


# --------------------------------------------------------------------------- third-party readers
def test_plain_mcap_reader_decodes_everything(written):
    path, record = written
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        topics = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
        assert topics == {
            "/joint_states": "sensor_msgs/msg/JointState",
            "/expert/effort": "sensor_msgs/msg/JointState",
            "/ee/measured": "geometry_msgs/msg/PointStamped",
            "/ee/reference": "geometry_msgs/msg/PointStamped",
        }
        assert set(summary.statistics.channel_message_counts.values()) == {80}
        assert len(summary.chunk_indexes) > 5  # small chunks
        js = list(reader.iter_decoded_messages(topics=["/joint_states"]))
        ee = list(reader.iter_decoded_messages(topics=["/ee/measured"]))
        attachments = list(reader.iter_attachments())
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert len(js) == 80
    for k, (_, ch, msg, dec) in enumerate(js):
        assert ch.message_encoding == "cdr" and list(dec.name) == ["shoulder", "elbow"]
        assert list(dec.position) == record.q[k].tolist() and list(dec.velocity) == record.qd[k].tolist()
        assert list(dec.effort) == record.tau[k].tolist()
        assert dec.header.stamp.sec * 10**9 + dec.header.stamp.nanosec == msg.log_time == round(k * 0.05 * 1e9)
    assert [(d.point.x, d.point.y, d.point.z) for *_, d in ee] == [(x, y, 0.0) for x, y in record.ee.tolist()]
    assert ee[0].decoded_message.header.frame_id == "world"
    assert [(a.name, a.media_type, a.data.decode()) for a in attachments] == [
        ("two_link_arm.xml", "application/xml", MJCF)
    ]
    assert {k: json.loads(v) for k, v in metadata["arm_imitation"].items()} == record.metadata
    assert metadata["arm_imitation.file"]["n_steps"] == "80"


def test_rerun_mcap_import_sees_joint_states(written, tmp_path):
    import rerun.chunk as rrc

    path, record = written
    rerun_cli = Path(sys.executable).with_name("rerun")
    out = tmp_path / "demo.rrd"
    env = dict(os.environ, RERUN_TELEMETRY_ENABLED="false")
    subprocess.run(
        [str(rerun_cli), "mcap", "convert", str(path), "-o", str(out)],
        check=True,
        capture_output=True,
        env=env,
        timeout=60,
    )
    chunks = rrc.RrdReader(out).stream().to_chunks()
    entities = {str(c.entity_path) for c in chunks}
    assert {"/joint_states", "/joint_states/position", "/joint_states/effort", "/ee/measured"} <= entities
    rows = {"/joint_states/position": [], "/joint_states/effort": []}
    for chunk in chunks:
        if str(chunk.entity_path) in rows:
            batch = chunk.to_record_batch().to_pydict()
            rows[str(chunk.entity_path)] += list(zip(batch["ros2_timestamp"], batch["Scalars:scalars"]))
    for entity, field in (("/joint_states/position", record.q), ("/joint_states/effort", record.tau)):
        got = [v for _, v in sorted(rows[entity], key=lambda r: r[0])]
        assert np.array_equal(np.array(got, dtype=np.float64), field), entity


# ----------------------------------------------------------------------------------- damage
def data_layout(path: Path) -> tuple[int, int]:
    """(offset of the first chunk, offset just past the last chunk and its message indexes)."""
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    last = chunks[-1]
    return chunks[0].chunk_start_offset, last.chunk_start_offset + last.chunk_length + last.message_index_length


def cut_copy(src: Path, dst: Path, n_bytes: int) -> Path:
    dst.write_bytes(src.read_bytes()[:n_bytes])
    return dst


def chunk_message_counts(path: Path) -> list[dict[str, int]]:
    """Messages per topic inside each chunk, in file order, counted with the mcap library."""
    from mcap.records import Channel, Chunk
    from mcap.stream_reader import StreamReader, breakup_chunk

    topics, per_chunk = {}, []
    with open(path, "rb") as f:
        for rec in StreamReader(f, emit_chunks=True).records:
            if isinstance(rec, Chunk):
                counts = dict.fromkeys(mcap_io.TOPICS, 0)
                for inner in breakup_chunk(rec):
                    if isinstance(inner, Channel):
                        topics[inner.id] = inner.topic
                    elif hasattr(inner, "channel_id"):
                        counts[topics[inner.channel_id]] += 1
                per_chunk.append(counts)
    return per_chunk


def test_truncated_files_raise_with_recovered_prefix(written, tmp_path):
    path, record = written
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    per_chunk = chunk_message_counts(path)
    assert len(per_chunk) == len(chunks) > 5
    first = chunks[0].chunk_start_offset
    cuts = [(9, 0), (first // 2, 0), (first, 0)]  # (bytes kept, complete chunks before the cut)
    cuts += [
        (c.chunk_start_offset + c.chunk_length // 2, i) for i, c in enumerate(chunks) if i in (0, 1, 3, len(chunks) - 1)
    ]
    for n_bytes, n_chunks in cuts:
        cut = cut_copy(path, tmp_path / f"cut_{n_bytes}.mcap", n_bytes)
        with pytest.raises(McapReadError) as info:
            read_demo(cut)
        err, part = info.value, info.value.recovered
        expected = {t: sum(c[t] for c in per_chunk[:n_chunks]) for t in mcap_io.TOPICS}
        assert part.counts == expected, n_bytes  # exactly the complete chunks
        assert str(cut) in str(err) and "recovered messages per topic" in str(err)
        assert all(f"{t} {n}" in str(err) for t, n in expected.items())
        if n_bytes >= first:  # attachment and metadata come first, so they survive later cuts
            assert part.metadata == record.metadata and part.mjcf_xml == MJCF and part.expected_steps == 80
            assert "of 80 expected" in str(err)
        else:
            assert part.metadata is None
        for key, topic in (
            ("q", "/joint_states"),
            ("tau", "/joint_states"),
            ("tau_expert", "/expert/effort"),
            ("ee", "/ee/measured"),
            ("ee_ref", "/ee/reference"),
        ):
            np.testing.assert_array_equal(part.arrays[key], getattr(record, key)[: expected[topic]])
    assert 60 < sum(c["/joint_states"] for c in per_chunk[:-1]) < 80


def test_file_missing_only_its_tail_recovers_every_message(written, tmp_path):
    path, record = written
    _, end_of_data = data_layout(path)
    for n_bytes in (end_of_data, path.stat().st_size - 1):
        with pytest.raises(McapReadError, match="truncated or corrupt") as info:
            read_demo(cut_copy(path, tmp_path / "tail.mcap", n_bytes))
        part = info.value.recovered
        assert set(part.counts.values()) == {80}
        np.testing.assert_array_equal(part.arrays["qd"], record.qd)
        np.testing.assert_array_equal(part.arrays["tau_expert"], record.tau_expert)


def flip_byte(src: Path, dst: Path, offset: int) -> Path:
    data = bytearray(src.read_bytes())
    data[offset] ^= 0x5A
    dst.write_bytes(bytes(data))
    return dst


def test_corrupted_bytes_are_detected(written, tmp_path):
    path, _ = written
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    chunk = summary.chunk_indexes[len(summary.chunk_indexes) // 2]
    meta_idx = {m.name: m for m in summary.metadata_indexes}
    att = summary.attachment_indexes[0]
    size = path.stat().st_size
    cases = {  # name: (offset, messages still recovered per topic)
        "magic": (2, 0),
        "attachment": (att.offset + att.length - 12, 80),  # MJCF bytes: data-section CRC
        "metadata": (meta_idx["arm_imitation"].offset + meta_idx["arm_imitation"].length - 8, None),
        "file_info": (meta_idx["arm_imitation.file"].offset + 40, 80),
        "chunk": (chunk.chunk_start_offset + chunk.chunk_length - 10, None),  # compressed data
        "summary": (size - 100, 80),  # summary CRC (third-party readers rely on the summary)
        "footer": (size - 14, 80),
    }
    for what, (offset, n_recovered) in cases.items():
        bad = flip_byte(path, tmp_path / f"bad_{what}.mcap", offset)
        with pytest.raises(McapReadError, match="truncated or corrupt") as info:
            read_demo(bad)
        assert str(bad) in str(info.value), what
        if n_recovered is not None:
            assert set(info.value.recovered.counts.values()) == {n_recovered}, what
    for offset in range(0, size, 97):  # no single flipped byte anywhere goes unnoticed
        with pytest.raises(McapReadError):
            read_demo(flip_byte(path, tmp_path / "sweep.mcap", offset))
    with pytest.raises(McapReadError) as info:
        read_demo(tmp_path / "bad_chunk.mcap")
    assert 0 < info.value.recovered.counts["/joint_states"] < 80


def test_not_an_mcap_file(tmp_path):
    junk = tmp_path / "demo_0.mcap"
    junk.write_bytes(b"this is not an mcap file at all" * 10)
    with pytest.raises(McapReadError, match="recovered messages per topic: /joint_states 0"):
        read_demo(junk)
    with pytest.raises(McapReadError, match="no such file"):
        read_demo(tmp_path / "absent.mcap")


# ------------------------------------------------------- structurally valid files with wrong content
def reference_messages(record: DemoRecord, names=None, stamp_shift_ns=0):
    """Per-topic message dicts for mcap_ros2's generic encoder."""
    names = names or record.joint_names
    out = {t: [] for t in mcap_io.TOPICS}
    for k in range(record.n_steps):
        ns = round(k * record.metadata["control_period"] * 1e9) + (stamp_shift_ns if k == 2 else 0)

        def head(frame, ns=ns):
            return {"stamp": {"sec": ns // 10**9, "nanosec": ns % 10**9}, "frame_id": frame}

        out["/joint_states"].append(
            {
                "header": head(""),
                "name": names,
                "position": record.q[k].tolist(),
                "velocity": record.qd[k].tolist(),
                "effort": record.tau[k].tolist(),
            }
        )
        out["/expert/effort"].append({"header": head(""), "name": names, "effort": record.tau_expert[k].tolist()})
        for topic, xy in (("/ee/measured", record.ee[k]), ("/ee/reference", record.ee_ref[k])):
            out[topic].append({"header": head("world"), "point": {"x": xy[0], "y": xy[1], "z": 0.0}})
    return out


def write_variant(
    path: Path,
    record: DemoRecord,
    *,
    drop_key=None,
    attach=True,
    topic_schema=None,
    skip_topic=None,
    schema_prefix="",
    names=None,
    stamp_shift_ns=0,
    extra_channel=False,
):
    """Write a demo with mcap_ros2's generic writer (not our encoder), optionally with one defect."""
    meta = {k: v for k, v in record.metadata.items() if k != drop_key}
    messages = reference_messages(record, names, stamp_shift_ns)
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=4096)
        if attach:
            w.add_attachment(0, 0, mcap_io.MJCF_ATTACHMENT_NAME, mcap_io.MJCF_MEDIA_TYPE, record.mjcf_xml.encode())
        w.add_metadata(mcap_io.METADATA_NAME, {k: json.dumps(v) for k, v in meta.items()})
        w.add_metadata(mcap_io.FILE_INFO_NAME, mcap_io._file_info(record))
        schemas = {
            t: w.register_msgdef(n, schema_prefix + mcap_io.schema_text(n)) for t, n in mcap_io.TOPIC_SCHEMAS.items()
        }
        if topic_schema:
            schemas["/joint_states"] = w.register_msgdef(topic_schema, "string data\n")
            messages["/joint_states"] = [{"data": "x"}] * record.n_steps
        for k in range(record.n_steps):
            ns = round(k * record.metadata["control_period"] * 1e9)
            for topic in mcap_io.TOPICS:
                if topic != skip_topic:
                    w.write_message(topic, schemas[topic], messages[topic][k], log_time=ns)
        if extra_channel:  # a second channel on /joint_states (mcap_ros2 keys channels by topic)
            w._writer.register_channel("/joint_states", "cdr", schemas["/ee/measured"].id)
        w.finish()
    return path


@pytest.mark.parametrize("prefix", ["", "# This message holds the state of joints\n"])
def test_files_from_the_reference_writer_read_exactly(tmp_path, prefix):
    # prefix "" hits the fixed-layout fast path; a commented schema forces the generic decoder
    record = make_record(25, seed=4)
    path = write_variant(tmp_path / "demo_0.mcap", record, schema_prefix=prefix)
    assert_exact(record, read_demo(path))


def test_joint_names_stamps_and_channels_are_checked(tmp_path):
    rec = make_record(6)
    with pytest.raises(McapReadError, match="names differ from metadata joint_names"):
        read_demo(write_variant(tmp_path / "a.mcap", rec, names=["hip", "knee"]))
    with pytest.raises(McapReadError, match="not on the grid"):
        read_demo(write_variant(tmp_path / "b.mcap", rec, stamp_shift_ns=1))
    with pytest.raises(McapReadError, match="more than one channel"):
        read_demo(write_variant(tmp_path / "c.mcap", rec, extra_channel=True))


def test_wrong_schema_names_expected_and_found(tmp_path):
    bad = write_variant(tmp_path / "demo_0.mcap", make_record(5), topic_schema="std_msgs/msg/String")
    with pytest.raises(
        McapReadError, match=r"/joint_states has schema 'std_msgs/msg/String'.*expected 'sensor_msgs/msg/JointState'"
    ) as info:
        read_demo(bad)
    part = info.value.recovered  # every McapReadError carries what could be read
    assert part.counts["/joint_states"] == 5 and part.metadata is not None and part.arrays == {}


def test_missing_metadata_key_is_named(tmp_path):
    bad = write_variant(tmp_path / "demo_0.mcap", make_record(5), drop_key="torque_limits")
    with pytest.raises(McapReadError, match=r"missing required keys \['torque_limits'\]"):
        read_demo(bad)


def test_missing_attachment_and_topic(tmp_path):
    with pytest.raises(McapReadError, match="attachment 'two_link_arm.xml' missing"):
        read_demo(write_variant(tmp_path / "a.mcap", make_record(5), attach=False))
    with pytest.raises(McapReadError, match=r"topics \['/ee/reference'\] missing") as info:
        read_demo(write_variant(tmp_path / "b.mcap", make_record(5), skip_topic="/ee/reference"))
    assert info.value.recovered.counts["/joint_states"] == 5


def test_wrong_profile(tmp_path):
    from mcap.writer import Writer as PlainWriter

    path = tmp_path / "demo_0.mcap"
    with open(path, "wb") as f:
        w = PlainWriter(f)
        w.start(profile="", library="test")
        w.finish()
    with pytest.raises(McapReadError, match="profile '', expected 'ros2'"):
        read_demo(path)


# ------------------------------------------------------------------------------- atomic writes
def test_atomic_write_leaves_no_temp_and_keeps_good_file_on_failure(tmp_path):
    path = tmp_path / "Angle" / "demo_0.mcap"
    good = make_record(12)
    write_demo(path, good)
    assert sorted(p.name for p in path.parent.iterdir()) == ["demo_0.mcap"]
    assert (path.stat().st_mode & 0o777) == 0o666 & ~atomic._umask()
    before = path.read_bytes()
    broken = make_record(12, seed=1)
    broken.tau[3, 1] = np.nan  # a record damaged after construction is re-validated
    with pytest.raises(ConfigError, match="tau has a non-finite value at step 3"):
        write_demo(path, broken)
    assert path.read_bytes() == before
    assert sorted(p.name for p in path.parent.iterdir()) == ["demo_0.mcap"]
    assert_exact(good, read_demo(path))
    # a failure after the whole file was written (os.replace onto a directory) removes the temp file
    blocker = tmp_path / "Angle" / "demo_1.mcap"
    (blocker / "keep").mkdir(parents=True)
    with pytest.raises(OSError):
        write_demo(blocker, good)
    assert sorted(p.name for p in path.parent.iterdir()) == ["demo_0.mcap", "demo_1.mcap"]
    assert [p.name for p in blocker.iterdir()] == ["keep"]
    with pytest.raises(ConfigError, match="chunk_size"):
        write_demo(path, good, chunk_size=10)
    with pytest.raises(TypeError, match="DemoRecord"):
        write_demo(path, {"q": 1})


# ---------------------------------------------------------------------------- record validation
@pytest.mark.parametrize(
    "change, match",
    [
        (dict(t=np.arange(5) * 0.05 + 1e-12), "t must equal np.arange"),
        (dict(t=np.cumsum(np.full(5, 0.05)) - 0.05), "t must equal np.arange"),
        (dict(q=np.zeros((5, 2), dtype=np.float32)), "q must be float64"),
        (dict(qd=np.zeros((4, 2))), r"qd must have shape \(5, 2\)"),
        (dict(ee=np.array([[0, 0]] * 4 + [[np.nan, 0]], dtype=float)), "ee has a non-finite value at step 4"),
        (dict(mjcf_xml="  "), "mjcf_xml"),
        (dict(metadata={"shape": "Angle"}), "missing required keys"),
        (dict(metadata=make_metadata(joint_names=["a"])), "joint_names"),
        (dict(metadata=make_metadata(control_period=0)), "control_period"),
        (dict(metadata=make_metadata(seed=object())), "not JSON-serializable"),
        (dict(metadata=make_metadata(noise_std=[float("nan"), 0.0])), "NaN"),
        (dict(metadata=make_metadata(variant="\udc80")), "UTF-8"),
        (dict(mjcf_xml="<mujoco>\ud800</mujoco>"), "UTF-8"),
    ],
)
def test_record_validation(change, match):
    fields = dict(
        metadata=make_metadata(), t=time_grid(5, 0.05), mjcf_xml=MJCF, **{f: np.zeros((5, 2)) for f in ARRAY_FIELDS}
    )
    fields.update(change)
    with pytest.raises(ConfigError, match=match):
        DemoRecord(**fields)


def test_required_keys_are_the_documented_ones():
    assert set(REQUIRED_METADATA_KEYS) == {
        "shape",
        "demo_index",
        "episode",
        "control_period",
        "physics_timestep",
        "workspace_origin",
        "workspace_scale",
        "goal_xy",
        "q_goal",
        "variant",
        "expert_gains",
        "joint_names",
        "torque_limits",
        "package_version",
        "seed",
        "noise_std",
    }


# ------------------------------------------------------------------------------------ folders
def test_read_demo_dir_natural_order(tmp_path):
    names = [
        "demo_10.mcap",
        "demo_2.mcap",
        "demo_0_noise1.mcap",
        "demo_0.mcap",
        "demo_0_noise0.mcap",
        "demo_1_goal0.mcap",
        "demo_0_noise10.mcap",
        "demo_0_noise2.mcap",
    ]
    for i, name in enumerate(names):
        write_demo(tmp_path / name, make_record(3, seed=i, demo_index=i))
    (tmp_path / "notes.txt").write_text("ignored")
    order = [
        "demo_0.mcap",
        "demo_0_noise0.mcap",
        "demo_0_noise1.mcap",
        "demo_0_noise2.mcap",
        "demo_0_noise10.mcap",
        "demo_1_goal0.mcap",
        "demo_2.mcap",
        "demo_10.mcap",
    ]
    assert [p.name for p in demo_paths(tmp_path)] == order
    records = read_demo_dir(tmp_path)
    assert [r.metadata["demo_index"] for r in records] == [names.index(n) for n in order]
    with pytest.raises(FileNotFoundError, match="no files matching"):
        read_demo_dir(tmp_path, pattern="nothing_*.mcap")
    with pytest.raises(FileNotFoundError, match="not found"):
        read_demo_dir(tmp_path / "absent")


def test_read_demo_dir_stops_at_a_bad_file(tmp_path):
    write_demo(tmp_path / "demo_0.mcap", make_record(4))
    shutil.copy(tmp_path / "demo_0.mcap", tmp_path / "demo_1.mcap")
    cut_copy(tmp_path / "demo_0.mcap", tmp_path / "demo_1.mcap", 300)
    with pytest.raises(McapReadError, match="demo_1.mcap"):
        read_demo_dir(tmp_path)
