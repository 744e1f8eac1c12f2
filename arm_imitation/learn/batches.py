"""Training episodes -> one batch with the masks each loss term needs (the multi-step and masked losses).

Every episode is a dict ``{"x" (T, n), "u" (T, m) torque the arm received, "u_expert" (T, m)
label, "demo", "clean"}`` plus ``"tag"`` (recorded files: "clean", "noise0", ...) or ``"kind"``
(episodes made during training). Its *kind* says which terms may use it:

=========  ===========================  ===================  =========
kind       source                       applied == label?    labelled?
=========  ===========================  ===================  =========
clean      recorded demo                yes                  yes
perturb    recorded, offset start       yes                  yes
goal       recorded, goal regulation    yes                  yes
noise      recorded, expert + noise     no                   yes
dagger     the policy on the plant      no                   yes (the expert's label of the state)
recovery   expert from visited states   yes                  yes
rest       zero torque from rest        no                   no
=========  ===========================  ===================  =========

* identification terms see every transition (``ident``);
* closed-loop terms (one-step and windows) see only episodes whose applied torque is the label
  (``cl``; ``cl_mask="all"``: every episode, the paper's J_SL);
* imitation terms see labelled samples (``labelled``); reconstruction sees every sample (``mask``).

An episode may switch its identification / imitation use off with ``use_ident`` / ``use_label``
False. Layout: the episodes end to end in one row with a masked separator sample between two
(as ``dataset.padded``). ``cl_win_idx`` / ``cl_win_mask`` (W, L): window w starts at sample
j·step (j < n_starts) of a closed-loop episode and runs to its end (M1's default windows);
``id_win_idx`` (W', H+1): identification windows of H transitions, one every ``id_stride`` samples;
``sim_win_idx`` (W'', H_s+1): plant simulation windows of H_s transitions, one every ``sim_stride``
samples of an episode whose applied torque is the label (whatever ``cl_mask``: their recorded path is
the expert's closed loop, the target of the plant simulation term).

A recorded demonstration starts at rest and its reference eases in, so its first samples repeat the
start state while the expert's torque changes with time: a state-feedback policy that imitates them
holds the arm there. With ``lead_tol`` > 0 the *lead* of every recorded episode (kinds in
:data:`LEAD_KINDS`), its samples before the normalised state first moves by more than ``lead_tol``
(∞-norm) from its first sample (:func:`lead_length`), is left out of the closed-loop, imitation and
simulation terms; the identification and reconstruction terms keep it (what the arm does there is
still physics). With ``lead_label`` "depart" the imitation terms keep the lead, labelled with the
torque of the episode's first moving sample: at its resting start the policy is taught the torque
with which the expert leaves it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from arm_imitation.data.augment import split_tag
from arm_imitation.errors import ConfigError

KINDS = ("clean", "perturb", "goal", "noise", "dagger", "recovery", "rest")
LABEL_IS_APPLIED = ("clean", "perturb", "goal", "recovery")
UNLABELLED = ("rest",)
LEAD_KINDS = ("clean", "perturb", "noise")
"""Recorded episodes, each starting at rest: the kinds whose lead ``lead_tol`` may leave out."""
CL_MASKS = ("label", "all")
LEAD_LABELS = ("drop", "depart")


def episode_kind(e: dict) -> str:
    """The kind of an episode: its "kind", else the kind of its recorded "tag", else clean / noise."""
    if "kind" in e:
        kind = str(e["kind"])
    elif "tag" in e:
        kind = split_tag(str(e["tag"]))[0]
    else:
        kind = "clean" if e.get("clean") else "noise"
    if kind not in KINDS:
        raise ConfigError(f"unknown episode kind {kind!r}; valid: {list(KINDS)}")
    return kind


@dataclass(frozen=True)
class BatchConfig:
    """cl_mask: "label" (closed-loop terms only where the applied torque is the label) or "all";
    cl_windows: (n_starts, step) of the closed-loop windows; id_horizon: H of the identification
    windows (0: none); id_stride: samples between identification windows; sim_windows: (H_s, stride)
    of the plant simulation windows (H_s = 0: none); lead_tol, lead_label: see the module docstring
    (lead_tol 0: keep the leads)."""

    cl_mask: str = "label"
    cl_windows: tuple[int, int] = (2, 5)
    id_horizon: int = 0
    id_stride: int = 2
    sim_windows: tuple[int, int] = (0, 5)
    lead_tol: float = 0.0
    lead_label: str = "drop"

    def __post_init__(self) -> None:
        if self.cl_mask not in CL_MASKS:
            raise ConfigError(f"unknown cl_mask {self.cl_mask!r}; valid: {list(CL_MASKS)}")
        if self.lead_label not in LEAD_LABELS:
            raise ConfigError(f"unknown lead_label {self.lead_label!r}; valid: {list(LEAD_LABELS)}")
        n, step = self.cl_windows
        bad = n < 1 or step < 1 or self.id_horizon < 0 or self.id_stride < 1 or not self.lead_tol >= 0
        if bad or self.sim_windows[0] < 0 or self.sim_windows[1] < 1:
            raise ConfigError(
                f"need cl_windows >= (1, 1), id_horizon >= 0, id_stride >= 1, sim_windows >= (0, 1), "
                f"lead_tol >= 0; got {self}"
            )


def _windows(rows: list[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray]:
    """(start, length) rows -> index (W, L) (clamped to each window's last sample) and mask (W, L)."""
    if not rows:
        return np.zeros((0, 1), dtype=np.int64), np.zeros((0, 1), dtype=bool)
    ar = np.arange(max(n for _, n in rows))
    idx = np.stack([np.minimum(a + ar, a + n - 1) for a, n in rows])
    return idx, np.stack([ar < n for _, n in rows])


def lead_length(x_n: np.ndarray, tol: float) -> int:
    """The lead of the normalised states x_n (T, n): the samples t whose transition t -> t+1 leaves the
    state within ``tol`` (∞-norm) of x_n[0]; the sample whose transition first moves it further stays.
    T if no sample is further; 0 when tol is 0."""
    if tol <= 0:
        return 0
    moved = np.abs(x_n - x_n[0]).max(axis=1) > tol
    return max(int(np.argmax(moved)) - 1, 0) if moved.any() else len(x_n)


def _fill(out: dict, s: int, e: dict, norm, closed: bool, labelled: bool, lead: int) -> None:
    L = len(e["x"])
    out["X"][0, s : s + L] = e["x"] / norm.x_scale
    out["U"][0, s : s + L] = e["u"] / norm.u_scale
    out["U_label"][0, s : s + L] = e["u_expert"] / norm.u_scale
    out["mask"][0, s : s + L] = True
    out["ident"][0, s : s + L - 1] = bool(e.get("use_ident", True))
    out["cl"][0, s + lead : s + L - 1] = closed
    out["labelled"][0, s + lead : s + L] = labelled


def masked_batch(episodes: list[dict], norm, cfg: BatchConfig = BatchConfig()) -> dict[str, np.ndarray]:
    """Normalised batch: X (1, T, n), U, U_label (1, T, m), mask, ident, cl, labelled (1, T) bool
    (ident / cl mark transition t -> t+1), cl_win_idx / cl_win_mask (W, L), id_win_idx (W', H+1),
    sim_win_idx (W'', H_s+1)."""
    if not episodes:
        raise ConfigError("no training episodes")
    lens = [len(e["x"]) for e in episodes]
    starts = np.cumsum([0] + [k + 1 for k in lens[:-1]])
    T, n, m = int(sum(lens) + len(lens) - 1), episodes[0]["x"].shape[1], episodes[0]["u"].shape[1]
    out = {k: np.zeros((1, T, d)) for k, d in (("X", n), ("U", m), ("U_label", m))}
    out.update({k: np.zeros((1, T), dtype=bool) for k in ("mask", "ident", "cl", "labelled")})
    cl_rows, id_rows, sim_rows = [], [], []
    (n_starts, step), H, (H_s, sim_stride) = cfg.cl_windows, cfg.id_horizon, cfg.sim_windows
    for s, e, L in zip(starts, episodes, lens):
        kind = episode_kind(e)
        closed = kind in LABEL_IS_APPLIED or cfg.cl_mask == "all"
        a = lead_length(e["x"] / norm.x_scale, cfg.lead_tol) if cfg.lead_tol > 0 and kind in LEAD_KINDS else 0
        labelled = kind not in UNLABELLED and bool(e.get("use_label", True))
        _fill(out, int(s), e, norm, closed, labelled, a)
        if a and labelled and cfg.lead_label == "depart" and a < L:
            out["U_label"][0, s : s + a], out["labelled"][0, s : s + a] = out["U_label"][0, s + a], True
        if closed:
            cl_rows += [(int(s) + j, L - j) for j in range(a, a + n_starts * step, step) if j < L - 1]
        if H and e.get("use_ident", True):
            id_rows += [int(s) + j for j in range(0, L - H, cfg.id_stride)]
        if H_s and kind in LABEL_IS_APPLIED:
            sim_rows += [int(s) + j for j in range(a, L - H_s, sim_stride)]
    out["cl_win_idx"], out["cl_win_mask"] = _windows(cl_rows)
    out["id_win_idx"], out["sim_win_idx"] = _fixed_windows(id_rows, H), _fixed_windows(sim_rows, H_s)
    return out


def _fixed_windows(starts: list[int], H: int) -> np.ndarray:
    """(W, H+1) sample indices of windows of H transitions from each start ((0, H+1) without starts)."""
    return np.asarray(starts)[:, None] + np.arange(H + 1) if starts else np.zeros((0, H + 1), dtype=np.int64)


WINDOW_KEYS = ("cl_win_idx", "cl_win_mask", "id_win_idx", "sim_win_idx")


def to_torch(batch: dict[str, np.ndarray], n_models: int) -> dict:
    """(1, T, ·) arrays -> torch (E, 1, T, ·) views; the window index arrays as they are."""
    import torch

    from arm_imitation.learn.policies import expand

    out = expand({k: v for k, v in batch.items() if k not in WINDOW_KEYS}, n_models)
    out.update({k: torch.from_numpy(np.ascontiguousarray(batch[k])) for k in WINDOW_KEYS if k in batch})
    return out
