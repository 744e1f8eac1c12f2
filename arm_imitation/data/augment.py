"""Excitation episodes recorded beside every clean demonstration (pure numpy, seeded).

Why: with clean expert data the torque is almost a function of the state, so a learned model's
input matrix is unidentifiable (docs/method.md). For each LASA demo k we therefore also record

* ``noise<j>``   the clean reference tracked while executing expert + zero-mean Gaussian torque
                 noise, i.i.d. per control step (held over the step), std = ``noise_scale`` x the
                 clean episode's per-joint torque std (the noise continues through the settle
                 phase, exciting the dynamics around the goal too);
* ``perturb<j>`` the clean reference tracked from a start offset from the path's first point by a
                 random vector of length in [0.5, 1] x ``perturb_radius`` (m), at rest;
* ``goal<j>``    regulation to the goal for ``goal_duration`` s from a start offset from the goal by
                 [0.5, 1] x ``goal_radius`` (m), at rest.

Every episode draws from its own generator seeded by (seed, shape, demo, kind, j), so results do
not depend on worker scheduling and one episode can be regenerated alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from arm_imitation.errors import ConfigError

KINDS = ("clean", "noise", "perturb", "goal")
AUGMENT_KINDS = KINDS[1:]


@dataclass(frozen=True)
class AugmentConfig:
    """Counts per demo of each augmentation kind and their magnitudes (SI units)."""

    n_noise: int = 2
    n_perturb: int = 2
    n_goal: int = 2
    noise_scale: float = 1.0  # x clean per-joint torque std
    perturb_radius: float = 0.02  # m
    goal_radius: float = 0.015  # m
    goal_duration: float = 2.0  # s

    def __post_init__(self) -> None:
        for name in ("n_noise", "n_perturb", "n_goal"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
                raise ConfigError(f"{name} must be an integer >= 0, got {value!r}")
        for name in ("noise_scale", "perturb_radius", "goal_radius", "goal_duration"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"{name} must be finite and > 0, got {value!r}")

    @classmethod
    def only(cls, kinds: tuple[str, ...], **kwargs) -> AugmentConfig:
        """Config with the counts of kinds not in ``kinds`` set to 0 (``()`` = clean demos only)."""
        unknown = [k for k in kinds if k not in AUGMENT_KINDS]
        if unknown:
            raise ConfigError(f"unknown augmentation kind(s) {unknown}; valid: {list(AUGMENT_KINDS)} or none")
        cfg = cls(**kwargs)
        zeroed = {f"n_{k}": 0 for k in AUGMENT_KINDS if k not in kinds}
        return cls(**{**cfg.__dict__, **zeroed})

    def tags(self) -> list[str]:
        """Episode tags in recording order, e.g. ['clean', 'noise0', 'noise1', 'perturb0', ...]."""
        counts = {"noise": self.n_noise, "perturb": self.n_perturb, "goal": self.n_goal}
        return ["clean"] + [f"{kind}{j}" for kind in AUGMENT_KINDS for j in range(counts[kind])]

    def as_dict(self) -> dict:
        """JSON-serialisable description (for file metadata)."""
        return dict(self.__dict__)


def split_tag(tag: str) -> tuple[str, int]:
    """'perturb1' -> ('perturb', 1); 'clean' -> ('clean', 0)."""
    if tag == "clean":
        return "clean", 0
    for kind in AUGMENT_KINDS:
        if tag.startswith(kind) and tag[len(kind) :].isdigit():
            return kind, int(tag[len(kind) :])
    raise ConfigError(f"bad episode tag {tag!r}; expected 'clean' or <kind><j> with kind in {list(AUGMENT_KINDS)}")


def episode_seed(seed: int, shape_index: int, demo_index: int, tag: str) -> int:
    """Deterministic 32-bit seed of one episode, from the run seed and the episode's identity."""
    kind, j = split_tag(tag)
    key = [int(seed), int(shape_index), int(demo_index), KINDS.index(kind), j]
    return int(np.random.SeedSequence(key).generate_state(1, dtype=np.uint32)[0])


def disc_offset(rng: np.random.Generator, radius: float) -> np.ndarray:
    """Random offset (2,) m: uniform direction, length uniform in [0.5, 1] x ``radius``."""
    angle = rng.uniform(0.0, 2.0 * np.pi)
    length = radius * rng.uniform(0.5, 1.0)
    return length * np.array([np.cos(angle), np.sin(angle)])


def start_offset(cfg: AugmentConfig, tag: str, seed: int) -> np.ndarray:
    """Start offset (2,) m of episode ``tag`` (zero for clean and noise episodes)."""
    kind, _ = split_tag(tag)
    if kind not in ("perturb", "goal"):
        return np.zeros(2)
    radius = cfg.perturb_radius if kind == "perturb" else cfg.goal_radius
    return disc_offset(np.random.default_rng(seed), radius)


def torque_noise(seed: int, n_steps: int, std: np.ndarray) -> np.ndarray:
    """Zero-mean Gaussian torque noise (n_steps, 2) N m with per-joint ``std`` (2,) N m.

    Drawn from a generator separate from :func:`start_offset`'s (seed + 1 stream) so the two never
    share random numbers.
    """
    std = np.asarray(std, dtype=float)
    if std.shape != (2,) or np.any(std < 0) or not np.all(np.isfinite(std)):
        raise ConfigError(f"noise std must be two finite numbers >= 0 N m, got {std!r}")
    rng = np.random.default_rng([seed, 1])
    return rng.standard_normal((int(n_steps), 2)) * std
