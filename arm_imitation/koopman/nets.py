"""Batched multilayer perceptrons: E independent networks evaluated in one tensor op."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

ACTIVATIONS = {"relu": torch.relu, "tanh": torch.tanh}


class BatchedMLP(nn.Module):
    """E independent MLPs with identical layer sizes.

    Input (E, ..., d_in) -> output (E, ..., d_out); network e sees only slice e.
    Weights are initialised like torch.nn.Linear (uniform in +-1/sqrt(fan_in)) from the global RNG.
    """

    def __init__(self, n_models: int, sizes: Sequence[int], activation: str = "relu",
                 dtype: torch.dtype = torch.float64):
        super().__init__()
        if activation not in ACTIVATIONS:
            raise ValueError(f"unknown activation {activation!r}; valid: {sorted(ACTIVATIONS)}")
        if len(sizes) < 2 or n_models < 1:
            raise ValueError("need n_models >= 1 and at least input and output sizes")
        self.activation = activation
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for d_in, d_out in zip(sizes[:-1], sizes[1:]):
            bound = 1.0 / math.sqrt(d_in)
            self.weights.append(nn.Parameter(torch.empty(n_models, d_in, d_out, dtype=dtype).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(n_models, 1, d_out, dtype=dtype).uniform_(-bound, bound)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        act = ACTIVATIONS[self.activation]
        lead = x.shape[1:-1]
        h = x.reshape(x.shape[0], -1, x.shape[-1])
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = torch.baddbmm(b, h, w)
            if i < last:
                h = act(h)
        return h.reshape(x.shape[0], *lead, h.shape[-1])
