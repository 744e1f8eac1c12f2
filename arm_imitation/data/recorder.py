"""Record one LASA demonstration and its excitation episodes as MCAP files.

``plan_demo`` (kinematics only) maps the demo into the workspace, checks every sample and every
augmented start for reachability, and builds the references; ``DemoRecorder.record`` simulates the
episodes with the computed-torque expert and writes ``<out>/<Shape>/demo_<k>[_<tag>].mcap``.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from arm_imitation import __version__
from arm_imitation.data.augment import episode_seed, split_tag, start_offset, torque_noise
from arm_imitation.data.settings import RecordConfig
from arm_imitation.data.writer import DemoRecord, write_demo
from arm_imitation.sim.arm import JOINT_NAMES
from arm_imitation.sim.expert import ComputedTorqueExpert, Episode, run_episode
from arm_imitation.sim.plant import Plant
from arm_imitation.task.lasa import SHAPES, load_shape
from arm_imitation.task.reference import JointReference, RetimedPath, hold_reference, sample_path
from arm_imitation.task.workspace import ReachabilityLimits, check_reachable


@dataclass
class DemoPlan:
    """References and start states of one demo's episodes: ``starts[tag]`` is q0 (2,) rad."""

    shape: str
    demo_index: int
    path_ref: JointReference
    goal_ref: JointReference
    starts: dict[str, np.ndarray]
    seeds: dict[str, int]
    path_time: float


@dataclass
class EpisodeStats:
    """Summary of one recorded episode (errors in m, ``peak_ratio`` = max |tau_expert| / limit)."""

    shape: str
    demo_index: int
    tag: str
    file: str
    n_steps: int
    duration: float
    rms_error: float
    max_error: float
    final_error: float
    peak_ratio: list[float]
    saturated_steps: int
    clipped_steps: int


def plan_demo(cfg: RecordConfig, shape: str, k: int) -> DemoPlan:
    """Map demo ``k`` of ``shape``, check reachability of path and starts, build the references.

    Raises UnknownShapeError or UnreachableMappingError (naming the first offending sample).
    """
    demo = load_shape(shape).demos[k]
    kin = cfg.arm.kinematics()
    limits = (
        cfg.limits
        if cfg.limits.joint_ranges
        else ReachabilityLimits(cfg.limits.singularity_margin, cfg.arm.joint_ranges)
    )
    path_m = cfg.workspace.to_workspace(demo.pos)
    check_reachable(path_m, kin, limits, cfg.workspace, f"{shape} demo {k}")
    path = RetimedPath(demo.t, path_m, cfg.reference.ramp_time)
    period = cfg.expert.control_period
    path_ref = sample_path(path, kin, period, cfg.reference.settle_time)
    goal = np.asarray(cfg.workspace.goal)
    goal_ref = hold_reference(goal, kin, period, cfg.augment.goal_duration)
    starts, seeds = {}, {}
    for tag in cfg.augment.tags():
        seeds[tag] = episode_seed(cfg.seed, SHAPES.index(shape), k, tag)
        anchor = goal if split_tag(tag)[0] == "goal" else path_m[0]
        start = anchor + start_offset(cfg.augment, tag, seeds[tag])
        starts[tag] = check_reachable(start, kin, limits, cfg.workspace, f"{shape} demo {k} {tag} start")[0]
    return DemoPlan(shape, k, path_ref, goal_ref, starts, seeds, path.path_time)


def episode_file(out: Path, shape: str, k: int, tag: str) -> Path:
    """``out/<shape>/demo_<k>.mcap`` for the clean demo, ``demo_<k>_<tag>.mcap`` otherwise."""
    name = f"demo_{k}.mcap" if tag == "clean" else f"demo_{k}_{tag}.mcap"
    return Path(out) / shape / name


_EPISODE_NAME = re.compile(r"demo_(0|[1-9][0-9]{0,5})(?:_([a-z]+[0-9]+))?\.mcap")


def parse_episode_file(name: str) -> tuple[int, str] | None:
    """(demo index, episode tag) of a file name made by :func:`episode_file`, or None."""
    m = _EPISODE_NAME.fullmatch(name)
    return None if m is None else (int(m.group(1)), m.group(2) or "clean")


class DemoRecorder:
    """Simulates and writes episodes; build once per process (compiling the model is the cost)."""

    def __init__(self, cfg: RecordConfig, xml: str | None = None) -> None:
        self.cfg = cfg
        self.plant = Plant.build(cfg.arm, cfg.expert.control_period, cfg.workspace.goal, xml)
        self.expert = ComputedTorqueExpert(self.plant, cfg.expert)

    def simulate(self, plan: DemoPlan) -> dict[str, tuple[Episode, np.ndarray]]:
        """Run every episode of ``plan``: tag -> (episode, noise std (2,) N m)."""
        clean = run_episode(self.expert, plan.path_ref, plan.starts["clean"])
        std = self.cfg.augment.noise_scale * clean.tau.std(axis=0)
        episodes = {"clean": (clean, np.zeros(2))}
        for tag, q0 in plan.starts.items():
            kind = split_tag(tag)[0]
            if kind == "noise":
                noise = torque_noise(plan.seeds[tag], len(plan.path_ref) - 1, std)
                episodes[tag] = (run_episode(self.expert, plan.path_ref, q0, noise=noise), std)
            elif kind in ("perturb", "goal"):
                ref = plan.goal_ref if kind == "goal" else plan.path_ref
                episodes[tag] = (run_episode(self.expert, ref, q0), np.zeros(2))
        return episodes

    def metadata(self, plan: DemoPlan, tag: str, episode: Episode, std: np.ndarray) -> dict:
        """The metadata record of one episode file (all REQUIRED_METADATA_KEYS and more)."""
        cfg = self.cfg
        return {
            "shape": plan.shape,
            "demo_index": plan.demo_index,
            "episode": tag,
            "control_period": cfg.expert.control_period,
            "physics_timestep": cfg.arm.timestep,
            "workspace_origin": list(cfg.workspace.goal),
            "workspace_scale": cfg.workspace.scale,
            "workspace_map": cfg.workspace.as_dict(),
            "goal_xy": list(cfg.workspace.goal),
            "q_goal": self.plant.q_goal.tolist(),
            "variant": cfg.arm.variant,
            "expert_gains": cfg.expert.as_dict(),
            "joint_names": list(JOINT_NAMES),
            "torque_limits": list(cfg.arm.torque_limits),
            "package_version": __version__,
            "seed": plan.seeds[tag],
            "run_seed": cfg.seed,
            "noise_std": std.tolist(),
            "start_q": plan.starts[tag].tolist(),
            "lasa_path_time": plan.path_time,
            "reference": {
                "ramp_time": cfg.reference.ramp_time,
                "settle_time": cfg.reference.settle_time,
                "method": "CubicSpline path, quintic-smootherstep time warp",
            },
            "augmentation": cfg.augment.as_dict(),
            "arm": cfg.arm.as_dict(),
            "singularity_margin": cfg.limits.singularity_margin,
            "stats": {
                "rms_error_m": episode.rms_error,
                "final_error_m": episode.final_error,
                "peak_torque_ratio": episode.peak_ratio.tolist(),
                "saturated_steps": episode.saturated_steps,
                "clipped_steps": episode.clipped_steps,
            },
        }

    def record(self, shape: str, k: int, out: Path, stop: Callable[[], bool] | None = None) -> list[EpisodeStats]:
        """Plan, simulate and write every episode of demo ``k`` of ``shape``; one stats row each.
        ``stop``: checked before each file; once it returns True nothing more is written."""
        plan = plan_demo(self.cfg, shape, k)
        rows = []
        for tag, (ep, std) in self.simulate(plan).items():
            if stop is not None and stop():
                break
            path = episode_file(out, shape, k, tag)
            record = DemoRecord(
                self.metadata(plan, tag, ep, std),
                ep.t,
                ep.q,
                ep.qd,
                ep.tau,
                ep.tau_expert,
                ep.ee,
                ep.ee_ref,
                self.plant.xml,
            )
            write_demo(path, record)
            duration = len(ep.t) * self.cfg.expert.control_period
            rows.append(
                EpisodeStats(
                    shape,
                    k,
                    tag,
                    str(path),
                    len(ep.t),
                    duration,
                    ep.rms_error,
                    float(ep.tracking_error.max()),
                    ep.final_error,
                    ep.peak_ratio.tolist(),
                    ep.saturated_steps,
                    ep.clipped_steps,
                )
            )
        return rows
