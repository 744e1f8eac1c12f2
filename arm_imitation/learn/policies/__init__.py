"""The registry of trainable policies: every command, study and tool reads its methods from here.

A policy kind (``m2``, ``bc``) is a module offering, in normalised units (x_n = x / x_scale,
u_n = u / u_scale):

* ``model_fields(settings) -> dict``: the fields of its model config (stored in config.json);
* ``build(config) -> nn.Module``: a fresh model of a run config;
* ``loss_fn(model, batch, losses=None) -> () -> {term: (E,)}``: the training loss on a padded batch
  from :func:`expand`, or on a masked batch (``learn.batches``) with M2's step losses ``losses``;
* ``init_from_data(model, batch)``: a data-driven start (may do nothing);
* ``torque_fn(model) -> f``: the deployed torque ``f(x_n (E, P, n_x)) -> u_n (E, P, m)``,
  differentiable, with what does not depend on the state computed once for the current parameters;
  ``torch_policy(model, x_n)``: the same torque without gradients;
* ``closed_loop(model, x0_n (B, n_x), T) -> (B, T, n_x) or None``: the model's own closed-loop
  prediction (None where the policy has no model of its dynamics);
* ``fast_policy(config, model) -> f``: the same torque in numpy, ``f(x_n (B, n_x)) -> (u_n, z or None)``,
  with attributes ``K`` and ``P`` (None where the policy has no lifted model).

:data:`PRESETS` names the method variants the studies compare and ``train-policy --preset`` offers:
``m2_coupling``, ``m2_linear`` and ``bc`` are the defaults (the closed-loop imitation recipe:
multi-step closed-loop loss on the label-masked episodes, cosine step size, validation with
best-checkpoint keeping, two aggregation rounds feeding M2's identification), ``bc_aggregated`` is
BC whose rounds feed its imitation (BC with the same on-policy data), and the ``*_paper`` presets are
the paper's training (:data:`PAPER_RECIPE`).
This module imports nothing heavy, so listing methods costs nothing.
"""

from __future__ import annotations

import copy
import dataclasses
import importlib
from types import ModuleType

import numpy as np

from arm_imitation.errors import CheckpointError, ConfigError

METHODS = ("m2", "bc")
PAPER_RECIPE: dict = {
    "max_iters": 1500,
    "loss_closed_loop": "one_step",
    "loss_identification": "one_step",
    "cl_mask": "all",
    "alpha_bound": False,
    "alpha_dynamics": "none",
    "rho_bound": 1.0,
    "rest_per_demo": 0,
    "push_episodes": 0,
    "rounds": 0,
    "lr_schedule": "constant",
    "c_gain": 0.0,
    "c_plant": 0.0,
    "c_plant_sim": 0.0,
    "c_plant_lyap": 0.0,
    "lead_tol": 0.0,
    "val_demo": None,
    "lyapunov_q": "identity",
}
"""The paper's training as TrainSettings fields (one-step losses on every episode, constant-lr Adam
for 1500 iterations, no validation, no aggregation); any of these switches off its value here selects
:mod:`arm_imitation.learn.rounds`."""
PRESETS: dict[str, dict] = {
    "m2_coupling": {"method": "m2", "alpha": "coupling"},
    "m2_linear": {"method": "m2", "alpha": "linear"},
    "bc": {"method": "bc"},
    "bc_aggregated": {"method": "bc", "agg_use": "both"},
    "m2_paper": {"method": "m2", "alpha": "coupling", **PAPER_RECIPE},
    "m2_linear_paper": {"method": "m2", "alpha": "linear", **PAPER_RECIPE},
    "bc_paper": {"method": "bc", **PAPER_RECIPE},
}
"""Study method name -> the TrainSettings fields it sets."""


def kind(method: str) -> ModuleType:
    """The module implementing ``method`` (ConfigError listing the valid methods)."""
    if method not in METHODS:
        raise ConfigError(f"unknown method {method!r}; valid: {list(METHODS)}")
    return importlib.import_module(f"{__name__}.{method}")


def preset(name: str) -> dict:
    """The TrainSettings fields of study method ``name`` (ConfigError listing the valid names)."""
    if name not in PRESETS:
        raise ConfigError(f"unknown method {name!r}; valid: {list(PRESETS)}")
    return dict(PRESETS[name])


def build(config: dict):
    """Fresh model of ``config["method"]``."""
    return kind(config["method"]).build(config)


def rebuild(config: dict, tensors: dict):
    """Model of a saved config with its saved tensors (CheckpointError if they do not fit)."""
    try:
        model = build(config)
        model.load_state_dict(tensors, strict=True)
    except (RuntimeError, TypeError, KeyError, ValueError, IndexError, OverflowError, MemoryError, ConfigError) as exc:
        raise CheckpointError(
            f"checkpoint tensors/config do not rebuild a {config.get('method')!r} model: {exc}"
        ) from None
    return model.eval()


def pick(config: dict, model, e: int) -> tuple[dict, object]:
    """(config, model) of model ``e`` alone out of a model of E batched seeds: a copy of its
    parameters, ``n_models`` 1 and the seed of model e (``seed + e``) in both configs."""
    from arm_imitation.koopman.nets import select_models

    if not 0 <= e < model.n_models:
        raise ConfigError(f"model index {e} is not one of the {model.n_models} models")
    cfg = copy.deepcopy(config)
    cfg["model"].update(n_models=1, seed=int(config["model"]["seed"]) + e)
    one = select_models(model, [e])
    one.config = dataclasses.replace(model.config, n_models=1, seed=cfg["model"]["seed"])
    return cfg, one


def expand(batch: dict[str, np.ndarray], n_models: int) -> dict:
    """Padded numpy trajectories (B, T, ·) -> torch (E, B, T, ·) views for E models."""
    import torch

    out = {}
    for key, val in batch.items():
        t = torch.from_numpy(np.ascontiguousarray(val))
        out[key] = t.expand(n_models, *t.shape)
    return out


def verify_fast(config: dict, model, fast, n: int = 64, rtol: float = 1e-9) -> float:
    """Max |numpy − torch| torque over random normalised states; CheckpointError above rtol·(1+max|u|)."""
    import torch

    g = torch.Generator().manual_seed(12345)
    x = torch.randn(1, n, model.config.n_x, dtype=torch.float64, generator=g)
    u_ref = kind(config["method"]).torch_policy(model, x)[0].numpy()
    u_np, _ = fast(x[0].numpy())
    err = float(np.max(np.abs(u_np - u_ref)))
    if not err <= rtol * (1.0 + float(np.max(np.abs(u_ref)))):
        raise CheckpointError(
            f"numpy policy disagrees with the torch model by {err:.3g}; the checkpoint's "
            "structure does not match this version of the code"
        )
    return err
