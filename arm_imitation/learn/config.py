"""Training settings (validated, documented once) and the JSON run config stored in config.json.

The run config holds everything needed to rebuild the model (method, model dataclass fields,
u_eq) and to refuse a mismatched load or resume (state space, plant, normalisation, data
fingerprint, hyper-parameters).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from arm_imitation import __version__
from arm_imitation.errors import ConfigError
from arm_imitation.learn.policies import METHODS
from arm_imitation.settings import check_choices, finite_numbers, option
from arm_imitation.task.lasa import SHAPES
from arm_imitation.task.state import STATE_SPACES

ALPHAS = ("coupling", "linear")
DECODERS = ("learned", "projection")
S_MODES = ("normalized", "free")
INITS = ("ls", "random")

if TYPE_CHECKING:
    from arm_imitation.learn.dataset import DemoData


@dataclass(frozen=True)
class TrainSettings:
    """One training run (every field is also a ``train-policy`` option)."""

    demo_dir: Path = option(help="folder of one shape's demo_*.mcap files", cli=False)
    method: str = option("m2", "policy kind: stabilizable Koopman model or behavioural cloning", choices=METHODS)
    alpha: str = option("coupling", "M2 pre-feedback α: affine coupling layer or linear", choices=ALPHAS)
    linear_offset: bool = option(True, "linear α: u = u_eq + v (else u = v)")
    s_mode: str = option("normalized", "coupling α: s(0) = 0 (removes the scale gauge) or free s", choices=S_MODES)
    s_max: float | None = option(2.0, "coupling α: bound |s| <= S_MAX by a scaled tanh ('none': unbounded)")
    state: str = option("joint", "learner state: [q − q_goal, q̇] or [y − y_goal, ẏ]", choices=STATE_SPACES)
    decoder: str = option("learned", "M2 decoder φ_L: an MLP or the exact projection [I 0]", choices=DECODERS)
    c1: float = option(1.0, "weight of J_SE' (one-step prediction under the executed torque)")
    c2: float = option(1.0, "weight of J_SL (closed-loop step and imitation in v)")
    c3: float = option(1.0, "weight of α_rec · J_RE' (reconstruction)")
    c4: float = option(1.0, "weight of the torque-space imitation |ũ − α(x̃, Kφ(x̃))|²")
    n_z: int = option(20, "lifted dimension N")
    init: str = option("ls", "M2 start: least-squares (A, B, K) for the initial φ, or the random draw", choices=INITS)
    holdout: tuple[int, ...] | None = option(
        None, "demo index kept out of training (repeatable; default: the highest index)", metavar="K"
    )
    max_iters: int = option(1500, "full-batch Adam iterations", flag=("--max-iters", "--epochs"))
    lr: float = option(1e-2, "Adam step size (after the warm-up)")
    patience: int = option(200, "early stop after this many non-improving iterations (0: never)")
    min_delta: float = option(1e-3, "relative improvement of the best loss that resets the patience")
    warmup: int = option(100, "iterations of linear lr warm-up")
    seed: int = option(0, "seed of the model's initial parameters")
    threads: int = option(1, "torch threads (bitwise determinism needs the same value)")
    out: Path | None = option(None, "run directory (default runs/<shape>_<method>[_<alpha>]_s<seed>)")
    progress: bool = option(True, "show a progress bar")
    plots: bool = option(True, "draw the loss curves into loss.png")
    stop_after: int | None = option(None, "test hook: behave as interrupted after this many iterations", cli=False)

    def __post_init__(self) -> None:
        check_choices(self)
        c = (self.c1, self.c2, self.c3, self.c4)
        if min(c) < 0:
            raise ConfigError(f"loss weights c1..c4 must be >= 0, got {c}")
        if self.s_max is not None and not self.s_max > 0:
            raise ConfigError(f"s_max must be > 0 (or None for an unbounded s), got {self.s_max}")
        if self.n_z < 4 or self.threads < 1:
            raise ConfigError(f"need n_z >= 4 (the state dimension) and threads >= 1, got {self.n_z}, {self.threads}")
        self.loop_config()  # validates lr, max_iters, patience, min_delta

    def loop_config(self):
        """The optimisation loop's settings."""
        from arm_imitation.koopman.fit import LoopConfig

        names = ("lr", "max_iters", "patience", "min_delta", "warmup", "stop_after", "progress")
        return LoopConfig(**{n: getattr(self, n) for n in names})

    def default_name(self, shape: str) -> str:
        tag = self.method if self.method == "bc" else f"{self.method}_{self.alpha}"
        return f"{shape}_{tag}_s{self.seed}"


def model_fields(s: TrainSettings) -> dict:
    """Fields of the model's config dataclass, JSON-serialisable (from the policy registry)."""
    from arm_imitation.learn import policies

    return policies.kind(s.method).model_fields(s)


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
        "plant": data.plant_facts,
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


def _matrix(v, rows: int, cols: int) -> bool:
    return isinstance(v, list) and len(v) == rows and all(finite_numbers(r, cols) for r in v)


def _files(v) -> bool:
    return isinstance(v, list) and all(
        isinstance(f, dict) and isinstance(f.get("name"), str) and isinstance(f.get("sha256"), str) for f in v
    )


_RUN_CONFIG_RULES = (
    ("method", "one of " + str(list(METHODS)), lambda v: v in METHODS),
    ("state_space", "one of " + str(list(STATE_SPACES)), lambda v: v in STATE_SPACES),
    ("alpha", f"null or one of {list(ALPHAS)}", lambda v: v is None or v in ALPHAS),
    ("linear_offset", "null, true or false", lambda v: v is None or isinstance(v, bool)),
    ("model", "an object", lambda v: isinstance(v, dict)),
    ("normalization.x_scale", "4 finite numbers > 0", lambda v: finite_numbers(v, 4, positive=True)),
    ("normalization.u_scale", "2 finite numbers > 0", lambda v: finite_numbers(v, 2, positive=True)),
    ("u_eq", "2 finite numbers", lambda v: finite_numbers(v, 2)),
    ("u_eq_n", "2 finite numbers", lambda v: finite_numbers(v, 2)),
    ("plant.shape", "a LASA shape name", lambda v: v in SHAPES),
    ("plant.variant", "a string", lambda v: isinstance(v, str)),
    (
        "plant.joint_names",
        "2 strings",
        lambda v: isinstance(v, list) and len(v) == 2 and all(isinstance(x, str) for x in v),
    ),
    ("plant.q_goal", "2 finite numbers", lambda v: finite_numbers(v, 2)),
    ("plant.goal_xy", "2 finite numbers", lambda v: finite_numbers(v, 2)),
    ("plant.task_map", "a 5 x 2 matrix of finite numbers", lambda v: _matrix(v, 5, 2)),
    ("plant.torque_limits", "2 finite numbers > 0", lambda v: finite_numbers(v, 2, positive=True)),
    ("plant.control_period", "a number > 0", lambda v: finite_numbers([v], 1, positive=True)),
    ("hyper.seed", "an integer", lambda v: isinstance(v, int) and not isinstance(v, bool)),
    (
        "data.holdout",
        "a list of demo indices >= 0",
        lambda v: (
            isinstance(v, list) and all(isinstance(k, int) and not isinstance(k, bool) and 0 <= k < 10**6 for k in v)
        ),
    ),
    ("data.files", "a list of {name, sha256}", _files),
    ("data.demo_dir", "null or a path string", lambda v: v is None or (isinstance(v, str) and "\0" not in v)),
)


def run_config_problems(config: dict) -> list[str]:
    """Every field of a run config (config.json) that is missing or not what loading and evaluation
    read (types, lengths, finiteness, scales > 0, a LASA shape); [] when all are sound."""
    out = []
    for path, want, ok in _RUN_CONFIG_RULES:
        node, present = config, True
        for key in path.split("."):
            if not isinstance(node, dict) or key not in node:
                present = False
                break
            node = node[key]
        if not present:
            out.append(f"{path}: missing (expected {want})")
        elif not ok(node):
            shown = repr(node)
            out.append(f"{path}: {shown[:60] + '...' if len(shown) > 60 else shown} (expected {want})")
    return out
