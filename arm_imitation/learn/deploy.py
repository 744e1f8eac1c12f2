"""Deployment interface for rollouts: ``load_policy(run_dir) -> Policy``; ``Policy.act(q, qd) -> tau``.

Pure numpy at call time: the gain K, the Lyapunov matrix P and every network's weights are extracted
once at load (from the verified checkpoint, through the same torch model that was trained) and
cached as float64 arrays, so a call costs a few small matmuls for a whole batch. At load, the numpy
path is checked against the torch model on random states and refused if they disagree.

Units: q (B, 2) rad, qd (B, 2) rad/s, tau (B, 2) N·m (unclipped; the plant's actuators clip).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from arm_imitation.errors import CheckpointError, DataShapeError
from arm_imitation.task.state import state_from_joints


class Policy:
    """A trained policy in physical units.

    Attributes: config (dict, the checkpoint's config.json), certificate (dict or None; M2 only),
    method ("m2" | "bc"), state_space ("joint" | "task"), x_scale (4,), u_scale (2,), u_eq (2,) N·m,
    K (2, N) and P (N, N) for M2 (normalised lifted coordinates; None for BC); model: the torch model
    the numpy path was exported from (None when not given), for :meth:`predict`.
    """

    def __init__(self, config: dict, fast, certificate: dict | None = None, model=None):
        self.config = config
        self.model = model
        self.certificate = certificate
        self.method = config["method"]
        self.state_space = config["state_space"]
        norm = config["normalization"]
        self.x_scale = np.asarray(norm["x_scale"], dtype=np.float64)
        self.u_scale = np.asarray(norm["u_scale"], dtype=np.float64)
        self.u_eq = np.asarray(config["u_eq"], dtype=np.float64)
        plant = config["plant"]
        self._q_goal = np.asarray(plant["q_goal"], dtype=np.float64)
        self._task_map = np.asarray(plant["task_map"], dtype=np.float64)
        self._fast = fast
        self.K = getattr(fast, "K", None)
        self.P = getattr(fast, "P", None)

    @staticmethod
    def _check(q, qd) -> tuple[np.ndarray, np.ndarray]:
        q = np.asarray(q, dtype=np.float64)
        qd = np.asarray(qd, dtype=np.float64)
        if q.ndim == 1:
            q, qd = q[None], qd[None]
        if q.shape != qd.shape or q.ndim != 2 or q.shape[1] != 2:
            raise DataShapeError(f"q and qd must both be (B, 2) (rad, rad/s), got {q.shape} and {qd.shape}")
        return q, qd

    def state(self, q, qd) -> np.ndarray:
        """Training state (B, 4) in physical units: [q − q_goal, q̇] or [y − y_goal, ẏ]."""
        q, qd = self._check(q, qd)
        return state_from_joints(q, qd, self.state_space, self._q_goal, self._task_map)

    def torque_from_state(self, x) -> np.ndarray:
        """tau (B, 2) N·m from the physical training state x (B, 4)."""
        x = np.asarray(x, dtype=np.float64)
        u_n, _ = self._fast(x / self.x_scale)
        return u_n * self.u_scale

    def act(self, q, qd) -> np.ndarray:
        """Policy torque tau (B, 2) N·m for joint angles q (B, 2) rad and velocities qd (B, 2) rad/s."""
        return self.torque_from_state(self.state(q, qd))

    def act_lifted(self, q, qd) -> tuple[np.ndarray, np.ndarray | None]:
        """(tau (B, 2) N·m, z = φ(x_n) (B, N); None for BC) from one pass of the networks."""
        u_n, z = self._fast(self.state(q, qd) / self.x_scale)
        return u_n * self.u_scale, z

    def lifted(self, q, qd) -> np.ndarray | None:
        """z = φ(x_n) (B, N) for M2; None for BC."""
        if self.method != "m2":
            return None
        return self._fast.encode(self.state(q, qd) / self.x_scale)

    def predict(self, x0, T: int) -> np.ndarray | None:
        """The model's own closed-loop prediction x̂_t = φ_L(A_CLᵗ φ(x̂_0)), t = 0..T−1, (B, T, 4) in
        physical training-state units, from x0 (B, 4); None for BC or without the torch model."""
        if self.model is None:
            return None
        from arm_imitation.learn import policies

        x0 = np.atleast_2d(np.asarray(x0, dtype=np.float64))
        pred = policies.kind(self.method).closed_loop(self.model, x0 / self.x_scale, int(T))
        return None if pred is None else pred * self.x_scale

    def lyapunov(self, q, qd) -> np.ndarray:
        """zᵀ P z (B,) for M2 (P from the certificate, P − A_CLᵀ P A_CL ≻ 0); NaN for BC."""
        q, qd = self._check(q, qd)
        if self.P is None:
            return np.full(q.shape[0], np.nan)
        z = self.lifted(q, qd)
        return np.einsum("bi,ij,bj->b", z, self.P, z)

    def check_compatible(self, metadata: dict, atol: float = 1e-9) -> None:
        """Refuse (CheckpointError) a demo/plant whose shape, variant, joints, goal or period differ."""
        plant = self.config["plant"]
        bad = []
        for key in ("shape", "variant", "joint_names"):
            if key in metadata and metadata[key] != plant[key] and list(metadata[key]) != list(plant[key]):
                bad.append(f"{key}: policy {plant[key]!r}, demo {metadata[key]!r}")
        for key in ("q_goal", "goal_xy", "torque_limits", "control_period"):
            if key in metadata and not np.allclose(metadata[key], plant[key], rtol=0, atol=atol):
                bad.append(f"{key}: policy {plant[key]!r}, demo {metadata[key]!r}")
        if bad:
            raise CheckpointError("policy was trained on another plant/shape: " + "; ".join(bad))


def numpy_policy(config: dict, model):
    """The deployed numpy Policy of the model being trained (no certificate; for rollouts on the arm)."""
    from arm_imitation.learn import policies

    return Policy(config, policies.kind(config["method"]).fast_policy(config, model))


def load_policy(run_dir: str | Path, expected: dict | None = None, verify: bool = True) -> Policy:
    """Load a run directory written by train-policy.

    expected: optional nested dict of config values that must match (e.g. {"method": "m2",
    "plant": {"variant": "vertical"}}); any difference raises CheckpointError listing it. The
    config's own digest, its fields (:func:`~arm_imitation.learn.config_checks.run_config_problems`), and
    the weights' SHA-256 and tensor manifest are always checked. verify: compare the numpy fast path
    with the torch model on random states (refuse if they differ by > 1e-9 relative). An M2 run's
    certificate.json is required and recomputed from the weights: any stored number, matrix or the
    certified flag that disagrees is refused (CheckpointError listing each).
    """
    from arm_imitation.learn import policies
    from arm_imitation.learn.checkpoint import load_policy_files, read_json
    from arm_imitation.learn.config_checks import run_config_problems
    from arm_imitation.learn.metrics import certificate_problems

    run_dir = Path(run_dir)
    config, tensors = load_policy_files(run_dir, expected)
    bad = run_config_problems(config)
    if bad:
        raise CheckpointError(f"{run_dir / 'config.json'} has invalid fields: " + "; ".join(bad))
    model = policies.rebuild(config, tensors)
    fast = policies.kind(config["method"]).fast_policy(config, model)
    if verify:
        policies.verify_fast(config, model, fast)
    cert = None
    if config["method"] == "m2":
        path = run_dir / "certificate.json"
        cert = read_json(path, "certificate")
        bad = certificate_problems(cert, model)
        if bad:
            raise CheckpointError(
                f"{path} does not belong to this checkpoint or was edited (recomputed from the weights): "
                + "; ".join(bad)
            )
    return Policy(config, fast, cert, model)
