"""Stability certificates for trained models, per model of a batch, as JSON-serialisable dicts.

For the autonomous models (M1, LKIS, SOC) the certified matrix is A; for M2 it is A_CL = A + BK.
Each record holds the spectral radius, a Lyapunov matrix P solving P − A_CLᵀ P A_CL = Q (Q = I; for an
M2 with a fitted weight its Q, stored in the record), λmin(P), λmin(P − A_CLᵀ P A_CL) (recomputed
from P, not assumed), and for M2 the gain residual ‖A + BK − A_CL‖₂ (absolute and
relative to ‖A‖₂ + ‖B‖₂‖K‖₂ + ‖A_CL‖₂) plus the matrices themselves as nested lists.
"""

from __future__ import annotations

import numpy as np
import torch

from arm_imitation.errors import ConfigError, StabilityError

from .converse import lyapunov_P, spectral_radius


def lyapunov_record(A_cl: np.ndarray, Q: np.ndarray | None = None) -> dict:
    """Certificate fields for one matrix A_cl (N, N) in float64, with P − A_clᵀ P A_cl = Q (None: I;
    else Q is stored in the record)."""
    rho = spectral_radius(A_cl)
    rec = {"spectral_radius": rho, "P": None, "P_min_eig": None, "decrease_min_eig": None}
    if Q is not None:
        rec["Q"] = Q.tolist()
    try:
        P = lyapunov_P(A_cl, Q)
    except StabilityError:
        rec["certified"] = False
        return rec
    D = P - A_cl.T @ P @ A_cl
    rec.update(
        P=P.tolist(),
        P_min_eig=float(np.linalg.eigvalsh(P)[0]),
        decrease_min_eig=float(np.linalg.eigvalsh(0.5 * (D + D.T))[0]),
    )
    rec["certified"] = bool(rho < 1 and rec["P_min_eig"] > 0 and rec["decrease_min_eig"] > 0)
    return rec


AUTONOMOUS = ("m1", "lkis", "soc")


def _autonomous_records(model) -> list[dict]:
    A = model.A().detach().cpu().numpy()
    return [{**lyapunov_record(a), "A": a.tolist()} for a in A]


def _m2_records(model) -> list[dict]:
    A, B, K, A_cl = (t.detach().cpu().numpy() for t in model.matrices())
    fitted = model.config.lyapunov == "fitted"
    Q = model.lyapunov_weight().detach().cpu().numpy() if fitted else [None] * len(A)
    out = []
    for a, b, k, acl, q in zip(A, B, K, A_cl, Q):
        res = float(np.linalg.norm(a + b @ k - acl, 2))
        scale = float(np.linalg.norm(a, 2) + np.linalg.norm(b, 2) * np.linalg.norm(k, 2) + np.linalg.norm(acl, 2))
        rec = lyapunov_record(acl, q)
        rec.update(
            spectral_radius_open_loop=spectral_radius(a),
            gain_residual=res,
            gain_residual_relative=res / scale if scale > 0 else 0.0,
            A=a.tolist(),
            B=b.tolist(),
            K=k.tolist(),
            A_CL=acl.tolist(),
        )
        out.append(rec)
    return out


@torch.no_grad()
def certificate(model) -> dict:
    """{"model": name, "n_models": E, "all_certified": bool, "max_spectral_radius": float,
    "models": [per-model record, ...]} for an M1, M2, LKIS or SOC instance."""
    name = getattr(model, "name", None)
    if name in AUTONOMOUS:
        records = _autonomous_records(model)
    elif name == "m2":
        records = _m2_records(model)
    else:
        raise ConfigError(f"no certificate for model {name!r}; valid: {sorted([*AUTONOMOUS, 'm2'])}")
    return {
        "model": name,
        "n_models": len(records),
        "all_certified": all(r["certified"] for r in records),
        "max_spectral_radius": max(r["spectral_radius"] for r in records),
        "models": records,
    }
