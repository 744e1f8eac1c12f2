"""Demo files as viewers import them: Rerun's MCAP import draws the arm, TF frames are the simulated
arm's, every channel states its ROS 2 QoS, and the viewer messages are standard CDR."""

import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rerun.chunk import RrdReader
from rollout_fixtures import demo_dir, heldout_record
from test_cdr import reference_bytes

from arm_imitation.data.schema import (
    LATCHED_TOPICS,
    POSE_STAMPED,
    STRING,
    TF_MESSAGE,
    TOPICS,
    VIEWER_TOPICS,
    pose_stamped_layout,
    string_message,
    tf_message_layout,
)
from arm_imitation.sim.plant import Plant

RERUN = Path(sys.executable).with_name("rerun")


def _messages(path):
    """{topic: [decoded ROS message]} and {topic: channel metadata} of an MCAP file (mcap_ros2)."""
    out, meta = defaultdict(list), {}
    with open(path, "rb") as f:
        for _schema, channel, _message, decoded in make_reader(
            f, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages():
            out[channel.topic].append(decoded)
            meta[channel.topic] = dict(channel.metadata)
    return out, meta


def _rrd_columns(path) -> dict[str, dict[str, list]]:
    """{entity: {column: values of every row}} of an .rrd."""
    cols = defaultdict(lambda: defaultdict(list))
    for chunk in RrdReader(path).stream():
        rb = chunk.to_record_batch()
        for name in rb.schema.names:
            col = rb.column(name)
            cols[chunk.entity_path][name] += (
                col.cast(pa.int64()).to_pylist() if pa.types.is_duration(col.type) else col.to_pylist()
            )
    return cols


def test_rerun_mcap_import_draws_the_arm_and_finds_the_data_columns(tmp_path):
    rec, src = heldout_record(), demo_dir() / "demo_2.mcap"
    out = tmp_path / "demo_2.rrd"
    subprocess.run(
        [str(RERUN), "mcap", "convert", str(src), "-o", str(out), "--timeline-type", "duration"],
        check=True,
        capture_output=True,
    )
    cols = _rrd_columns(out)
    links = {e.split("/")[3] for e in cols if e.startswith("/two_link_arm/visual_geometries/")}
    assert links == {"base", "upper_arm", "forearm"}  # the URDF's links, drawn
    assert any("Cylinders3D:lengths" in cols[e] for e in cols if "/upper_arm/" in e)
    tf = cols["/tf"]
    assert sorted(set(sum(tf["Transform3D:child_frame"], []))) == ["forearm", "upper_arm"]
    assert len(sum(tf["Transform3D:translation"], [])) == 2 * rec.n_steps
    assert sorted(sum(cols["/tf_static"]["Transform3D:child_frame"], [])) == ["base", "end_effector"]
    pose = np.array(sum(cols["/ee/measured/pose"]["InstancePoses3D:translations"], []))
    np.testing.assert_allclose(pose[:, :2], rec.ee, atol=1e-6)  # float32 columns
    q = np.array(sum(cols["/joint_states/position"]["Scalars:scalars"], [])).reshape(-1, 2)
    np.testing.assert_array_equal(q, rec.q)
    stamps = np.array(cols["/joint_states/position"]["ros2_timestamp"])
    np.testing.assert_array_equal(stamps, np.rint(rec.t * 1e9).astype(np.int64))  # durations from 0


def test_every_channel_states_its_ros2_qos():
    _, meta = _messages(demo_dir() / "demo_2.mcap")
    assert set(meta) == set(TOPICS) | set(VIEWER_TOPICS)
    for topic, m in meta.items():
        qos = dict(line.strip().split(": ", 1) for line in m["offered_qos_profiles"].splitlines() if ": " in line)
        assert qos["reliability"] == "1" and qos["liveliness"] == "1", topic
        assert qos["durability"] == ("1" if topic in LATCHED_TOPICS else "2"), topic


def _compose(a, b):
    """Pose a ∘ b of (translation (3,), quaternion x y z w)."""
    (ta, qa), (tb, qb) = a, b

    def rot(q, v):
        w, u = q[3], np.asarray(q[:3])
        return v + 2 * np.cross(u, np.cross(u, v) + w * v)

    w1, u1, w2, u2 = qa[3], np.asarray(qa[:3]), qb[3], np.asarray(qb[:3])
    q = np.r_[w1 * u2 + w2 * u1 + np.cross(u1, u2), w1 * w2 - u1 @ u2]
    return ta + rot(qa, tb), q


def _pose(t):
    return np.array([t.transform.translation.x, t.transform.translation.y, t.transform.translation.z]), np.array(
        [t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z, t.transform.rotation.w]
    )


def test_tf_frames_compose_to_the_measured_end_effector():
    rec = heldout_record()
    msgs, _ = _messages(demo_dir() / "demo_2.mcap")
    static = {t.child_frame_id: (t.header.frame_id, _pose(t)) for t in msgs["/tf_static"][0].transforms}
    assert len(msgs["/tf"]) == rec.n_steps and msgs["/robot_description"][0].data.startswith("<?xml")
    for k, tf in enumerate(msgs["/tf"]):
        tree = {**static, **{t.child_frame_id: (t.header.frame_id, _pose(t)) for t in tf.transforms}}
        frame, pose = "end_effector", (np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))
        while frame != "world":
            parent, rel = tree[frame]
            pose, frame = _compose(rel, pose), parent
        np.testing.assert_allclose(pose[0][:2], rec.ee[k], rtol=0, atol=1e-12)
        angle = rec.q[k].sum()
        np.testing.assert_allclose(pose[1], [0, 0, np.sin(angle / 2), np.cos(angle / 2)], atol=1e-12)
        stamp = tf.transforms[0].header.stamp
        assert stamp.sec * 10**9 + stamp.nanosec == round(rec.t[k] * 1e9)
    measured = msgs["/ee/measured/pose"][5].pose
    np.testing.assert_array_equal([measured.position.x, measured.position.y], rec.ee[5])


def test_urdf_matches_the_compiled_arm():
    import xml.etree.ElementTree as ET

    rec = heldout_record()
    plant = Plant.from_demo(rec.mjcf_xml, rec.metadata)
    msgs, _ = _messages(demo_dir() / "demo_2.mcap")
    robot = ET.fromstring(msgs["/robot_description"][0].data.split("\n", 1)[1])
    joints = {j.get("name"): j for j in robot.iter("joint")}
    assert set(joints) == {"shoulder", "elbow", "end_effector_fixed"}
    limit = joints["elbow"].find("limit")
    assert (float(limit.get("lower")), float(limit.get("upper"))) == tuple(plant.model.jnt_range[1])
    assert float(limit.get("effort")) == plant.torque_limits[1]
    assert float(joints["elbow"].find("origin").get("xyz").split()[0]) == plant.kin.l1


@pytest.mark.parametrize("pairs", [[("base", "upper_arm"), ("upper_arm", "forearm")], [("world", "x")], []])
def test_tf_pose_and_string_messages_match_the_reference_encoder(pairs):
    rng = np.random.default_rng(len(pairs))
    t, r = rng.normal(size=(3, len(pairs), 3)), rng.normal(size=(3, len(pairs), 4))
    sec, nsec = [0, 1, 7], [0, 50_000_000, 999_999_999]
    cols = {}
    for j in range(len(pairs)):
        cols.update({f"sec{j}": sec, f"nanosec{j}": nsec, f"translation{j}": t[:, j], f"rotation{j}": r[:, j]})
    ours = tf_message_layout(pairs).encode(**cols) if pairs else tf_message_layout(pairs).encode() * 3
    ref = reference_bytes(
        TF_MESSAGE,
        [
            {
                "transforms": [
                    {
                        "header": {"stamp": {"sec": sec[k], "nanosec": nsec[k]}, "frame_id": p},
                        "child_frame_id": c,
                        "transform": {
                            "translation": dict(zip("xyz", t[k, j].tolist())),
                            "rotation": dict(zip("xyzw", r[k, j].tolist())),
                        },
                    }
                    for j, (p, c) in enumerate(pairs)
                ]
            }
            for k in range(3)
        ],
    )
    assert ours == ref
    pos, ori = t[:, 0] if pairs else np.zeros((3, 3)), r[:, 0] if pairs else np.ones((3, 4))
    pose = pose_stamped_layout().encode(sec=sec, nanosec=nsec, position=pos, orientation=ori)
    assert pose == reference_bytes(
        POSE_STAMPED,
        [
            {
                "header": {"stamp": {"sec": sec[k], "nanosec": nsec[k]}, "frame_id": "world"},
                "pose": {
                    "position": dict(zip("xyz", pos[k].tolist())),
                    "orientation": dict(zip("xyzw", ori[k].tolist())),
                },
            }
            for k in range(3)
        ],
    )
    assert [string_message("<robot é/>")] == reference_bytes(STRING, [{"data": "<robot é/>"}])


def test_record_demos_rrd_shows_the_arm_the_reference_and_the_measured_path(tmp_path):
    from rerun_fixtures import read_rrd, static, temporal

    from arm_imitation.atomic import file_mode
    from arm_imitation.cli.record_demos import main
    from arm_imitation.data.reader import read_demo

    rrd = tmp_path / "demos.rrd"
    argv = ["--shape", "Angle", "--demo", "1", "--augment", "none", "--out", str(tmp_path), "--workers", "1"]
    assert main([*argv, "--no-progress", "--rrd", str(rrd)]) == 0
    rec, ents = read_demo(tmp_path / "Angle" / "demo_1.mcap"), read_rrd(rrd)
    root = "/rollouts/expert/Angle/demo_1"
    steps, times, translation = temporal(ents[f"{root}/arm/forearm"], "Transform3D:translation")
    assert list(steps) == list(range(rec.n_steps))
    np.testing.assert_allclose(times, rec.t, atol=1e-9)
    np.testing.assert_allclose(translation[:, 0, :2], 0.3 * np.c_[np.cos(rec.q[:, 0]), np.sin(rec.q[:, 0])], atol=1e-6)
    reference = np.array(static(ents[f"{root}/demo"], "LineStrips3D:strips")[0])[:, :2]
    np.testing.assert_allclose(reference, rec.ee_ref, atol=1e-6)
    _, _, path = temporal(ents[f"{root}/ee_path"], "LineStrips3D:strips")
    np.testing.assert_allclose(path[0, 0, :, :2], rec.ee, atol=1e-6)
    _, _, tau = temporal(ents[f"{root}/torque"], "Scalars:scalars")
    np.testing.assert_allclose(tau[1:, :2], rec.tau[:-1], rtol=1e-12)
    assert len(RrdReader(rrd).blueprints()) == 1 and (rrd.stat().st_mode & 0o777) == file_mode()
    assert main([*argv, "--no-progress", "--view"]) == 2  # --view needs the recording
