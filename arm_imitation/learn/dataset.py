"""Demonstrations -> training tensors: state choice, scale-only normalisation, split by demo index.

A recorded episode gives, per control step t, the measured joint state (q_t, q̇_t), the torque that
was executed over [t, t+1) and the expert's noise-free label. The learner's state is relative to the
goal, so the goal is the origin:

* ``joint``: ``x = [q − q_goal, q̇]`` (rad, rad/s);
* ``task``:  ``x = [y − y_goal, ẏ]`` (m, m/s) with ``y = fk(q)`` and ``ẏ = J(q) q̇``.

Normalisation divides each state and torque dimension by its max |value| over the *training* samples
(never a mean shift: it would move the equilibrium). Held-out demos take every file derived from
demo k (``demo_<k>.mcap`` and ``demo_<k>_<tag><j>.mcap``) with them.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from arm_imitation.errors import ConfigError, McapReadError
from arm_imitation.sim.plant import Plant
from arm_imitation.task.state import STATE_SPACES, state_from_joints


@dataclass(frozen=True)
class DatasetConfig:
    """How demos become tensors.

    holdout: demo indices kept out of training; ``None`` holds out the highest index present.
    settle_q_tol / settle_qd_tol: a sample is 'settled at the goal' when every |q − q_goal| (rad)
    and every |q̇| (rad/s) is below these; u_eq is the mean expert torque over those samples.
    """

    state: str = "joint"
    holdout: tuple[int, ...] | None = None
    settle_q_tol: float = 2e-3
    settle_qd_tol: float = 2e-2
    min_settled: int = 5

    def __post_init__(self) -> None:
        if self.state not in STATE_SPACES:
            raise ConfigError(f"unknown state space {self.state!r}; valid: {list(STATE_SPACES)}")
        if self.holdout is not None and any(int(k) < 0 for k in self.holdout):
            raise ConfigError(f"holdout demo indices must be >= 0, got {list(self.holdout)}")
        if self.settle_q_tol <= 0 or self.settle_qd_tol <= 0 or self.min_settled < 1:
            raise ConfigError("settle tolerances must be > 0 and min_settled >= 1")


@dataclass(frozen=True)
class Transitions:
    """One-step transitions, physical units, concatenated over episodes.

    x, x_next: (P, n) state at t and t+1; u: (P, m) executed torque N·m; u_expert: (P, m) expert
    label N·m; demo: (P,) demo index k; clean: (P,) True for samples of the clean demo file.
    """

    x: np.ndarray
    x_next: np.ndarray
    u: np.ndarray
    u_expert: np.ndarray
    demo: np.ndarray
    clean: np.ndarray

    def __len__(self) -> int:
        return int(self.x.shape[0])


@dataclass(frozen=True)
class Normalizer:
    """Scale-only normalisation: x_n = x / x_scale (n,), u_n = u / u_scale (m,)."""

    x_scale: np.ndarray
    u_scale: np.ndarray

    def to_dict(self) -> dict:
        return {"x_scale": self.x_scale.tolist(), "u_scale": self.u_scale.tolist()}

    @staticmethod
    def from_dict(d: dict) -> Normalizer:
        return Normalizer(np.asarray(d["x_scale"], dtype=np.float64), np.asarray(d["u_scale"], dtype=np.float64))


@dataclass(frozen=True)
class DemoData:
    """Everything training needs: train/held-out transitions, stats, plant facts, provenance."""

    train: Transitions
    heldout: Transitions
    train_episodes: list[dict]
    heldout_episodes: list[dict]
    norm: Normalizer
    u_eq: np.ndarray
    plant: Plant
    shape: str
    plant_facts: dict
    state: str
    train_demos: tuple[int, ...]
    holdout: tuple[int, ...]
    files: list[dict] = field(default_factory=list)
    fingerprint: str = ""


FACT_KEYS = ("variant", "joint_names", "q_goal", "goal_xy", "torque_limits", "control_period")
"""Metadata every file of one run must share (with the shape)."""


def plant_facts(meta: dict) -> dict:
    """The shape and FACT_KEYS of one file's metadata (McapReadError naming a missing key)."""
    try:
        return {"shape": str(meta["shape"]), **{k: meta[k] for k in FACT_KEYS}}
    except KeyError as exc:
        raise McapReadError(f"demo metadata lacks key {exc.args[0]!r}; has: {sorted(meta)}") from None


def _check_same_plant(facts: list[dict], names: list[str]) -> dict:
    ref = facts[0]
    for f, name in zip(facts[1:], names[1:]):
        for key, a in ref.items():
            b = f[key]
            numeric = key not in ("shape", "variant", "joint_names")
            same = np.allclose(a, b, rtol=0, atol=1e-12) if numeric else a == b
            if not same:
                raise McapReadError(f"{name}: {key}={b!r} differs from {names[0]}'s {a!r}; one shape and arm per run")
    return ref


def plant_record(plant: Plant, facts: dict) -> dict:
    """config.json's "plant": the shared metadata facts plus the task map (5, 2) of the plant."""
    return {
        "shape": facts["shape"],
        "variant": str(facts["variant"]),
        "joint_names": [str(j) for j in facts["joint_names"]],
        "q_goal": [float(v) for v in facts["q_goal"]],
        "goal_xy": [float(v) for v in facts["goal_xy"]],
        "task_map": plant.task_map().tolist(),
        "torque_limits": [float(v) for v in facts["torque_limits"]],
        "control_period": float(facts["control_period"]),
    }


def _episode(rec, plant: dict, space: str) -> dict:
    x = state_from_joints(rec.q, rec.qd, space, plant["q_goal"], plant["task_map"])
    meta = rec.metadata
    clean = str(meta.get("episode", "clean")) == "clean"
    if x.shape[0] < 2:
        raise McapReadError(f"demo {meta.get('demo_index')} episode {meta.get('episode')!r} has < 2 samples")
    k = int(meta["demo_index"])
    return {
        "x": x,
        "u": np.asarray(rec.tau, dtype=np.float64),
        "u_expert": np.asarray(rec.tau_expert, dtype=np.float64),
        "demo": k,
        "clean": clean,
        "tag": str(meta.get("episode", "clean")),
    }


def transitions(episodes: list[dict], n: int = 4, m: int = 2) -> Transitions:
    """Flat one-step transitions of a list of episodes (each {"x" (T, n), "u", "u_expert" (T, m), ...})."""
    if not episodes:
        empty = np.zeros((0, n)), np.zeros((0, n)), np.zeros((0, m)), np.zeros((0, m))
        return Transitions(*empty, np.zeros(0, dtype=np.int64), np.zeros(0, dtype=bool))
    cat = lambda key, sl: np.concatenate([e[key][sl] for e in episodes])  # noqa: E731
    return Transitions(
        x=cat("x", slice(0, -1)),
        x_next=cat("x", slice(1, None)),
        u=cat("u", slice(0, -1)),
        u_expert=cat("u_expert", slice(0, -1)),
        demo=np.concatenate([np.full(len(e["x"]) - 1, e["demo"]) for e in episodes]),
        clean=np.concatenate([np.full(len(e["x"]) - 1, e["clean"]) for e in episodes]),
    )


def padded(episodes: list[dict], norm: Normalizer, layout: str = "concat") -> dict[str, np.ndarray]:
    """Normalised trajectories for the models' (B, T, ·) + mask interface.

    layout "concat" (default, no padding waste): B = 1, all episodes end to end with one masked-out
    separator sample between consecutive episodes, so no transition crosses an episode boundary and a
    per-trajectory mean is the mean over all samples. layout "pad": B = #episodes, zero-padded to the
    longest. Returns X (B, T, n), U and U_label (B, T, m), mask (B, T) bool.
    """
    if layout not in ("concat", "pad"):
        raise ConfigError(f"unknown layout {layout!r}; valid: ['concat', 'pad']")
    lens = [len(e["x"]) for e in episodes]
    if layout == "concat":
        rows, T = [(0, s) for s in np.cumsum([0] + [k + 1 for k in lens[:-1]])], sum(lens) + len(lens) - 1
    else:
        rows, T = [(i, 0) for i in range(len(lens))], max(lens)
    B, n, m = max(r for r, _ in rows) + 1, episodes[0]["x"].shape[1], episodes[0]["u"].shape[1]
    out = {
        "X": np.zeros((B, T, n)),
        "U": np.zeros((B, T, m)),
        "U_label": np.zeros((B, T, m)),
        "mask": np.zeros((B, T), dtype=bool),
    }
    for (b, s), e, k in zip(rows, episodes, lens):
        out["X"][b, s : s + k] = e["x"] / norm.x_scale
        out["U"][b, s : s + k] = e["u"] / norm.u_scale
        out["U_label"][b, s : s + k] = e["u_expert"] / norm.u_scale
        out["mask"][b, s : s + k] = True
    return out


def estimate_u_eq(records, q_goal: np.ndarray, cfg: DatasetConfig) -> np.ndarray:
    """Holding torque (m,) N·m: mean expert label over training samples settled at the goal."""
    picked = []
    for rec in records:
        dq = np.abs(np.asarray(rec.q) - np.asarray(q_goal))
        ok = (dq.max(axis=1) < cfg.settle_q_tol) & (np.abs(np.asarray(rec.qd)).max(axis=1) < cfg.settle_qd_tol)
        picked.append(np.asarray(rec.tau_expert, dtype=np.float64)[ok])
    settled = np.concatenate(picked) if picked else np.zeros((0, 2))
    if settled.shape[0] < cfg.min_settled:
        raise ConfigError(
            f"only {settled.shape[0]} training samples settled at the goal (|q-q_goal| < "
            f"{cfg.settle_q_tol} rad, |qd| < {cfg.settle_qd_tol} rad/s); need {cfg.min_settled} "
            "to estimate the holding torque u_eq: record demos with settling time"
        )
    return settled.mean(axis=0)


def _scales(t: Transitions) -> Normalizer:
    xs = np.max(np.abs(np.concatenate([t.x, t.x_next])), axis=0)
    us = np.max(np.abs(np.concatenate([t.u, t.u_expert])), axis=0)
    if np.any(xs <= 0) or np.any(us <= 0):
        raise ConfigError(
            f"a state or torque dimension is identically zero in the training data "
            f"(x max |.| = {xs.tolist()}, u max |.| = {us.tolist()})"
        )
    return Normalizer(xs, us)


def demo_steps(data: DemoData, demo_dir: Path, validation: tuple[int, ...] = ()) -> dict[str, int]:
    """{"k": samples} of each clean training demo and of each ``validation`` demo (read from
    ``demo_dir``): the demonstrations a run has seen, stored in config.json for the handover's budget."""
    from arm_imitation.data.writer import read_demo

    steps = {str(e["demo"]): len(e["x"]) for e in data.train_episodes if e["clean"]}
    steps.update({str(k): len(read_demo(Path(demo_dir) / f"demo_{k}.mcap").q) for k in validation})
    return dict(sorted(steps.items(), key=lambda kv: int(kv[0])))


def file_hashes(demo_dir: Path) -> tuple[list[dict], str]:
    """SHA-256 of every demo file (sorted by name) and one fingerprint over all of them."""
    files = sorted(Path(demo_dir).glob("*.mcap"))
    rows = [{"name": f.name, "sha256": hashlib.sha256(f.read_bytes()).hexdigest()} for f in files]
    total = hashlib.sha256("".join(f"{r['name']}:{r['sha256']}\n" for r in rows).encode()).hexdigest()
    return rows, total


def resolve_holdout(demos: list[int], holdout: tuple[int, ...] | None) -> tuple[int, ...]:
    """Validated held-out indices: default = the highest demo index; at least one demo must train."""
    present = sorted(set(demos))
    if not present:
        raise ConfigError("no clean demo (demo_<k>_clean.mcap) is recorded: nothing to train on")
    chosen = (present[-1],) if holdout is None else tuple(sorted(set(int(k) for k in holdout)))
    missing = [k for k in chosen if k not in present]
    if missing:
        raise ConfigError(f"--holdout {missing} not among the recorded demos; valid: {present}")
    if len(chosen) >= len(present):
        raise ConfigError(f"holding out {list(chosen)} leaves no training demo; recorded demos: {present}")
    return chosen


def build_dataset(
    records,
    cfg: DatasetConfig,
    files: list[dict] | None = None,
    fingerprint: str = "",
    sources: list[str] | None = None,
) -> DemoData:
    """DemoData from a list of DemoRecord (one shape, one arm), checked by
    :mod:`arm_imitation.learn.dataset_checks`; ``sources``: the records' file names
    (then also checked against their metadata), else they are named by demo and episode."""
    from arm_imitation.learn.dataset_checks import check_metadata, check_records

    if not records:
        raise McapReadError("no demonstrations given")
    names = sources or [f"demo {r.metadata.get('demo_index')} {r.metadata.get('episode', 'clean')}" for r in records]
    check_metadata(records, names)
    xmls = {r.mjcf_xml for r in records}
    if len(xmls) != 1:
        raise McapReadError(f"the demos carry {len(xmls)} different MJCF models; one arm per run")
    facts = _check_same_plant([plant_facts(r.metadata) for r in records], names)
    plant = Plant.from_demo(xmls.pop(), records[0].metadata)
    record = plant_record(plant, facts)
    holdout = resolve_holdout([int(r.metadata["demo_index"]) for r in records], cfg.holdout)
    check_records(records, names, plant, holdout, file_names=sources is not None)
    train_recs = [r for r in records if int(r.metadata["demo_index"]) not in holdout]
    held_recs = [r for r in records if int(r.metadata["demo_index"]) in holdout]
    train_eps = [_episode(r, record, cfg.state) for r in train_recs]
    held_eps = [_episode(r, record, cfg.state) for r in held_recs]
    train = transitions(train_eps)
    train_demos = tuple(sorted({int(r.metadata["demo_index"]) for r in train_recs}))
    return DemoData(
        train=train,
        heldout=transitions(held_eps),
        train_episodes=train_eps,
        heldout_episodes=held_eps,
        norm=_scales(train),
        u_eq=estimate_u_eq(train_recs, plant.q_goal, cfg),
        plant=plant,
        shape=facts["shape"],
        plant_facts=record,
        state=cfg.state,
        train_demos=train_demos,
        holdout=holdout,
        files=files or [],
        fingerprint=fingerprint,
    )


def load_dataset(demo_dir: str | Path, cfg: DatasetConfig) -> DemoData:
    """Read DIR/demo_*.mcap through the project's reader and build the dataset; a folder whose
    recording manifest says it is incomplete, or does not vouch for its files, is refused."""
    from arm_imitation.data.manifest import check_folder
    from arm_imitation.data.writer import demo_paths, read_demo

    demo_dir = Path(demo_dir)
    if not demo_dir.is_dir():
        raise ConfigError(f"demo directory {str(demo_dir)!r} does not exist")
    files, fingerprint = file_hashes(demo_dir)
    paths = demo_paths(demo_dir)
    if not files or not paths:
        raise ConfigError(f"no demo_*.mcap files in {str(demo_dir)!r}")
    check_folder(demo_dir, files)
    records = [read_demo(p) for p in paths]
    return build_dataset(records, cfg, files, fingerprint, sources=[p.name for p in paths])
