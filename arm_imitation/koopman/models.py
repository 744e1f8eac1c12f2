"""One small interface for the Koopman models, chosen by name.

Every model (batched over E = config.n_models) offers:
  encode(x (E, ..., n_x)) -> z (E, ..., N);  decode(z) -> x;
  step(z, v=None) -> z⁺ (M1: A z; M2: A z + B v, or A_CL z when v is None);
  simulate(x0 (E, B, n_x), T) -> (E, B, T, n_x) (M1: autonomous; M2: model closed loop);
  loss(X, mask=None, *, U=None, U_label=None) -> scalar; loss_terms(...) -> {term: (E,)};
  certificate() -> JSON-serialisable dict; subset(indices) -> model of the chosen members.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import torch

from arm_imitation.errors import ConfigError

from .lkis import LKIS, LKISConfig
from .m1 import M1, M1Config
from .m2 import M2, M2Config
from .soc import SOC, SOCConfig

MODELS = {"m1": (M1, M1Config), "m2": (M2, M2Config), "lkis": (LKIS, LKISConfig), "soc": (SOC, SOCConfig)}
"""Name -> (model class, config dataclass). "lkis" and "soc" are the Fig. 4 baselines (autonomous,
like m1; LKIS needs ``freeze(X, mask)`` after training, SOC is fitted by ``fit(X, mask)``)."""


@runtime_checkable
class KoopmanModel(Protocol):
    """Structural type satisfied by M1, M2, LKIS and SOC."""

    name: str
    n_models: int

    def encode(self, x: torch.Tensor) -> torch.Tensor: ...
    def decode(self, z: torch.Tensor) -> torch.Tensor: ...
    def step(self, z: torch.Tensor, v: torch.Tensor | None = None) -> torch.Tensor: ...
    def simulate(self, x0: torch.Tensor, T: int) -> torch.Tensor: ...
    def loss(self, X: torch.Tensor, mask: torch.Tensor | None = None, *, U=None, U_label=None) -> torch.Tensor: ...
    def certificate(self) -> dict: ...


def config_class(name: str):
    """The config dataclass of model ``name``."""
    if name not in MODELS:
        raise ConfigError(f"unknown model {name!r}; valid: {sorted(MODELS)}")
    return MODELS[name][1]


def make_model(name: str, config) -> KoopmanModel:
    """Build model ``name`` (a key of MODELS: "m1" | "m2" | "lkis" | "soc") from its config dataclass
    or a dict of its fields."""
    cls, cfg_cls = MODELS[name] if name in MODELS else (None, config_class(name))
    if isinstance(config, dict):
        config = cfg_cls(**config)
    if not isinstance(config, cfg_cls):
        raise ConfigError(f"model {name!r} needs a {cfg_cls.__name__} (or dict), got {type(config).__name__}")
    return cls(config)
