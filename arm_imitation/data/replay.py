"""The recording's computed-torque expert and references, rebuilt from one demo file.

A demo file's metadata holds everything that defined its recording (arm, expert gains, workspace
map, reference timing, augmentation, singularity margin, run seed) and the file carries the exact
MJCF: :func:`record_config` rebuilds the :class:`~arm_imitation.data.settings.RecordConfig`,
:func:`recorded_expert` re-plans the demo (the same time-indexed joint references as the recording)
and compiles the expert on the file's own plant. Its labels of the recorded states equal the
recorded labels bit for bit (tested).
"""

from __future__ import annotations

from dataclasses import dataclass

from arm_imitation.data.augment import AugmentConfig
from arm_imitation.data.recorder import plan_demo
from arm_imitation.data.settings import RecordConfig
from arm_imitation.errors import McapReadError
from arm_imitation.sim.arm import ArmConfig
from arm_imitation.sim.expert import ComputedTorqueExpert, ExpertConfig
from arm_imitation.sim.plant import Plant
from arm_imitation.task.reference import JointReference, ReferenceConfig
from arm_imitation.task.workspace import ReachabilityLimits, WorkspaceMap


def record_config(meta: dict) -> RecordConfig:
    """The RecordConfig a demo file was recorded with (McapReadError naming a missing key)."""
    try:
        a, g, w, r = meta["arm"], meta["expert_gains"], meta["workspace_map"], meta["reference"]
        arm = ArmConfig(
            variant=a["variant"],
            link_lengths=tuple(a["link_lengths"]),
            link_radii=tuple(a["link_radii"]),
            link_masses=tuple(a["link_masses"]),
            joint_damping=tuple(a["joint_damping"]),
            torque_limits=tuple(a["torque_limits"]),
            joint_ranges=tuple(tuple(x) for x in a["joint_ranges"]),
            timestep=float(a["timestep"]),
        )
        expert = ExpertConfig(float(g["kp"]), float(g["kd"]), float(meta["control_period"]), str(g["on_saturation"]))
        return RecordConfig(
            arm=arm,
            expert=expert,
            workspace=WorkspaceMap(tuple(w["goal_m"]), float(w["scale_m_per_mm"])),
            limits=ReachabilityLimits(float(meta["singularity_margin"])),
            reference=ReferenceConfig(float(r["ramp_time"]), float(r["settle_time"])),
            augment=AugmentConfig(**meta["augmentation"]),
            seed=int(meta["run_seed"]),
        )
    except KeyError as exc:
        raise McapReadError(f"demo metadata lacks {exc.args[0]!r}: the recording cannot be replayed") from None


@dataclass
class RecordedExpert:
    """The expert of one recording: ``expert`` on the file's plant, demo ``demo_index``'s path
    reference ``path_ref`` (tracked by its clean, noise and perturbed-start episodes) and the
    goal-regulation episodes' hold reference ``goal_ref``."""

    expert: ComputedTorqueExpert
    path_ref: JointReference
    goal_ref: JointReference
    demo_index: int


def recorded_expert(meta: dict, mjcf_xml: str) -> RecordedExpert:
    """Rebuild the expert and the references of the demo in ``meta`` from the file's metadata and MJCF."""
    cfg = record_config(meta)
    plan = plan_demo(cfg, str(meta["shape"]), int(meta["demo_index"]))
    expert = ComputedTorqueExpert(Plant.from_demo(mjcf_xml, meta), cfg.expert)
    return RecordedExpert(expert, plan.path_ref, plan.goal_ref, int(meta["demo_index"]))
