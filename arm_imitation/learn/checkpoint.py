"""Checkpoint files: safetensors weights (no pickle: loading never executes code) + JSON config.

A run directory holds

* ``policy.safetensors`` — the trained model's tensors (float64);
* ``config.json`` — everything needed to rebuild the model and to refuse a mismatched load: schema
  version, method, α, state space, dims, hyper-parameters, normalisation, data fingerprint, the
  SHA-256 of ``policy.safetensors`` plus the name/shape/dtype of every tensor in it, and
  ``config_sha256``, the SHA-256 of the config itself (:func:`config_digest`), so a hand edit such as
  ``x_scale = [0, 0, 0, 0]`` is refused. A config.json without that digest (written before configs
  carried it) is refused too, with a message saying so: retrain such a run;
* ``resume.safetensors`` + ``resume.json`` — model, optimizer and RNG state to continue training.

Every write is atomic (temp file in the same directory + ``os.replace``).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import torch
from safetensors.torch import load as st_load
from safetensors.torch import save as st_save

from arm_imitation.atomic import atomic_write_bytes, atomic_write_json
from arm_imitation.errors import CheckpointError

SCHEMA_VERSION = 1
KIND = "arm_imitation.policy"
WEIGHTS_FILE = "policy.safetensors"
CONFIG_FILE = "config.json"
RESUME_WEIGHTS = "resume.safetensors"
RESUME_FILE = "resume.json"


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def tensors_to_bytes(tensors: dict[str, torch.Tensor]) -> bytes:
    """safetensors bytes of detached, contiguous CPU tensors (deterministic for equal tensors)."""
    clean = {k: v.detach().cpu().contiguous() for k, v in sorted(tensors.items())}
    return st_save(clean)


def manifest(tensors: dict[str, torch.Tensor]) -> dict:
    """{name: {"shape": [...], "dtype": "float64"}} for a tensor dict."""
    return {
        k: {"shape": list(v.shape), "dtype": str(v.dtype).replace("torch.", "")} for k, v in sorted(tensors.items())
    }


def _read(path: Path, what: str) -> bytes:
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise CheckpointError(f"{what} not found: {path}") from None


def read_json(path: str | Path, what: str = "checkpoint config") -> dict:
    """Parse a JSON file, turning every failure (also nesting too deep to parse) into CheckpointError
    naming the file."""
    path = Path(path)
    data = _read(path, what)
    try:
        obj = json.loads(data)
    except (ValueError, UnicodeDecodeError) as exc:  # JSONDecodeError is a ValueError
        raise CheckpointError(f"{what} {path} is not valid JSON: {exc}") from None
    except RecursionError:
        raise CheckpointError(f"{what} {path} is nested too deeply to be a {what}") from None
    if not isinstance(obj, dict):
        raise CheckpointError(f"{what} {path} must hold a JSON object")
    return obj


def _tensors_checked(path: Path, expected_sha: str, expected_manifest: dict | None, what: str) -> dict:
    data = _read(path, what)
    got = sha256_bytes(data)
    if got != expected_sha:
        raise CheckpointError(
            f"{path} was modified or corrupted: its SHA-256 {got[:16]}… does not match "
            f"the {expected_sha[:16]}… recorded at save time; refusing to load it"
        )
    try:
        tensors = st_load(data)
    except Exception as exc:  # safetensors raises its own error types
        raise CheckpointError(f"{path} is not a valid safetensors file: {exc}") from None
    if expected_manifest is not None and manifest(tensors) != expected_manifest:
        raise CheckpointError(f"{path}: tensor names/shapes differ from those recorded in the config")
    return tensors


DIGEST_KEY = "config_sha256"


def config_digest(config: dict) -> str:
    """SHA-256 of ``config`` without its DIGEST_KEY, as canonical JSON (sorted keys, no spaces, no NaN);
    CheckpointError for a config that JSON cannot hold exactly (NaN, infinity, nesting too deep)."""
    body = {k: v for k, v in config.items() if k != DIGEST_KEY}
    try:
        text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    except (ValueError, TypeError, RecursionError) as exc:
        raise CheckpointError(f"config cannot be digested: {type(exc).__name__}: {exc}") from None
    return sha256_bytes(text.encode())


def seal(config: dict) -> dict:
    """``config`` with its DIGEST_KEY set (what save_policy writes)."""
    return dict(config, **{DIGEST_KEY: config_digest(config)})


def _check_digest(run_dir: Path, cfg: dict) -> None:
    stored = cfg.get(DIGEST_KEY)
    if stored is None:
        raise CheckpointError(
            f"{run_dir / CONFIG_FILE} carries no {DIGEST_KEY}: it was written before configs carried their "
            "own digest (or the field was removed); retrain the run"
        )
    if stored != config_digest(cfg):
        raise CheckpointError(
            f"{run_dir / CONFIG_FILE} was edited or corrupted: its content does not match its {DIGEST_KEY}; "
            "refusing to load it"
        )


def save_policy(run_dir: str | Path, tensors: dict[str, torch.Tensor], config: dict) -> dict:
    """Write policy.safetensors then config.json (with schema, SHA-256, manifest and the config's own
    digest); returns the config."""
    run_dir = Path(run_dir)
    data = tensors_to_bytes(tensors)
    atomic_write_bytes(run_dir / WEIGHTS_FILE, data)
    full = dict(
        config,
        schema_version=SCHEMA_VERSION,
        kind=KIND,
        weights_file=WEIGHTS_FILE,
        weights_sha256=sha256_bytes(data),
        tensors=manifest(tensors),
    )
    full = seal(full)
    atomic_write_json(run_dir / CONFIG_FILE, full)
    return full


def config_mismatches(saved: dict, expected: dict, prefix: str = "") -> list[str]:
    """Human-readable differences for every key of ``expected`` (nested dicts compared recursively)."""
    out = []
    for key, want in expected.items():
        name = f"{prefix}{key}"
        if key not in saved:
            out.append(f"{name}: missing in checkpoint (expected {want!r})")
        elif isinstance(want, dict) and isinstance(saved[key], dict):
            out.extend(config_mismatches(saved[key], want, prefix=f"{name}."))
        elif saved[key] != want:
            out.append(f"{name}: checkpoint has {saved[key]!r}, expected {want!r}")
    return out


def load_policy_files(run_dir: str | Path, expected: dict | None = None) -> tuple[dict, dict]:
    """(config, tensors) of a run directory, verified.

    Refuses (CheckpointError, with the reason) a missing file, another schema version or kind, a
    config whose own digest is missing or differs, a weights file whose SHA-256 or tensor manifest
    differs from config.json, and any key of ``expected`` (nested dict) whose value differs from the
    saved config.
    """
    run_dir = Path(run_dir)
    cfg = read_json(run_dir / CONFIG_FILE)
    if cfg.get("kind") != KIND:
        raise CheckpointError(
            f"{run_dir / CONFIG_FILE} is not an arm_imitation policy config (kind={cfg.get('kind')!r})"
        )
    if cfg.get("schema_version") != SCHEMA_VERSION:
        raise CheckpointError(
            f"{run_dir}: checkpoint schema version {cfg.get('schema_version')!r} is not "
            f"supported (this version reads {SCHEMA_VERSION}); retrain the policy"
        )
    _check_digest(run_dir, cfg)
    for key, kind in (("weights_sha256", str), ("tensors", dict), ("method", str), ("weights_file", str)):
        if not isinstance(cfg.get(key, WEIGHTS_FILE if key == "weights_file" else None), kind):
            raise CheckpointError(f"{run_dir / CONFIG_FILE}: {key!r} is missing or not a {kind.__name__}")
    if cfg.get("weights_file", WEIGHTS_FILE) != WEIGHTS_FILE:
        raise CheckpointError(f"{run_dir / CONFIG_FILE}: weights_file must be {WEIGHTS_FILE!r}")
    bad = config_mismatches(cfg, expected or {})
    if bad:
        raise CheckpointError(f"{run_dir}: checkpoint does not match what was asked for: " + "; ".join(bad))
    tensors = _tensors_checked(run_dir / WEIGHTS_FILE, cfg["weights_sha256"], cfg["tensors"], "policy weights")
    return cfg, tensors


def save_resume(run_dir: str | Path, tensors: dict[str, torch.Tensor], state: dict) -> None:
    """Resumable training state: tensors (model, optimizer, RNG) + JSON state (step, history, ...)."""
    run_dir = Path(run_dir)
    data = tensors_to_bytes(tensors)
    atomic_write_bytes(run_dir / RESUME_WEIGHTS, data)
    atomic_write_json(
        run_dir / RESUME_FILE,
        dict(state, schema_version=SCHEMA_VERSION, tensors_sha256=sha256_bytes(data), tensors=manifest(tensors)),
    )


def load_resume(run_dir: str | Path) -> tuple[dict, dict]:
    """(state, tensors) written by save_resume, verified like load_policy_files."""
    run_dir = Path(run_dir)
    state = read_json(run_dir / RESUME_FILE, "resume state")
    if state.get("schema_version") != SCHEMA_VERSION:
        raise CheckpointError(
            f"{run_dir / RESUME_FILE}: schema version {state.get('schema_version')!r} "
            f"is not supported (expected {SCHEMA_VERSION})"
        )
    tensors = _tensors_checked(
        run_dir / RESUME_WEIGHTS, state.get("tensors_sha256", ""), state.get("tensors"), "resume state"
    )
    return state, tensors
