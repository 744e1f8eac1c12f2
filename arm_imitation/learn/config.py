"""Training settings: every ``train-policy`` option, validated and documented once (the JSON run
config built from them lives in :mod:`arm_imitation.learn.run_config`)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

from arm_imitation.errors import ConfigError
from arm_imitation.learn.policies import METHODS, PAPER_RECIPE
from arm_imitation.settings import check_choices, option
from arm_imitation.task.state import STATE_SPACES

ALPHAS = ("coupling", "linear")
DECODERS = ("learned", "projection")
S_MODES = ("normalized", "free")
INITS = ("ls", "random")
STEP_MODES = ("one_step", "multi_step", "both")  # = koopman.multistep.STEP_MODES (not imported: no torch here)
CL_MASKS = ("all", "label")
LEAD_LABELS = ("drop", "depart")  # = learn.batches.LEAD_LABELS
AGG_USES = ("both", "ident", "imit")
AGG_LABELS = ("time", "phase")
LR_SCHEDULES = ("constant", "cosine")
GAIN_WHERE = ("all", "rest")
ALPHA_DYNAMICS = ("none", "computed_torque")
LYAPUNOV_QS = ("identity", "plant")
LYAPUNOV_SOLVERS = ("adam", "lp")

LOSS_WEIGHTS = ("c1", "c2", "c3", "c4", "c_cl_ms", "c_id_ms", "c_gain", "c_plant", "c_plant_sim", "c_plant_lyap")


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
    max_iters: int | None = option(
        None,
        "full-batch Adam iterations of the first fit ('none': 400 for m2, 600 for bc)",
        flag=("--max-iters", "--epochs"),
    )
    lr: float = option(1e-2, "Adam step size (after the warm-up)")
    patience: int = option(200, "early stop after this many non-improving iterations (0: never)")
    min_delta: float = option(1e-3, "relative improvement of the best loss that resets the patience")
    warmup: int = option(100, "iterations of linear lr warm-up")
    seed: int = option(0, "seed of the model's initial parameters")
    threads: int = option(1, "torch and BLAS threads (bitwise determinism needs the same value)")
    out: Path | None = option(None, "run directory (default runs/<shape>_<method>[_<alpha>]_s<seed>)")
    progress: bool = option(True, "show a progress bar")
    plots: bool = option(True, "draw the loss curves into loss.png")
    stop_after: int | None = option(None, "test hook: behave as interrupted after this many iterations", cli=False)
    # Closed-loop imitation options (learn/rounds.py). The defaults are the recipe chosen on validation
    # shapes (docs/method.md); policies.PAPER_RECIPE holds the paper's values.
    loss_closed_loop: str = option(
        "multi_step",
        "M2 closed-loop term: the paper's one-step |z̃⁺ − A_CL z̃|², multi-step A_CL simulation windows "
        "(|z̃_{s+t} − A_CLᵗ z̃_s|², as M1), or both",
        choices=STEP_MODES,
    )
    loss_identification: str = option(
        "one_step",
        "M2 (A, B) identification: the paper's one-step J_SE', multi-step windows under the executed torques, or both",
        choices=STEP_MODES,
    )
    c_cl_ms: float = option(2.0, "weight of the multi-step closed-loop term (times c2)")
    c_id_ms: float = option(1.0, "weight of the multi-step identification term (times c1)")
    cl_window_starts: int = option(2, "multi-step closed-loop windows per episode (starts 0, step, 2·step, ...)")
    cl_window_step: int = option(5, "samples between the starts of two closed-loop windows")
    id_horizon: int = option(10, "transitions per multi-step identification window")
    id_stride: int = option(2, "samples between two identification windows")
    cl_mask: str = option(
        "label",
        "closed-loop terms on every episode (the paper), or only on episodes whose applied torque is "
        "the expert's label ('label': not the torque-noise, on-policy or rest episodes)",
        choices=CL_MASKS,
    )
    lead_tol: float = option(
        0.0,
        "leave each recorded episode's first samples, before its normalised state moves by more than this "
        "from its start, out of the closed-loop, imitation and plant simulation terms (0: keep them)",
    )
    lead_label: str = option(
        "drop",
        "with LEAD_TOL > 0, the imitation terms leave the lead out, or keep it labelled with the torque "
        "of the episode's first moving sample ('depart')",
        choices=LEAD_LABELS,
    )
    alpha_bound: bool = option(
        False, "M2: bounded α, u = u_max tanh(w / u_max): the policy's torque inside the actuator limits"
    )
    alpha_dynamics: str = option(
        "computed_torque",
        "M2: α's output read as a joint acceleration a and sent through the arm's inverse dynamics, "
        "u = M(q) a + c(q, q̇) (closed form from the demo's MJCF; joint-space state), or α's output is the torque",
        choices=ALPHA_DYNAMICS,
    )
    rho_bound: float = option(
        0.97, "M2: A_CL = γ·(Schur matrix), so ρ(A_CL) < γ per control period by construction (1: the paper's)"
    )
    rest_per_demo: int = option(0, "zero-torque episodes from rest states on each training demo (M2; 0: none)")
    rest_duration: float = option(0.5, "s, length of a zero-torque rest episode")
    push_episodes: int = option(
        2,
        "expert push recoveries per training demo: the expert's own return from a push of the evaluation's "
        "size (seeds disjoint from it), from the push's end on, as labelled episodes (0: none)",
    )
    push_window: float | None = option(
        2.0, "s of each expert push recovery kept from the push's end ('none': to 1 s past the demo)"
    )
    rounds: int = option(
        2,
        "on-policy aggregation rounds (DAgger) after the first fit (0: none; BC runs them only when the "
        "on-policy episodes feed its imitation, --agg-use both or imit)",
    )
    round_iters: int | None = option(None, "Adam iterations of each aggregation round ('none': 60 for m2, 240 for bc)")
    agg_perturbed: int = option(2, "aggregation: perturbed starts per training demo and round")
    agg_pushes: int = option(1, "aggregation: pushes per training demo and round (besides the nominal start)")
    agg_use: str = option(
        "ident", "what the on-policy episodes feed: identification and imitation, or one of them", choices=AGG_USES
    )
    agg_label: str = option(
        "time",
        "on-policy label: the expert at the same time index, or at the nearest reference sample ('phase')",
        choices=AGG_LABELS,
    )
    agg_recovery: int = option(0, "control steps of expert recovery episodes from visited states (0: none)")
    agg_recovery_every: int = option(15, "one recovery episode every this many samples of an on-policy rollout")
    lr_schedule: str = option(
        "cosine", "step size per round: constant lr (after the warm-up), or a cosine decay", choices=LR_SCHEDULES
    )
    lr_final_ratio: float = option(0.05, "cosine schedule: the step size at the end of a round, relative to lr")
    round_lr_ratio: float = option(0.05, "cosine schedule: the step size at the start of rounds >= 1, relative to lr")
    c_gain: float = option(0.0, "weight of the feedback-gain term |(J_π − J_expert) P⊥|² (0: none)")
    gain_samples: int = option(512, "recorded samples with feedback-gain labels")
    gain_where: str = option(
        "all", "gain labels on every recorded sample, or only where the reference is at rest", choices=GAIN_WHERE
    )
    c_plant: float = option(
        0.0,
        "M2: weight of the plant closed-loop term |φ(f(x, π(x))) − A_CL φ(x)|², f the arm's closed-form "
        "dynamics over one control period (0: none)",
    )
    plant_samples: int = option(256, "states of the training batch at which the plant closed-loop term is taken")
    c_plant_sim: float | None = option(
        None,
        "weight of the plant simulation term: the arm's closed-form closed loop under the policy, "
        "SIM_HORIZON control periods from recorded states, against the recorded trajectory (0: none; "
        "'none': 1 for m2 in the joint state, else 0)",
    )
    sim_horizon: int | None = option(
        None, "control periods of each plant simulation window ('none': 10 for m2, 5 for bc)"
    )
    sim_stride: int | None = option(
        None, "samples between the starts of two plant simulation windows ('none': 10 for m2, 5 for bc)"
    )
    sim_substeps: int = option(2, "semi-implicit Euler steps per control period in the plant simulation term")
    sim_windows: int = option(
        0, "plant simulation windows per iteration: a fresh seeded draw of at most this many (0: every window)"
    )
    c_plant_lyap: float = option(
        0.0,
        "M2: weight of the plant Lyapunov term, the mean over the plant simulation windows' control periods "
        "of τ·softplus(ΔV / (τ V)), V = φᵀPφ along the arm's closed-form closed loop (0: none)",
    )
    lyap_tau: float = option(0.005, "temperature τ of the plant Lyapunov term (relative change of V per period)")
    plant_jitter: float = option(0.0, "std of the noise moving the plant term's states (normalised units; 0: none)")
    val_demo: int | None = option(
        -1,
        "validation demo for early stopping and best-checkpoint selection, neither trained on nor scored "
        "(-1: the highest demo below the held-out one; 'none': no validation)",
        metavar="K",
    )
    val_pushes: int = option(0, "pushes (5 N x 0.1 s, as evaluated) per validation check, besides 4 perturbed starts")
    val_every: int = option(100, "iterations between two validation checks")
    val_patience: int = option(100, "validation checks without improvement before a round stops")
    lyapunov_q: str = option(
        "plant",
        "M2: the weight Q of the certificate's P − A_CLᵀPA_CL = Q, the identity, or fitted after training so "
        "that V = φᵀPφ falls over one control period of the arm at states in the certificate's tube around "
        "the training demos (the torque is unchanged)",
        choices=LYAPUNOV_QS,
    )
    lyapunov_eps: float = option(1e-4, "fitted Q: the share of the identity in Q (trace 1), so λmin(Q) >= this / N")
    lyapunov_samples: int = option(1024, "fitted Q: tube states (one real control period each) it is fitted on")
    lyapunov_starts: int = option(
        5,
        "fitted Q: also every step of the policy's rollouts on the arm from each training demo's start and "
        "this − 1 perturbed starts (0: none)",
    )
    lyapunov_pushes: int = option(
        0, "fitted Q: also every step of this many pushed rollouts (5 N x 0.1 s) per training demo, outside the pushes"
    )
    lyapunov_solver: str = option(
        "adam",
        "fitted Q: 'adam', a smooth search for V falling over single steps, or 'lp', from it a convex program "
        "for V monotone along each whole rollout (at most a rise of 5e-4 V(z_0)) and falling over the tube's steps",
        choices=LYAPUNOV_SOLVERS,
    )
    candidates: int = option(
        1,
        "models of seeds SEED, SEED+1, ... fitted side by side in the first fit; the validation demo picks "
        "the best checkpoint of any of them, and that model alone runs the aggregation rounds",
    )

    def __post_init__(self) -> None:
        check_choices(self)
        for name, value in method_defaults(self.method, self.state).items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, value)
        c = tuple(getattr(self, name) for name in LOSS_WEIGHTS)
        if not all(math.isfinite(x) and x >= 0 for x in c):
            raise ConfigError(f"loss weights {', '.join(LOSS_WEIGHTS)} must be finite and >= 0, got {c}")
        if self.s_max is not None and not self.s_max > 0:
            raise ConfigError(f"s_max must be > 0 (or None for an unbounded s), got {self.s_max}")
        if self.n_z < 4 or self.threads < 1:
            raise ConfigError(f"need n_z >= 4 (the state dimension) and threads >= 1, got {self.n_z}, {self.threads}")
        self.loop_config()  # validates lr, max_iters, patience, min_delta
        _check_counts(self)

    def extended(self) -> bool:
        """True when any closed-loop imitation option is off the paper's value (:data:`PAPER_RECIPE`;
        training then runs :mod:`arm_imitation.learn.rounds`, else the paper's one loop)."""
        return any(getattr(self, name) != value for name, value in PAPER_RECIPE.items() if name != "max_iters")

    def simulates_plant(self) -> bool:
        """Whether training rolls out the plant simulation windows (J_plant_sim or J_plant_lyap is on)."""
        return self.c_plant_sim + self.c_plant_lyap > 0

    def aggregation_rounds(self) -> int:
        """The rounds that run: all of ``rounds`` for M2; for BC only when the on-policy episodes feed
        its imitation (``agg_use`` both or imit), since BC has no identification to feed."""
        return self.rounds if self.method == "m2" or self.agg_use != "ident" else 0

    def loop_config(self):
        """The optimisation loop's settings."""
        from arm_imitation.koopman.fit import LoopConfig

        names = ("lr", "max_iters", "patience", "min_delta", "warmup", "stop_after", "progress")
        return LoopConfig(**{n: getattr(self, n) for n in names})

    def default_name(self, shape: str) -> str:
        tag = self.method if self.method == "bc" else f"{self.method}_{self.alpha}"
        return f"{shape}_{tag}_s{self.seed}"


def method_defaults(method: str, state: str) -> dict:
    """The values that fields left None take: M2's shorter schedule with the plant simulation term
    (chosen on validation shapes, docs/method.md), BC's longer one without it."""
    if method == "m2":
        c_plant_sim = 1.0 if state == "joint" else 0.0
        return {"max_iters": 400, "round_iters": 60, "c_plant_sim": c_plant_sim, "sim_horizon": 10, "sim_stride": 10}
    return {"max_iters": 600, "round_iters": 240, "c_plant_sim": 0.0, "sim_horizon": 5, "sim_stride": 5}


_FIELDS = [f.name for f in dataclasses.fields(TrainSettings)]
EXTENDED_FIELDS = tuple(_FIELDS[_FIELDS.index("stop_after") + 1 :])
"""The closed-loop imitation options (declared after ``stop_after``), stored in config.json["training"]."""


def _check_counts(s: TrainSettings) -> None:
    """ConfigError naming every closed-loop imitation option outside its range."""
    at_least_one = ("cl_window_starts", "cl_window_step", "id_horizon", "id_stride", "round_iters")
    at_least_one += ("agg_recovery_every", "gain_samples", "plant_samples", "sim_horizon", "sim_stride")
    at_least_one += ("sim_substeps", "val_every", "val_patience", "candidates", "lyapunov_samples")
    at_least_zero = ("rest_per_demo", "push_episodes", "rounds", "agg_perturbed", "agg_pushes", "agg_recovery")
    at_least_zero += ("val_pushes", "lyapunov_starts", "lyapunov_pushes", "sim_windows")
    bad = [f"{n} >= 1" for n in at_least_one if getattr(s, n) < 1]
    bad += [f"{n} >= 0" for n in at_least_zero if getattr(s, n) < 0]
    bad += [f"{n} in (0, 1]" for n in ("lr_final_ratio", "round_lr_ratio") if not 0 < getattr(s, n) <= 1]
    bad += ["rest_duration > 0"] if not s.rest_duration > 0 else []
    bad += ["push_window > 0 or none"] if s.push_window is not None and not s.push_window > 0 else []
    bad += ["plant_jitter >= 0"] if not s.plant_jitter >= 0 else []
    bad += ["lead_tol >= 0"] if not s.lead_tol >= 0 else []
    bad += ["rho_bound in (0, 1]"] if not 0 < s.rho_bound <= 1 else []
    bad += ["lyapunov_eps in (0, 1]"] if not 0 < s.lyapunov_eps <= 1 else []
    if s.candidates > 1 and s.val_demo is None:
        bad += ["a validation demo with candidates > 1 (it picks the candidate)"]
    bad += ["val_demo >= -1 (or none)"] if s.val_demo is not None and s.val_demo < -1 else []
    bad += ["state joint with c_gain > 0 (gain labels are joint-space)"] if s.c_gain > 0 and s.state != "joint" else []
    if s.c_plant_sim > 0 and s.state != "joint":
        bad += ["state joint with c_plant_sim > 0 (the closed-form arm is in joints)"]
    for name in ("c_plant", "c_plant_lyap"):
        if getattr(s, name) > 0 and (s.method != "m2" or s.state != "joint"):
            bad += [f"method m2 with state joint for {name} > 0 (the closed-form arm is in joints)"]
    bad += ["lyap_tau > 0"] if not s.lyap_tau > 0 else []
    if s.method == "m2" and s.alpha_dynamics != "none":
        bad += ["alpha_dynamics none with state task (the inverse dynamics is in joints)"] if s.state != "joint" else []
        bad += ["alpha_dynamics none with alpha_bound"] if s.alpha_bound else []
    if bad:
        raise ConfigError("need " + ", ".join(bad))
