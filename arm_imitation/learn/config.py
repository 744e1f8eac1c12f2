"""Training settings (validated) and the JSON run config stored in config.json.

The run config holds everything needed to rebuild the model (method, model dataclass fields,
u_eq) and to refuse a mismatched load or resume (state space, plant, normalisation, data
fingerprint, hyper-parameters).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path

from arm_imitation import __version__
from arm_imitation.errors import ConfigError
from arm_imitation.learn.dataset import STATE_SPACES, DemoData
from arm_imitation.learn.loop import LoopConfig

ALPHAS = ("coupling", "linear")
DECODERS = ("learned", "projection")
S_MODES = ("normalized", "free")


@dataclass(frozen=True)
class TrainSettings:
    """One training run. c = (c1, c2, c3, c4): weights of J_SE', J_SL, α J_RE', torque imitation."""

    demo_dir: Path
    method: str = "m2"
    alpha: str = "coupling"
    linear_offset: bool = True
    s_mode: str = "normalized"
    s_max: float | None = 2.0
    state: str = "joint"
    decoder: str = "learned"
    c: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    n_z: int = 20
    init: str = "ls"
    holdout: tuple[int, ...] | None = None
    max_iters: int = 1500
    lr: float = 1e-2
    patience: int = 200
    min_delta: float = 1e-3
    warmup: int = 100
    seed: int = 0
    threads: int = 1
    out: Path | None = None
    progress: bool = True
    stop_after: int | None = None

    def __post_init__(self) -> None:
        for name, value, valid in (
            ("method", self.method, ("m2", "bc")),
            ("alpha", self.alpha, ALPHAS),
            ("state", self.state, STATE_SPACES),
            ("decoder", self.decoder, DECODERS),
            ("s_mode", self.s_mode, S_MODES),
            ("init", self.init, ("ls", "random")),
        ):
            if value not in valid:
                raise ConfigError(f"unknown {name} {value!r}; valid: {list(valid)}")
        if len(self.c) != 4 or min(self.c) < 0:
            raise ConfigError(f"loss weights c1..c4 must be 4 numbers >= 0, got {self.c}")
        if self.s_max is not None and not self.s_max > 0:
            raise ConfigError(f"s_max must be > 0 (or None for an unbounded s), got {self.s_max}")
        if self.n_z < 4 or self.threads < 1:
            raise ConfigError(f"need n_z >= 4 (the state dimension) and threads >= 1, got {self.n_z}, {self.threads}")
        self.loop_config()  # validates lr, max_iters, patience, min_delta

    def loop_config(self) -> LoopConfig:
        return LoopConfig(
            lr=self.lr,
            max_iters=self.max_iters,
            patience=self.patience,
            min_delta=self.min_delta,
            warmup=self.warmup,
            stop_after=self.stop_after,
            progress=self.progress,
        )

    def default_name(self, shape: str) -> str:
        tag = self.method if self.method == "bc" else f"{self.method}_{self.alpha}"
        return f"{shape}_{tag}_s{self.seed}"


def model_fields(s: TrainSettings) -> dict:
    """Fields of the model's config dataclass (BCConfig or M2Config), JSON-serialisable."""
    if s.method == "bc":
        return {"n_x": 4, "n_u": 2, "hidden": [20, 20], "activation": "tanh", "n_models": 1, "seed": s.seed}
    c1, c2, c3, c4 = s.c
    alpha = {
        "kind": s.alpha,
        "hidden": [20, 20],
        "activation": "tanh",
        "s_max": s.s_max,
        "s_mode": s.s_mode,
        "anchored": True,
        "use_u_eq": bool(s.linear_offset),
    }
    return {
        "n_models": 1,
        "n_x": 4,
        "n_u": 2,
        "n_z": s.n_z,
        "hidden": [50, 50],
        "activation": "relu",
        "eps": 1e-8,
        "alpha_rec": 1e3,
        "decoder": s.decoder,
        "anchor_decoder": True,
        "init_range": [0.0, 1.0],
        "seed": s.seed,
        "gain": "S",
        "alpha": alpha,
        "c1": c1,
        "c2": c2,
        "c3": c3,
        "c4": c4,
        "reduction": "mean",
    }


def make_run_config(s: TrainSettings, data: DemoData) -> dict:
    """The JSON config of a run (config.json minus the checkpoint module's own fields)."""
    return {
        "method": s.method,
        "alpha": s.alpha if s.method == "m2" else None,
        "linear_offset": bool(s.linear_offset) if s.method == "m2" and s.alpha == "linear" else None,
        "state_space": s.state,
        "decoder": s.decoder if s.method == "m2" else None,
        "dims": {"n_x": 4, "n_u": 2, "n_z": s.n_z if s.method == "m2" else None},
        "model": model_fields(s),
        "hyper": {
            "lr": s.lr,
            "max_iters": s.max_iters,
            "patience": s.patience,
            "min_delta": s.min_delta,
            "warmup": s.warmup,
            "seed": s.seed,
            "threads": s.threads,
            "optimizer": "adam",
            "batch": "full",
            "init": s.init,
        },
        "normalization": data.norm.to_dict(),
        "u_eq": data.u_eq.tolist(),
        "u_eq_n": (data.u_eq / data.norm.u_scale).tolist(),
        "plant": data.plant.to_dict(),
        "data": {
            "demo_dir": str(Path(s.demo_dir).resolve()),
            "fingerprint": data.fingerprint,
            "files": data.files,
            "train_demos": list(data.train_demos),
            "holdout": list(data.holdout),
            "n_train_samples": int(sum(len(e["x"]) for e in data.train_episodes)),
            "n_train_episodes": len(data.train_episodes),
        },
        "package_version": __version__,
    }


def resume_key(config: dict) -> dict:
    """The part of a run config that must match to resume (all but the iteration budget and data path)."""
    key = copy.deepcopy(config)
    key["hyper"].pop("max_iters", None)
    key["data"].pop("demo_dir", None)  # the fingerprint identifies the data wherever it lives
    return key
