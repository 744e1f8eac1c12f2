"""Physical plausibility of a recorded demonstration against the plant it claims to come from.

A file can be intact (every CRC and digest right) and still hold values no arm produced: one sample
of q = 1e6 rad trains, certifies and then fails on the arm. :func:`check_record` bounds every sample:

* joint angles q (``/joint_states`` position) within the MJCF joint range plus ``angle_margin`` rad
  (the simulator's limits are soft, so a recording may overshoot a little);
* joint speeds q̇ (``/joint_states`` velocity) within ``speed_factor`` × ``speed_limit`` rad/s. The
  arm's MJCF has no velocity limit, so the limit is stated here: 2π rad/s (one turn per second,
  about five times the fastest joint speed a LASA reference asks of the default arm);
* torques τ (``/joint_states`` effort) and the expert's labels (``/expert/effort``) within
  ``torque_factor`` × the actuator limits (both are clipped to the limits when recorded).

The error, :class:`~arm_imitation.errors.ImplausibleDataError`, names the file, topic, field, step,
joint, value and bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from arm_imitation.errors import ConfigError, ImplausibleDataError


@dataclass(frozen=True)
class PlausibilityLimits:
    """angle_margin rad; speed_limit rad/s; speed_factor and torque_factor dimensionless multiples."""

    angle_margin: float = 0.5
    speed_limit: float = 2 * math.pi
    speed_factor: float = 5.0
    torque_factor: float = 1.5

    def __post_init__(self) -> None:
        values = (self.angle_margin, self.speed_limit, self.speed_factor, self.torque_factor)
        if not all(math.isfinite(v) and v > 0 for v in values):
            raise ConfigError(f"plausibility limits must be finite and > 0, got {self}")


def joint_bounds(model, limits: PlausibilityLimits) -> np.ndarray:
    """(2, 2) [lo, hi] rad per joint: the MJCF range ± margin (±inf for an unlimited joint)."""
    rng = np.asarray(model.jnt_range[:2], dtype=np.float64).copy()
    limited = np.asarray(model.jnt_limited[:2], dtype=bool) & (rng[:, 0] < rng[:, 1])
    rng[~limited] = (-np.inf, np.inf)
    return rng + np.array([-limits.angle_margin, limits.angle_margin])


def _first_outside(values: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[int, int] | None:
    bad = (values < lo) | (values > hi)
    if not bad.any():
        return None
    step, joint = np.argwhere(bad)[0]
    return int(step), int(joint)


def check_record(record, plant, source: str, limits: PlausibilityLimits = PlausibilityLimits()) -> None:
    """ImplausibleDataError for the first sample of ``record`` (a DemoRecord) outside the bounds of
    ``plant`` (a :class:`~arm_imitation.sim.plant.Plant`); ``source`` names the file."""
    names = list(record.metadata.get("joint_names") or ("joint 0", "joint 1"))
    q_lim = joint_bounds(plant.model, limits)
    v_lim = np.full(2, limits.speed_factor * limits.speed_limit)
    t_lim = limits.torque_factor * np.asarray(plant.torque_limits, dtype=np.float64)
    checks = (
        ("/joint_states", "position", record.q, q_lim[:, 0], q_lim[:, 1], "rad"),
        ("/joint_states", "velocity", record.qd, -v_lim, v_lim, "rad/s"),
        ("/joint_states", "effort", record.tau, -t_lim, t_lim, "N·m"),
        ("/expert/effort", "effort", record.tau_expert, -t_lim, t_lim, "N·m"),
    )
    for topic, field, values, lo, hi, unit in checks:
        hit = _first_outside(np.asarray(values), lo, hi)
        if hit is not None:
            step, j = hit
            raise ImplausibleDataError(
                f"{source}: {topic} {field} at step {step}, joint {names[j]!r}: {values[step, j]:.6g} {unit} is "
                f"outside the plausible range [{lo[j]:.6g}, {hi[j]:.6g}] {unit} for this arm; "
                "the file does not hold a physical recording"
            )
