"""Benchmark: one forward + backward pass of M2's plant simulation term, the policy's gain K computed
once per pass (``torque_fn``, as training does) against once per simulated control period
(``M2.policy``), and every window against a fresh draw of ``--drawn`` of them (``SimTerms``'
``max_windows``, training's ``--sim-windows``), in the same run.

Prints ms per pass of each and their ratios (best of 5 repeats of ``--reps`` passes). The windows are
random normalised states of the default arm; the model is a fresh coupling M2 with the training
defaults' network sizes, its α giving the torque itself (no inverse dynamics). The machine's cores
may be shared: the figures are wall-clock.

    python tools/bench_plant_sim.py [--windows 400] [--horizon 5] [--drawn 64] [--reps 20] [--threads 1]
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import torch
from timing import best_per_call


def _setup(n_windows: int, horizon: int):
    """(model, step, X (1, T, 4), idx (W, H+1)) on the default arm."""
    from arm_imitation.koopman.alpha import AlphaConfig
    from arm_imitation.koopman.m2 import M2, M2Config
    from arm_imitation.learn.plant_loss import PlantStep
    from arm_imitation.sim.plant import Plant

    plant = Plant.build()
    xs, us = np.array([0.5, 0.8, 2.0, 3.0]), plant.torque_limits / 2
    step = PlantStep(plant.rigid_arm(), np.array([0.3, 1.2]), xs, us, plant.torque_limits, plant.control_period, 2)
    alpha = AlphaConfig(kind="coupling", hidden=(20, 20), activation="tanh")
    model = M2(M2Config(n_models=1, n_x=4, n_u=2, n_z=20, hidden=(50, 50), activation="relu", alpha=alpha))
    T = n_windows + horizon + 1
    X = torch.from_numpy(np.random.default_rng(0).normal(0, 0.3, (1, T, 4)))
    idx = torch.arange(n_windows)[:, None] + torch.arange(horizon + 1)
    return model, step, X, idx


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--windows", type=int, default=400)
    p.add_argument("--horizon", type=int, default=5)
    p.add_argument("--drawn", type=int, default=64)
    p.add_argument("--reps", type=int, default=20)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    from arm_imitation.learn.plant_loss import SimTerms, plant_sim_loss

    torch.set_num_threads(args.threads)
    model, step, X, idx = _setup(args.windows, args.horizon)

    def per_period() -> None:
        plant_sim_loss(model.policy, step, X, idx).sum().backward()

    def once() -> None:
        plant_sim_loss(model.policy_fn(), step, X, idx).sum().backward()

    drawn_terms = SimTerms(step, X, idx, 1.0, max_windows=args.drawn)

    def drawn() -> None:
        drawn_terms(model.policy_fn())["plant_sim"][1].sum().backward()

    base, fast, few = (1e3 * best_per_call(f, args.reps) for f in (per_period, once, drawn))
    print(f"plant simulation term, {args.windows} windows x {args.horizon} periods, {args.threads} thread(s):")
    print(f"  K per control period: {base:8.2f} ms per forward + backward")
    print(f"  K once per pass:      {fast:8.2f} ms per forward + backward  ({base / fast:.2f}x faster)")
    ratio = f"({fast / few:.2f}x faster than all)"
    print(f"  {args.drawn:4d} drawn windows:   {few:8.2f} ms per forward + backward  {ratio}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
