"""Load the writing task as a ``dm_env`` environment; evaluate any policy function on the scenarios.

    from arm_imitation.env.suite import load
    env = load(shape="Angle", demo=2, scenario="pushes", index=3)
    step = env.reset()
    while not step.last():
        step = env.step(torque(step.observation))     # (2,) N·m

The demonstration is read from recorded files (``demos=DIR``, as ``rollout-policy --demos``) or,
without files, recorded in memory with ``record-demos``' defaults (its clean demo, bit for bit).
The scenario's rollouts are ``eval.scenarios.build_batch``'s, so start states, pushes and scaled
arms are exactly ``rollout-policy``'s for the same demo index and ``ScenarioConfig.seed``;
``evaluate`` scores every rollout with ``rollout-policy``'s scores.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from dm_control.rl import control

from arm_imitation.env.physics import ArmPhysics
from arm_imitation.env.task import EpisodeSpec, WriteShape
from arm_imitation.errors import ConfigError
from arm_imitation.eval.scenarios import SCENARIOS, DemoCase, ScenarioConfig, build_batch, demo_case
from arm_imitation.eval.scoring import Criteria, ScoreInput, score, task_state
from arm_imitation.settings import check_choices, option
from arm_imitation.sim.arm import VARIANTS, ArmConfig
from arm_imitation.sim.plant import Plant
from arm_imitation.task.lasa import N_DEMOS, SHAPES

Observation = dict
TorqueFunction = Callable[[Observation], np.ndarray]


@dataclass(frozen=True)
class EnvConfig:
    """Which demonstration and which rollout of which scenario an environment runs."""

    shape: str = option("Angle", "LASA shape", choices=SHAPES)
    demo: int = option(0, "LASA demonstration index (its start, path and the scenario draws' seed)")
    variant: str = option("vertical", "arm variant: gravity in the arm plane or perpendicular to it", choices=VARIANTS)
    scenario: str = option("nominal", "evaluation scenario", choices=SCENARIOS)
    index: int = option(0, "rollout of the scenario: perturbed start, push or mismatch arm number")
    demos: Path | None = option(None, "recorded demos: DIR/<Shape> or DIR holding <Shape>/ (none: record in memory)")
    scenarios: ScenarioConfig = field(default_factory=ScenarioConfig)

    def __post_init__(self) -> None:
        check_choices(self)
        if not 0 <= self.demo < N_DEMOS or self.index < 0:
            raise ConfigError(f"demo must be in 0..{N_DEMOS - 1} and index >= 0, got {self.demo}, {self.index}")


def _demo_file(demos: Path, shape: str, k: int) -> Path:
    for folder in (Path(demos) / shape, Path(demos)):
        if (folder / f"demo_{k}.mcap").is_file():
            return folder / f"demo_{k}.mcap"
    raise ConfigError(f"no demo_{k}.mcap in {str(Path(demos) / shape)!r} or {str(demos)!r}")


@functools.lru_cache(maxsize=8)
def demo_source(shape: str, demo: int, variant: str, demos: Path | None) -> tuple[Plant, DemoCase]:
    """(plant, demo case) of a recorded clean demo (``demos``) or of one recorded now in memory."""
    if demos is None:
        from arm_imitation.data.augment import AugmentConfig
        from arm_imitation.data.recorder import DemoRecorder, plan_demo
        from arm_imitation.data.settings import RecordConfig

        cfg = RecordConfig(arm=ArmConfig(variant=variant), augment=AugmentConfig.only(()))
        recorder = DemoRecorder(cfg)
        episode, _ = recorder.simulate(plan_demo(cfg, shape, demo))["clean"]
        return recorder.plant, demo_case(demo, episode.q, episode.qd, recorder.plant)
    from arm_imitation.data.reader import read_demo

    record = read_demo(_demo_file(demos, shape, demo))
    if record.metadata["variant"] != variant or record.metadata["shape"] != shape:
        raise ConfigError(
            f"the demo file is {record.metadata['shape']}/{record.metadata['variant']}, not {shape}/{variant}"
        )
    plant = Plant.from_demo(record.mjcf_xml, record.metadata)
    return plant, demo_case(demo, record.q, record.qd, plant)


def episodes(config: EnvConfig) -> tuple[Plant, list[tuple[EpisodeSpec, object]]]:
    """The plant and every rollout of ``config.scenario``: (episode spec, MuJoCo model) each."""
    plant, case = demo_source(config.shape, config.demo, config.variant, config.demos)
    batch = build_batch(plant, case, (config.scenario,), config.scenarios, "env")
    models = (plant.model, *batch.models)
    tol = Criteria().tol_mm
    out = []
    for i, name in enumerate(batch.names):
        push = batch.pushes[i] if batch.pushes is not None else None
        spec = EpisodeSpec(name, config.scenario, batch.q0[i], batch.qd0[i], push, batch.n_steps, case.ee, tol)
        out.append((spec, models[int(batch.model_index[i])]))
    return plant, out


def load(config: EnvConfig | None = None, **fields) -> control.Environment:
    """The environment of ``config`` with ``fields`` replaced (e.g. ``load(scenario="pushes", index=3)``)."""
    config = _config(config, fields)
    plant, runs = episodes(config)
    if config.index >= len(runs):
        raise ConfigError(f"scenario {config.scenario!r} has {len(runs)} rollouts: index 0..{len(runs) - 1}")
    spec, model = runs[config.index]
    physics = ArmPhysics.from_plant(plant, model)
    return control.Environment(physics, WriteShape(spec), n_sub_steps=plant.substeps)


def _config(config: EnvConfig | None, fields: dict) -> EnvConfig:
    names = [f.name for f in dataclasses.fields(EnvConfig)]
    unknown = sorted(set(fields) - set(names))
    if unknown:
        raise ConfigError(f"unknown environment options {unknown}; valid: {names}")
    return dataclasses.replace(config or EnvConfig(), **fields)


def joint_policy(policy) -> TorqueFunction:
    """Observation -> torque for any object with ``act(q (B, 2), qd (B, 2)) -> (B, 2)`` (e.g. a trained
    run's :func:`~arm_imitation.learn.deploy.load_policy`)."""

    def torque(obs: Observation) -> np.ndarray:
        return np.asarray(policy.act(obs["joint_angles"][None], obs["joint_velocities"][None]), np.float64)[0]

    return torque


def run_episode(env: control.Environment, torque: TorqueFunction) -> dict[str, np.ndarray]:
    """One episode: q, qd (n_steps, 2) and the torques commanded (n_steps − 1, 2), rewards (n_steps − 1,)."""
    step = env.reset()
    q, qd, tau, rew = [step.observation["joint_angles"]], [step.observation["joint_velocities"]], [], []
    while not step.last():
        tau.append(np.asarray(torque(step.observation), dtype=np.float64))
        step = env.step(tau[-1])
        q.append(step.observation["joint_angles"])
        qd.append(step.observation["joint_velocities"])
        rew.append(step.reward)
    return {"q": np.array(q), "qd": np.array(qd), "tau_cmd": np.array(tau).reshape(-1, 2), "reward": np.array(rew)}


def evaluate(torque: TorqueFunction, config: EnvConfig | None = None, scenarios=SCENARIOS) -> list[dict]:
    """Every rollout of ``scenarios`` for ``config``'s demo, scored as ``rollout-policy`` scores them
    (on the end-effector state), plus the episode ``return``; one record per rollout."""
    config = config or EnvConfig()
    records = []
    for scenario in scenarios:
        plant, runs = episodes(dataclasses.replace(config, scenario=scenario))
        _, case = demo_source(config.shape, config.demo, config.variant, config.demos)
        for spec, model in runs:
            env = control.Environment(ArmPhysics.from_plant(plant, model), WriteShape(spec), n_sub_steps=plant.substeps)
            ep = run_episode(env, torque)
            records.append(
                {
                    "name": spec.name,
                    "scenario": scenario,
                    "return": float(ep["reward"].sum()),
                    **_score(plant, case, ep),
                }
            )
    return records


def _score(plant: Plant, case: DemoCase, ep: dict) -> dict:
    ee, ee_vel = plant.ee(ep["q"], ep["qd"])
    s = ScoreInput(
        x=task_state(ee, ee_vel, plant.goal_xy),
        x_ref=task_state(case.ee, case.ee_vel, plant.goal_xy),
        ee=ee,
        ee_vel=ee_vel,
        ee_ref=case.ee,
        ee_vel_ref=case.ee_vel,
        goal_xy=plant.goal_xy,
        tau_cmd=ep["tau_cmd"],
        torque_limits=plant.torque_limits,
        dt=plant.control_period,
    )
    return score(s)
