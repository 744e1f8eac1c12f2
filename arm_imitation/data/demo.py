"""DemoRecord: one recorded demonstration as typed arrays (pure numpy; no mcap import).

Stored on disk by :mod:`arm_imitation.data.writer`. Time scheme: ``t[k] = k * control_period`` exactly
(float64 ``np.arange(T) * control_period``, see :func:`time_grid`), so time round-trips bitwise.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from arm_imitation.errors import ConfigError

REQUIRED_METADATA_KEYS: tuple[str, ...] = (
    "shape",  # LASA shape name, e.g. "Angle"
    "demo_index",  # LASA demo k, 0..6
    "episode",  # episode tag: "clean" or e.g. "noise0", "perturb1", "goal2"
    "control_period",  # s, float > 0; t[k] = k * control_period
    "physics_timestep",  # s, MuJoCo timestep
    "workspace_origin",  # [x, y] m, workspace point of the LASA origin (the goal)
    "workspace_scale",  # m per LASA mm
    "goal_xy",  # [x, y] m, end-effector goal
    "q_goal",  # [q1, q2] rad, joint goal
    "variant",  # arm variant, e.g. "vertical" / "table"
    "expert_gains",  # {"kp": ..., "kd": ...} or similar, JSON
    "joint_names",  # [name1, name2], names in JointState messages
    "torque_limits",  # [tau1_max, tau2_max] N·m
    "package_version",  # arm_imitation.__version__
    "seed",  # int RNG seed of the episode
    "noise_std",  # [s1, s2] N·m torque-noise std (0 for clean)
)
"""Keys that every DemoRecord.metadata must contain (values: any JSON)."""

ARRAY_FIELDS: tuple[str, ...] = ("q", "qd", "tau", "tau_expert", "ee", "ee_ref")
"""The (T, 2) float64 fields of DemoRecord, in order."""


def _to_json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, tuple):
        return list(obj)
    raise TypeError(f"metadata value of type {type(obj).__name__} is not JSON-serializable")


def canonical_json(value: Any) -> str:
    """Deterministic JSON (sorted keys, no NaN/inf; numpy scalars/arrays become numbers/lists).

    Python floats are written with ``repr`` and so parse back to the identical float64.
    """
    try:
        return json.dumps(
            value, sort_keys=True, allow_nan=False, default=_to_json_default, separators=(",", ":"), ensure_ascii=False
        )
    except ValueError as exc:
        raise ConfigError(f"metadata must not contain NaN or infinity: {exc}") from exc


def time_grid(n_steps: int, control_period: float) -> np.ndarray:
    """The only time vector a DemoRecord accepts: ``np.arange(n_steps) * control_period``, (T,) s."""
    return np.arange(int(n_steps), dtype=np.float64) * float(control_period)


def normalize_metadata(metadata: Any) -> dict[str, Any]:
    """JSON round trip of ``metadata`` (tuples -> lists, numpy -> Python), checked for required keys."""
    if not isinstance(metadata, dict):
        raise ConfigError(f"metadata must be a dict, got {type(metadata).__name__}")
    try:
        text = canonical_json(metadata)
        text.encode("utf-8")
    except (TypeError, UnicodeEncodeError) as exc:
        raise ConfigError(f"metadata cannot be stored as UTF-8 JSON: {exc}") from exc
    norm = json.loads(text)
    missing = [k for k in REQUIRED_METADATA_KEYS if k not in norm]
    if missing:
        raise ConfigError(f"metadata is missing required keys {missing}; required: {list(REQUIRED_METADATA_KEYS)}")
    names = norm["joint_names"]
    if not (isinstance(names, list) and len(names) == 2 and all(isinstance(n, str) and n for n in names)):
        raise ConfigError(f"metadata['joint_names'] must be 2 non-empty strings, got {names!r}")
    dt = norm["control_period"]
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not (math.isfinite(dt) and dt > 0):
        raise ConfigError(f"metadata['control_period'] must be a positive number of seconds, got {dt!r}")
    return norm


def _check_array(name: str, value: Any, n_steps: int) -> np.ndarray:
    arr = np.asarray(value)
    if arr.dtype != np.float64:
        raise ConfigError(f"DemoRecord.{name} must be float64, got {arr.dtype}")
    if arr.shape != (n_steps, 2):
        raise ConfigError(f"DemoRecord.{name} must have shape ({n_steps}, 2), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.argwhere(~np.isfinite(arr))[0, 0])
        raise ConfigError(f"DemoRecord.{name} has a non-finite value at step {bad}")
    return np.ascontiguousarray(arr)


@dataclass(eq=False)
class DemoRecord:
    """One demonstration episode sampled at the control period.

    metadata:   JSON-serializable dict with at least :data:`REQUIRED_METADATA_KEYS` (normalized by a
                JSON round trip, so it equals what the reader returns).
    t:          (T,) s, must equal ``time_grid(T, metadata["control_period"])`` bitwise.
    q, qd:      (T, 2) measured joint angles (rad) and velocities (rad/s).
    tau:        (T, 2) N·m torque actually applied over [t_k, t_k + dt) (zero-order hold).
    tau_expert: (T, 2) N·m expert's noise-free torque label.
    ee:         (T, 2) m measured end-effector xy.
    ee_ref:     (T, 2) m reference end-effector xy.
    mjcf_xml:   the exact MJCF XML used.
    """

    metadata: dict[str, Any]
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    tau_expert: np.ndarray
    ee: np.ndarray
    ee_ref: np.ndarray
    mjcf_xml: str = field(repr=False)

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Check (and normalise) every field; raises ConfigError naming the field. Idempotent."""
        self.metadata = normalize_metadata(self.metadata)
        t = np.asarray(self.t)
        if t.dtype != np.float64 or t.ndim != 1 or t.size < 1:
            raise ConfigError(f"DemoRecord.t must be a float64 (T,) array with T >= 1, got {t.dtype} {t.shape}")
        grid = time_grid(t.size, self.metadata["control_period"])
        if not np.array_equal(t, grid):
            bad = int(np.argmax(t != grid))
            raise ConfigError(
                f"DemoRecord.t must equal np.arange(T) * control_period exactly "
                f"(time_grid); first mismatch at step {bad}: {t[bad]!r} != {grid[bad]!r}"
            )
        self.t = np.ascontiguousarray(t)
        for name in ARRAY_FIELDS:
            setattr(self, name, _check_array(name, getattr(self, name), t.size))
        if not isinstance(self.mjcf_xml, str) or not self.mjcf_xml.strip():
            raise ConfigError("DemoRecord.mjcf_xml must be a non-empty XML string")
        try:
            self.mjcf_xml.encode("utf-8")
        except UnicodeEncodeError as exc:
            raise ConfigError(f"DemoRecord.mjcf_xml is not encodable as UTF-8: {exc}") from exc

    @property
    def n_steps(self) -> int:
        """T, the number of control steps."""
        return int(self.t.size)

    @property
    def joint_names(self) -> list[str]:
        """The two joint names, from metadata["joint_names"]."""
        return list(self.metadata["joint_names"])

    def equals(self, other: DemoRecord) -> bool:
        """Exact equality: metadata, MJCF text, and every array bitwise (incl. the sign of zeros)."""
        if self.metadata != other.metadata or self.mjcf_xml != other.mjcf_xml:
            return False
        return all(
            getattr(self, f).shape == getattr(other, f).shape
            and getattr(self, f).tobytes() == getattr(other, f).tobytes()
            for f in ("t",) + ARRAY_FIELDS
        )
