"""Training with the closed-loop imitation options: masked and multi-step losses, rest episodes,
validation selection, feedback-gain labels, the plant closed-loop term and on-policy aggregation rounds.

``learn.training.train`` runs this when :meth:`TrainSettings.extended` (any such option off the
paper's value, as with the defaults; with ``policies.PAPER_RECIPE`` it runs the paper's one loop
itself). Flow (one shape, one seed):

1. Split (:func:`arm_imitation.learn.validation.split_demos`): the test holdout (``--holdout``,
   default the highest demo) and the validation demo (``--val-demo``) are kept out of training;
   config.json records ``data.holdout`` (what rollout-policy scores) and ``data.validation`` apart.
2. Episodes: the recorded training episodes, plus ``rest_per_demo`` zero-torque rest episodes per
   training demo (M2) and ``push_episodes`` expert push recoveries per training demo, in one masked
   batch (:mod:`arm_imitation.learn.batches`).
3. Fit: the least-squares start (M2), then full-batch Adam through the package's one loop
   (:func:`arm_imitation.koopman.fit.run`) with a constant or cosine step size per round; every
   ``val_every`` iterations the validation score on the real arm
   (:class:`~arm_imitation.learn.validation.Selection`) keeps the best checkpoint, and a round stops
   after ``val_patience`` checks without improvement, at its budget, or on a loss plateau. With
   ``candidates`` E > 1 the first fit trains E seeds side by side, each scored at every check; the
   model of the best checkpoint goes on alone, with its Adam moments.
4. Rounds r = 1..``rounds``: from the best checkpoint so far, the policy runs on the arm from
   training-side starts (:func:`arm_imitation.learn.aggregation.collect`), the labelled episodes join
   the data, and Adam continues for ``round_iters`` iterations (selection continues).
5. The selected checkpoint is what the run saves, after (M2, ``lyapunov_q`` plant) its certificate's
   Lyapunov weight is fitted on the arm (:mod:`arm_imitation.learn.lyapunov_fit`). BC takes the same
   path when the on-policy episodes feed its imitation (``agg_use`` both or imit); with ``agg_use``
   ident (the default, for M2's identification) BC runs no rounds
   (:meth:`TrainSettings.aggregation_rounds`).

Not resumable (``--resume`` is refused); deterministic for a fixed thread count.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import TYPE_CHECKING

import torch

from arm_imitation.koopman.fit import LoopConfig, LoopState, run, warmup_cosine
from arm_imitation.learn import policies
from arm_imitation.learn.batches import BatchConfig, masked_batch, to_torch
from arm_imitation.learn.config import TrainSettings
from arm_imitation.learn.deploy import numpy_policy

if TYPE_CHECKING:
    from arm_imitation.learn.validation import Selection


def round_schedule(settings: TrainSettings, r: int, begin: int, end: int):
    """LoopConfig.schedule of round r (iterations begin..end−1): None for a constant step size (the
    loop's warm-up), else a cosine from 1 (round 0, after the warm-up) or ``round_lr_ratio`` (later
    rounds) down to ``lr_final_ratio`` at the round's last iteration."""
    if settings.lr_schedule == "constant":
        return None
    hi, lo = (1.0 if r == 0 else settings.round_lr_ratio), settings.lr_final_ratio
    warm = settings.warmup if r == 0 else 0
    return lambda step: hi * warmup_cosine(step - begin, end - begin, warm, lo / hi)


class RoundsTrainer:
    """The flow of the module docstring for one model (see :func:`arm_imitation.learn.training.train`)."""

    def __init__(self, settings: TrainSettings, config: dict, data, model, opt) -> None:
        t0 = time.perf_counter()
        self.s, self.config, self.data, self.model, self.opt = settings, config, data, model, opt
        self.kind = policies.kind(settings.method)
        self.plant, self.m2 = data.plant, settings.method == "m2"
        self.fit_q = self.m2 and settings.lyapunov_q == "plant"
        self.sides = self._sides()
        self.episodes = list(data.train_episodes) + self._rest() + self._push_recoveries()
        self.selection = self._selection()
        self.gains = self._gain_targets()
        self.log: list[dict] = []
        self.batch = self._batch()
        self.plant_steps = self._plant_steps()
        self.candidate, self.lyapunov = 0, None
        self.setup_s = time.perf_counter() - t0

    def _sides(self):
        s = self.s
        need = s.aggregation_rounds() > 0 or s.c_gain > 0 or s.push_episodes > 0
        need = need or (self.m2 and (s.rest_per_demo > 0 or self.fit_q))
        if not need:
            return []
        from arm_imitation.learn.aggregation import training_sides

        return training_sides(Path(s.demo_dir), self.data.train_demos, self.plant)

    def _rest(self) -> list[dict]:
        if not (self.m2 and self.s.rest_per_demo > 0):
            return []
        from arm_imitation.learn.aggregation import rest_episodes

        return rest_episodes(self.plant, self.sides, self._state_fn(), self.s.rest_per_demo, self.s.rest_duration)

    def _push_recoveries(self) -> list[dict]:
        if self.s.push_episodes <= 0:
            return []
        from arm_imitation.learn.aggregation import push_recoveries

        return push_recoveries(self.plant, self.sides, self._state_fn(), self.s.push_episodes, self.s.push_window)

    def _state_fn(self):
        from arm_imitation.task.state import state_from_joints

        facts = self.data.plant_facts
        return lambda q, qd: state_from_joints(q, qd, self.data.state, facts["q_goal"], facts["task_map"])

    def _selection(self) -> Selection | None:
        val = self.config["data"].get("validation") or []
        if not val:
            return None
        from arm_imitation.data.writer import read_demo
        from arm_imitation.eval.scenarios import demo_case
        from arm_imitation.learn.validation import Selection, ValidationConfig, Validator

        recs = {k: read_demo(Path(self.s.demo_dir) / f"demo_{k}.mcap") for k in val}
        cases = [demo_case(k, r.q, r.qd, self.plant) for k, r in recs.items()]
        validator = Validator(self.plant, cases, ValidationConfig(n_pushes=self.s.val_pushes))
        return Selection(validator, self.config, self.model, self.s.val_patience)

    def _gain_targets(self) -> dict | None:
        if self.s.c_gain <= 0:
            return None
        from arm_imitation.learn.gain_labels import gain_targets

        labs = {sd.case.index: {"path": sd.labeller, "goal": sd.goal_labeller} for sd in self.sides}
        q_goal = self.data.plant_facts["q_goal"]
        gt = gain_targets(
            self.data.train_episodes, labs, self.data.norm, q_goal, self.s.gain_samples, self.s.seed, self.s.gain_where
        )
        E = self.config["model"]["n_models"]
        return {k: torch.from_numpy(v).expand(E, *v.shape) for k, v in gt.items()}

    def _plant_steps(self) -> dict:
        """The closed-form arm steps of the plant terms that are on: one control period ("plant") and
        the simulation term's ("plant_sim", its own Euler steps per period)."""
        from arm_imitation.learn.plant_loss import PlantStep

        s, q_goal = self.s, self.data.plant_facts["q_goal"]
        steps = {"plant": (s.c_plant > 0, PlantStep.substeps), "plant_sim": (s.simulates_plant(), s.sim_substeps)}
        return {k: PlantStep.of(self.plant, self.data.norm, q_goal, n) for k, (on, n) in steps.items() if on}

    def _batch(self) -> dict:
        s = self.s
        cfg = BatchConfig(
            cl_mask=s.cl_mask,
            cl_windows=(s.cl_window_starts, s.cl_window_step),
            id_horizon=s.id_horizon if s.loss_identification != "one_step" else 0,
            id_stride=s.id_stride,
            sim_windows=(s.sim_horizon if s.simulates_plant() else 0, s.sim_stride),
            lead_tol=s.lead_tol,
            lead_label=s.lead_label,
        )
        return to_torch(masked_batch(self.episodes, self.data.norm, cfg), self.config["model"]["n_models"])

    def init_from_data(self) -> None:
        """The policy kind's data-driven start on the first round's batch."""
        self.kind.init_from_data(self.model, self.batch)

    def _loss(self):
        from arm_imitation.koopman.multistep import StepLosses

        s = self.s
        losses = StepLosses(s.loss_closed_loop, s.loss_identification, s.c_cl_ms, s.c_id_ms) if self.m2 else None
        base, extra = self.kind.loss_fn(self.model, self.batch, losses), self._extra_terms()
        if not extra:
            return base

        def with_extra() -> dict:
            terms, torque = base(), self.kind.torque_fn(self.model)
            for term in extra:
                for name, (weight, value) in term(torque).items():
                    terms[name] = value
                    terms["total"] = terms["total"] + weight * value
            return terms

        return with_extra

    def _extra_terms(self) -> list:
        """The terms beyond the policy kind's loss on the current batch: functions of the policy's
        current torque function (``torque_fn``) that return {name: (weight, value (E,))}."""
        from arm_imitation.learn import plant_loss

        s, model, b = self.s, self.model, self.batch
        extra = []
        if self.gains is not None:
            from arm_imitation.learn.gain_labels import gain_loss

            extra.append(lambda torque: {"gain": (s.c_gain, gain_loss(torque, self.gains))})
        if s.c_plant > 0:
            X = plant_loss.tube_states(b, s.plant_samples, s.seed, s.plant_jitter)
            extra.append(lambda _: {"plant": (s.c_plant, plant_loss.plant_loss(model, self.plant_steps["plant"], X))})
        if s.simulates_plant():
            step, X, idx = self.plant_steps["plant_sim"], b["X"][:, 0], b["sim_win_idx"]
            terms = plant_loss.SimTerms(step, X, idx, s.c_plant_sim, s.c_plant_lyap, s.lyap_tau, model, s.sim_windows)
            extra.append(terms)
        return extra

    def _loop_config(self, r: int, begin: int, end: int) -> LoopConfig:
        """The settings' loop config for round r (iterations begin..end−1), with its schedule and the check."""
        return dataclasses.replace(
            self.s.loop_config(),
            max_iters=end,
            schedule=round_schedule(self.s, r, begin, end),
            check=self.selection,
            check_every=self.s.val_every if self.selection is not None else 0,
        )

    def _aggregate(self, r: int) -> None:
        """Collect round r's on-policy episodes with the best policy so far and rebuild the batch."""
        from arm_imitation.learn.aggregation import AggregationConfig, collect

        s, t0 = self.s, time.perf_counter()
        if self.selection is not None:
            self.selection.restore()
        agg = AggregationConfig(
            n_perturbed=s.agg_perturbed,
            n_pushes=s.agg_pushes,
            label_mode=s.agg_label,
            use=s.agg_use,
            recovery_steps=s.agg_recovery,
            recovery_every=s.agg_recovery_every,
        )
        new = collect(self.plant, numpy_policy(self.config, self.model), self.sides, agg, r)
        self.episodes += new
        self.batch = self._batch()
        self.log[-1].update(collected_episodes=len(new), collect_s=time.perf_counter() - t0)

    def run(self, should_stop) -> LoopState:
        """Every round (see the module docstring); the selected parameters are loaded at the end."""
        state = LoopState()
        for r in range(self.s.aggregation_rounds() + 1):
            if r:
                self._aggregate(r - 1)
            t0, begin = time.perf_counter(), state.step
            end = begin + (self.s.max_iters if r == 0 else self.s.round_iters)
            state.best, state.since_best = math.inf, 0
            if self.selection is not None:
                self.selection.start_round(r)
            state = run(self.model, self.opt, self._loss(), state, self._loop_config(r, begin, end), should_stop)
            samples = int(sum(len(e["x"]) for e in self.episodes))
            self.log.append(
                {
                    "round": r,
                    "episodes": len(self.episodes),
                    "samples": samples,
                    "end_step": state.step,
                    "status": state.status,
                    "wall_s": time.perf_counter() - t0,
                }
            )
            if state.status == "interrupted":
                break
            self._final_check(state)
            self._keep_candidate()
        if self.selection is not None:
            self.selection.restore()
        self._keep_candidate()
        if self.fit_q and state.status != "interrupted":
            self._fit_lyapunov()
        return state

    def _fit_lyapunov(self) -> None:
        from arm_imitation.learn.lyapunov_fit import FitSets, fit_lyapunov

        s, cases = self.s, [sd.case for sd in self.sides]
        sets = FitSets(s.lyapunov_samples, s.lyapunov_starts, s.lyapunov_pushes, s.lyapunov_solver, s.lyapunov_eps)
        self.lyapunov = fit_lyapunov(self.model, self.config, self.plant, cases, sets)

    def _keep_candidate(self) -> None:
        """With E > 1 candidates: the model of the best checkpoint alone (seed + e, its Adam moments)
        goes on; model 0 when nothing was validated (an interrupt)."""
        if self.model.n_models == 1:
            return
        from arm_imitation.learn.loop import narrow_adam

        sel = self.selection
        sel.restore()
        self.candidate = (sel.where or {}).get("candidate", 0)
        config, self.model = policies.pick(self.config, self.model, self.candidate)
        self.config["model"].update(config["model"])  # in place: training writes this config
        self.opt = narrow_adam(self.opt, self.model.parameters(), self.candidate)
        sel.narrow(self.model)
        self.gains = None if self.gains is None else {k: v[:1] for k, v in self.gains.items()}
        self.batch = self._batch()

    def _final_check(self, state: LoopState) -> None:
        """Validate a round that ended between two checks (a loss plateau)."""
        sel = self.selection
        if sel is not None and (not sel.history or sel.history[-1]["step"] != state.step):
            sel(state)

    def timing(self, loop_s: float) -> dict:
        """metrics.json's timing fields of the fit (rounds, validation history, the selected checkpoint)."""
        sel = self.selection
        return {
            "data_setup_s": self.setup_s,
            "loop_wall_s": loop_s,
            "rounds": self.log,
            "validation": sel.history if sel is not None else [],
            "selected": None if sel is None or sel.where is None else {"score": sel.best, **sel.where},
            "lyapunov_fit": self.lyapunov,
        }
