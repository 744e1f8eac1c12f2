"""Computed-torque expert and the zero-order-hold episode simulation in MuJoCo.

Control law at control step k (time t_k = k T, measured state q, qd), torque held for [t_k, t_k+1]:

    a_k   = (qd_ref[k+1] - qd_ref[k]) / T + kp (q_ref[k] - q) + kd (qd_ref[k] - qd)
    tau_k = mj_inverse(q_m, qd_m, qacc = a_k),  q_m = q + qd T/2 + a_k T^2/8,  qd_m = qd + a_k T/2

i.e. the computed-torque law (M(q) a + bias(q, qd) - passive(qd)) evaluated at the state predicted
for the middle of the hold interval. The feedforward acceleration is the reference's mean
acceleration over the interval, so a perfectly tracked state lands on the reference velocity (and,
to trapezoidal accuracy, position) at t_k+1; the midpoint evaluation averages the gravity and
Coriolis terms over the interval to second order. Measured on all 30 x 7 LASA demos (vertical
board, T = 0.05 s) it cuts the worst RMS tracking error from 0.97 mm (law evaluated at the sampled
state) to 0.27 mm, and the worst peak error from 2.06 to 0.61 mm.

Gains are in acceleration units (kp in 1/s^2, kd in 1/s): the same error dynamics at every pose;
kp = 100, kd = 20 is critically damped at 10 rad/s and stable under the 20 Hz hold (discrete error
poles 0.70 and 0.18).

Each step records the *measured* state and the torque actually *applied* (clipped to the actuator
limits, plus optional injected noise), together with the expert's noise-free label.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from arm_imitation.errors import ConfigError, TorqueSaturationError
from arm_imitation.sim.arm import check_warnings

if TYPE_CHECKING:  # the config is read without MuJoCo (e.g. for the command line's help)
    from arm_imitation.sim.plant import Plant
    from arm_imitation.task.reference import JointReference

SATURATION_POLICIES = ("clip", "raise")


@dataclass(frozen=True)
class ExpertConfig:
    """Gains ``kp`` (1/s^2), ``kd`` (1/s), ``control_period`` (s) and what to do on saturation."""

    kp: float = 100.0
    kd: float = 20.0
    control_period: float = 0.05
    on_saturation: str = "clip"

    def __post_init__(self) -> None:
        for name in ("kp", "kd", "control_period"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"{name} must be finite and > 0, got {value!r}")
        if self.on_saturation not in SATURATION_POLICIES:
            raise ConfigError(f"on_saturation must be one of {list(SATURATION_POLICIES)}, got {self.on_saturation!r}")

    def substeps(self, timestep: float) -> int:
        """Physics steps per control period; the period must be a whole multiple of ``timestep``."""
        n = int(round(self.control_period / timestep))
        if n < 1 or abs(n * timestep - self.control_period) > 1e-9:
            raise ConfigError(
                f"control_period {self.control_period} s must be a whole multiple of the physics timestep {timestep} s"
            )
        return n

    def as_dict(self) -> dict:
        """JSON-serialisable description (for file metadata)."""
        return {
            "kp": self.kp,
            "kd": self.kd,
            "units": "kp 1/s^2, kd 1/s (acceleration units)",
            "law": "a = qdd_ff + kp (q_ref - q) + kd (qd_ref - qd); "
            "tau = mj_inverse(q + qd T/2 + a T^2/8, qd + a T/2, a)",
            "feedforward": "mean reference acceleration over the hold interval",
            "on_saturation": self.on_saturation,
        }


@dataclass
class Episode:
    """One simulated episode, N control steps: ``t`` (N,) s; ``q`` rad, ``qd`` rad/s, ``tau`` N m
    applied, ``tau_expert`` N m noise-free label, ``ee`` / ``ee_ref`` m, each (N, 2).

    ``peak_ratio`` (2,): max |unclipped expert torque| / limit per joint; ``saturated_steps``: steps
    where the expert's torque had to be clipped; ``clipped_steps``: steps where expert + noise was.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    tau_expert: np.ndarray
    ee: np.ndarray
    ee_ref: np.ndarray
    peak_ratio: np.ndarray
    saturated_steps: int
    clipped_steps: int

    @property
    def tracking_error(self) -> np.ndarray:
        """(N,) m, distance between measured and reference end-effector."""
        return np.linalg.norm(self.ee - self.ee_ref, axis=1)

    @property
    def rms_error(self) -> float:
        """Root-mean-square tracking error (m) over the episode."""
        return float(np.sqrt(np.mean(self.tracking_error**2)))

    @property
    def final_error(self) -> float:
        """Distance (m) of the last measured end-effector from the last reference point (the goal)."""
        return float(self.tracking_error[-1])


class ComputedTorqueExpert:
    """Computed-torque controller for a :class:`Plant` (owns a scratch ``MjData`` for mj_inverse)."""

    def __init__(self, plant: Plant, config: ExpertConfig = ExpertConfig()) -> None:
        import mujoco

        self._inverse = mujoco.mj_inverse
        self.plant = plant
        self.config = config
        self.substeps = config.substeps(plant.model.opt.timestep)
        self.limits = plant.torque_limits
        self._scratch = mujoco.MjData(plant.model)

    def torque(self, q: np.ndarray, qd: np.ndarray, qacc: np.ndarray) -> np.ndarray:
        """Joint torque (2,) N m that produces acceleration ``qacc`` (2,) rad/s^2 at state (q, qd)."""
        d = self._scratch
        d.qpos[:] = q
        d.qvel[:] = qd
        d.qacc[:] = qacc
        self._inverse(self.plant.model, d)
        return d.qfrc_inverse.copy()

    def command(self, ref: JointReference, k: int, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Unclipped expert torque (2,) N m at step ``k`` for measured ``q``, ``qd`` (2,)."""
        qdd_ff = (ref.qd[k + 1] - ref.qd[k]) / self.config.control_period
        return self.command_at(ref.q[k], ref.qd[k], qdd_ff, q, qd)

    def command_at(self, q_ref, qd_ref, qdd_ff, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Unclipped torque (2,) N m of the law for one reference sample (q_ref, qd_ref (2,) rad, rad/s)
        and feed-forward acceleration qdd_ff (2,) rad/s² at the measured ``q``, ``qd`` (2,)."""
        cfg = self.config
        qacc = qdd_ff + cfg.kp * (q_ref - q) + cfg.kd * (qd_ref - qd)
        half = 0.5 * cfg.control_period
        return self.torque(q + half * qd + 0.5 * half**2 * qacc, qd + half * qacc, qacc)

    def label(self, ref: JointReference, k: int, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Expert torque clipped to the limits, and the unclipped torque, each (2,) N m."""
        raw = self.command(ref, k, q, qd)
        if self.config.on_saturation == "raise" and np.any(np.abs(raw) > self.limits):
            raise TorqueSaturationError(
                f"expert torque {raw.round(3).tolist()} N m exceeds limits {self.limits.tolist()} N m "
                f"at step {k} (t = {ref.t[k]:.2f} s)"
            )
        return np.clip(raw, -self.limits, self.limits), raw


def run_episode(
    expert: ComputedTorqueExpert,
    ref: JointReference,
    q0: np.ndarray,
    qd0: np.ndarray | None = None,
    noise: np.ndarray | None = None,
) -> Episode:
    """Simulate len(ref) - 1 control steps from (q0, qd0) (2,) under zero-order-hold torques.

    ``noise`` (N, 2) N m, optional, is added to the expert's label before clipping to the limits.
    Raises SimulationError on any MuJoCo warning and TorqueSaturationError if asked to.
    """
    from mujoco import mj_step as step

    plant, n = expert.plant, len(ref) - 1
    if noise is not None and np.shape(noise) != (n, 2):
        raise ConfigError(f"noise must have shape ({n}, 2), got {np.shape(noise)}")
    d = plant.new_data(q0, qd0)
    out = {k: np.empty((n, 2)) for k in ("q", "qd", "tau", "tau_expert", "ee")}
    peak, saturated, clipped = np.zeros(2), 0, 0
    for k in range(n):
        q, qd = d.qpos.copy(), d.qvel.copy()
        label, raw = expert.label(ref, k, q, qd)
        peak = np.maximum(peak, np.abs(raw) / expert.limits)
        saturated += int(np.any(label != raw))
        applied = label
        if noise is not None:
            applied = np.clip(label + noise[k], -expert.limits, expert.limits)
            clipped += int(np.any(applied != label + noise[k]))
        out["q"][k], out["qd"][k], out["tau"][k], out["tau_expert"][k] = q, qd, applied, label
        out["ee"][k] = plant.site_xy(d)
        d.ctrl[:] = applied
        step(plant.model, d, nstep=expert.substeps)
        check_warnings(d, f"control step {k}")
    return Episode(
        t=ref.t[:n].copy(),
        ee_ref=ref.y[:n].copy(),
        peak_ratio=peak,
        saturated_steps=saturated,
        clipped_steps=clipped,
        **out,
    )
