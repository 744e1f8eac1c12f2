"""Train one policy from recorded demos: data, model, optimisation, checkpoint, metrics (library API).

``train(settings)`` is what ``train-policy`` runs. It writes into ``settings.out`` (default
``runs/<shape>_<method>[_<alpha>]_s<seed>``): settings.json (the settings, demo folder resolved:
``train-policy --config`` of it trains the run again), policy.safetensors, config.json,
metrics.json, certificate.json (M2), loss.png (unless ``settings.plots`` is off) and
resume.safetensors/resume.json.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import torch

from arm_imitation import __version__
from arm_imitation.atomic import atomic_write_bytes, atomic_write_json
from arm_imitation.errors import CheckpointError, ConfigError
from arm_imitation.koopman.fit import LoopState, run
from arm_imitation.learn import policies
from arm_imitation.learn.checkpoint import (
    CONFIG_FILE,
    RESUME_FILE,
    config_mismatches,
    load_resume,
    save_policy,
    save_resume,
)
from arm_imitation.learn.config import TrainSettings, make_run_config, resume_key
from arm_imitation.learn.dataset import DatasetConfig, load_dataset, padded
from arm_imitation.learn.loop import StopFlag, interrupt_handlers, restore, snapshot
from arm_imitation.learn.metrics import certificate_json, imitation_metrics
from arm_imitation.settings import settings_to_dict

EXIT_INTERRUPTED = 130


def _prepare_out(out: Path, resume: bool, overwrite: bool) -> None:
    existing = (out / CONFIG_FILE).exists() or (out / RESUME_FILE).exists()
    if resume and overwrite:
        raise ConfigError("--resume and --overwrite exclude each other")
    if resume and not (out / RESUME_FILE).exists():
        raise ConfigError(f"--resume: no resumable run in {out} (missing {RESUME_FILE})")
    if existing and not (resume or overwrite):
        raise ConfigError(f"{out} already holds a run; pass --resume to continue it or --overwrite to replace it")
    out.mkdir(parents=True, exist_ok=True)


def _write_outputs(out: Path, config: dict, model, data, state: LoopState, timing: dict) -> dict:
    """policy + config (+ certificate), then metrics scored through the saved, reloaded policy."""
    from arm_imitation.learn.deploy import load_policy

    tensors = {k: v.detach() for k, v in model.state_dict().items()}
    save_policy(out, tensors, config)
    if config["method"] == "m2":
        atomic_write_json(out / "certificate.json", certificate_json(model))
    else:
        (out / "certificate.json").unlink(missing_ok=True)  # stale, from an overwritten M2 run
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
        "version": __version__,
    }
    atomic_write_json(out / "metrics.json", metrics)
    return metrics


def _resume(out: Path, config: dict, model, opt) -> LoopState:
    saved, tensors = load_resume(out)
    bad = config_mismatches(saved["config"], resume_key(config))
    if bad:
        raise CheckpointError(
            f"cannot resume {out}: the run was started with other settings or data: " + "; ".join(bad)
        )
    restore(model, opt, tensors, saved["optimizer"])
    return LoopState.from_dict(saved["loop"])


def train(
    settings: TrainSettings, resume: bool = False, overwrite: bool = False, flag: StopFlag | None = None
) -> tuple[int, dict]:
    """Train per ``settings``; returns (exit code, metrics). Raises ArmImitationError on bad input."""
    t0 = time.perf_counter()
    torch.set_num_threads(settings.threads)
    data = load_dataset(settings.demo_dir, DatasetConfig(state=settings.state, holdout=settings.holdout))
    out = settings.out or Path("runs") / settings.default_name(data.shape)
    _prepare_out(out, resume, overwrite)
    resolved = dataclasses.replace(settings, demo_dir=Path(settings.demo_dir).resolve(), out=out)
    atomic_write_json(out / "settings.json", settings_to_dict(resolved))
    config = make_run_config(settings, data)
    kind = policies.kind(settings.method)
    torch.manual_seed(settings.seed)
    model = kind.build(config)
    opt = torch.optim.Adam(model.parameters(), lr=settings.lr)
    state = _resume(out, config, model, opt) if resume else LoopState()
    batch = policies.expand(padded(data.train_episodes, data.norm), config["model"]["n_models"])
    if not resume and settings.init == "ls":
        kind.init_from_data(model, batch)
    t_setup = time.perf_counter() - t0
    with interrupt_handlers(flag or StopFlag()) as stop:
        state = run(model, opt, kind.loss_fn(model, batch), state, settings.loop_config(), stop.is_set)
    tensors, opt_meta = snapshot(model, opt)
    save_resume(out, tensors, {"config": resume_key(config), "optimizer": opt_meta, "loop": state.to_dict()})
    metrics = _write_outputs(out, config, model, data, state, {"setup_s": t_setup, "threads": settings.threads})
    if settings.plots and state.history:
        from arm_imitation.viz.figures import loss_curves

        atomic_write_bytes(out / "loss.png", loss_curves(state.history, f"{out.name}: {state.status}"))
    return (EXIT_INTERRUPTED if state.status == "interrupted" else 0), metrics
