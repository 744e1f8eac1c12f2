"""Recorded demonstrations in Rerun: each one replayed through the rollout observer.

One rollout per demo file, under ``/rollouts/expert/<Shape>/demo_<k>[_<tag>]``: the arm drawn from
the file's own MJCF and posed by its recorded joint angles (MuJoCo kinematics), the measured
end-effector trace against the reference path (the ``demo`` line), the applied torque against the
limits and the joint traces, on the ``step`` and ``sim_time`` timelines; its scores are the
tracking errors (mm) of the recording.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import mujoco
import numpy as np

from arm_imitation.data.demo import DemoRecord
from arm_imitation.sim.observer import RolloutBatchInfo, RolloutStep
from arm_imitation.viz.observer import RerunConfig, RerunObserver

LABEL = "expert"


def demo_name(record: DemoRecord) -> str:
    """``<Shape>/demo_<k>`` (clean) or ``<Shape>/demo_<k>_<tag>``."""
    meta = record.metadata
    tag = "" if meta["episode"] == "clean" else f"_{meta['episode']}"
    return f"{meta['shape']}/demo_{meta['demo_index']}{tag}"


def tracking_scores(record: DemoRecord) -> dict:
    """RMS, largest and final distance (mm) of the measured end effector from the reference."""
    err = 1e3 * np.linalg.norm(record.ee - record.ee_ref, axis=1)
    return {
        "rms_error_mm": float(np.sqrt(np.mean(err**2))),
        "max_error_mm": float(err.max()),
        "final_error_mm": float(err[-1]),
    }


def demo_steps(record: DemoRecord, model: mujoco.MjModel) -> list[RolloutStep]:
    """The record as the engine's per-sample observer steps (one rollout; torque applied before sample k)."""
    data = mujoco.MjData(model)
    steps = []
    for k in range(record.n_steps):
        data.qpos[:] = record.q[k]
        mujoco.mj_kinematics(model, data)
        steps.append(
            RolloutStep(
                step=k,
                t=float(record.t[k]),
                q=record.q[k : k + 1].copy(),
                qd=record.qd[k : k + 1].copy(),
                tau=record.tau[k - 1 : k].copy() if k else np.zeros((1, 2)),
                ee=record.ee[k : k + 1].copy(),
                xpos=data.xpos[None].copy(),
                xquat=data.xquat[None].copy(),
                lyapunov=np.full(1, np.nan),
            )
        )
    return steps


def log_demos(records: Iterable[DemoRecord], config: RerunConfig) -> Path:
    """Write ``records`` into one recording (file always, viewer per ``config.mode``); returns its path."""
    with RerunObserver(config) as observer:
        for record in records:
            model = mujoco.MjModel.from_xml_string(record.mjcf_xml)
            meta = record.metadata
            observer.on_start(
                RolloutBatchInfo(
                    names=(demo_name(record),),
                    model_xml=record.mjcf_xml,
                    control_period=float(meta["control_period"]),
                    goal_xy=np.asarray(meta["goal_xy"], dtype=np.float64),
                    demo_ee=record.ee_ref,
                    torque_limits=np.asarray(meta["torque_limits"], dtype=np.float64),
                    policy_label=LABEL,
                )
            )
            for step in demo_steps(record, model):
                observer.on_step(step)
            observer.on_end([tracking_scores(record)])
    return observer.path
