"""The evaluation's settings: which scenarios run, their parameters, the score thresholds (no simulator).

Each field is declared once with its default and help (:func:`~arm_imitation.settings.option`);
``rollout-policy``'s options and its ``--config`` file are generated from them. The scenarios
themselves are described in :mod:`arm_imitation.eval.scenarios`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from arm_imitation.errors import ConfigError
from arm_imitation.eval.scoring import Criteria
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
class EvalConfig:
    """Which scenarios, their parameters, the score thresholds, MuJoCo threads (0 = all CPUs);
    strict: a failed plant check raises :class:`~arm_imitation.errors.PlantCheckError` (needs the check)."""

    scenarios: tuple[str, ...] = option(SCENARIOS, f"scenarios to run, of {list(SCENARIOS)}", cli=False)
    scenario: ScenarioConfig = field(default_factory=ScenarioConfig, metadata={"cli": False})
    criteria: Criteria = field(default_factory=Criteria, metadata={"cli": False})
    threads: int = option(0, "MuJoCo batch threads (0: all CPUs)")
    plant_check: bool = option(True, "linearise the real closed loop at the goal (plant ρ)")
    strict: bool = option(False, "a failed plant check is an error: exit 1, after the metrics are written")

    def __post_init__(self) -> None:
        bad = [s for s in self.scenarios if s not in SCENARIOS]
        if bad or not self.scenarios:
            raise ConfigError(f"unknown scenarios {bad or []}; valid: {list(SCENARIOS)}")
        if self.strict and not self.plant_check:
            raise ConfigError("strict evaluation needs the plant check (plant_check=True)")
