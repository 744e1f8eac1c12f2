"""Batched multilayer perceptrons: E independent networks evaluated in one tensor op, and their numpy export.

Also the seeded-initialisation helpers shared by the Koopman models: every model e of a batch
draws its parameters from its own ``torch.Generator``, so model e of a batch is bit-identical to
the same model built alone with the same seed (batched == unbatched by construction).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

ACTIVATIONS = {"relu": torch.relu, "tanh": torch.tanh}
NUMPY_ACTIVATIONS = {"relu": lambda a: np.maximum(a, 0.0), "tanh": np.tanh}
_INPLACE = {"relu": torch.relu_, "tanh": torch.tanh_}  # on fresh baddbmm outputs: saves a copy


def make_generators(seeds: Sequence[int]) -> list[torch.Generator]:
    """One seeded CPU generator per model."""
    gens = []
    for s in seeds:
        g = torch.Generator()
        g.manual_seed(int(s))
        gens.append(g)
    return gens


def batched_uniform(
    shape: Sequence[int],
    low: float,
    high: float,
    generators: Sequence[torch.Generator] | None,
    n_models: int,
    dtype: torch.dtype = torch.float64,
) -> torch.Tensor:
    """(n_models, *shape) uniform in [low, high); slice e drawn from ``generators[e]`` (global RNG if None)."""
    if generators is None:
        return torch.empty(n_models, *shape, dtype=dtype).uniform_(low, high)
    if len(generators) != n_models:
        raise ValueError(f"need one generator per model: got {len(generators)} for n_models={n_models}")
    return torch.stack([torch.empty(*shape, dtype=dtype).uniform_(low, high, generator=g) for g in generators])


class BatchedMLP(nn.Module):
    """E independent MLPs with identical layer sizes.

    Input (E, ..., d_in) -> output (E, ..., d_out); network e sees only slice e.
    Weights are initialised like torch.nn.Linear (uniform in +-1/sqrt(fan_in)), from the global
    RNG, or from ``generators`` (one per model) when given.
    """

    def __init__(
        self,
        n_models: int,
        sizes: Sequence[int],
        activation: str = "relu",
        dtype: torch.dtype = torch.float64,
        *,
        generators: Sequence[torch.Generator] | None = None,
    ):
        super().__init__()
        if activation not in ACTIVATIONS:
            raise ValueError(f"unknown activation {activation!r}; valid: {sorted(ACTIVATIONS)}")
        if len(sizes) < 2 or n_models < 1:
            raise ValueError("need n_models >= 1 and at least input and output sizes")
        self.activation = activation
        self.sizes = tuple(int(s) for s in sizes)
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for d_in, d_out in zip(self.sizes[:-1], self.sizes[1:]):
            bound = 1.0 / math.sqrt(d_in)
            self.weights.append(
                nn.Parameter(batched_uniform((d_in, d_out), -bound, bound, generators, n_models, dtype))
            )
            self.biases.append(nn.Parameter(batched_uniform((1, d_out), -bound, bound, generators, n_models, dtype)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        act = _INPLACE[self.activation]
        lead = x.shape[1:-1]
        h = x.reshape(x.shape[0], -1, x.shape[-1])
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = torch.baddbmm(b, h, w)
            if i < last:
                h = act(h)
        return h.reshape(x.shape[0], *lead, h.shape[-1])

    @torch.no_grad()
    def numpy(self, index: int = 0) -> NumpyMLP:
        """Network ``index`` as float64 numpy arrays (the deployment path; same parameters)."""
        ws = tuple(np.ascontiguousarray(w.detach()[index].numpy()) for w in self.weights)
        bs = tuple(np.ascontiguousarray(b.detach()[index, 0].numpy()) for b in self.biases)
        return NumpyMLP(ws, bs, self.activation)


@dataclass(frozen=True)
class NumpyMLP:
    """One network of a :class:`BatchedMLP` in numpy: weights [(d_in, d_out)], biases [(d_out,)].

    ``mlp(x)`` maps (B, d_in) -> (B, d_out) with the same activation between layers.
    """

    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    activation: str

    def __call__(self, x: np.ndarray) -> np.ndarray:
        act = NUMPY_ACTIVATIONS[self.activation]
        h = x
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = h @ w + b
            if i < last:
                h = act(h)
        return h


def select_models(module: nn.Module, indices: Sequence[int]) -> nn.Module:
    """Deep copy of a batched module keeping only models ``indices`` (every parameter and buffer
    must carry the model index as its leading dimension). Attributes named ``n_models`` are updated."""
    import copy

    idx = torch.as_tensor(list(indices), dtype=torch.long)
    new = copy.deepcopy(module)
    with torch.no_grad():
        for sub in new.modules():
            for name, p in list(sub.named_parameters(recurse=False)):
                setattr(sub, name, nn.Parameter(p.detach()[idx].clone(), requires_grad=p.requires_grad))
            for name, b in list(sub.named_buffers(recurse=False)):
                if b is not None:
                    sub.register_buffer(name, b[idx].clone())
            if hasattr(sub, "n_models"):
                sub.n_models = len(idx)
    return new
