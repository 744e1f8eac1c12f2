"""On-policy data (DAgger-style aggregation), expert recoveries and zero-torque rest episodes.

After a fit, :func:`collect` runs the current policy on the MuJoCo arm (the evaluation's lock-step
engine) from *training-side* starts only — each training demo's first state, perturbed starts around
it and pushes during it, drawn with :class:`AggregationConfig` seeds disjoint from the evaluation's —
and records the real transitions (x_t, u_t, x_{t+1}), u_t the torque the arm received (clipped).
Every visited state is labelled with the recording expert's corrective torque at the same control
step (:class:`~arm_imitation.sim.labeller.ExpertLabeller`). These episodes have kind "dagger": their
transitions feed the (A, B) identification, their labels the imitation terms, never a closed-loop
term (the applied torque is not the label). :func:`recovery_episodes` runs the expert itself for a
few steps from visited states (kind "recovery": applied torque = label, so they may enter the
closed-loop terms). :func:`push_recoveries` runs the expert itself through pushes of the evaluation's
size during each training demo and keeps what follows each push (kind "recovery"): how the
demonstrator returns from a kicked state, which no recorded episode shows. :func:`rest_episodes`
records zero torque from rest states on the demo paths (nothing moves on the table, the arm falls
on the vertical board): identification data, no label.
Episode dicts as in :mod:`arm_imitation.learn.batches` (plus the joint trajectory "q", "qd" (T, 2)
rad, rad/s and the rollout's "name"); states in physical units.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from arm_imitation.errors import ConfigError
from arm_imitation.eval.scenarios import DemoCase, ScenarioConfig, build_batch, demo_case
from arm_imitation.sim.engine import EngineConfig, RolloutBatch, simulate
from arm_imitation.sim.labeller import LABEL_MODES, ExpertLabeller, TimeIndexedExpert

USES = ("both", "ident", "imit")
PUSH_SEED = 7907
"""Seed of the expert push recoveries' draws (the evaluation's is 0, the aggregation rounds' 7919 + round)."""


@dataclass(frozen=True)
class AggregationConfig:
    """Per training demo and round: the nominal start (``nominal``), ``n_perturbed`` starts in a
    ``perturb_radius`` m disc, ``n_pushes`` pushes of ``push_force`` N for ``push_steps`` periods;
    rollouts last the demo plus ``extra_time`` s; draws use ScenarioConfig(seed = seed + round).
    label_mode: "time" | "phase" (ExpertLabeller.labels); use: what the episodes feed ("both",
    "ident", "imit"); recovery_steps > 0: expert recoveries of that many steps from every
    ``recovery_every``-th visited state."""

    nominal: bool = True
    n_perturbed: int = 2
    n_pushes: int = 1
    perturb_radius: float = 0.02
    push_force: float = 5.0
    push_steps: int = 2
    extra_time: float = 1.0
    seed: int = 7919
    label_mode: str = "time"
    use: str = "both"
    recovery_steps: int = 0
    recovery_every: int = 15

    def __post_init__(self) -> None:
        if self.n_perturbed < 0 or self.n_pushes < 0 or self.recovery_steps < 0 or self.recovery_every < 1:
            raise ConfigError(f"need n_perturbed, n_pushes, recovery_steps >= 0 and recovery_every >= 1, got {self}")
        if self.label_mode not in LABEL_MODES or self.use not in USES:
            raise ConfigError(f"label_mode must be in {list(LABEL_MODES)} and use in {list(USES)}, got {self}")

    def scenarios(self) -> tuple[str, ...]:
        on = (("nominal", self.nominal), ("perturbed", self.n_perturbed > 0), ("pushes", self.n_pushes > 0))
        return tuple(s for s, yes in on if yes)

    def scenario_config(self, round_index: int) -> ScenarioConfig:
        return ScenarioConfig(
            n_perturbed=self.n_perturbed,
            perturb_radius=self.perturb_radius,
            n_pushes=self.n_pushes,
            push_force=self.push_force,
            push_steps=self.push_steps,
            mismatch=(),
            extra_time=self.extra_time,
            seed=self.seed + int(round_index),
        )


@dataclass
class TrainingSide:
    """A training demo as the aggregation needs it: its DemoCase, the expert labeller of its path
    reference and that of its goal-regulation episodes' hold reference."""

    case: DemoCase
    labeller: ExpertLabeller
    goal_labeller: ExpertLabeller


def training_sides(demo_dir: Path, demos, plant) -> list[TrainingSide]:
    """One TrainingSide per demo index in ``demos``, from ``demo_dir/demo_<k>.mcap``."""
    from arm_imitation.data.replay import recorded_expert
    from arm_imitation.data.writer import read_demo

    sides = []
    for k in demos:
        rec = read_demo(Path(demo_dir) / f"demo_{k}.mcap")
        r = recorded_expert(rec.metadata, rec.mjcf_xml)
        case = demo_case(k, rec.q, rec.qd, plant)
        sides.append(TrainingSide(case, ExpertLabeller(r.expert, r.path_ref), ExpertLabeller(r.expert, r.goal_ref)))
    return sides


def _episodes(res, state_fn, labels, demo: int, kind: str) -> list[dict]:
    """Episode dicts of the rows of ``res`` with >= 2 samples; ``labels(q, qd)`` -> (T, 2) or None (zeros)."""
    out = []
    for i, name in enumerate(res.names):
        n = int(res.fail_step[i])
        if n < 2:
            continue
        q, qd, tau = res.q[i, :n], res.qd[i, :n], res.tau[i, :n].copy()
        lab = np.zeros_like(tau) if labels is None else labels(q, qd)
        ep = {"x": state_fn(q, qd), "u": tau, "u_expert": lab, "demo": int(demo), "clean": False, "kind": kind}
        out.append({**ep, "name": name, "q": q, "qd": qd})
    return out


def collect(plant, policy, sides: list[TrainingSide], cfg: AggregationConfig, round_index: int) -> list[dict]:
    """On-policy episodes (kind "dagger") of ``policy`` from every training side, then the expert
    recoveries from their states when ``cfg.recovery_steps`` > 0."""
    out = []
    sc, engine = cfg.scenario_config(round_index), EngineConfig(threads=1, lyapunov=False)
    for side in sides:
        batch = build_batch(plant, side.case, cfg.scenarios(), sc, "aggregation")
        res = simulate(plant, policy, batch, engine)
        labels = lambda q, qd, lab=side.labeller: lab.labels(q, qd, mode=cfg.label_mode)  # noqa: E731
        out += _episodes(res, policy.state, labels, side.case.index, "dagger")
    for e in out:
        e["use_ident"], e["use_label"] = cfg.use in ("both", "ident"), cfg.use in ("both", "imit")
    if cfg.recovery_steps > 0:
        out += recovery_episodes(plant, policy.state, out, sides, cfg)
    return out


def _recovery_starts(visited: list[dict], side: TrainingSide, every: int) -> tuple[list, list]:
    """(q, qd) starts every ``every`` samples of the visited episodes, and the nearest reference
    index of each (searched around the sample's own step)."""
    starts, k0 = [], []
    for e in visited:
        for t in range(0, len(e["x"]) - 1, every):
            q, qd = e["q"][t], e["qd"][t]
            starts.append((q, qd))
            k0.append(side.labeller.nearest_index(q, qd, t))
    return starts, k0


def recovery_episodes(plant, state_fn, visited: list[dict], sides: list[TrainingSide], cfg: AggregationConfig):
    """Expert recoveries (kind "recovery", applied torque = label) of ``cfg.recovery_steps`` steps from
    every ``cfg.recovery_every``-th state of the on-policy episodes ``visited``, each tracking its
    demo's reference from the sample nearest to that state. Real transitions under the expert."""
    out = []
    engine = EngineConfig(threads=1, lyapunov=False)
    for side in sides:
        mine = [e for e in visited if e["demo"] == side.case.index]
        starts, k0 = _recovery_starts(mine, side, cfg.recovery_every)
        if not starts:
            continue
        q0, qd0 = np.array([s[0] for s in starts]), np.array([s[1] for s in starts])
        names = tuple(f"recovery/demo{side.case.index}_{j:03d}" for j in range(len(starts)))
        batch = RolloutBatch(names, ("recovery",) * len(starts), q0, qd0, cfg.recovery_steps + 1)
        res = simulate(plant, TimeIndexedExpert(side.labeller, k0), batch, engine)
        out += _episodes(res, state_fn, None, side.case.index, "recovery")
    for e in out:
        e["u_expert"] = e["u"].copy()  # the expert's own clipped torque is the label
    return out


class ZeroTorque:
    """TorquePolicy that applies no torque."""

    def act(self, q, qd):
        return np.zeros((np.atleast_2d(q).shape[0], 2))


def rest_episodes(plant, sides: list[TrainingSide], state_fn, n_per_demo: int, duration: float, seed: int = 104729):
    """Zero-torque episodes (kind "rest") of ``duration`` s from rest at random samples of each demo."""
    out = []
    steps = int(round(duration / plant.control_period)) + 1
    for side in sides:
        ks = np.random.default_rng([seed, side.case.index]).integers(0, side.case.n_steps, size=n_per_demo)
        q0 = side.case.q[ks]
        names = tuple(f"rest/demo{side.case.index}_{j}" for j in range(n_per_demo))
        batch = RolloutBatch(names, ("rest",) * n_per_demo, q0, np.zeros_like(q0), steps)
        res = simulate(plant, ZeroTorque(), batch, EngineConfig(threads=1, lyapunov=False))
        out += _episodes(res, state_fn, None, side.case.index, "rest")
    return out


def push_recoveries(
    plant, sides: list[TrainingSide], state_fn, n_per_demo: int, window: float | None = None, seed: int = PUSH_SEED
) -> list[dict]:
    """Expert push recoveries (kind "recovery", applied torque = label): per training demo, the expert
    tracks its time-indexed reference through ``n_per_demo`` pushes drawn as the evaluation's
    (ScenarioConfig defaults, this ``seed``, 1 s past the demo), each episode from the push's end on
    for ``window`` s (None: to the rollout's end). The transitions while a push acts are not the
    arm's own and are left out."""
    out = []
    sc = ScenarioConfig(n_pushes=n_per_demo, mismatch=(), extra_time=1.0, seed=seed)
    engine = EngineConfig(threads=1, lyapunov=False)
    keep = None if window is None else int(round(window / plant.control_period)) + 1
    for side in sides:
        batch = build_batch(plant, side.case, ("pushes",), sc, "push-recovery")
        res = simulate(plant, TimeIndexedExpert(side.labeller), batch, engine)
        ends = {name: p.start_step + p.n_steps for name, p in zip(batch.names, batch.pushes)}
        for e in _episodes(res, state_fn, None, side.case.index, "recovery"):
            k = ends[e["name"]]
            stop = None if keep is None else k + keep
            if len(e["x"][k:stop]) >= 2:
                cut = {key: (v[k:stop] if isinstance(v, np.ndarray) else v) for key, v in e.items()}
                out.append({**cut, "u_expert": cut["u"].copy()})  # the expert's own clipped torque is the label
    return out
