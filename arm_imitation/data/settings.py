"""What a recording is configured by: :class:`RecordConfig` (nested, one part per concern) and
:class:`RecordSettings`, the same as flat documented options (``record-demos``' command line and its
``--config`` files) whose defaults are read from the parts' own defaults.

Importing this module needs neither MuJoCo nor scipy (the command line's help stays fast).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from arm_imitation.data.augment import AUGMENT_KINDS, AugmentConfig
from arm_imitation.errors import ConfigError
from arm_imitation.settings import check_choices, option
from arm_imitation.sim.arm import VARIANTS, ArmConfig
from arm_imitation.sim.expert import ExpertConfig
from arm_imitation.task.reference import ReferenceConfig
from arm_imitation.task.workspace import ReachabilityLimits, WorkspaceMap


@dataclass(frozen=True)
class RecordConfig:
    """Everything that defines a recording (each part validates itself); ``seed`` is the run seed."""

    arm: ArmConfig = field(default_factory=ArmConfig)
    expert: ExpertConfig = field(default_factory=ExpertConfig)
    workspace: WorkspaceMap = field(default_factory=WorkspaceMap)
    limits: ReachabilityLimits = field(default_factory=ReachabilityLimits)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    seed: int = 0


_D = RecordConfig()
_ARM, _EXP, _MAP, _LIM, _REF, _AUG = _D.arm, _D.expert, _D.workspace, _D.limits, _D.reference, _D.augment


def augment_kinds(text: str) -> tuple[str, ...]:
    """'all' | 'none' | a comma list of excitation kinds -> the kinds (ConfigError for an unknown one)."""
    kinds = AUGMENT_KINDS if text == "all" else () if text == "none" else tuple(k.strip() for k in text.split(","))
    bad = [k for k in kinds if k not in AUGMENT_KINDS]
    if bad:
        raise ConfigError(f"unknown excitation kind(s) {bad}; valid: 'all', 'none' or a comma list of {AUGMENT_KINDS}")
    return kinds


@dataclass(frozen=True)
class RecordSettings:
    """The options of a recording (SI units); :meth:`record_config` builds the RecordConfig."""

    variant: str = option(
        _ARM.variant, "vertical: gravity in the arm plane; table: perpendicular to it", choices=VARIANTS
    )
    control_period: float = option(_EXP.control_period, "s, zero-order-hold period")
    timestep: float = option(_ARM.timestep, "s, physics step (divides the period)")
    scale: float = option(_MAP.scale, "workspace m per LASA mm")
    goal: tuple[float, float] = option(
        _MAP.goal, "end-effector goal, m (the image of the LASA origin)", metavar=("X", "Y")
    )
    singularity_margin: float = option(_LIM.singularity_margin, "rad kept from the elbow singularities")
    kp: float = option(_EXP.kp, "1/s^2, the expert's position gain (acceleration units)")
    kd: float = option(_EXP.kd, "1/s, the expert's velocity gain")
    ramp_time: float = option(_REF.ramp_time, "s, smooth start/stop of the reference")
    settle_time: float = option(_REF.settle_time, "s recorded at rest at the goal")
    strict_saturation: bool = option(_EXP.on_saturation == "raise", "fail instead of clipping the expert's torque")
    augment: str = option(
        "all", f"excitation episodes: 'all', 'none', or a comma list of {','.join(AUGMENT_KINDS)}", metavar="KINDS"
    )
    n_noise: int = option(_AUG.n_noise, "torque-noise episodes per demo")
    n_perturb: int = option(_AUG.n_perturb, "perturbed-start episodes per demo")
    n_goal: int = option(_AUG.n_goal, "goal-regulation episodes per demo")
    noise_scale: float = option(_AUG.noise_scale, "torque-noise std / the clean episode's torque std")
    perturb_radius: float = option(_AUG.perturb_radius, "m, start offset radius of perturbed starts")
    goal_radius: float = option(_AUG.goal_radius, "m, start offset radius of goal regulation")
    goal_duration: float = option(_AUG.goal_duration, "s per goal-regulation episode")
    seed: int = option(_D.seed, "run seed (each episode derives its own)")

    def __post_init__(self) -> None:
        check_choices(self)
        augment_kinds(self.augment)

    def record_config(self) -> RecordConfig:
        """The validated RecordConfig of these options (ConfigError naming a bad value)."""
        counts = {f"n_{k}": getattr(self, f"n_{k}") for k in AUGMENT_KINDS}
        augment = AugmentConfig.only(
            augment_kinds(self.augment),
            **counts,
            noise_scale=self.noise_scale,
            perturb_radius=self.perturb_radius,
            goal_radius=self.goal_radius,
            goal_duration=self.goal_duration,
        )
        on_saturation = "raise" if self.strict_saturation else "clip"
        cfg = RecordConfig(
            arm=ArmConfig(variant=self.variant, timestep=self.timestep),
            expert=ExpertConfig(
                kp=self.kp, kd=self.kd, control_period=self.control_period, on_saturation=on_saturation
            ),
            workspace=WorkspaceMap(goal=tuple(self.goal), scale=self.scale),
            limits=ReachabilityLimits(singularity_margin=self.singularity_margin),
            reference=ReferenceConfig(ramp_time=self.ramp_time, settle_time=self.settle_time),
            augment=augment,
            seed=self.seed,
        )
        cfg.expert.substeps(cfg.arm.timestep)
        return cfg
