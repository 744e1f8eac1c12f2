"""The vectorised CDR codec is byte-identical to the reference ROS 2 encoder (mcap_ros2)."""

import io

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.writer import Writer

from arm_imitation.data.cdr import FixedLayout
from arm_imitation.data.schema import (
    JOINT_STATE,
    POINT_STAMPED,
    joint_state_layout,
    point_stamped_layout,
    schema_text,
)


def reference_bytes(schema_name: str, messages: list[dict]) -> list[bytes]:
    """Encode with mcap_ros2's generic writer and return the raw CDR payloads."""
    buf = io.BytesIO()
    writer = Writer(buf)
    schema = writer.register_msgdef(schema_name, schema_text(schema_name))
    for k, msg in enumerate(messages):
        writer.write_message("/t", schema, msg, log_time=k)
    writer.finish()
    buf.seek(0)
    return [m.data for _, _, m in make_reader(buf).iter_messages()]


def joint_state_dicts(names, sec, nsec, pos, vel, eff):
    return [
        {
            "header": {"stamp": {"sec": int(s), "nanosec": int(n)}, "frame_id": ""},
            "name": names,
            "position": p,
            "velocity": v,
            "effort": e,
        }
        for s, n, p, v, e in zip(sec, nsec, pos, vel, eff)
    ]


finite = st.floats(allow_nan=False, width=64)  # includes +-inf, -0.0, subnormals


@settings(max_examples=40, deadline=None)
@given(names=st.lists(st.text(min_size=0, max_size=9), min_size=1, max_size=3), data=st.data())
def test_joint_state_matches_reference_encoder(names, data):
    n, t = len(names), data.draw(st.integers(1, 4))

    def draw():
        return np.array(data.draw(st.lists(finite, min_size=n * t, max_size=n * t))).reshape(t, n)

    pos, vel, eff = draw(), draw(), draw()
    sec = data.draw(st.lists(st.integers(0, 2**31 - 1), min_size=t, max_size=t))
    nsec = data.draw(st.lists(st.integers(0, 10**9 - 1), min_size=t, max_size=t))
    ours = joint_state_layout(names).encode(sec=sec, nanosec=nsec, position=pos, velocity=vel, effort=eff)
    ref = reference_bytes(JOINT_STATE, joint_state_dicts(names, sec, nsec, pos.tolist(), vel.tolist(), eff.tolist()))
    assert ours == ref
    back = joint_state_layout(names).decode(ours)
    assert back["effort"].tobytes() == eff.tobytes() and back["position"].tobytes() == pos.tobytes()
    assert back["sec"].tolist() == sec and back["nanosec"].tolist() == nsec


@pytest.mark.parametrize("names", [["a", "b"], ["shoulder", "elbow"], ["joint_1_long_name", "é"]])
def test_effort_only_joint_state_matches_reference(names):
    eff = np.array([[1.5, -2.25], [np.pi, -0.0]])
    ours = joint_state_layout(names, with_state=False).encode(sec=[0, 1], nanosec=[0, 5], effort=eff)
    ref = reference_bytes(JOINT_STATE, joint_state_dicts(names, [0, 1], [0, 5], [[], []], [[], []], eff.tolist()))
    assert ours == ref
    dec = DecoderFactory().decoder_for(
        "cdr", Writer(io.BytesIO()).register_msgdef(JOINT_STATE, schema_text(JOINT_STATE))
    )
    msg = dec(ours[1])
    assert list(msg.name) == names and list(msg.position) == [] and list(msg.effort) == eff[1].tolist()


@pytest.mark.parametrize("frame", ["world", "", "map_frame_7"])
def test_point_stamped_matches_reference(frame):
    pts = np.array([[0.3, 0.15, 0.0], [-1e-300, 1e300, 0.0]])
    ours = point_stamped_layout(frame).encode(sec=[2, 3], nanosec=[50_000_000, 0], point=pts)
    ref = reference_bytes(
        POINT_STAMPED,
        [
            {"header": {"stamp": {"sec": s, "nanosec": n}, "frame_id": frame}, "point": dict(zip("xyz", p))}
            for s, n, p in zip([2, 3], [50_000_000, 0], pts.tolist())
        ],
    )
    assert ours == ref
    np.testing.assert_array_equal(point_stamped_layout(frame).decode(ours)["point"], pts)


def test_decode_rejects_other_layouts():
    msgs = joint_state_layout(["a", "b"]).encode(
        sec=[1], nanosec=[2], position=[[1.0, 2.0]], velocity=[[3.0, 4.0]], effort=[[5.0, 6.0]]
    )
    assert joint_state_layout(["a", "c"]).decode(msgs) is None  # same size, different constant byte
    assert joint_state_layout(["a", "bb"]).decode(msgs) is None  # different size
    assert joint_state_layout(["a", "b"], with_state=False).decode(msgs) is None
    empty = joint_state_layout(["a", "b"]).decode([])
    assert empty["position"].shape == (0, 2) and empty["sec"].shape == (0,)


def test_encode_checks_columns():
    layout = FixedLayout().var("x", "<f8")
    with pytest.raises(ValueError, match="exactly the variables"):
        layout.encode(y=[1.0])
    layout = FixedLayout().var("x", "<f8").var("y", "<i4")
    with pytest.raises(ValueError, match="same leading length"):
        layout.encode(x=[1.0, 2.0], y=[1])
    assert layout.variables == ("x", "y") and layout.dtype.itemsize == 4 + 8 + 4
