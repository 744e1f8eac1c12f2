"""Evaluate trained runs: load policy + held-out demos + plant, run the scenarios, score, aggregate.

The logic behind `rollout-policy` (rollout_cli.py only parses options and prints). A run's held-out
demos are the ``data.holdout`` indices of its config.json; each ``demo_<k>.mcap`` must have the
SHA-256 the run recorded for it (else CheckpointError), must be physically plausible
(:mod:`arm_imitation.data.plausibility`), and the policy refuses a demo whose shape, variant, goal,
limits or control period differ from its training plant. Runs are grouped by label (method tag);
runs that would share a label are reported one by one under their unique names, never pooled. With
``EvalConfig.strict`` a failed plant check raises :class:`~arm_imitation.errors.PlantCheckError`
(carrying the full metrics) once every run is evaluated.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from arm_imitation import __version__
from arm_imitation.errors import CheckpointError, ConfigError, PlantCheckError
from arm_imitation.eval.config import EvalConfig  # noqa: F401  (re-exported API)
from arm_imitation.eval.plant_check import plant_check
from arm_imitation.eval.records import rollout_records, score_rows
from arm_imitation.eval.scenarios import DemoCase, build_batch, demo_case, describe
from arm_imitation.eval.scoring import aggregate
from arm_imitation.sim.engine import EngineConfig, RolloutResult, simulate
from arm_imitation.sim.plant import Plant


@dataclass
class LoadedRun:
    """A run ready to roll out: policy, plant, held-out demo cases and its labels."""

    run_dir: Path
    policy: object
    plant: Plant
    cases: list[DemoCase]
    tag: str
    shape: str
    variant: str
    seed: int
    demo_dir: Path
    demo_files: dict = field(default_factory=dict)
    """held-out demo k -> (metadata, MJCF) of its file (the expert row rebuilds the expert from them)"""
    demo_steps: int | None = None
    """M2: control periods of the shortest demonstration the run trained or validated on (the handover's budget)"""


def method_tag(config: dict) -> str:
    """'bc', 'm2-coupling', 'm2-linear' or 'm2-linear-nooffset', plus '+task' for the task-space state."""
    tag = "bc" if config["method"] == "bc" else f"m2-{config.get('alpha')}"
    if config.get("method") == "m2" and config.get("alpha") == "linear" and config.get("linear_offset") is False:
        tag += "-nooffset"
    return tag + ("+task" if config.get("state_space") == "task" else "")


def demo_folder(config: dict, demos: Path | None) -> Path:
    """DIR/<Shape> from --demos (DIR/<Shape> or DIR), else the run's data.demo_dir, else demos/<Shape>."""
    shape = config["plant"]["shape"]
    base = Path(demos) if demos is not None else Path(config["data"].get("demo_dir") or Path("demos") / shape)
    for cand in (base / shape, base):
        if (cand / "demo_0.mcap").exists() or any(cand.glob("demo_*.mcap")):
            return cand
    raise ConfigError(
        f"no demo_*.mcap for shape {shape!r} in {str(base)!r} or {str(base / shape)!r}; "
        "pass --demos DIR (the folder train-policy read)"
    )


def load_run(run_dir: Path, demos: Path | None) -> LoadedRun:
    """Load and cross-check a run (CheckpointError / ConfigError / McapReadError on any mismatch)."""
    from arm_imitation.data.plausibility import check_record
    from arm_imitation.learn.dataset import file_hashes
    from arm_imitation.learn.deploy import load_policy

    policy = load_policy(run_dir)
    cfg = policy.config
    folder = demo_folder(cfg, demos)
    recorded = {f["name"]: f["sha256"] for f in cfg["data"]["files"]}
    actual = {f["name"]: f["sha256"] for f in file_hashes(folder)[0]}
    cases, plant, files = [], None, {}
    for k in cfg["data"]["holdout"]:
        rec = _recorded_demo(folder, k, recorded, actual, run_dir)
        policy.check_compatible(rec.metadata)
        plant = plant or Plant.from_demo(rec.mjcf_xml, rec.metadata)
        if rec.mjcf_xml != plant.xml:
            raise CheckpointError(f"held-out demos of {run_dir} carry different MJCF models")
        check_record(rec, plant, str(folder / f"demo_{k}.mcap"))
        cases.append(demo_case(k, rec.q, rec.qd, plant))
        files[k] = (rec.metadata, rec.mjcf_xml)
    if plant is None:
        raise CheckpointError(f"{run_dir} has no held-out demos to evaluate (config data.holdout is empty)")
    seen = sorted({*cfg["data"].get("train_demos", []), *cfg["data"].get("validation", [])})
    steps = None  # the handover's budget: the shortest demonstration the run trained or validated on
    if policy.P is not None and seen:
        stored = cfg["data"].get("demo_steps")  # written at training (runs of older versions: read the files)
        if stored:
            steps = min(int(stored[str(k)]) for k in seen)
        else:
            steps = min(len(_recorded_demo(folder, k, recorded, actual, run_dir).q) for k in seen)
    return LoadedRun(
        Path(run_dir),
        policy,
        plant,
        cases,
        method_tag(cfg),
        cfg["plant"]["shape"],
        cfg["plant"]["variant"],
        int(cfg["hyper"]["seed"]),
        folder,
        files,
        steps,
    )


def _recorded_demo(folder: Path, k: int, recorded: dict, actual: dict, run_dir: Path):
    """``folder/demo_<k>.mcap`` read, once its SHA-256 (``actual``: name -> digest) is the one the run
    recorded (``recorded``); else CheckpointError."""
    from arm_imitation.data.writer import read_demo

    name = f"demo_{k}.mcap"
    if name not in actual or recorded.get(name) != actual[name]:
        raise CheckpointError(
            f"{folder / name} is missing or differs from the file {run_dir} was trained "
            "beside (SHA-256 mismatch); pass the --demos folder the run used"
        )
    return read_demo(folder / name)


def evaluate_run(
    lr: LoadedRun, label: str, name: str, cfg: EvalConfig, observers=(), results: list | None = None, expert=None
) -> tuple[list[dict], dict]:
    """All scenario rollouts of one run (one lock-step batch per held-out demo), its plant check and
    (M2) the certificate's plant section; ``results`` (optional) receives (label, demo case,
    RolloutResult, goal (2,) m) per batch (for figures); ``expert``: the evaluation's ExpertRow (or None)."""
    records, stats = [], {"physics_steps": 0, "sim_wall_s": 0.0}
    for case in lr.cases:
        batch = build_batch(lr.plant, case, cfg.scenarios, cfg.scenario, name)
        res, scores = _scored_rollouts(lr, lr.policy, case, batch, cfg, observers)
        rows = rollout_records(res, scores, batch, lr, label, case)
        records += _diagnosed(rows, res, batch, case, lr, cfg, expert)
        if cfg.handover and lr.policy.P is not None:
            records += _handover_records(lr, case, batch, label, cfg, expert, observers)
        if results is not None:
            results.append((label, case, res, lr.plant.goal_xy))
        stats["physics_steps"] += res.physics_steps
        stats["sim_wall_s"] += res.wall_time_s
    check = plant_check(lr.plant, lr.policy) if cfg.plant_check else {}
    if cfg.plant_certificate and lr.policy.P is not None:
        from arm_imitation.eval.plant_certificate import plant_certificate

        check["plant_certificate"] = plant_certificate(lr.plant, lr.policy, lr.cases, cfg.certificate)
    return records, {**check, "label": label, "run": str(lr.run_dir), **stats}


def _scored_rollouts(lr: LoadedRun, policy, case, batch, cfg: EvalConfig, observers) -> tuple[RolloutResult, list]:
    """``batch`` rolled out under ``policy`` and its score dicts (scored once, also for the observers)."""
    scores: list[dict] = []

    def scorer(r: RolloutResult) -> list[dict]:
        if not scores:
            scores.extend(score_rows(r, case, lr, cfg.criteria, batch.pushes))
        return scores

    res = simulate(lr.plant, policy, batch, EngineConfig(threads=cfg.threads), observers, scorer)
    return res, scorer(res)


def _handover_records(lr: LoadedRun, case, batch, label: str, cfg: EvalConfig, expert, observers) -> list[dict]:
    """The records of ``batch`` rolled out under the handover supervisor (label ``<label>+handover``,
    also the observers' policy label), each with its ``handover_step`` (−1: M2 acted throughout) and
    ``handover_reason`` (:data:`~arm_imitation.learn.handover.HANDOVER_REASONS`, None: M2 throughout)."""
    from arm_imitation.learn.handover import GoalRegulator, Handover, handover_label

    sup = cfg.supervisor
    regulator = GoalRegulator(lr.plant.rigid_arm(), lr.plant.q_goal, sup.kp, sup.kd)
    policy = Handover(lr.policy, regulator, sup, len(batch.names), lr.demo_steps)
    supervised = dataclasses.replace(batch, label=handover_label(batch.label))
    res, scores = _scored_rollouts(lr, policy, case, supervised, cfg, observers)
    rows = rollout_records(res, scores, batch, lr, handover_label(label), case)
    steps, reasons = policy.handover_step, policy.handover_reason
    rows = [{**r, "handover_step": int(k), "handover_reason": why} for r, k, why in zip(rows, steps, reasons)]
    return _diagnosed(rows, res, batch, case, lr, cfg, expert)


def _diagnosed(rows: list[dict], res, batch, case, lr: LoadedRun, cfg: EvalConfig, expert) -> list[dict]:
    """``rows`` with the diagnostics' fields (:mod:`arm_imitation.eval.diagnostics`) when they are on."""
    exp = expert.result(lr, case, batch) if expert is not None else None
    if not cfg.diagnostics:
        return rows
    from arm_imitation.eval.diagnostics import rollout_diagnostics

    diag = rollout_diagnostics(res, case, lr.policy, lr.plant, rows, cfg.criteria, exp)
    return [{**r, **d} for r, d in zip(rows, diag)]


def _names(runs: list[LoadedRun]) -> tuple[list[str], list[str]]:
    """Group label per run (tag, plus shape/variant when runs differ) and a unique name per run; runs
    that share a label are labelled by their unique names instead, so no two runs are pooled."""
    plants = {(r.shape, r.variant) for r in runs}
    labels = [r.tag if len(plants) == 1 else f"{r.tag}@{r.shape}/{r.variant}" for r in runs]
    names, seen = [], set()
    for r, label in zip(runs, labels):
        base = f"{label}_s{r.seed}"
        name, i = base, 1
        while name in seen:
            i += 1
            name = f"{base}_{i}"
        seen.add(name)
        names.append(name)
    shared = {lab for lab in labels if labels.count(lab) > 1}
    return [n if lab in shared else lab for lab, n in zip(labels, names)], names


def _aggregates(scenarios: dict, policies: list[str], cfg: EvalConfig) -> dict:
    """Per scenario and label: the scores' aggregate, plus the diagnostics' when they are on."""
    from arm_imitation.eval.diagnostics import aggregate_diagnostics

    def one(group: list[dict]) -> dict:
        out = aggregate(group, seed=cfg.scenario.seed)
        return {**out, **aggregate_diagnostics(group, cfg.criteria.tol_mm)} if cfg.diagnostics else out

    return {s: {p: one([r for r in recs if r["label"] == p]) for p in policies} for s, recs in scenarios.items()}


def _run_rows(runs: list[LoadedRun], labels: list[str], names: list[str]) -> list[dict]:
    keys = ("run", "label", "name", "shape", "variant", "seed", "holdout", "demo_dir")
    return [
        dict(
            zip(keys, (str(r.run_dir), lab, n, r.shape, r.variant, r.seed, [c.index for c in r.cases], str(r.demo_dir)))
        )
        for r, lab, n in zip(runs, labels, names)
    ]


def evaluate_runs(run_dirs, demos: Path | None, cfg: EvalConfig, observers=(), results: list | None = None) -> dict:
    """The metrics.json dict for ``run_dirs`` (see rollout_cli's docstring for the layout); ``results``
    as in :func:`evaluate_run`."""
    from arm_imitation.eval.expert_row import ExpertRow

    t0 = time.perf_counter()
    runs = [load_run(Path(r), demos) for r in run_dirs]
    labels, names = _names(runs)
    expert = ExpertRow(cfg, len({(r.shape, r.variant) for r in runs}) > 1) if cfg.expert_row else None
    scenarios = {s: [] for s in cfg.scenarios}
    checks, physics, sim_wall = {}, 0, 0.0
    for lr, label, name in zip(runs, labels, names):
        records, check = evaluate_run(lr, label, name, cfg, observers, results, expert)
        for rec in records:
            scenarios[rec["scenario"]].append(rec)
        checks[name] = check
        physics, sim_wall = physics + check["physics_steps"], sim_wall + check["sim_wall_s"]
    policies = list(dict.fromkeys(r["label"] for recs in scenarios.values() for r in recs))
    config = {"scenarios": list(cfg.scenarios), "scenario": describe(cfg.scenario, runs[0].plant.control_period)}
    config.update(criteria=asdict(cfg.criteria), threads=cfg.threads, certificate=asdict(cfg.certificate))
    config.update({k: getattr(cfg, k) for k in ("diagnostics", "expert_row", "plant_certificate", "handover")})
    config["supervisor"] = asdict(cfg.supervisor)
    metrics = {
        "version": __version__,
        "policies": policies,
        "scenarios": scenarios,
        "aggregate": _aggregates(scenarios, policies, cfg),
        "plant_check": checks,
        "runs": _run_rows(runs, labels, names),
        "config": config,
        "timing": {
            "wall_time_s": time.perf_counter() - t0,
            "sim_wall_s": sim_wall,
            "physics_steps": physics,
            "physics_steps_per_s": physics / sim_wall if sim_wall else None,
        },
    }
    if expert is not None:
        metrics["expert"] = expert.metrics()
    _strict(metrics, cfg)
    return metrics


def _strict(metrics: dict, cfg: EvalConfig) -> None:
    """PlantCheckError carrying ``metrics`` when strict and a plant check failed."""
    failed = {k: c.get("rho_plant") for k, c in metrics["plant_check"].items() if not c.get("passed")}
    if cfg.strict and failed:
        raise PlantCheckError(
            f"plant check FAILED (the real closed loop is not stable at the goal, ρ_plant >= 1 or not "
            f"computable): {failed}",
            metrics,
        )
