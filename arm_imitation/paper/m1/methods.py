"""The registry of identification methods on the LASA protocol: SKEL (M1) and the LKIS / SOC baselines.

A method is a config dataclass (accepting at least epochs, seed, batch_size, workers, threads,
progress) plus a runner ``run(folds, config) -> BenchmarkRun``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from arm_imitation.errors import ConfigError
from arm_imitation.paper.m1.baselines import LkisBenchConfig, SocBenchConfig, run_lkis, run_soc
from arm_imitation.paper.m1.protocol import FoldData
from arm_imitation.paper.m1.runner import BenchmarkRun, run_skel
from arm_imitation.paper.m1.skel import SkelConfig


@dataclass(frozen=True)
class Method:
    """A benchmark method: its config dataclass and runner."""

    config: type
    run: Callable[[Sequence[FoldData], object], BenchmarkRun]


METHODS: dict[str, Method] = {
    "skel": Method(SkelConfig, run_skel),
    "lkis": Method(LkisBenchConfig, run_lkis),
    "soc": Method(SocBenchConfig, run_soc),
}
"""Method name -> Method."""


def get_method(name: str) -> Method:
    """Method ``name``; ConfigError listing the valid names otherwise."""
    if name not in METHODS:
        raise ConfigError(f"unknown method {name!r}; valid: {sorted(METHODS)}")
    return METHODS[name]
