"""checkpoint.py: exact round trip, refusal of tampered/mismatched checkpoints, atomic writes."""

from __future__ import annotations

import json
import os
import pickle

import pytest
import torch

from arm_imitation.atomic import atomic_write_json
from arm_imitation.errors import CheckpointError
from arm_imitation.learn import checkpoint as ck


def _tensors():
    g = torch.Generator().manual_seed(0)
    return {
        "a.weight": torch.randn(3, 4, dtype=torch.float64, generator=g),
        "b": torch.tensor([1e-300, -0.0, 3.5], dtype=torch.float64),
        "step": torch.tensor(7),
    }


def _config():
    return {
        "method": "m2",
        "alpha": "coupling",
        "plant": {"variant": "vertical", "q_goal": [0.1, 1.2]},
        "hyper": {"lr": 0.003},
    }


def test_round_trip_is_exact(tmp_path):
    tens = _tensors()
    saved = ck.save_policy(tmp_path, tens, _config())
    cfg, back = ck.load_policy_files(tmp_path)
    assert cfg == saved and cfg["schema_version"] == ck.SCHEMA_VERSION
    assert set(back) == set(tens)
    for k, v in tens.items():
        assert back[k].dtype == v.dtype and back[k].shape == v.shape
        assert back[k].numpy().tobytes() == v.numpy().tobytes()  # bitwise, including -0.0 and subnormals
    first = (tmp_path / ck.WEIGHTS_FILE).read_bytes()
    ck.save_policy(tmp_path, tens, _config())
    assert (tmp_path / ck.WEIGHTS_FILE).read_bytes() == first  # deterministic bytes


def test_tampered_weights_are_refused(tmp_path):
    ck.save_policy(tmp_path, _tensors(), _config())
    path = tmp_path / ck.WEIGHTS_FILE
    blob = bytearray(path.read_bytes())
    blob[-3] ^= 0x01  # flip one bit of one float
    path.write_bytes(bytes(blob))
    with pytest.raises(CheckpointError, match="modified or corrupted"):
        ck.load_policy_files(tmp_path)


def test_pickle_in_place_of_weights_is_refused(tmp_path):
    ck.save_policy(tmp_path, _tensors(), _config())
    path = tmp_path / ck.WEIGHTS_FILE
    path.write_bytes(pickle.dumps({"x": 1}))
    cfg = json.loads((tmp_path / ck.CONFIG_FILE).read_text())
    cfg["weights_sha256"] = ck.sha256_bytes(path.read_bytes())  # even with a matching hash
    (tmp_path / ck.CONFIG_FILE).write_text(json.dumps(ck.seal(cfg)))
    with pytest.raises(CheckpointError, match="not a valid safetensors"):
        ck.load_policy_files(tmp_path)


def test_mismatched_configs_are_refused(tmp_path):
    ck.save_policy(tmp_path, _tensors(), _config())
    with pytest.raises(CheckpointError, match=r"plant\.variant: checkpoint has 'vertical', expected 'table'"):
        ck.load_policy_files(tmp_path, expected={"plant": {"variant": "table"}})
    with pytest.raises(CheckpointError, match="method: checkpoint has 'm2', expected 'bc'"):
        ck.load_policy_files(tmp_path, expected={"method": "bc"})
    cfg = json.loads((tmp_path / ck.CONFIG_FILE).read_text())
    (tmp_path / ck.CONFIG_FILE).write_text(json.dumps(dict(cfg, schema_version=99)))
    with pytest.raises(CheckpointError, match="schema version 99 is not supported"):
        ck.load_policy_files(tmp_path)
    other = ck.seal(dict(cfg, tensors={"other": {"shape": [1], "dtype": "float64"}}))
    (tmp_path / ck.CONFIG_FILE).write_text(json.dumps(other))
    with pytest.raises(CheckpointError, match="tensor names/shapes differ"):
        ck.load_policy_files(tmp_path)
    (tmp_path / ck.CONFIG_FILE).write_text("{not json")
    with pytest.raises(CheckpointError, match="not valid JSON"):
        ck.load_policy_files(tmp_path)


def test_missing_files_are_refused(tmp_path):
    with pytest.raises(CheckpointError, match="not found"):
        ck.load_policy_files(tmp_path)
    ck.save_policy(tmp_path, _tensors(), _config())
    (tmp_path / ck.WEIGHTS_FILE).unlink()
    with pytest.raises(CheckpointError, match="policy weights not found"):
        ck.load_policy_files(tmp_path)


def test_atomic_write_keeps_the_old_file_on_failure(tmp_path, monkeypatch):
    target = tmp_path / "x.json"
    atomic_write_json(target, {"v": 1})

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError):
        atomic_write_json(target, {"v": 2})
    assert json.loads(target.read_text()) == {"v": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["x.json"]  # no temp file left behind


def test_resume_state_round_trip_and_tamper(tmp_path):
    tens = _tensors()
    ck.save_resume(tmp_path, tens, {"loop": {"step": 3}})
    state, back = ck.load_resume(tmp_path)
    assert state["loop"] == {"step": 3}
    assert all(back[k].numpy().tobytes() == v.numpy().tobytes() for k, v in tens.items())
    path = tmp_path / ck.RESUME_WEIGHTS
    blob = bytearray(path.read_bytes())
    blob[-1] ^= 0x80
    path.write_bytes(bytes(blob))
    with pytest.raises(CheckpointError, match="modified or corrupted"):
        ck.load_resume(tmp_path)
