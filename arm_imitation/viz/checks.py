"""Input checks of the Rerun observer: batch descriptions, step arrays and entity-path uniqueness."""

from __future__ import annotations

import warnings

import numpy as np

from arm_imitation.errors import ConfigError, DataShapeError
from arm_imitation.sim.observer import RolloutBatchInfo, RolloutStep


def check_info(info: RolloutBatchInfo) -> None:
    """Names non-empty and unique; goal_xy, torque_limits (2,); demo_ee (T, 2) metres or empty."""
    if not info.names or len(set(info.names)) != len(info.names):
        raise ConfigError(f"RolloutBatchInfo.names must be non-empty and unique, got {info.names!r}")
    for name, arr, shape in (("goal_xy", info.goal_xy, (2,)), ("torque_limits", info.torque_limits, (2,))):
        if np.shape(arr) != shape:
            raise DataShapeError(f"RolloutBatchInfo.{name} must have shape {shape}, got {np.shape(arr)}")
    demo = np.asarray(info.demo_ee, dtype=np.float64)
    if demo.size and (demo.ndim != 2 or demo.shape[1] != 2):
        raise DataShapeError(f"RolloutBatchInfo.demo_ee must be (T, 2) metres or empty, got {demo.shape}")


def check_step(step: RolloutStep, n: int, nbody: int) -> None:
    """Every array of ``step`` has the shape of a batch of ``n`` rollouts of an ``nbody``-body model."""
    expected = {
        "q": (n, 2),
        "qd": (n, 2),
        "tau": (n, 2),
        "ee": (n, 2),
        "xpos": (n, nbody, 3),
        "xquat": (n, nbody, 4),
        "lyapunov": (n,),
    }
    for name, shape in expected.items():
        if np.shape(getattr(step, name)) != shape:
            raise DataShapeError(
                f"RolloutStep.{name} must have shape {shape} (B={n} rollouts, "
                f"nbody={nbody}), got {np.shape(getattr(step, name))}"
            )


def unique_paths(roots: list[str], taken: set[str]) -> list[str]:
    """``roots`` with ``_2``, ``_3``... appended where a path is already ``taken`` (warns): logging
    the same label and names twice must not abort an evaluation."""
    taken, out = set(taken), []
    for root in roots:
        unique, n = root, 1
        while unique in taken:
            n += 1
            unique = f"{root}_{n}"
        taken.add(unique)
        out.append(unique)
    if out != roots:
        warnings.warn(
            f"rollout entity paths already used in this recording; logging as {out}", RuntimeWarning, stacklevel=4
        )
    return out
