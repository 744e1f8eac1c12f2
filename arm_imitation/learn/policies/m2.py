"""The stabilizable Koopman policy (policy kind ``m2``): build, loss, least-squares start, numpy policy.

The model is :class:`arm_imitation.koopman.m2.M2` (z⁺ = A z + B v, u = α(x, v), A + BK = A_CL Schur);
the deployed torque is u = α(x, K φ(x)) (Section 5). Everything works in normalised units
(x_n = x / x_scale, u_n = u / u_scale). The module-level functions are this kind's entry in
:mod:`arm_imitation.learn.policies`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from arm_imitation.koopman.alpha import NumpyAlpha
from arm_imitation.koopman.m2 import M2, M2Config
from arm_imitation.koopman.nets import NumpyMLP


def model_fields(settings) -> dict:
    """M2Config fields of a run (JSON-ready), from its TrainSettings."""
    alpha = {
        "kind": settings.alpha,
        "hidden": [20, 20],
        "activation": "tanh",
        "s_max": settings.s_max,
        "s_mode": settings.s_mode,
        "anchored": True,
        "use_u_eq": bool(settings.linear_offset),
    }
    return {
        "n_models": settings.candidates,
        "n_x": 4,
        "n_u": 2,
        "n_z": settings.n_z,
        "hidden": [50, 50],
        "activation": "relu",
        "eps": 1e-8,
        "alpha_rec": 1e3,
        "decoder": settings.decoder,
        "anchor_decoder": True,
        "init_range": [0.0, 1.0],
        "seed": settings.seed,
        "gain": "S",
        "alpha": alpha,
        "c1": settings.c1,
        "c2": settings.c2,
        "c3": settings.c3,
        "c4": settings.c4,
        "reduction": "mean",
        "rho_bound": settings.rho_bound,
        "lyapunov": "fitted" if settings.lyapunov_q == "plant" else "identity",
    }


def build(config: dict) -> M2:
    """Fresh M2 of a run config, with the data's holding torque u_eq_n as α's equilibrium."""
    model = M2(M2Config(**dict(config["model"])))
    model.alpha.set_u_eq(torch.tensor(config["u_eq_n"], dtype=torch.float64))
    return model


def loss_fn(model: M2, batch: dict[str, torch.Tensor], losses=None):
    """Closure of M2's per-model loss terms on ``batch``: Eq. 26 plus the torque-space term on a
    padded batch (``losses`` None), or :func:`arm_imitation.koopman.multistep.loss_terms` with the
    :class:`~arm_imitation.koopman.multistep.StepLosses` ``losses`` on a masked batch."""
    if losses is None:
        return lambda: model.loss_terms(batch["X"], batch["mask"], U=batch["U"], U_label=batch["U_label"])
    from arm_imitation.koopman.multistep import loss_terms

    return lambda: loss_terms(model, batch, losses)


def torque_fn(model: M2):
    """x_n (E, P, n_x) -> u_n = α(x_n, K φ(x_n)) (E, P, m), differentiable in the parameters, with K
    computed once (call it again after a parameter update)."""
    return model.policy_fn()


@torch.no_grad()
def torch_policy(model: M2, x_n: torch.Tensor) -> torch.Tensor:
    """u_n = α(x_n, K φ(x_n)): (E, P, n_x) -> (E, P, m)."""
    return model.policy(x_n)


@torch.no_grad()
def closed_loop(model: M2, x0_n: np.ndarray, T: int) -> np.ndarray:
    """The model's own closed loop x̂_t = φ_L(A_CLᵗ φ(x̂_0)), t = 0..T−1, of model 0 in normalised
    units: x0_n (B, n_x) -> (B, T, n_x)."""
    x0 = torch.from_numpy(np.ascontiguousarray(x0_n, dtype=np.float64))[None]
    return model.simulate(x0.expand(model.n_models, *x0.shape[1:]), T)[0].numpy()


@dataclass(frozen=True)
class FastM2:
    """u_n = α(x_n, K φ(x_n)) in numpy with cached K (m, N), P (N, N) and networks (model 0)."""

    phi: NumpyMLP | None
    phi0: np.ndarray | None
    K: np.ndarray
    P: np.ndarray | None
    alpha: NumpyAlpha

    def encode(self, x: np.ndarray) -> np.ndarray:
        """φ(x_n) = [x_n ; φ_NN(x_n) − φ_NN(0)]: (B, n) -> (B, N)."""
        if self.phi is None:
            return x
        return np.concatenate([x, self.phi(x) - self.phi0], axis=-1)

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        z = self.encode(x)
        return self.alpha(x, z @ self.K.T), z


@torch.no_grad()
def fast_policy(config: dict, model: M2) -> FastM2:
    """Numpy fast path of model 0: K and the Lyapunov P cached, networks exported."""
    from arm_imitation.errors import StabilityError
    from arm_imitation.koopman.converse import lyapunov_P

    _, _, K, A_cl = (t[0].numpy().copy() for t in model.matrices())
    try:
        P = lyapunov_P(A_cl, model.lyapunov_weight()[0].numpy())
    except (StabilityError, np.linalg.LinAlgError):  # not certifiable: the policy then reports no Lyapunov value
        P = None
    emb = model.embedding
    phi = emb.net.numpy() if emb.net is not None else None
    phi0 = phi(np.zeros((1, emb.n_x)))[0] if phi is not None else None
    return FastM2(phi, phi0, K, P, model.alpha.numpy())


@torch.no_grad()
def init_from_data(model: M2, batch: dict[str, torch.Tensor], rho_max: float = 0.99, ridge: float = 1e-6) -> None:
    """Least-squares start for M2's linear part, given its (random) φ and α.

    (A, B) from z̃_{t+1} ≈ A z̃_t + B ṽ_t, K from ṽᴸ_t ≈ K z̃_t, then A_CL = A + BK shrunk to
    ρ ≤ rho_max · rho_bound and A := A_CL − BK, written through the converse parameterisation. A learned
    decoder starts as the exact projection (see init_decoder_as_projection). On a masked batch
    (``learn.batches``) the transitions are its ``ident`` ones and K fits its ``labelled`` samples;
    on a padded batch every valid transition and sample.
    """
    init_decoder_as_projection(model)
    from arm_imitation.koopman.converse import least_squares_A, least_squares_AB, shrink_to_schur

    X, mask = batch["X"], batch["mask"]
    Z = model.encode(X)
    V, VL = model.alpha.inverse(X, batch["U"]), model.alpha.inverse(X, batch["U_label"])
    pair = batch["ident"][..., :-1] if "ident" in batch else mask[..., 1:] & mask[..., :-1]
    labelled = batch.get("labelled", mask)
    E = X.shape[0]
    flat = lambda t, msk: t[msk].reshape(E, -1, t.shape[-1])  # noqa: E731
    z0, z1, v0 = flat(Z[:, :, :-1], pair), flat(Z[:, :, 1:], pair), flat(V[:, :, :-1], pair)
    A, B = least_squares_AB(z0, v0, z1, ridge)
    K = least_squares_A(flat(Z, labelled), flat(VL, labelled), ridge)  # (E, m, N): vᴸ ≈ K z
    A_cl = shrink_to_schur(A + B @ K, rho_max * model.config.rho_bound)
    model.set_matrices(A_cl - B @ K, B, K)


@torch.no_grad()
def init_decoder_as_projection(model: torch.nn.Module) -> bool:
    """Make a learned ReLU decoder φ_L compute the exact left inverse [I 0] (x = relu(x) − relu(−x)
    through 2n pass-through units); its other units keep their random input weights and start with
    zero output weights, free to learn. Returns False (no-op) for a projection decoder."""
    net = getattr(model.decoder, "net", None)
    if net is None or len(net.weights) < 2 or net.activation != "relu":
        return False
    n = model.config.n_x
    if min(w.shape[-1] for w in net.weights[:-1]) < 2 * n:
        return False
    eye = torch.eye(n, dtype=torch.float64)
    first, last = net.weights[0], net.weights[-1]
    first[:, :, : 2 * n] = 0.0
    first[:, :n, :n], first[:, :n, n : 2 * n] = eye, -eye
    for w, b in zip(net.weights[1:-1], net.biases[1:-1]):
        w[:, : 2 * n, :] = 0.0
        w[:, :, : 2 * n] = 0.0
        w[:, : 2 * n, : 2 * n] = torch.eye(2 * n, dtype=torch.float64)
        b[:, :, : 2 * n] = 0.0
    net.biases[0][:, :, : 2 * n] = 0.0
    last.zero_()
    last[:, :n, :], last[:, n : 2 * n, :] = eye, -eye
    net.biases[-1].zero_()
    return True
