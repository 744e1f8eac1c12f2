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
    coordinates), spectral radius of A_CL, Lyapunov P with its minimum eigenvalue (and the weight Q
    of its equation when fitted), ‖A + BK − A_CL‖₂."""
    cert = model.certificate()
    rec = dict(cert["models"][0])
    rec["A_plus_BK_minus_A_CL_norm"] = rec.get("gain_residual")
    rec["coordinates"] = "normalised lifted state z = phi(x / x_scale); v in units of u / u_scale"
    rec["lyapunov_equation"] = "P - A_CL^T P A_CL = " + ("Q" if "Q" in rec else "I")
    return rec


CERTIFICATE_NUMBERS = (
    "spectral_radius",
    "spectral_radius_open_loop",
    "P_min_eig",
    "decrease_min_eig",
    "gain_residual",
    "gain_residual_relative",
    "A_plus_BK_minus_A_CL_norm",
)
CERTIFICATE_MATRICES = ("A", "B", "K", "A_CL", "P", "Q")


def _as_array(value) -> np.ndarray | None:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        return None
    return arr if arr.ndim == 2 and np.all(np.isfinite(arr)) else None


def _stored_residuals(stored: dict) -> list[str]:
    """Re-derive from the stored matrices: ‖A + BK − A_CL‖₂ and ‖P − A_CLᵀ P A_CL − Q‖₂ (relative; Q = I
    unless stored)."""
    A, B, K, A_cl, P, Q = (_as_array(stored.get(k)) for k in CERTIFICATE_MATRICES)
    out = []
    try:
        if A is not None and B is not None and K is not None and A_cl is not None:
            if np.linalg.norm(A + B @ K - A_cl, 2) > 1e-8 * (1.0 + np.linalg.norm(A_cl, 2)):
                out.append("its A + BK differs from its A_CL")
        if P is not None and A_cl is not None:
            lyap = P - A_cl.T @ P @ A_cl - (np.eye(len(P)) if Q is None else Q)
            if np.linalg.norm(lyap, 2) > 1e-6 * (1.0 + np.linalg.norm(P, 2)):
                out.append("its P does not solve P − A_CLᵀ P A_CL = " + ("I" if Q is None else "Q"))
    except ValueError:
        out.append("its matrices have inconsistent shapes")
    return out


def certificate_problems(stored: dict, model) -> list[str]:
    """Every way certificate.json ``stored`` differs from the certificate recomputed from ``model``
    (spectral radii, λmin, residuals, matrices, the certified flag), plus the residuals re-derived
    from the stored matrices themselves; [] when it is the model's certificate."""
    fresh = certificate_json(model)
    out = []
    for key in CERTIFICATE_NUMBERS:
        want, got = fresh.get(key), stored.get(key)
        if want is None or got is None:
            if want is not got:
                out.append(f"{key}: stored {got!r}, recomputed {want!r}")
            continue
        ok = (
            isinstance(got, (int, float)) and not isinstance(got, bool) and np.isclose(got, want, rtol=1e-9, atol=1e-12)
        )
        if not ok:
            out.append(f"{key}: stored {got!r}, recomputed {want!r}")
    for key in CERTIFICATE_MATRICES:
        want, got = fresh.get(key), _as_array(stored.get(key))
        if want is None and stored.get(key) is None:
            continue
        want = np.asarray(want, dtype=np.float64) if want is not None else None
        if want is None or got is None or got.shape != want.shape or not np.allclose(got, want, rtol=1e-9, atol=1e-12):
            out.append(f"{key} differs from the weights' {key}")
    if stored.get("certified") is not fresh["certified"]:
        out.append(f"certified: stored {stored.get('certified')!r}, recomputed {fresh['certified']!r}")
    return out + _stored_residuals(stored)
