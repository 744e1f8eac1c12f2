"""Selection without the test set: a validation demo, scored on the real arm during training.

The validation demos are recorded demos that are neither trained on nor scored by the evaluation
(``--val-demo K``; -1: the highest demo below the held-out test demo, e.g. demo 5 when demo 6 is
held out). Each check rolls the current policy out on the MuJoCo arm from the validation demo's
first state, from ``n_perturbed`` perturbed starts and with ``n_pushes`` pushes (the evaluation's
distributions, a seed disjoint from the evaluation's) and scores

    score = min(nse_task(nominal), cap) + miss_penalty · (fraction of these rollouts not converged)

(lower is better; nse_task and "converged" as in :mod:`arm_imitation.eval.scoring`, over the demo's
samples plus ``extra_time`` s). Training keeps the checkpoint with the lowest score and stops a round
after ``patience`` checks without improvement (:mod:`arm_imitation.learn.rounds`).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from arm_imitation.errors import ConfigError
from arm_imitation.eval.scenarios import DemoCase, ScenarioConfig, build_batch
from arm_imitation.eval.scoring import Criteria, converged, nse, task_state
from arm_imitation.learn.deploy import numpy_policy
from arm_imitation.sim.engine import EngineConfig, simulate

if TYPE_CHECKING:
    from arm_imitation.koopman.fit import LoopState
    from arm_imitation.learn.config import TrainSettings


def split_demos(settings: TrainSettings) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """(test holdout, validation demos) of the recorded clean demos in ``settings.demo_dir``."""
    from arm_imitation.data.recorder import parse_episode_file
    from arm_imitation.learn.dataset import resolve_holdout

    folder = Path(settings.demo_dir)
    if not folder.is_dir():
        raise ConfigError(f"demo directory {str(folder)!r} does not exist")
    parsed = [parse_episode_file(p.name) for p in folder.glob("demo_*.mcap")]
    present = sorted({k for k, tag in filter(None, parsed) if tag == "clean"})
    test = resolve_holdout(present, settings.holdout)
    return test, resolve_validation(settings.val_demo, present, test)


def resolve_validation(val_demo: int | None, present: list[int], test: tuple[int, ...]) -> tuple[int, ...]:
    """() when ``val_demo`` is None; -1: the highest demo below min(test) (else the highest one left);
    else (val_demo,). ConfigError when it is held out for the test, not recorded, or leaves no training demo."""
    if val_demo is None:
        return ()
    rest = [k for k in present if k not in test]
    below = [k for k in rest if k < min(test)]
    pick = (max(below) if below else max(rest, default=-1)) if val_demo == -1 else int(val_demo)
    if pick in test or pick not in present:
        raise ConfigError(
            f"validation demo {pick} must be a recorded demo outside the held-out {list(test)}; recorded: {present}"
        )
    if len(rest) < 2:
        raise ConfigError(f"holding out {list(test)} and validating on demo {pick} leaves no training demo")
    return (pick,)


@dataclass(frozen=True)
class ValidationConfig:
    """n_perturbed starts (m disc of the evaluation's radius), n_pushes pushes, extra_time s, cap on
    the NSE, miss_penalty per unconverged fraction, seed of the starts and pushes."""

    n_perturbed: int = 4
    n_pushes: int = 0
    extra_time: float = 1.5
    cap: float = 10.0
    miss_penalty: float = 1.0
    seed: int = 15485863


class Validator:
    """Scores policies on the validation demos ``cases`` of one plant (see the module docstring)."""

    def __init__(self, plant, cases: list[DemoCase], cfg: ValidationConfig = ValidationConfig()) -> None:
        self.plant, self.cases, self.cfg = plant, cases, cfg
        self.scenario = ScenarioConfig(
            n_perturbed=cfg.n_perturbed, n_pushes=cfg.n_pushes, mismatch=(), extra_time=cfg.extra_time, seed=cfg.seed
        )
        on = (("perturbed", cfg.n_perturbed), ("pushes", cfg.n_pushes))
        self.scenarios = ("nominal", *(name for name, n in on if n))
        self.criteria = Criteria()

    def _rollouts(self, policy, case: DemoCase) -> tuple[list[float], list[bool]]:
        batch = build_batch(self.plant, case, self.scenarios, self.scenario, "validation")
        res = simulate(self.plant, policy, batch, EngineConfig(threads=1, lyapunov=False))
        goal, ref = self.plant.goal_xy, task_state(case.ee, case.ee_vel, self.plant.goal_xy)
        nses, conv = [], []
        for i in range(len(res.names)):
            n, ok = int(res.fail_step[i]), not res.failed[i]
            d, s = np.linalg.norm(res.ee[i, :n] - goal, axis=1), np.linalg.norm(res.ee_vel[i, :n], axis=1)
            conv.append(bool(ok and converged(d, s, res.dt, self.criteria)))
            if res.scenario[i] == "nominal":
                val = nse(task_state(res.ee[i], res.ee_vel[i], goal), ref) if ok else np.inf
                nses.append(val if np.isfinite(val) else np.inf)
        return nses, conv

    def score(self, policy) -> dict:
        """{"score", "nse_task" (median nominal), "converged_frac", "n_rollouts"} of ``policy`` (a
        TorquePolicy with ``state``)."""
        nses, conv = [], []
        for case in self.cases:
            n, c = self._rollouts(policy, case)
            nses, conv = nses + n, conv + c
        nse_nom, miss = float(np.median(nses)), 1.0 - float(np.mean(conv))
        score = min(nse_nom, self.cfg.cap) + self.cfg.miss_penalty * miss
        return {"score": score, "nse_task": nse_nom, "converged_frac": 1.0 - miss, "n_rollouts": len(conv)}


class Selection:
    """LoopConfig.check of the validation: scores the current policy of each of the model's E seeds
    (its candidates), keeps the best parameters (with the candidate that scored them in ``where``)
    and stops a round after ``patience`` checks without improvement."""

    def __init__(self, validator, config: dict, model, patience: int) -> None:
        self.validator, self.config, self.model, self.patience = validator, config, model, patience
        self.best, self.state, self.where, self.bad, self.round = math.inf, None, None, 0, 0
        self.history: list[dict] = []

    def start_round(self, r: int) -> None:
        self.round, self.bad = r, 0

    def _scores(self) -> list[dict]:
        if self.model.n_models == 1:
            return [self.validator.score(numpy_policy(self.config, self.model))]
        from arm_imitation.learn import policies

        picks = (policies.pick(self.config, self.model, e) for e in range(self.model.n_models))
        return [self.validator.score(numpy_policy(*one)) for one in picks]

    def __call__(self, state: LoopState) -> bool:
        scores = self._scores()
        e = min(range(len(scores)), key=lambda i: scores[i]["score"])
        sc, where = scores[e], {"round": self.round, "step": state.step}
        extra = {"candidates": [s["score"] for s in scores]} if len(scores) > 1 else {}
        if extra:
            where["candidate"] = e
        self.history.append({**where, **sc, **extra})
        if sc["score"] < self.best:
            self.best, self.bad, self.where = sc["score"], 0, where
            self.state = copy.deepcopy(self.model.state_dict())
        else:
            self.bad += 1
        return self.bad >= self.patience

    def restore(self) -> None:
        if self.state is not None:
            self.model.load_state_dict(self.state)

    def narrow(self, model) -> None:
        """Follow ``model``, the selected candidate alone (its parameters: the best checkpoint)."""
        self.model, self.state = model, copy.deepcopy(model.state_dict())
