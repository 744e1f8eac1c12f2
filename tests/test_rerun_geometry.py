"""MJCF -> Rerun geometry frames, fast Arrow columns vs Rerun's own builders, score tables."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest
import rerun as rr
from scipy.spatial.transform import Rotation

from arm_imitation.errors import ConfigError
from arm_imitation.viz.columns import scalars_column, seconds_to_ns, strips_column, time_indexes, transform_columns
from arm_imitation.viz.geometry import (
    archetype,
    capsule_start,
    quat_rotate,
    read_geometry,
    static_archetypes,
    wxyz_to_xyzw,
)
from arm_imitation.viz.scores import any_values, scores_markdown

# Every primitive kind, off-centre and rotated, on a hinged and a welded body, plus a skipped plane.
ZOO = """
<mujoco><compiler angle="radian"/>
  <worldbody>
    <geom name="floor" type="plane" size="1 1 0.1"/>
    <body name="fixed" pos="0.1 0.2 0.3" quat="0.9 0.1 0.3 0.2">
      <geom name="box" type="box" size="0.1 0.2 0.3" pos="0.05 0 0" euler="0.3 0.2 0.1" rgba="1 0 0 1"/>
      <body name="swing" pos="0.4 0 0">
        <joint name="j" type="hinge" axis="0.3 0.5 0.8"/>
        <geom name="ball" type="sphere" size="0.07" pos="0 0.1 0"/>
        <geom name="egg" type="ellipsoid" size="0.1 0.05 0.03" pos="0.1 0 0" euler="0.5 0 0.2"/>
        <geom name="can" type="cylinder" size="0.04 0.12" pos="0 0 0.2" euler="0 0.7 0"/>
        <geom name="pill" type="capsule" fromto="0 0 0 0.2 0.1 -0.1" size="0.03"/>
      </body>
    </body>
  </worldbody>
</mujoco>"""


@pytest.fixture(scope="module")
def zoo():
    model = mujoco.MjModel.from_xml_string(ZOO)
    data = mujoco.MjData(model)
    data.qpos[:] = 0.8
    mujoco.mj_forward(model, data)
    return model, data, read_geometry(model)


def test_quaternion_helpers_match_scipy():
    rng = np.random.default_rng(3)
    for _ in range(50):
        wxyz = rng.standard_normal(4)
        wxyz /= np.linalg.norm(wxyz)
        vec = rng.standard_normal(3)
        rot = Rotation.from_quat(wxyz_to_xyzw(wxyz))  # scipy is scalar-last, like Rerun
        np.testing.assert_allclose(quat_rotate(wxyz, vec), rot.apply(vec), atol=1e-12)
        np.testing.assert_allclose(rot.as_matrix().reshape(-1), _mat(wxyz), atol=1e-12)


def _mat(wxyz) -> np.ndarray:
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(wxyz, dtype=np.float64))
    return out


def test_every_primitive_lands_on_mujocos_world_pose(zoo):
    """body world pose o primitive body-frame pose == MuJoCo's geom_xpos / geom_xmat."""
    model, data, geometry = zoo
    assert geometry.skipped == ["floor (plane)"]
    assert sorted(p.kind for p in geometry.primitives) == ["boxes", "capsules", "cylinders", "ellipsoids", "ellipsoids"]
    assert set(geometry.welded) == {1}  # "fixed" has no DOF; "swing" hinges
    assert geometry.up == "z"  # default gravity (0, 0, -9.81)
    np.testing.assert_allclose(geometry.welded[1][0], data.xpos[1], atol=1e-12)
    for prim in geometry.primitives:
        g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, prim.name)
        body = Rotation.from_quat(wxyz_to_xyzw(data.xquat[prim.body]))
        centre = data.xpos[prim.body] + body.apply(prim.pos)
        np.testing.assert_allclose(centre, data.geom_xpos[g], atol=1e-9)
        rot = body * Rotation.from_quat(wxyz_to_xyzw(prim.quat))
        np.testing.assert_allclose(rot.as_matrix().reshape(-1), data.geom_xmat[g], atol=1e-9)
        if prim.kind == "capsules":  # Rerun capsules run from (0,0,0) to (0,0,L): MJCF fromto ends
            start = data.xpos[prim.body] + body.apply(capsule_start(prim))
            end = start + rot.apply([0.0, 0.0, 2 * prim.size[1]])
            ends = sorted([tuple(start), tuple(end)])  # MuJoCo may orient the axis either way
            fromto = sorted([tuple(data.xpos[prim.body]), tuple(data.xpos[prim.body] + body.apply([0.2, 0.1, -0.1]))])
            np.testing.assert_allclose(ends, fromto, atol=1e-9)


def test_archetypes_carry_mujoco_sizes(zoo):
    _, _, geometry = zoo
    arch = dict(static_archetypes(geometry, list(geometry.body_names)))
    assert set(arch) == {"fixed/boxes", "swing/ellipsoids", "swing/cylinders", "swing/capsules"}
    np.testing.assert_allclose(
        arch["fixed/boxes"].half_sizes.as_arrow_array().to_pylist(), [[0.1, 0.2, 0.3]], rtol=1e-6
    )
    halves = np.array(arch["swing/ellipsoids"].half_sizes.as_arrow_array().to_pylist())
    np.testing.assert_allclose(sorted(map(tuple, halves)), [(0.07, 0.07, 0.07), (0.1, 0.05, 0.03)], rtol=1e-6)
    cyl = arch["swing/cylinders"]
    assert cyl.lengths.as_arrow_array().to_pylist() == pytest.approx([0.24])
    cap = arch["swing/capsules"]
    assert cap.lengths.as_arrow_array().to_pylist() == pytest.approx([np.linalg.norm([0.2, 0.1, -0.1])])
    assert arch["fixed/boxes"].colors.as_arrow_array().to_pylist() == [0xFF0000FF]
    with pytest.raises(ConfigError, match="valid"):
        archetype("meshes", geometry.primitives[:1])


def test_fast_columns_equal_rerun_builders():
    rng = np.random.default_rng(0)
    k = 17
    tr, quat, vals, strips = rng.random((k, 3)), rng.random((k, 4)), rng.random((k, 2)), rng.random((k, 2, 3))
    for ours, theirs in zip(transform_columns(tr, quat), rr.Transform3D.columns(translation=tr, quaternion=quat)):
        assert ours.component_descriptor() == theirs.component_descriptor()
        assert ours.as_arrow_array().equals(theirs.as_arrow_array())
    for ours, theirs in (
        (scalars_column(vals), rr.Scalars.columns(scalars=vals)),
        (scalars_column(vals[:, 0]), rr.Scalars.columns(scalars=vals[:, 0])),
        (strips_column(strips), rr.LineStrips3D.columns(strips=strips)),
    ):
        assert ours.as_arrow_array().equals(list(theirs)[0].as_arrow_array())
    steps, t = np.arange(k), np.arange(k) * 0.01
    ours = time_indexes(steps, t)
    theirs = [rr.TimeColumn("step", sequence=steps), rr.TimeColumn("sim_time", duration=t)]
    assert [c.timeline_name() for c in ours] == ["step", "sim_time"]
    assert ours[0].as_arrow_array().equals(theirs[0].as_arrow_array())
    assert ours[1].as_arrow_array().type == theirs[1].as_arrow_array().type


def test_seconds_round_to_the_nearest_nanosecond():
    t = np.arange(1000) * 0.01  # 2.05 s * 1e9 = 2049999999.9999998: truncation would lose 1 ns
    ns = seconds_to_ns(t)
    np.testing.assert_array_equal(ns, np.arange(1000) * 10_000_000)


def test_score_table_and_values():
    rows = [
        (
            "nominal/demo_0",
            {
                "name": "nominal/demo_0",
                "nse_task": np.float64(0.123456),
                "converged": True,
                "steps": np.int64(7),
                "curve": [1, 2],
            },
        ),
        ("nominal/demo_1", {"nse_task": 0.5, "converged": False, "extra": "x"}),
    ]
    table = scores_markdown("m2", rows).splitlines()
    assert table[2] == "| rollout | nse_task | converged | steps | extra |"
    assert table[4] == "| nominal/demo_0 | 0.1235 | True | 7 |  |"
    assert table[5] == "| nominal/demo_1 | 0.5 | False |  | x |"
    batches = {
        b.component_descriptor().component: b.as_arrow_array().to_pylist()
        for b in any_values(rows[0][1]).as_component_batches()
    }
    assert batches["nse_task"] == [0.123456] and batches["converged"] == [True]
    assert json.loads(batches["curve"][0]) == [1, 2]
