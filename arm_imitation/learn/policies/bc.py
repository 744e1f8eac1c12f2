"""Behavioural cloning (policy kind ``bc``): an MLP x -> u (2 hidden layers of 20, tanh), MSE loss, float64.

Works in normalised units (x_n = x / x_scale, u_n = u / u_scale; see learn.dataset.Normalizer). E
independent models (seeds) live in one BatchedMLP; the loss is summed over models, so one backward
trains all of them independently. The module-level functions are this kind's entry in
:mod:`arm_imitation.learn.policies`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from arm_imitation.errors import ConfigError
from arm_imitation.koopman.nets import ACTIVATIONS, BatchedMLP, NumpyMLP, make_generators


@dataclass
class BCConfig:
    """n_models: E seeds trained at once (model e uses seed + e); hidden widths; activation."""

    n_x: int = 4
    n_u: int = 2
    hidden: tuple[int, ...] = (20, 20)
    activation: str = "tanh"
    n_models: int = 1
    seed: int = 0

    def __post_init__(self) -> None:
        self.hidden = tuple(int(h) for h in self.hidden)
        if self.n_x < 1 or self.n_u < 1 or self.n_models < 1 or any(h < 1 for h in self.hidden):
            raise ConfigError(
                f"BC dims must be >= 1: n_x={self.n_x}, n_u={self.n_u}, hidden={self.hidden}, n_models={self.n_models}"
            )
        if self.activation not in ACTIVATIONS:
            raise ConfigError(f"unknown activation {self.activation!r}; valid: {sorted(ACTIVATIONS)}")


class BC(nn.Module):
    """u_n = MLP(x_n): (E, ..., n_x) -> (E, ..., n_u)."""

    def __init__(self, config: BCConfig):
        super().__init__()
        self.config = config
        self.n_models = config.n_models
        gens = make_generators([config.seed + e for e in range(config.n_models)])
        self.net = BatchedMLP(
            config.n_models, [config.n_x, *config.hidden, config.n_u], config.activation, generators=gens
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)

    def torque(self, x: torch.Tensor) -> torch.Tensor:
        """Deployed policy, normalised units: x_n (E, P, n_x) -> u_n (E, P, n_u)."""
        return self.net(x)

    def loss_terms(self, x: torch.Tensor, u_expert: torch.Tensor) -> dict[str, torch.Tensor]:
        """Per-model MSE (E,): mean over samples of |u_expert − MLP(x)|², normalised units.

        x (E, P, n_x) or (P, n_x); u_expert likewise with n_u.
        """
        if x.dim() == 2:
            x = x.expand(self.n_models, *x.shape)
            u_expert = u_expert.expand(self.n_models, *u_expert.shape)
        mse = ((self.net(x) - u_expert) ** 2).sum(-1).mean(-1)
        return {"bc": mse, "total": mse}


def model_fields(settings) -> dict:
    """BCConfig fields of a run (JSON-ready)."""
    fields = {"n_x": 4, "n_u": 2, "hidden": [20, 20], "activation": "tanh"}
    return {**fields, "n_models": settings.candidates, "seed": settings.seed}


def build(config: dict) -> BC:
    """Fresh BC model of a run config."""
    return BC(BCConfig(**config["model"]))


def loss_fn(model: BC, batch: dict[str, torch.Tensor], losses=None):
    """Closure of the per-model MSE on the expert labels of every valid sample of ``batch`` (of its
    ``labelled`` samples on a masked batch); ``losses`` (M2's step losses) does not apply to BC."""
    x, u, mask = batch["X"], batch["U_label"], batch.get("labelled", batch["mask"])
    E = model.n_models
    xs, us = x[mask].reshape(E, -1, x.shape[-1]), u[mask].reshape(E, -1, u.shape[-1])
    return lambda: model.loss_terms(xs, us)


def init_from_data(model: BC, batch: dict[str, torch.Tensor]) -> None:
    """BC starts from its seeded random weights."""


def torque_fn(model: BC):
    """x_n (E, P, n_x) -> u_n (E, P, m), differentiable in the parameters."""
    return model.torque


@torch.no_grad()
def torch_policy(model: BC, x_n: torch.Tensor) -> torch.Tensor:
    """u_n (E, P, m) from x_n (E, P, n_x)."""
    return model.torque(x_n)


def closed_loop(model: BC, x0_n: np.ndarray, T: int) -> None:
    """BC has no model of its own closed loop."""
    return None


@dataclass(frozen=True)
class FastBC:
    """u_n = MLP(x_n) in numpy (model 0); no lifted state, no Lyapunov matrix."""

    net: NumpyMLP
    K = None
    P = None

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, None]:
        return self.net(x), None


def fast_policy(config: dict, model: BC) -> FastBC:
    """Numpy fast path of model 0."""
    return FastBC(model.net.numpy())
