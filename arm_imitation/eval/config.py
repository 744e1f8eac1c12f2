"""The evaluation's settings: which scenarios run, their parameters, the score thresholds (no simulator).

Each field is declared once with its default and help (:func:`~arm_imitation.settings.option`);
``rollout-policy``'s options and its ``--config`` file are generated from them. The scenarios
themselves are described in :mod:`arm_imitation.eval.scenarios`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from arm_imitation.errors import ConfigError
from arm_imitation.eval.scoring import Criteria
from arm_imitation.learn.handover import HandoverConfig
from arm_imitation.settings import option

SCENARIOS = ("nominal", "perturbed", "pushes", "mismatch")
_MISMATCH = ((0.8, 0.8), (0.8, 1.2), (1.2, 0.8), (1.2, 1.2))


@dataclass(frozen=True)
class ScenarioConfig:
    """Scenario parameters (SI units); see :mod:`arm_imitation.eval.scenarios`."""

    n_perturbed: int = option(20, "perturbed starts per held-out demo")
    perturb_radius: float = option(0.02, "m, radius of the disc of end-effector start offsets")
    n_pushes: int = option(8, "push rollouts per held-out demo")
    push_force: float = option(5.0, "N, constant force on a link's centre of mass")
    push_steps: int = option(2, "control periods a push lasts")
    push_window: tuple[float, float] = option((0.25, 0.75), "fractions of the demo in which pushes start", cli=False)
    mismatch: tuple[tuple[float, float], ...] = option(_MISMATCH, "(mass, damping) scales of the arms", cli=False)
    extra_time: float = option(2.0, "s simulated past the demo's end")
    seed: int = option(0, "seed of the scenario draws")

    def __post_init__(self) -> None:
        if self.n_perturbed < 0 or self.n_pushes < 0 or self.push_steps < 1:
            raise ConfigError(
                f"need n_perturbed, n_pushes >= 0 and push_steps >= 1, got "
                f"{self.n_perturbed}, {self.n_pushes}, {self.push_steps}"
            )
        if not (self.perturb_radius >= 0 and self.push_force >= 0 and self.extra_time >= 0):
            raise ConfigError("perturb_radius, push_force and extra_time must be >= 0")
        lo, hi = self.push_window
        if not 0 <= lo <= hi <= 1:
            raise ConfigError(f"push_window must satisfy 0 <= lo <= hi <= 1, got {self.push_window}")
        for m, d in self.mismatch:
            if not (m > 0 and d >= 0):
                raise ConfigError(f"mismatch scales need mass > 0, damping >= 0, got {(m, d)}")


@dataclass(frozen=True)
class TubeConfig:
    """The stated tube of the certificate's plant section (:mod:`arm_imitation.eval.plant_certificate`)."""

    tube_samples: int = option(256, "states sampled in the tube around the demos")
    tube_radius: float = option(0.02, "m, end-effector radius of the tube")
    tube_speed: float = option(0.05, "m/s, end-effector speed bound of the tube around the demo's velocity")
    pass_fraction: float = option(0.95, "the plant section passes when V decreases on at least this fraction")
    tube_seed: int = option(0, "seed of the tube's samples")

    def __post_init__(self) -> None:
        if self.tube_samples < 1 or not (self.tube_radius >= 0 and self.tube_speed >= 0):
            raise ConfigError(f"need tube_samples >= 1 and tube_radius, tube_speed >= 0, got {self}")
        if not 0 < self.pass_fraction <= 1:
            raise ConfigError(f"pass_fraction must be in (0, 1], got {self.pass_fraction}")


@dataclass(frozen=True)
class EvalConfig:
    """Which scenarios, their parameters, the score thresholds, MuJoCo threads (0 = all CPUs);
    strict: a failed plant check raises :class:`~arm_imitation.errors.PlantCheckError` (needs the check);
    diagnostics, expert_row, plant_certificate: the evaluation-only additions (they change no score);
    handover: M2 runs are also rolled out under :class:`~arm_imitation.learn.handover.Handover` with
    ``supervisor``'s thresholds, as a row of their own."""

    scenarios: tuple[str, ...] = option(SCENARIOS, f"scenarios to run, of {list(SCENARIOS)}", cli=False)
    scenario: ScenarioConfig = field(default_factory=ScenarioConfig, metadata={"cli": False})
    criteria: Criteria = field(default_factory=Criteria, metadata={"cli": False})
    certificate: TubeConfig = field(default_factory=TubeConfig, metadata={"cli": False})
    threads: int = option(0, "MuJoCo batch threads (0: all CPUs)")
    plant_check: bool = option(True, "linearise the real closed loop at the goal (plant ρ)")
    strict: bool = option(False, "a failed plant check is an error: exit 1, after the metrics are written")
    diagnostics: bool = option(
        True, "per rollout: the model's own closed-loop NSE beside the plant's (M2) and a failure class"
    )
    expert_row: bool = option(True, "run the recording's expert through the same scenarios (the expert row)")
    plant_certificate: bool = option(
        True, "M2: the certificate's plant section (V decrease over one real control period in a tube)"
    )
    handover: bool = option(True, "M2: also roll out each run under the handover supervisor, as <label>+handover")
    supervisor: HandoverConfig = field(default_factory=HandoverConfig, metadata={"cli": False})

    def __post_init__(self) -> None:
        bad = [s for s in self.scenarios if s not in SCENARIOS]
        if bad or not self.scenarios:
            raise ConfigError(f"unknown scenarios {bad or []}; valid: {list(SCENARIOS)}")
        if self.strict and not self.plant_check:
            raise ConfigError("strict evaluation needs the plant check (plant_check=True)")
