"""The JSON run config stored in config.json, built from the training settings and the data.

It holds everything needed to rebuild the model (method, model dataclass fields, u_eq) and to refuse
a mismatched load or resume (state space, plant, normalisation, data fingerprint, hyper-parameters).
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from arm_imitation import __version__
from arm_imitation.learn.config import EXTENDED_FIELDS, TrainSettings

if TYPE_CHECKING:
    from arm_imitation.learn.dataset import DemoData


def training_fields(s: TrainSettings) -> dict:
    """The closed-loop imitation options of a run, as stored in config.json["training"] (JSON-ready)."""
    return {name: getattr(s, name) for name in EXTENDED_FIELDS}


def model_fields(s: TrainSettings) -> dict:
    """Fields of the model's config dataclass, JSON-serialisable (from the policy registry)."""
    from arm_imitation.learn import policies

    return policies.kind(s.method).model_fields(s)


def make_run_config(s: TrainSettings, data: DemoData) -> dict:
    """The JSON config of a run (config.json minus the checkpoint module's own fields); with any
    closed-loop imitation option on (:meth:`TrainSettings.extended`) also its ``training`` block, and
    for a bounded α the bound u_max in normalised units (the actuator limits / u_scale)."""
    config = _run_config(s, data)
    if s.extended():
        config["training"] = training_fields(s)
    if s.method == "m2" and s.alpha_bound:
        limits = np.asarray(data.plant_facts["torque_limits"], dtype=np.float64)
        config["model"]["alpha"]["u_max"] = (limits / data.norm.u_scale).tolist()
    if s.method == "m2" and s.alpha_dynamics == "computed_torque":
        config["model"]["alpha"]["dynamics"] = computed_torque_fields(data)
    return config


def computed_torque_fields(data: DemoData) -> dict:
    """The computed-torque α's spec: the plant's closed-form dynamics, the goal, the scales, and
    a_scale = u_scale / diag M(q_goal) (rad/s²), so that w = 1 is about one torque unit at the goal."""
    arm = data.plant.rigid_arm()
    q_goal = np.asarray(data.plant_facts["q_goal"], dtype=np.float64)
    m11, _, m22 = arm.mass_matrix(q_goal, np)
    return {
        "arm": arm.as_dict(),
        "q_goal": q_goal.tolist(),
        **data.norm.to_dict(),
        "a_scale": (data.norm.u_scale / np.array([m11, m22])).tolist(),
    }


def _run_config(s: TrainSettings, data: DemoData) -> dict:
    return {
        "method": s.method,
        "alpha": s.alpha if s.method == "m2" else None,
        "linear_offset": bool(s.linear_offset) if s.method == "m2" and s.alpha == "linear" else None,
        "state_space": s.state,
        "decoder": s.decoder if s.method == "m2" else None,
        "dims": {"n_x": 4, "n_u": 2, "n_z": s.n_z if s.method == "m2" else None},
        "model": model_fields(s),
        "hyper": {
            "lr": s.lr,
            "max_iters": s.max_iters,
            "patience": s.patience,
            "min_delta": s.min_delta,
            "warmup": s.warmup,
            "seed": s.seed,
            "threads": s.threads,
            "optimizer": "adam",
            "batch": "full",
            "init": s.init,
        },
        "normalization": data.norm.to_dict(),
        "u_eq": data.u_eq.tolist(),
        "u_eq_n": (data.u_eq / data.norm.u_scale).tolist(),
        "plant": data.plant_facts,
        "data": {
            "demo_dir": str(Path(s.demo_dir).resolve()),
            "fingerprint": data.fingerprint,
            "files": data.files,
            "train_demos": list(data.train_demos),
            "holdout": list(data.holdout),
            "n_train_samples": int(sum(len(e["x"]) for e in data.train_episodes)),
            "n_train_episodes": len(data.train_episodes),
        },
        "package_version": __version__,
    }


def resume_key(config: dict) -> dict:
    """The part of a run config that must match to resume (all but the iteration budget and data path)."""
    key = copy.deepcopy(config)
    key["hyper"].pop("max_iters", None)
    key["data"].pop("demo_dir", None)  # the fingerprint identifies the data wherever it lives
    return key
