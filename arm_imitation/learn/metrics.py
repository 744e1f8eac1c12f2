"""Scores of a trained policy on its data, and the M2 certificate as written to certificate.json."""

from __future__ import annotations

import numpy as np

from arm_imitation.learn.dataset import DemoData, Transitions


def torque_errors(u_hat: np.ndarray, u: np.ndarray) -> dict:
    """Torque-space imitation error of predictions u_hat vs labels u, both (P, 2) N·m.

    rmse_nm: sqrt(mean_t |û − ũ|²) over both joints; rmse_per_joint_nm (2,); nse: Σ|û − ũ|² / Σ|ũ|²;
    nse_dev: Σ|û − ũ|² / Σ|ũ − mean ũ|² (error relative to the torque's variation, not its offset).
    """
    if u.shape[0] == 0:
        return {
            "n": 0,
            "rmse_nm": float("nan"),
            "rmse_per_joint_nm": [float("nan")] * 2,
            "nse": float("nan"),
            "nse_dev": float("nan"),
        }
    err = u_hat - u
    sq = float((err**2).sum())
    return {
        "n": int(u.shape[0]),
        "rmse_nm": float(np.sqrt(sq / u.shape[0])),
        "rmse_per_joint_nm": np.sqrt((err**2).mean(axis=0)).tolist(),
        "nse": sq / float((u**2).sum()),
        "nse_dev": sq / float(((u - u.mean(axis=0)) ** 2).sum()),
    }


def _split_scores(policy, t: Transitions) -> dict:
    u_hat = policy.torque_from_state(t.x) if len(t) else np.zeros((0, 2))
    return {"all": torque_errors(u_hat, t.u_expert), "clean": torque_errors(u_hat[t.clean], t.u_expert[t.clean])}


def imitation_metrics(policy, data: DemoData) -> dict:
    """Deployed-policy torque vs the expert labels on train and held-out samples ("all" files and the
    "clean" demo files only), scored through the saved policy's numpy path."""
    return {"train": _split_scores(policy, data.train), "heldout": _split_scores(policy, data.heldout)}


def certificate_json(model) -> dict:
    """certificate.json for model 0 of an M2 batch: A, B, K, A_CL (nested lists, normalised lifted
    coordinates), spectral radius of A_CL, Lyapunov P with its minimum eigenvalue, ‖A + BK − A_CL‖₂."""
    cert = model.certificate()
    rec = dict(cert["models"][0])
    rec["A_plus_BK_minus_A_CL_norm"] = rec.get("gain_residual")
    rec["coordinates"] = "normalised lifted state z = phi(x / x_scale); v in units of u / u_scale"
    rec["lyapunov_equation"] = "P - A_CL^T P A_CL = I"
    return rec
