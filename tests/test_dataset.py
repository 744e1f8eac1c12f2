"""dataset.py on a real recording: state maps, split by demo index, scale-only normalisation, u_eq."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from train_fixtures import DEMOS, SHAPE, tiny_demos

from arm_imitation.data.writer import read_demo_dir
from arm_imitation.errors import ConfigError
from arm_imitation.learn.dataset import (
    DatasetConfig,
    build_dataset,
    file_hashes,
    load_dataset,
    padded,
)
from arm_imitation.sim.plant import Plant
from arm_imitation.task.kinematics import TwoLinkKinematics
from arm_imitation.task.state import state_from_joints


@pytest.fixture(scope="module")
def records():
    return read_demo_dir(tiny_demos() / SHAPE)


@pytest.fixture(scope="module")
def data(records):
    return build_dataset(records, DatasetConfig())


def test_task_map_is_the_arms_forward_kinematics(records):
    C = Plant.from_demo(records[0].mjcf_xml, records[0].metadata).task_map()
    kin = TwoLinkKinematics()
    q = np.random.default_rng(1).uniform(-3, 3, size=(200, 2))
    y = np.stack([np.ones(200), np.cos(q[:, 0]), np.sin(q[:, 0]), np.cos(q.sum(1)), np.sin(q.sum(1))], 1) @ C
    assert np.allclose(y - y[:1], kin.fk(q) - kin.fk(q[:1]), atol=1e-12)


def test_joint_and_task_states(records):
    rec = records[0]
    q_goal = np.asarray(rec.metadata["q_goal"])
    C = Plant.from_demo(rec.mjcf_xml, rec.metadata).task_map()
    xj = state_from_joints(rec.q, rec.qd, "joint", q_goal, C)
    assert np.array_equal(xj, np.concatenate([rec.q - q_goal, rec.qd], axis=1))
    xt = state_from_joints(rec.q, rec.qd, "task", q_goal, C)
    kin = TwoLinkKinematics()
    assert np.allclose(xt[:, :2], kin.fk(rec.q) - kin.fk(q_goal), atol=1e-12)
    h = 1e-6  # ẏ = J q̇ against a central finite difference of y along q̇
    fd = (kin.fk(rec.q + h * rec.qd) - kin.fk(rec.q - h * rec.qd)) / (2 * h)
    assert np.allclose(xt[:, 2:], fd, atol=1e-8)
    assert np.allclose(state_from_joints(q_goal, np.zeros(2), "task", q_goal, C), 0.0, atol=1e-15)


def test_holdout_takes_every_file_of_its_demo(records):
    d = build_dataset(records, DatasetConfig(holdout=(1,)))
    assert d.holdout == (1,) and d.train_demos == (0, 2)
    n_held = sum(len(r.t) - 1 for r in records if r.metadata["demo_index"] == 1)
    assert set(d.heldout.demo.tolist()) == {1} and len(d.heldout) == n_held
    assert 1 not in set(d.train.demo.tolist())
    assert (
        d.heldout.clean.sum()
        == len(next(r for r in records if r.metadata["demo_index"] == 1 and r.metadata["episode"] == "clean").t) - 1
    )


def test_default_holdout_and_bad_holdouts(records, data):
    assert data.holdout == (max(DEMOS),)
    with pytest.raises(ConfigError, match=r"valid: \[0, 1, 2\]"):
        build_dataset(records, DatasetConfig(holdout=(5,)))
    with pytest.raises(ConfigError, match="leaves no training demo"):
        build_dataset(records, DatasetConfig(holdout=DEMOS))
    with pytest.raises(ConfigError, match=r"valid: \['joint', 'task'\]"):
        DatasetConfig(state="polar")


def test_scale_only_normalisation(data):
    b = padded(data.train_episodes, data.norm)
    X, mask = b["X"][0], b["mask"][0]
    raw = np.concatenate([e["x"] for e in data.train_episodes])
    assert np.array_equal(X[mask] * data.norm.x_scale, raw) or np.allclose(
        X[mask] * data.norm.x_scale, raw, rtol=1e-15, atol=0
    )
    assert np.allclose(np.abs(X[mask]).max(axis=0), 1.0)  # max |x_n| = 1 per dimension
    assert np.all(X[~mask] == 0)  # separators carry nothing; a zero state stays zero (no mean shift)


def test_concat_layout_never_bridges_episodes(data):
    b = padded(data.train_episodes, data.norm)
    mask = b["mask"][0]
    pairs = mask[1:] & mask[:-1]
    assert pairs.sum() == len(data.train)
    X = b["X"][0]
    assert np.allclose(X[:-1][pairs] * data.norm.x_scale, data.train.x, rtol=1e-15, atol=1e-300)
    assert np.allclose(X[1:][pairs] * data.norm.x_scale, data.train.x_next, rtol=1e-15, atol=1e-300)
    pad = padded(data.train_episodes, data.norm, layout="pad")
    assert pad["mask"].sum() == mask.sum() and pad["X"].shape[0] == len(data.train_episodes)


def test_u_eq_is_the_gravity_holding_torque(records, data):
    model = mujoco.MjModel.from_xml_string(records[0].mjcf_xml)
    d = mujoco.MjData(model)
    d.qpos[:] = records[0].metadata["q_goal"]
    mujoco.mj_forward(model, d)
    gravity = d.qfrc_bias.copy()  # at rest: the torque that holds the arm still
    assert np.linalg.norm(gravity) > 1.0  # vertical arm: gravity matters
    assert np.allclose(data.u_eq, gravity, atol=5e-3)


def test_fingerprint_tracks_file_contents(tmp_path):
    src = tiny_demos() / SHAPE
    for f in sorted(src.glob("demo_0*.mcap")):
        (tmp_path / f.name).write_bytes(f.read_bytes())
    rows, fp = file_hashes(tmp_path)
    victim = tmp_path / rows[0]["name"]
    blob = bytearray(victim.read_bytes())
    blob[-10] ^= 1
    victim.write_bytes(bytes(blob))
    assert file_hashes(tmp_path)[1] != fp


def test_load_dataset_errors(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_dataset(tmp_path / "nope", DatasetConfig())
    with pytest.raises(ConfigError, match="no demo_"):
        load_dataset(tmp_path, DatasetConfig())
