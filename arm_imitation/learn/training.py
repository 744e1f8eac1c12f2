"""Train one policy from recorded demos: data, model, optimisation, checkpoint, metrics (library API).

``train(settings)`` is what ``train-policy`` runs. It writes into ``settings.out`` (default
``runs/<shape>_<method>[_<alpha>]_s<seed>``): settings.json (the settings, demo folder resolved:
``train-policy --config`` of it trains the run again), policy.safetensors, config.json,
metrics.json, certificate.json (M2), loss.png (unless ``settings.plots`` is off) and
resume.safetensors/resume.json, committed together under a lock
(:class:`arm_imitation.rundir.RunCommit`): the output folder is checked before any work, and a run
that diverged or changed nothing (:mod:`arm_imitation.learn.health`) is not written at all. With
the defaults (any closed-loop imitation option off the paper's value, :meth:`TrainSettings.extended`)
the fit is :class:`arm_imitation.learn.rounds.RoundsTrainer` (validation split, masked / multi-step
losses, aggregation rounds); with ``policies.PAPER_RECIPE`` it is the paper's recipe in one loop.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import torch
from threadpoolctl import threadpool_limits

from arm_imitation.atomic import atomic_write_bytes, atomic_write_json
from arm_imitation.errors import CheckpointError, ConfigError
from arm_imitation.koopman.fit import LoopState, run
from arm_imitation.learn import health, policies, rounds
from arm_imitation.learn.checkpoint import (
    config_mismatches,
    load_resume,
    save_policy,
    save_resume,
)
from arm_imitation.learn.config import TrainSettings
from arm_imitation.learn.dataset import DatasetConfig, demo_steps, file_hashes, load_dataset, padded
from arm_imitation.learn.loop import StopFlag, interrupt_handlers, restore, snapshot
from arm_imitation.learn.metrics import certificate_json, imitation_metrics
from arm_imitation.learn.run_config import make_run_config, resume_key
from arm_imitation.learn.validation import split_demos
from arm_imitation.paths import check_output_dir, check_slug, inside
from arm_imitation.provenance import code_identity
from arm_imitation.rundir import RunCommit
from arm_imitation.settings import settings_to_dict

EXIT_INTERRUPTED = 130
RUNS_ROOT = Path("runs")
"""Where runs go without ``--out``."""


def check_resumable(settings: TrainSettings, resume: bool) -> None:
    """ConfigError for ``--resume`` off the paper's recipe (the defaults included)."""
    if resume and settings.extended():
        raise ConfigError(
            "--resume is not supported with the closed-loop imitation options (the defaults: multi-step or "
            "masked losses, validation, lr schedule, aggregation rounds; also bounded α, rest episodes, gain "
            "labels); rerun with --overwrite, or train with --preset m2_paper / bc_paper to be able to resume"
        )


def default_run_dir(settings: TrainSettings, shape: str) -> Path:
    """``runs/<name>``, the name a checked slug that stays under ``runs/``."""
    return inside(RUNS_ROOT, RUNS_ROOT / check_slug(settings.default_name(shape), "run name"), "run directory")


def _write_outputs(out: Path, config: dict, model, data, state: LoopState, timing: dict) -> dict:
    """policy + config (+ certificate), then metrics scored through the saved, reloaded policy."""
    from arm_imitation.learn.deploy import load_policy

    tensors = {k: v.detach() for k, v in model.state_dict().items()}
    save_policy(out, tensors, config)
    if config["method"] == "m2":
        atomic_write_json(out / "certificate.json", certificate_json(model))
    policy = load_policy(out)
    metrics = {
        "status": state.status,
        "iterations": state.step,
        "wall_time_s": state.elapsed_s,
        "cpu_time_s": state.cpu_s,
        "cpu_ms_per_iter": 1e3 * state.cpu_s / max(state.step, 1),
        "ms_per_iter": 1e3 * state.elapsed_s / max(state.step, 1),
        **timing,
        "final_loss": state.history[-1] if state.history else None,
        "loss_history": state.history,
        "imitation": imitation_metrics(policy, data),
        **code_identity(),
    }
    atomic_write_json(out / "metrics.json", metrics)
    return metrics


def _resume(out: Path, config: dict, model, opt) -> tuple[LoopState, dict]:
    saved, tensors = load_resume(out)
    bad = config_mismatches(saved["config"], resume_key(config))
    if bad:
        raise CheckpointError(
            f"cannot resume {out}: the run was started with other settings or data: " + "; ".join(bad)
        )
    restore(model, opt, tensors, saved["optimizer"])
    return LoopState.from_dict(saved["loop"]), saved.get("health") or {}


def finished_training(settings: TrainSettings) -> dict | None:
    """The training metrics (metrics.json) of the run folder ``settings.out`` when it holds a finished
    (not interrupted) training by this code (package version and source digest) with exactly
    ``settings`` on the demo files now in ``settings.demo_dir``; None otherwise. A sweep whose
    evaluation settings alone changed reuses such a run."""
    run = Path(settings.out)
    try:
        stored = json.loads((run / "settings.json").read_text())
        metrics = json.loads((run / "metrics.json").read_text())
        config = json.loads((run / "config.json").read_text())
    except (OSError, ValueError):
        return None
    resolved = dataclasses.replace(settings, demo_dir=Path(settings.demo_dir).resolve())
    files = {f["name"]: f["sha256"] for f in config.get("data", {}).get("files", [])}
    same = stored == json.loads(json.dumps(settings_to_dict(resolved)))
    same = same and all(metrics.get(k) == v for k, v in code_identity().items())
    same = same and files == {f["name"]: f["sha256"] for f in file_hashes(settings.demo_dir)[0]}
    return metrics if same and metrics.get("status") not in (None, "interrupted") else None


def train(
    settings: TrainSettings, resume: bool = False, overwrite: bool = False, flag: StopFlag | None = None
) -> tuple[int, dict]:
    """Train per ``settings``; returns (exit code, metrics). Raises ArmImitationError on bad input,
    OutputError when the output folder cannot be used, TrainingDivergedError (nothing written).
    torch and numpy's BLAS both run on ``settings.threads`` threads, so a run's bits depend on that
    value and not on the environment (OMP_NUM_THREADS, a Ray worker's)."""
    t0 = time.perf_counter()
    if resume and overwrite:
        raise ConfigError("--resume and --overwrite exclude each other")
    check_resumable(settings, resume)
    check_output_dir(settings.out if settings.out is not None else RUNS_ROOT)  # before any work
    torch.set_num_threads(settings.threads)
    with threadpool_limits(limits=settings.threads, user_api="blas"):
        return _load_and_train(settings, resume, overwrite, flag, t0)


def _load_and_train(settings: TrainSettings, resume: bool, overwrite: bool, flag, t0: float):
    """:func:`train` after its checks: split, load, then fit into a new, resumed or replaced run folder."""
    test, validation = split_demos(settings) if settings.val_demo is not None else (settings.holdout, ())
    holdout = settings.holdout if not validation else tuple(sorted({*test, *validation}))
    data = load_dataset(settings.demo_dir, DatasetConfig(state=settings.state, holdout=holdout))
    out = settings.out or default_run_dir(settings, data.shape)
    with RunCommit(out, "resume" if resume else "overwrite" if overwrite else "new") as commit:
        config = make_run_config(settings, data)
        if validation:
            config["data"]["holdout"], config["data"]["validation"] = list(test), list(validation)
        config["data"]["demo_steps"] = demo_steps(data, Path(settings.demo_dir), validation)
        return _train_into(commit, dataclasses.replace(settings, out=out), config, data, resume, flag, t0)


def _fit(settings: TrainSettings, config: dict, data, model, opt, start: tuple, flag):
    """(state, health baseline, timing, model, optimiser) of the fit from ``start`` = (loop state, saved
    health record, resumed?): the paper's recipe, or :mod:`.rounds` (whose model is the selected
    candidate alone when E > 1 were fitted)."""
    (state, saved, resume), kind = start, policies.kind(settings.method)
    if settings.extended():
        trainer = rounds.RoundsTrainer(settings, config, data, model, opt)
        if settings.init == "ls":
            trainer.init_from_data()
        E = model.n_models
        starts = [model] if E == 1 else [policies.pick(config, model, e)[1] for e in range(E)]
        bases = [health.baseline(kind, one, data, state.step, saved) for one in starts]
        t0, c0 = time.perf_counter(), time.process_time()
        with interrupt_handlers(flag or StopFlag()) as stop:
            state = trainer.run(stop.is_set)
        loop_s, state.elapsed_s = state.elapsed_s, trainer.setup_s + time.perf_counter() - t0
        timing = {**trainer.timing(loop_s), "loop_ms_per_iter": 1e3 * loop_s / max(state.step, 1)}
        timing["cpu_total_s"] = time.process_time() - c0
        return state, bases[trainer.candidate], timing, trainer.model, trainer.opt
    batch = policies.expand(padded(data.train_episodes, data.norm), config["model"]["n_models"])
    if not resume and settings.init == "ls":
        kind.init_from_data(model, batch)
    base = health.baseline(kind, model, data, state.step, saved)
    with interrupt_handlers(flag or StopFlag()) as stop:
        state = run(model, opt, kind.loss_fn(model, batch), state, settings.loop_config(), stop.is_set)
    return state, base, {}, model, opt


def _train_into(commit: RunCommit, settings: TrainSettings, config: dict, data, resume: bool, flag, t0: float):
    """Fit, check, then write every run file into the commit's stage; (exit code, metrics)."""
    kind = policies.kind(settings.method)
    torch.manual_seed(settings.seed)
    model = kind.build(config)
    opt = torch.optim.Adam(model.parameters(), lr=settings.lr)
    state, saved = _resume(commit.out, config, model, opt) if resume else (LoopState(), {})
    t_setup = time.perf_counter() - t0
    state, base, timing, model, opt = _fit(settings, config, data, model, opt, (state, saved, resume), flag)
    health.check(kind, model, data, base, state.step, state.history)
    stage = commit.stage()
    resolved = dataclasses.replace(settings, demo_dir=Path(settings.demo_dir).resolve())
    atomic_write_json(stage / "settings.json", settings_to_dict(resolved))
    tensors, opt_meta = snapshot(model, opt)
    record = {"initial_heldout_rmse_nm": base.heldout_rmse}
    meta = {"config": resume_key(config), "optimizer": opt_meta, "loop": state.to_dict(), "health": record}
    save_resume(stage, tensors, meta)
    timing = {"setup_s": t_setup, "threads": settings.threads, **timing}
    metrics = _write_outputs(stage, config, model, data, state, timing)
    if settings.plots and state.history:
        from arm_imitation.viz.figures import loss_curves

        title = f"{Path(settings.out).name}: {state.status}"
        atomic_write_bytes(stage / "loss.png", loss_curves(state.history, title))
    return (EXIT_INTERRUPTED if state.status == "interrupted" else 0), metrics
