"""Shared data for the rollout tests: real recorded demos and real trained runs (through the
training tests' session cache), and plants of both arm variants."""

from __future__ import annotations

import numpy as np
from train_fixtures import SHAPE, tiny_demos, trained_run

from arm_imitation.sim.arm import ArmConfig, build_xml
from arm_imitation.sim.plant import Plant


def demo_dir():
    """DIR/Angle with demos 0..2 (clean + noise0 + perturb0 + goal0), vertical arm."""
    return tiny_demos() / SHAPE


def m2_run():
    """A tiny trained M2 (coupling α) run whose held-out demo is 2."""
    return trained_run("rollout_m2", method="m2")


def bc_run():
    """A tiny trained BC run whose held-out demo is 2."""
    return trained_run("rollout_bc", method="bc")


def heldout_record():
    from arm_imitation.data.writer import read_demo

    return read_demo(demo_dir() / "demo_2.mcap")


def table_plant(q_goal=(-0.3, 1.8), **arm):
    """The table-top arm (gravity perpendicular to the arm plane) as a rollout plant."""
    cfg = ArmConfig(variant="table", **arm)
    kin = cfg.kinematics()
    meta = {
        "control_period": 0.05,
        "physics_timestep": cfg.timestep,
        "q_goal": list(q_goal),
        "goal_xy": kin.fk(np.asarray(q_goal)).tolist(),
        "torque_limits": list(cfg.torque_limits),
        "variant": "table",
    }
    return Plant.from_demo(build_xml(cfg), meta)


class RowwisePolicy:
    """Evaluates a real policy one row at a time, so each row's torque is independent of the batch
    (BLAS gemm vs gemv round differently in the last bit); used for the bitwise lock-step tests."""

    def __init__(self, policy) -> None:
        self.policy = policy
        self.method = getattr(policy, "method", "")

    def act(self, q, qd):
        return np.concatenate([self.policy.act(q[i : i + 1], qd[i : i + 1]) for i in range(len(q))]).reshape(-1, 2)

    def lyapunov(self, q, qd):
        return np.concatenate([self.policy.lyapunov(q[i : i + 1], qd[i : i + 1]) for i in range(len(q))])

    def state(self, q, qd):
        return self.policy.state(q, qd)


class ReplayPolicy:
    """Open-loop replay of recorded torques (T, 2), one row per control step, for every rollout."""

    def __init__(self, tau) -> None:
        self.tau, self.k = np.asarray(tau, dtype=np.float64), 0

    def act(self, q, qd):
        t = self.tau[min(self.k, len(self.tau) - 1)]
        self.k += 1
        return np.repeat(t[None], len(q), axis=0)
