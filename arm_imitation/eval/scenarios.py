"""Evaluation scenarios: which rollouts to run from a held-out demonstration (seeded, documented).

* ``nominal``: one rollout from the demo's first state (q̃_0, q̃̇_0), x̂_0 = x̃_0.
* ``perturbed``: ``n_perturbed`` starts whose end-effector position is the demo's start plus an
  offset drawn area-uniformly in a disc of radius ``perturb_radius`` (default 20 mm, the
  record-demos default for its perturbed-start episodes) in the arm plane, mapped to joints by IK on
  the demo's elbow branch; joint velocity = the demo's start velocity.
* ``pushes``: ``n_pushes`` rollouts from the nominal start, each with one push: a constant force of
  ``push_force`` N (default 5 N) on a link's centre of mass, in a uniformly random direction of the
  arm plane, for ``push_steps`` control periods (default 2 x 0.05 s: impulse 0.5 N·s), starting at a
  uniformly random sample in [25 %, 75 %] of the demo's duration. Links alternate: upper_arm for even
  rollouts, forearm for odd ones. (At the forearm's centre 5 N is ≈ 2.1 N·m about the shoulder and
  0.6 N·m about the elbow, within the 8 / 3 N·m torque limits.)
* ``mismatch``: the nominal start on arms whose link masses and inertias are scaled by m and joint
  damping by d, for (m, d) in ``mismatch`` (default the four corners of {0.8, 1.2}^2, i.e. ±20 %).

Every rollout runs for the demo's T samples plus ``extra_time`` seconds (default 2 s) at the goal,
so ``converged`` judges where the arm settles; NSEs use the first T samples (the paper's horizon).
Random draws use ``np.random.default_rng([seed, demo_index, scenario id])``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import mujoco
import numpy as np

from arm_imitation.errors import ConfigError, UnreachableMappingError
from arm_imitation.eval.config import SCENARIOS, ScenarioConfig  # noqa: F401  (re-exported API)
from arm_imitation.sim.arm import LINK_BODIES
from arm_imitation.sim.engine import Push, RolloutBatch
from arm_imitation.sim.plant import Plant, scaled_model
from arm_imitation.task.kinematics import TwoLinkKinematics


def describe(cfg: ScenarioConfig, dt: float) -> dict:
    """JSON description of the distributions of ``cfg`` at control period ``dt`` s, for metrics.json."""
    return {
        **asdict(cfg),
        "push_impulse_Ns": cfg.push_force * cfg.push_steps * dt,
        "push_bodies": list(LINK_BODIES),
        "doc": __doc__,
    }


@dataclass(frozen=True)
class DemoCase:
    """A held-out demonstration: index k; q, qd (T, 2) rad, rad/s; ee, ee_vel (T, 2) m, m/s."""

    index: int
    q: np.ndarray
    qd: np.ndarray
    ee: np.ndarray
    ee_vel: np.ndarray

    @property
    def n_steps(self) -> int:
        return int(self.q.shape[0])


def demo_case(index: int, q: np.ndarray, qd: np.ndarray, plant: Plant) -> DemoCase:
    """DemoCase with the end-effector path from the plant's kinematics of the recorded joints."""
    q, qd = np.asarray(q, float), np.asarray(qd, float)
    ee, ee_vel = plant.ee(q, qd)
    return DemoCase(int(index), q, qd, ee, ee_vel)


def _rng(cfg: ScenarioConfig, case: DemoCase, scenario: str) -> np.random.Generator:
    return np.random.default_rng([cfg.seed, case.index, SCENARIOS.index(scenario)])


def perturbed_starts(plant: Plant, case: DemoCase, cfg: ScenarioConfig) -> tuple[np.ndarray, np.ndarray]:
    """q0, qd0 (n_perturbed, 2): end-effector offsets area-uniform in the disc, IK on the demo's branch."""
    rng = _rng(cfg, case, "perturbed")
    n = cfg.n_perturbed
    rho, theta = cfg.perturb_radius * np.sqrt(rng.uniform(size=n)), rng.uniform(0, 2 * np.pi, size=n)
    target = case.ee[0] + np.stack([rho * np.cos(theta), rho * np.sin(theta)], axis=1)
    branch = 1 if case.q[0, 1] >= 0 else -1
    kin = TwoLinkKinematics(plant.kin.l1, plant.kin.l2, elbow_sign=branch)
    q0 = kin.ik(target)
    q0[:, 0] += np.round((case.q[0, 0] - q0[:, 0]) / (2 * np.pi)) * 2 * np.pi  # same turn as the demo
    lo, hi = plant.model.jnt_range[:, 0], plant.model.jnt_range[:, 1]
    bad = np.flatnonzero(np.any((q0 < lo) | (q0 > hi), axis=1))
    if bad.size:
        raise UnreachableMappingError(
            f"perturbed start {int(bad[0])} (q = {q0[bad[0]].tolist()} rad) leaves "
            f"the joint ranges {plant.model.jnt_range.tolist()}; lower perturb_radius"
        )
    return q0, np.repeat(case.qd[:1], n, axis=0)


def push_schedule(case: DemoCase, cfg: ScenarioConfig) -> list[Push]:
    """The n_pushes pushes of the module docstring (start sample within the demo's push window)."""
    rng = _rng(cfg, case, "pushes")
    lo, hi = (int(round(f * (case.n_steps - 1))) for f in cfg.push_window)
    pushes = []
    for i in range(cfg.n_pushes):
        theta = rng.uniform(0, 2 * np.pi)
        start = int(rng.integers(lo, hi + 1))
        force = (cfg.push_force * np.cos(theta), cfg.push_force * np.sin(theta), 0.0)
        pushes.append(Push(LINK_BODIES[i % 2], start, cfg.push_steps, tuple(float(f) for f in force)))
    return pushes


def mismatch_models(plant: Plant, cfg: ScenarioConfig) -> list[tuple[str, mujoco.MjModel]]:
    """(name, model) per (mass, damping) scale pair, e.g. ("m1.2_d0.8", model)."""
    return [(f"m{m:g}_d{d:g}", scaled_model(plant.model, m, d)) for m, d in cfg.mismatch]


def build_batch(plant: Plant, case: DemoCase, scenarios, cfg: ScenarioConfig, label: str) -> RolloutBatch:
    """One lock-step batch with every rollout of ``scenarios`` (subset of SCENARIOS) for ``case``."""
    unknown = [s for s in scenarios if s not in SCENARIOS]
    if unknown or not scenarios:
        raise ConfigError(f"unknown scenarios {unknown or list(scenarios)}; valid: {list(SCENARIOS)}")
    k, q_start, qd_start = case.index, case.q[0], case.qd[0]
    rows: list[tuple] = []  # (name, scenario, q0, qd0, push, model index, meta)
    if "nominal" in scenarios:
        rows.append(("", "nominal", q_start, qd_start, None, 0, {}))
    if "perturbed" in scenarios:
        for i, (q, qd) in enumerate(zip(*perturbed_starts(plant, case, cfg))):
            rows.append((f"_{i:03d}", "perturbed", q, qd, None, 0, {}))
    if "pushes" in scenarios:
        for i, push in enumerate(push_schedule(case, cfg)):
            rows.append((f"_{i:03d}", "pushes", q_start, qd_start, push, 0, {"push": asdict(push)}))
    models = []
    if "mismatch" in scenarios:
        for (name, model), scales in zip(mismatch_models(plant, cfg), cfg.mismatch):
            models.append(model)
            rows.append((f"_{name}", "mismatch", q_start, qd_start, None, len(models), {"mismatch": list(scales)}))
    if not rows:
        raise ConfigError(
            f"scenarios {list(scenarios)} select no rollout (n_perturbed={cfg.n_perturbed}, "
            f"n_pushes={cfg.n_pushes}, {len(cfg.mismatch)} mismatch arms)"
        )
    names, scen, q0, qd0, pushes, model_idx, meta = zip(*rows)
    n_steps = case.n_steps + int(round(cfg.extra_time / plant.control_period))
    return RolloutBatch(
        tuple(f"{s}/demo{k}{n}" for n, s in zip(names, scen)),
        scen,
        np.array(q0, float),
        np.array(qd0, float),
        n_steps,
        pushes,
        np.array(model_idx),
        tuple(models),
        label,
        case.ee.copy(),
        meta,
    )
