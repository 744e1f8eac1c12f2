"""M2's loss on a masked batch, with multi-step closed-loop and identification terms (pure maths).

Notation as in :mod:`.m2`: z̃ = φ(x̃), ṽ = α⁻¹(x̃, ũ) with ũ the torque the arm received,
ṽᴸ = α⁻¹(x̃, ũᴸ) with ũᴸ the expert's label, (A, B, K, A_CL) with A + BK = A_CL Schur. The batch
(``learn.batches.masked_batch``) holds one row of episodes end to end and says which samples each
term may see: ``ident`` (transitions t → t+1 for identification: every transition), ``cl``
(transitions whose applied torque is the label), ``labelled`` (samples with an expert label),
``mask`` (every sample), and window index arrays. Every term is a mean over what it sees:

* ``se``      one-step identification, |z̃_{t+1} − A z̃_t − B ṽ_t|² over ``ident`` (J_SE', Eq. 26);
* ``se_ms``   multi-step identification: windows of H transitions, ẑ_0 = z̃_s,
  ẑ_{j+1} = A ẑ_j + B ṽ_{s+j} under the executed inputs, mean_j |z̃_{s+j+1} − ẑ_{j+1}|²;
* ``sl_dyn``  one-step closed loop, |z̃_{t+1} − A_CL z̃_t|² over ``cl`` (first term of J_SL);
* ``sl_ms``   multi-step closed-loop simulation (as M1's J_SE): per window from z̃_s of a ``cl``
  episode to its end, mean_t |z̃_{s+t} − A_CLᵗ z̃_s|², averaged over windows;
* ``sl_imit`` |ṽᴸ − K z̃|² and ``u_imit`` |ũᴸ − α(x̃, K z̃)|² over ``labelled``;
* ``re``      |x̃ − φ_L(z̃)|² over ``mask``.

total = c1·se + c1·c_id_ms·se_ms + c2·(sl_dyn + sl_imit) + c2·c_cl_ms·sl_ms + c3·α_rec·re + c4·u_imit,
each of se / se_ms and sl_dyn / sl_ms present per :class:`StepLosses` ("one_step", "multi_step" or
"both"). With one-step terms and every transition in ``cl`` this is ``M2.loss_terms`` with the
"mean" reduction (tested). The α network is evaluated once per call.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from arm_imitation.errors import ConfigError

from .base import reduce_masked
from .rollout import apply_matrix, power_rollout

STEP_MODES = ("one_step", "multi_step", "both")


@dataclass(frozen=True)
class StepLosses:
    """closed_loop / identification: which of the one-step and multi-step terms enter the loss;
    c_cl_ms, c_id_ms: weights of the multi-step terms relative to c2 and c1."""

    closed_loop: str = "one_step"
    identification: str = "one_step"
    c_cl_ms: float = 1.0
    c_id_ms: float = 1.0

    def __post_init__(self) -> None:
        for name in ("closed_loop", "identification"):
            if getattr(self, name) not in STEP_MODES:
                raise ConfigError(f"unknown {name} loss {getattr(self, name)!r}; valid: {list(STEP_MODES)}")
        if not (self.c_cl_ms >= 0 and self.c_id_ms >= 0):
            raise ConfigError(f"c_cl_ms and c_id_ms must be >= 0, got {self.c_cl_ms}, {self.c_id_ms}")

    def uses(self, term: str, mode: str) -> bool:
        """Whether ``term`` ("closed_loop" | "identification") includes ``mode`` ("one_step" | "multi_step")."""
        return getattr(self, term) in (mode, "both")


def _mean(err: torch.Tensor, msk: torch.Tensor) -> torch.Tensor:
    """err, msk (E, 1, T) -> (E,): mean over the True entries (0 if none)."""
    return reduce_masked(err, msk, "mean")


def closed_loop_windows(A_cl: torch.Tensor, Z: torch.Tensor, idx: torch.Tensor, wmask: torch.Tensor) -> torch.Tensor:
    """Mean over windows w of mean_t |z̃_{idx[w, t]} − A_CLᵗ z̃_{idx[w, 0]}|² over t with wmask[w, t]:
    A_cl (E, N, N), Z (E, T, N), idx / wmask (W, L) -> (E,) (0 without windows)."""
    if idx.shape[0] == 0:
        return torch.zeros(Z.shape[0], dtype=Z.dtype)
    pred = power_rollout(A_cl, Z[:, idx[:, 0]], idx.shape[1])  # (E, W, L, N)
    err = ((pred - Z[:, idx]) ** 2).sum(-1)
    w = wmask.to(Z.dtype)
    return ((err * w).sum(-1) / w.sum(-1)).mean(-1)


def identification_windows(
    A: torch.Tensor, B: torch.Tensor, Z: torch.Tensor, V: torch.Tensor, idx: torch.Tensor
) -> torch.Tensor:
    """Mean over windows and steps of |z̃_{s+j+1} − ẑ_{j+1}|² with ẑ_0 = z̃_s, ẑ_{j+1} = A ẑ_j + B ṽ_{s+j}:
    A (E, N, N), B (E, N, m), Z (E, T, N), V (E, T, m), idx (W, H+1) sample indices -> (E,)."""
    H = idx.shape[1] - 1
    if idx.shape[0] == 0 or H < 1:
        return torch.zeros(Z.shape[0], dtype=Z.dtype)
    z = Z[:, idx[:, 0]]
    total = torch.zeros(Z.shape[0], dtype=Z.dtype)
    for j in range(H):
        z = apply_matrix(A, z) + apply_matrix(B, V[:, idx[:, j]])
        total = total + ((z - Z[:, idx[:, j + 1]]) ** 2).sum(-1).mean(-1)
    return total / H


def _step_terms(model, b: dict, Z, V, losses: StepLosses) -> dict[str, torch.Tensor]:
    """The identification and closed-loop terms that ``losses`` selects (unweighted)."""
    A, B, _, A_cl = model.matrices()
    z0, z1 = Z[:, :, :-1], Z[:, :, 1:]
    t = {}
    if losses.uses("identification", "one_step"):
        t["se"] = _mean(((z1 - apply_matrix(A, z0) - apply_matrix(B, V[:, :, :-1])) ** 2).sum(-1), b["ident"][..., :-1])
    if losses.uses("identification", "multi_step"):
        t["se_ms"] = identification_windows(A, B, Z[:, 0], V[:, 0], b["id_win_idx"])
    if losses.uses("closed_loop", "one_step"):
        t["sl_dyn"] = _mean(((z1 - apply_matrix(A_cl, z0)) ** 2).sum(-1), b["cl"][..., :-1])
    if losses.uses("closed_loop", "multi_step"):
        t["sl_ms"] = closed_loop_windows(A_cl, Z[:, 0], b["cl_win_idx"], b["cl_win_mask"])
    return t


def _reconstruction(model, X: torch.Tensor, Z: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """(E,) re = mean over ``mask`` of |x̃ − φ_L(z̃)|². Where it is exactly 0 (a learned decoder at its
    start, the exact left inverse of φ, which no other term moves) its gradient is exactly 0 too: the
    term is then returned off the graph, so the backward pass skips the decoder."""
    re = _mean(((X - model.decode(Z)) ** 2).sum(-1), mask)
    return re.detach() if bool((re == 0).all()) else re


def loss_terms(model, b: dict, losses: StepLosses = StepLosses()) -> dict[str, torch.Tensor]:
    """Per-model terms (E,) of an M2 ``model`` on a masked batch ``b`` (see the module docstring):
    X (E, 1, T, n_x), U / U_label (E, 1, T, m), mask / ident / cl / labelled (E, 1, T) bool, windows."""
    c = model.config
    X, lab = b["X"], b["labelled"]
    K = model.matrices()[2]
    Z = model.encode(X)
    s, off = model.alpha.scale_shift(X)
    V, VL = model.alpha.invert_scale_shift(X, s, off, b["U"]), model.alpha.invert_scale_shift(X, s, off, b["U_label"])
    KZ = apply_matrix(K, Z)
    t = _step_terms(model, b, Z, V, losses)
    t["sl_imit"] = _mean(((VL - KZ) ** 2).sum(-1), lab)
    t["re"] = _reconstruction(model, X, Z, b["mask"])
    t["u_imit"] = _mean(((b["U_label"] - model.alpha.apply_scale_shift(X, s, off, KZ)) ** 2).sum(-1), lab)
    weights = {
        "se": c.c1,
        "se_ms": c.c1 * losses.c_id_ms,
        "sl_dyn": c.c2,
        "sl_ms": c.c2 * losses.c_cl_ms,
        "sl_imit": c.c2,
        "re": c.c3 * c.alpha_rec,
        "u_imit": c.c4,
    }
    t["total"] = sum(weights[k] * v for k, v in t.items())
    return t
