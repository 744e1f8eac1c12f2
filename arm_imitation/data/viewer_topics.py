"""The viewer topics of a demo file (:data:`~arm_imitation.data.schema.VIEWER_TOPICS`), encoded.

Derived from the record alone: the attached MJCF is compiled and its kinematics give the link
frames at every recorded joint sample, so the arm a viewer draws is the simulated one. Stamps
follow the file's time scheme (the data topics' stamps); the URDF and static frames are stamped 0.
A record whose MJCF does not compile to a model with one joint coordinate per recorded joint gets
no viewer topics (its data topics are written all the same).
"""

from __future__ import annotations

import functools

import mujoco
import numpy as np

from arm_imitation.data.demo import DemoRecord
from arm_imitation.data.schema import (
    TOPIC_EE_MEASURED_POSE,
    TOPIC_EE_REFERENCE_POSE,
    TOPIC_ROBOT_DESCRIPTION,
    TOPIC_TF,
    TOPIC_TF_STATIC,
    pose_stamped_layout,
    stamp_ns,
    string_message,
    tf_message_layout,
)
from arm_imitation.sim.description import frames, urdf

_IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


def _tf_columns(sec, nanosec, translation: np.ndarray, rotation: np.ndarray) -> dict[str, np.ndarray]:
    """Columns of :func:`tf_message_layout` for K transforms: translation (T, K, 3), rotation (T, K, 4)."""
    cols = {}
    for j in range(translation.shape[1]):
        cols.update({f"sec{j}": sec, f"nanosec{j}": nanosec})
        cols.update({f"translation{j}": translation[:, j], f"rotation{j}": rotation[:, j]})
    return cols


@functools.lru_cache(maxsize=4)
def _described(mjcf_xml: str) -> tuple[mujoco.MjModel, str] | None:
    """(compiled model, URDF) of an MJCF text (the files of one recording share it), None if it fails."""
    try:
        model = mujoco.MjModel.from_xml_string(mjcf_xml)
    except ValueError:
        return None
    return model, urdf(model)


def viewer_messages(record: DemoRecord) -> tuple[dict[str, bytes], dict[str, list[bytes]]]:
    """({topic: the one message at t = 0}, {topic: T messages, one per control step}); both empty
    when the MJCF does not describe the recorded joints."""
    described = _described(record.mjcf_xml)
    if described is None or described[0].nq != record.q.shape[1]:
        return {}, {}
    model, description = described
    tree = frames(model, record.q)
    ns = stamp_ns(record.t)
    sec, nanosec = ns // 1_000_000_000, ns % 1_000_000_000
    zero = np.zeros(1, dtype=np.int64)
    static_t = np.array([[t for _, _, t, _ in tree.static]])
    static_r = np.array([[r for _, _, _, r in tree.static]])
    static = tf_message_layout([(p, c) for p, c, _, _ in tree.static])
    once = {
        TOPIC_ROBOT_DESCRIPTION: string_message(description),
        TOPIC_TF_STATIC: static.encode(**_tf_columns(zero, zero, static_t, static_r))[0],
    }
    zeros = np.zeros((record.n_steps, 1))
    pose = pose_stamped_layout()
    per_step = {
        TOPIC_TF: tf_message_layout(tree.moving).encode(**_tf_columns(sec, nanosec, tree.translation, tree.rotation)),
        TOPIC_EE_MEASURED_POSE: pose.encode(
            sec=sec, nanosec=nanosec, position=np.hstack([record.ee, zeros]), orientation=tree.ee_rotation
        ),
        TOPIC_EE_REFERENCE_POSE: pose.encode(
            sec=sec,
            nanosec=nanosec,
            position=np.hstack([record.ee_ref, zeros]),
            orientation=np.broadcast_to(_IDENTITY, (record.n_steps, 4)),
        ),
    }
    return once, per_step
