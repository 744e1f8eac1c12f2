"""Training methods behind one interface: build a model from a run config, its loss on a batch, its
deployed torque policy (torch and a cached-numpy fast path), and the check that both agree.

Methods: "m2" (helper C's batched M2, α "coupling" or "linear") and "bc" (arm_imitation.learn.policies.bc).
Everything works in normalised units (x_n = x / x_scale, u_n = u / u_scale).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from arm_imitation.errors import CheckpointError, ConfigError
from arm_imitation.learn.deploy import NumpyMLP
from arm_imitation.learn.policies.bc import BC, BCConfig

METHODS = ("m2", "bc")


def build(config: dict) -> torch.nn.Module:
    """Fresh model of config["method"] from config["model"] (its dataclass fields) and config["u_eq_n"]."""
    method = config["method"]
    if method == "bc":
        return BC(BCConfig(**config["model"]))
    if method == "m2":
        from arm_imitation.koopman.models import make_model

        model = make_model("m2", dict(config["model"]))
        model.alpha.set_u_eq(torch.tensor(config["u_eq_n"], dtype=torch.float64))
        return model
    raise ConfigError(f"unknown method {method!r}; valid: {list(METHODS)}")


def rebuild(config: dict, tensors: dict[str, torch.Tensor]) -> torch.nn.Module:
    """Model of a saved config with its saved tensors (CheckpointError if they do not fit)."""
    try:
        model = build(config)
        model.load_state_dict(tensors, strict=True)
    except (RuntimeError, TypeError, KeyError, ConfigError) as exc:
        raise CheckpointError(
            f"checkpoint tensors/config do not rebuild a {config.get('method')!r} model: {exc}"
        ) from None
    return model.eval()


def expand(batch: dict[str, np.ndarray], n_models: int) -> dict[str, torch.Tensor]:
    """Padded numpy trajectories (B, T, ·) -> torch (E, B, T, ·) views for E models."""
    out = {}
    for key, val in batch.items():
        t = torch.from_numpy(np.ascontiguousarray(val))
        out[key] = t.expand(n_models, *t.shape)
    return out


def loss_fn(model: torch.nn.Module, method: str, batch: dict[str, torch.Tensor]):
    """Closure returning the per-model loss terms {name: (E,)} on ``batch`` (from :func:`expand`)."""
    if method == "bc":
        x, u, mask = batch["X"], batch["U_label"], batch["mask"]
        xs, us = x[mask], u[mask]
        E = model.n_models
        xs, us = xs.reshape(E, -1, x.shape[-1]), us.reshape(E, -1, u.shape[-1])
        return lambda: model.loss_terms(xs, us)
    return lambda: model.loss_terms(batch["X"], batch["mask"], U=batch["U"], U_label=batch["U_label"])


@torch.no_grad()
def torch_policy(model: torch.nn.Module, method: str, x_n: torch.Tensor) -> torch.Tensor:
    """Deployed torque, normalised: x_n (E, P, n_x) -> u_n (E, P, m)."""
    return model.torque(x_n) if method == "bc" else model.policy(x_n)


@dataclass(frozen=True)
class FastM2:
    """u_n = α(x_n, K φ(x_n)) in numpy with cached K (m, N), P (N, N) and networks (model 0)."""

    phi: NumpyMLP | None
    phi0: np.ndarray | None
    K: np.ndarray
    P: np.ndarray | None
    kind: str
    net: NumpyMLP | None
    out0: np.ndarray | None
    u_eq: np.ndarray
    use_u_eq: bool
    s_mode: str
    anchored: bool
    s_max: float | None

    def encode(self, x: np.ndarray) -> np.ndarray:
        """φ(x_n) = [x_n ; φ_NN(x_n) − φ_NN(0)]: (B, n) -> (B, N)."""
        if self.phi is None:
            return x
        return np.concatenate([x, self.phi(x) - self.phi0], axis=-1)

    def alpha(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        m = v.shape[-1]
        if self.kind == "linear":
            return v + self.u_eq if self.use_u_eq else v
        out = self.net(x)
        s_hat, h = out[:, :m], out[:, m:]
        if self.s_mode == "normalized":
            s_hat = s_hat - self.out0[:m]
        if self.anchored:
            h = h - self.out0[m:] + self.u_eq
        s = s_hat if self.s_max is None else self.s_max * np.tanh(s_hat / self.s_max)
        return v * np.exp(s) + h

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        z = self.encode(x)
        return self.alpha(x, z @ self.K.T), z


@dataclass(frozen=True)
class FastBC:
    net: NumpyMLP
    K = None
    P = None

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, None]:
        return self.net(x), None


@torch.no_grad()
def fast_policy(config: dict, model: torch.nn.Module):
    """Numpy fast path of model 0 of ``model`` (FastM2 or FastBC)."""
    if config["method"] == "bc":
        return FastBC(NumpyMLP.from_batched(model.net))
    from arm_imitation.koopman.converse import lyapunov_P

    _, _, K, A_cl = (t[0].numpy().copy() for t in model.matrices())
    try:
        P = lyapunov_P(A_cl)
    except Exception:  # not certifiable: lyapunov() then reports NaN-free None
        P = None
    emb, al = model.embedding, model.alpha
    phi = NumpyMLP.from_batched(emb.net) if emb.net is not None else None
    phi0 = phi(np.zeros((1, emb.n_x)))[0] if phi is not None else None
    net = NumpyMLP.from_batched(al.net) if al.net is not None else None
    out0 = net(np.zeros((1, al.n_x)))[0] if net is not None else None
    c = al.config
    return FastM2(
        phi, phi0, K, P, c.kind, net, out0, al.u_eq[0].numpy().copy(), c.use_u_eq, c.s_mode, c.anchored, c.s_max
    )


def verify_fast(config: dict, model: torch.nn.Module, fast, n: int = 64, rtol: float = 1e-9) -> float:
    """Max |numpy − torch| torque over random normalised states; CheckpointError above rtol·(1+max|u|)."""
    g = torch.Generator().manual_seed(12345)
    x = torch.randn(1, n, model_n_x(model), dtype=torch.float64, generator=g)
    u_ref = torch_policy(model, config["method"], x)[0].numpy()
    u_np, _ = fast(x[0].numpy())
    err = float(np.max(np.abs(u_np - u_ref)))
    if not err <= rtol * (1.0 + float(np.max(np.abs(u_ref)))):
        raise CheckpointError(
            f"numpy policy disagrees with the torch model by {err:.3g}; the checkpoint's "
            "structure does not match this version of the code"
        )
    return err


def model_n_x(model: torch.nn.Module) -> int:
    return model.config.n_x


@torch.no_grad()
def init_from_data(
    model: torch.nn.Module, method: str, batch: dict[str, torch.Tensor], rho_max: float = 0.99, ridge: float = 1e-6
) -> None:
    """Least-squares start for M2's linear part, given its (random) φ and α (no-op for BC).

    (A, B) from z̃_{t+1} ≈ A z̃_t + B ṽ_t, K from ṽᴸ_t ≈ K z̃_t, then A_CL = A + BK shrunk to
    ρ ≤ rho_max and A := A_CL − BK, written through the converse parameterisation. A learned
    decoder starts as the exact projection (see init_decoder_as_projection).
    """
    if method != "m2":
        return
    init_decoder_as_projection(model)
    from arm_imitation.koopman.converse import least_squares_A, least_squares_AB, shrink_to_schur

    X, mask = batch["X"], batch["mask"]
    Z = model.encode(X)
    V, VL = model.alpha.inverse(X, batch["U"]), model.alpha.inverse(X, batch["U_label"])
    pair = mask[..., 1:] & mask[..., :-1]
    E = X.shape[0]
    flat = lambda t, msk: t[msk].reshape(E, -1, t.shape[-1])  # noqa: E731
    z0, z1, v0 = flat(Z[:, :, :-1], pair), flat(Z[:, :, 1:], pair), flat(V[:, :, :-1], pair)
    A, B = least_squares_AB(z0, v0, z1, ridge)
    K = least_squares_A(flat(Z, mask), flat(VL, mask), ridge)  # (E, m, N): vᴸ ≈ K z
    A_cl = shrink_to_schur(A + B @ K, rho_max)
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
