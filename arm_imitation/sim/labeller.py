"""The computed-torque expert as a labeller of visited states and as a time-indexed batch policy.

:class:`ExpertLabeller` gives the expert's corrective torque at a state the learner visited at
control step k, ``label(k, q, qd) = clip(expert.command(ref, k, q, qd))``, with the reference's last
sample held (at the goal, at rest, no feed-forward) past its end: the on-policy (DAgger) label. On
the recorded states of a demo it reproduces the recorded labels exactly. :class:`TimeIndexedExpert`
is the same law as a :class:`~arm_imitation.sim.plant.TorquePolicy` for lock-step batches: call j of
``act`` is control step k0 + j, so the evaluation can run the demonstrator through exactly the
learner's scenarios ("the expert row"). It uses the nominal arm's inverse dynamics (it does not know
a mass / damping mismatch). Units: q rad, qd rad/s (B, 2) or (2,), torques N·m.
"""

from __future__ import annotations

import numpy as np

from arm_imitation.errors import ConfigError, DataShapeError
from arm_imitation.sim.expert import ComputedTorqueExpert
from arm_imitation.task.reference import JointReference

LABEL_MODES = ("time", "phase")


class ExpertLabeller:
    """Labels of visited states by ``expert`` tracking ``ref`` (see the module docstring)."""

    def __init__(self, expert: ComputedTorqueExpert, ref: JointReference) -> None:
        self.expert, self.ref = expert, ref
        self._last = len(ref) - 2  # the last step k with a (k, k+1) pair of reference samples

    def command(self, k: int, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Unclipped expert torque (2,) at step k for the measured q, qd (2,)."""
        if k <= self._last:
            return self.expert.command(self.ref, int(k), q, qd)
        zero = np.zeros(2)
        return self.expert.command_at(self.ref.q[-1], zero, zero, q, qd)

    def label(self, k: int, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """The expert's torque (2,) at step k, clipped to the actuator limits."""
        return np.clip(self.command(k, q, qd), -self.expert.limits, self.expert.limits)

    def nearest_index(self, q: np.ndarray, qd: np.ndarray, k_hint: int, window: int = 10, vel_weight: float = 0.01):
        """The reference index within ±``window`` of ``k_hint`` nearest to (q, qd) (2,) in
        |q − q_ref|² + vel_weight·|q̇ − q̇_ref|²."""
        last = len(self.ref) - 1
        k = min(int(k_hint), last)
        lo, hi = max(0, k - window), min(last, k + window)
        d = ((self.ref.q[lo : hi + 1] - q) ** 2).sum(1) + vel_weight * ((self.ref.qd[lo : hi + 1] - qd) ** 2).sum(1)
        return lo + int(np.argmin(d))

    def labels(self, q: np.ndarray, qd: np.ndarray, k0: int = 0, mode: str = "time") -> np.ndarray:
        """Labels (T, 2) of a visited trajectory q, qd (T, 2) whose sample t is step k0 + t.

        mode "time": the expert at the same step k0 + t. mode "phase": at the reference index nearest
        to the visited state, searched around the previous sample's index (starting at k0): a state
        that lags the reference is labelled as the demo at that state, not pulled ahead."""
        if mode not in LABEL_MODES:
            raise ConfigError(f"unknown label mode {mode!r}; valid: {list(LABEL_MODES)}")
        if not len(q):
            return np.zeros((0, 2))
        if mode == "time":
            return np.stack([self.label(k0 + t, q[t], qd[t]) for t in range(len(q))])
        out, k = [], int(k0)
        for t in range(len(q)):
            k = self.nearest_index(q[t], qd[t], k)
            out.append(self.label(k, q[t], qd[t]))
        return np.stack(out)


class TimeIndexedExpert:
    """The expert as a batched TorquePolicy: call j of ``act`` is step k0 + j for every row (k0 (B,)
    per-row start indices, then every row must stay alive; default 0 for any number of rows)."""

    method = "expert"

    def __init__(self, labeller: ExpertLabeller, k0=None) -> None:
        self.labeller, self.k0, self.j = labeller, None if k0 is None else np.asarray(k0, dtype=int), 0

    def act(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        q, qd = np.atleast_2d(q), np.atleast_2d(qd)
        k0 = np.zeros(len(q), dtype=int) if self.k0 is None else self.k0
        if len(k0) != len(q):
            raise DataShapeError(f"TimeIndexedExpert with per-row starts got {len(q)} rows, not {len(k0)}")
        out = np.stack([self.labeller.command(k + self.j, qi, qdi) for k, qi, qdi in zip(k0, q, qd)])
        self.j += 1
        return out
