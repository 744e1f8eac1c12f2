"""Pre-feedback maps u = α(x, v) with exact inverses v = α⁻¹(x, u), batched over models E.

- "linear":   u = v (+ u_eq if ``use_u_eq``).
- "coupling": u = v ⊙ exp(s(x)) + h(x)                        (paper, anchored=False), or
              u = u_eq + v ⊙ exp(s(x)) + h(x) − h(0)          (anchored=True, default),
  with s bounded: s = s_max·tanh((ŝ(x) − ŝ(0))/s_max) ("normalized": s(0) = 0, which removes the scale
  gauge (v, B, K, s) → (c v, B/c, c K, s − log c) of docs/method.md) or s = s_max·tanh(ŝ(x)/s_max) ("free").
  ŝ and ĥ are the two halves of one small MLP x -> (ŝ, ĥ). s_max = None drops the tanh bound.
u_eq (E, n_u) is a buffer (not trained), set from data with ``set_u_eq``; it is the torque at x = 0.

Bounded α (``u_max`` set): the map above gives a pre-activation w (torque units) and
u = σ(w) = u_max ⊙ tanh(w / u_max), so |u| ≤ u_max by construction (strictly below it in exact
arithmetic; float64 tanh rounds to 1 past |w / u_max| ≈ 19) and actuator clipping never changes the
closed loop. The anchor becomes w_eq = σ⁻¹(u_eq), so α(0, 0) = u_eq still. Inverse:
σ⁻¹(u) = u_max ⊙ atanh(clip(u / u_max, ±(1 − bound_margin))) (exact for |u| inside the margin; a label
clipped at the limit maps to a finite w), then v = (w − offset(x)) ⊙ exp(−s(x)). Torch and numpy
evaluate the same functions (:func:`coupling_scale_shift`, :func:`squash`, :func:`unsquash`, with the
array module ``xp`` = torch or numpy).

Computed-torque α (``dynamics`` set, joint-space state): w is a joint acceleration (normalised by
a_scale, rad/s²) and u = (M(q) a_scale ⊙ w + c(q, q̇)) / u_scale with the arm's closed-form inverse
dynamics (:class:`arm_imitation.task.dynamics.RigidArm`, q = q_goal + x_scale[:2] ⊙ x[:2],
q̇ = x_scale[2:] ⊙ x[2:]); the inverse is the forward dynamics, exact. The plant then sees the
policy's v as an acceleration command: the lifted model's state rows become a double integrator.
The anchor is w_eq = M(q_goal)⁻¹ (u_eq − c(q_goal, 0)) / a_scale, so α(0, 0) = u_eq still.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from arm_imitation.errors import ConfigError, DataShapeError
from arm_imitation.task.dynamics import RigidArm

from .nets import ACTIVATIONS, BatchedMLP, NumpyMLP

ALPHAS = ("linear", "coupling")
S_MODES = ("normalized", "free")


@dataclass
class AlphaConfig:
    """kind: "linear" | "coupling"; hidden/activation: the (ŝ, ĥ) MLP; s_max: tanh bound on s (None:
    unbounded); s_mode: "normalized" (s(0) = 0) | "free"; anchored: coupling with u_eq and h(x) − h(0);
    use_u_eq: linear α adds u_eq; u_max: per-input bound (normalised torque units) of the bounded α
    (None: unbounded); bound_margin: σ⁻¹ clips |u| / u_max to 1 − bound_margin; dynamics: the
    computed-torque output {"arm": RigidArm fields, "q_goal" (2,), "x_scale" (4,), "u_scale" (2,),
    "a_scale" (2,)} (None: u = w), exclusive with u_max."""

    kind: str = "coupling"
    hidden: tuple[int, ...] = (20, 20)
    activation: str = "tanh"
    s_max: float | None = 2.0
    s_mode: str = "normalized"
    anchored: bool = True
    use_u_eq: bool = True
    u_max: tuple[float, ...] | None = None
    bound_margin: float = 0.01
    dynamics: dict | None = None

    def __post_init__(self) -> None:
        self.hidden = tuple(int(h) for h in self.hidden)
        if self.dynamics is not None:
            if self.u_max is not None:
                raise ConfigError("a computed-torque α (dynamics) cannot also be bounded (u_max)")
            ComputedTorque(self.dynamics)  # validates
        if self.u_max is not None:
            self.u_max = tuple(float(u) for u in self.u_max)
            if not all(u > 0 and np.isfinite(u) for u in self.u_max):
                raise ConfigError(f"u_max must be finite numbers > 0 (or None), got {self.u_max}")
        if not 0 < self.bound_margin < 1:
            raise ConfigError(f"bound_margin must be in (0, 1), got {self.bound_margin}")
        if self.kind not in ALPHAS:
            raise ConfigError(f"unknown alpha kind {self.kind!r}; valid: {list(ALPHAS)}")
        if self.s_mode not in S_MODES:
            raise ConfigError(f"unknown s_mode {self.s_mode!r}; valid: {list(S_MODES)}")
        if self.activation not in ACTIVATIONS:
            raise ConfigError(f"unknown activation {self.activation!r}; valid: {sorted(ACTIVATIONS)}")
        if self.s_max is not None and not self.s_max > 0:
            raise ConfigError(f"s_max must be > 0 or None, got {self.s_max}")
        if any(h < 1 for h in self.hidden):
            raise ConfigError(f"hidden widths must be >= 1, got {self.hidden}")


def squash(w, u_max, xp):
    """σ(w) = u_max ⊙ tanh(w / u_max) (the identity when ``u_max`` is None); ``xp``: torch or numpy."""
    return w if u_max is None else u_max * xp.tanh(w / u_max)


def unsquash(u, u_max, margin: float, xp):
    """σ⁻¹(u) = u_max ⊙ atanh(clip(u / u_max, ±(1 − margin))) (the identity when ``u_max`` is None)."""
    if u_max is None:
        return u
    lim = 1.0 - margin
    return u_max * xp.arctanh(xp.clip(u / u_max, -lim, lim))


def _like(values: np.ndarray, ref):
    """The float64 array ``values`` as ``ref``'s kind: a torch tensor of its dtype (no copy for
    float64), or the array itself."""
    return torch.as_tensor(values, dtype=ref.dtype) if isinstance(ref, torch.Tensor) else values


class ComputedTorque:
    """The computed-torque output of α: u_n = (M(q) a + c(q, q̇)) / u_scale with a = a_scale ⊙ w."""

    def __init__(self, spec: dict):
        try:
            self.arm = RigidArm(**spec["arm"])
            self.q_goal, self.x_scale, self.u_scale, self.a_scale = (
                np.array([float(v) for v in spec[k]]) for k in ("q_goal", "x_scale", "u_scale", "a_scale")
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"α dynamics needs arm, q_goal, x_scale, u_scale, a_scale: {exc}") from None
        sizes = (len(self.q_goal), len(self.x_scale), len(self.u_scale), len(self.a_scale))
        if sizes != (2, 4, 2, 2):
            raise ConfigError(f"α dynamics: q_goal (2,), x_scale (4,), u_scale (2,), a_scale (2,) > 0, got {spec}")
        scales = np.concatenate([self.x_scale, self.u_scale, self.a_scale])
        if not (np.all(np.isfinite(scales)) and np.all(np.isfinite(self.q_goal)) and scales.min() > 0):
            raise ConfigError(f"α dynamics: q_goal (2,), x_scale (4,), u_scale (2,), a_scale (2,) > 0, got {spec}")

    def _joints(self, x):
        q = _like(self.q_goal, x) + x[..., :2] * _like(self.x_scale[:2], x)
        return q, x[..., 2:] * _like(self.x_scale[2:], x)

    def torque(self, x, w, xp):
        """u_n (..., 2) from the normalised state x (..., 4) and acceleration command w (..., 2)."""
        q, qd = self._joints(x)
        return self.arm.torque(q, qd, w * _like(self.a_scale, w), xp) / _like(self.u_scale, w)

    def command(self, x, u, xp):
        """w (..., 2) with torque(x, w) = u: the forward dynamics, normalised."""
        q, qd = self._joints(x)
        return self.arm.acceleration(q, qd, u * _like(self.u_scale, u), xp) / _like(self.a_scale, u)


class OutputStage:
    """α's last map w -> u: the identity, the bound σ (``u_max``) or the computed torque (``dynamics``)."""

    def __init__(self, config: AlphaConfig):
        self.u_max = None if config.u_max is None else np.asarray(config.u_max, dtype=np.float64)
        self.margin = config.bound_margin
        self.dynamics = None if config.dynamics is None else ComputedTorque(config.dynamics)

    def forward(self, x, w, xp):
        """u (..., n_u) from the state x (..., n_x) and pre-activation w (..., n_u)."""
        if self.dynamics is not None:
            return self.dynamics.torque(x, w, xp)
        return squash(w, None if self.u_max is None else _like(self.u_max, w), xp)

    def anchor(self, u_eq, xp):
        """w at x = 0 with forward(0, w) = u_eq (..., n_u)."""
        x0 = None if self.dynamics is None else _like(np.zeros((*u_eq.shape[:-1], 4)), u_eq)
        return self.inverse(x0, u_eq, xp)

    def inverse(self, x, u, xp):
        """w with forward(x, w) = u (exact; for the bound, inside its margin)."""
        if self.dynamics is not None:
            return self.dynamics.command(x, u, xp)
        return unsquash(u, None if self.u_max is None else _like(self.u_max, u), self.margin, xp)


def coupling_scale_shift(out, out0, w_eq, cfg: AlphaConfig, xp):
    """(s, h) of the coupling layer from the network output ``out`` (..., 2 n_u) = (ŝ, ĥ), its value
    at x = 0 ``out0`` (broadcastable; None when neither normalised nor anchored), the pre-activation
    anchor ``w_eq`` (broadcastable, n_u: u_eq, or σ⁻¹(u_eq) when bounded) and ``cfg``; ``xp`` is torch
    or numpy, so the torch model and the numpy deployment path evaluate one formula."""
    m = w_eq.shape[-1]
    s_hat, h = out[..., :m], out[..., m:]
    if cfg.s_mode == "normalized":
        s_hat = s_hat - out0[..., :m]
    if cfg.anchored:
        h = h - out0[..., m:] + w_eq
    s = s_hat if cfg.s_max is None else cfg.s_max * xp.tanh(s_hat / cfg.s_max)
    return s, h


def _bcast(t: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """(E, d) -> (E, 1, ..., 1, d) broadcastable against ``like`` (E, ..., d)."""
    return t.reshape(t.shape[0], *([1] * (like.dim() - 2)), t.shape[-1])


class Alpha(nn.Module):
    """α for E models: forward(x (E, ..., n_x), v (E, ..., n_u)) -> u (E, ..., n_u); inverse(x, u) -> v."""

    def __init__(
        self,
        config: AlphaConfig,
        n_models: int,
        n_x: int,
        n_u: int,
        generators: Sequence[torch.Generator] | None = None,
    ):
        super().__init__()
        self.config, self.n_models, self.n_x, self.n_u = config, n_models, n_x, n_u
        self.register_buffer("u_eq", torch.zeros(n_models, n_u, dtype=torch.float64))
        if config.dynamics is not None and (n_x, n_u) != (4, 2):
            raise ConfigError(f"a computed-torque α needs n_x = 4, n_u = 2 (the arm's joints), got {n_x}, {n_u}")
        self.net, self.stage = None, OutputStage(config)
        self._anchor: tuple[torch.Tensor, torch.Tensor] | None = None  # (u_eq, w_eq) of the last w_eq()
        if config.kind == "coupling":
            self.net = BatchedMLP(n_models, [n_x, *config.hidden, 2 * n_u], config.activation, generators=generators)

    def set_u_eq(self, u_eq: torch.Tensor) -> None:
        """Set the equilibrium torque, (E, n_u) or (n_u,) (broadcast to every model)."""
        u_eq = torch.as_tensor(u_eq, dtype=torch.float64)
        if u_eq.shape not in ((self.n_u,), (self.n_models, self.n_u)):
            raise DataShapeError(
                f"u_eq must be ({self.n_u},) or ({self.n_models}, {self.n_u}), got {tuple(u_eq.shape)}"
            )
        self.u_eq.copy_(u_eq.expand(self.n_models, self.n_u))

    def w_eq(self) -> torch.Tensor:
        """Pre-activation anchor (E, n_u): u_eq, σ⁻¹(u_eq) for a bounded α, the holding acceleration
        for a computed-torque α. A function of the buffer u_eq alone, recomputed only when u_eq has
        changed (set_u_eq, a loaded state dict) since the last call."""
        last = self._anchor
        if last is None or not torch.equal(last[0], self.u_eq):
            u_eq = self.u_eq.clone()  # the key, and the anchor's input (which it may return as is)
            self._anchor = last = (u_eq, self.stage.anchor(u_eq, torch))
        return last[1]

    def scale_shift(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(s(x), offset(x)) each (E, ..., n_u) so that u = σ(v ⊙ exp(s) + offset)."""
        cfg = self.config
        if self.net is None:
            off = _bcast(self.w_eq(), x) if cfg.use_u_eq else torch.zeros((), dtype=x.dtype)
            return torch.zeros(*x.shape[:-1], self.n_u, dtype=x.dtype), off.expand(*x.shape[:-1], self.n_u)
        out, out0 = self.net(x), None  # net(x) first: the autograd accumulation order is part of the result
        if cfg.s_mode == "normalized" or cfg.anchored:
            out0 = _bcast(self.net(torch.zeros(x.shape[0], 1, self.n_x, dtype=x.dtype))[:, 0], x)
        return coupling_scale_shift(out, out0, _bcast(self.w_eq(), x), cfg, torch)

    def forward(self, x: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        return self.apply_scale_shift(x, *self.scale_shift(x), v)

    def inverse(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """v = (σ⁻¹(u) − offset(x)) ⊙ exp(−s(x)): exact inverse of forward (inside the bound's margin)."""
        return self.invert_scale_shift(x, *self.scale_shift(x), u)

    def apply_scale_shift(self, x: torch.Tensor, s: torch.Tensor, off: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        """u = σ(v ⊙ exp(s) + off) from a precomputed :meth:`scale_shift` (one network evaluation per loss)."""
        return self.stage.forward(x, v * torch.exp(s) + off, torch)

    def invert_scale_shift(self, x: torch.Tensor, s: torch.Tensor, off: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """v = (σ⁻¹(u) − off) ⊙ exp(−s) from a precomputed :meth:`scale_shift`."""
        return (self.stage.inverse(x, u, torch) - off) * torch.exp(-s)

    @torch.no_grad()
    def numpy(self, index: int = 0) -> NumpyAlpha:
        """α of model ``index`` in numpy (same parameters, same formula)."""
        net = self.net.numpy(index) if self.net is not None else None
        out0 = net(np.zeros((1, self.n_x)))[0] if net is not None else None
        return NumpyAlpha(self.config, net, out0, self.u_eq[index].numpy().copy())


class NumpyAlpha:
    """α of one model in numpy: ``alpha(x (B, n_x), v (B, n_u)) -> u (B, n_u)`` and ``inverse(x, u)``."""

    def __init__(self, config: AlphaConfig, net: NumpyMLP | None, out0: np.ndarray | None, u_eq: np.ndarray):
        self.config, self.net, self.out0, self.u_eq = config, net, out0, u_eq
        self.stage = OutputStage(config)
        self.w_eq = self.stage.anchor(u_eq, np)

    def scale_shift(self, x: np.ndarray) -> tuple[np.ndarray | float, np.ndarray]:
        """(s(x), offset(x)) with u = σ(v ⊙ exp(s) + offset) (s = 0 for the linear α)."""
        if self.net is None:
            return 0.0, (self.w_eq if self.config.use_u_eq else np.zeros_like(self.u_eq))
        return coupling_scale_shift(self.net(x), self.out0, self.w_eq, self.config, np)

    def __call__(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        s, off = self.scale_shift(x)
        return self.stage.forward(x, v * np.exp(s) + off, np)

    def inverse(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """v = (σ⁻¹(u) − offset(x)) ⊙ exp(−s(x))."""
        s, off = self.scale_shift(x)
        return (self.stage.inverse(x, u, np) - off) * np.exp(-s)
