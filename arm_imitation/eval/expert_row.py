"""The expert row of an evaluation: the demonstrator through exactly the learner's scenarios.

For every evaluated held-out demo the recording's computed-torque expert
(:func:`arm_imitation.data.replay.recorded_expert`) tracks the demo's time-indexed reference through
the same lock-step batch as the policy (nominal, perturbed starts, pushes, mismatched arms), and is
scored the same way, so every number has the demonstrator's beside it; under mismatch the policy's
``end_vs_expert_mm`` is its distance from where the expert settles on the same arm. Runs that share
the demo folder, the demo and the learner's state space share one expert batch.
"""

from __future__ import annotations

from arm_imitation.eval.diagnostics import aggregate_diagnostics, rollout_diagnostics, run_expert
from arm_imitation.eval.records import rollout_records, score_rows
from arm_imitation.eval.scoring import aggregate


class ExpertRow:
    """The expert's rollouts and records of one evaluation, one batch per (folder, demo, state space)."""

    def __init__(self, cfg, many_plants: bool = False) -> None:
        self.cfg, self.many_plants = cfg, many_plants
        self.results: dict[tuple, object] = {}
        self.records: list[dict] = []

    def label(self, lr) -> str:
        """ "expert", or "expert@<shape>/<variant>" when the evaluation spans several plants."""
        return f"expert@{lr.shape}/{lr.variant}" if self.many_plants else "expert"

    def result(self, lr, case, batch):
        """The expert's RolloutResult of ``batch`` of run ``lr`` for ``case`` (run once per key; its
        records kept under :meth:`label`)."""
        key = (str(lr.demo_dir), case.index, lr.policy.state_space)
        if key not in self.results:
            label = self.label(lr)
            from arm_imitation.data.replay import recorded_expert

            meta, xml = lr.demo_files[case.index]
            res = run_expert(lr.plant, batch, recorded_expert(meta, xml), self.cfg.threads)
            scores = score_rows(res, case, lr, self.cfg.criteria, batch.pushes)
            rows = rollout_records(res, scores, batch, lr, label, case)
            diag = rollout_diagnostics(res, case, _NoModel(lr.policy), lr.plant, scores, self.cfg.criteria)
            self.records += [{**r, **d, "run": None, "seed": None} for r, d in zip(rows, diag)]
            self.results[key] = res
        return self.results[key]

    def metrics(self) -> dict:
        """metrics.json's "expert": labels, records per scenario, aggregates per scenario and label."""
        labels = list(dict.fromkeys(r["label"] for r in self.records))
        scenarios = {s: [r for r in self.records if r["scenario"] == s] for s in self.cfg.scenarios}
        tol, seed = self.cfg.criteria.tol_mm, self.cfg.scenario.seed
        agg = {
            s: {
                lab: {**aggregate(g, seed=seed), **aggregate_diagnostics(g, tol)}
                for lab in labels
                if (g := [r for r in recs if r["label"] == lab])
            }
            for s, recs in scenarios.items()
        }
        return {"policies": labels, "scenarios": scenarios, "aggregate": agg}


class _NoModel:
    """The evaluated policy's state map without its model: the expert row has no model prediction."""

    def __init__(self, policy) -> None:
        self.state, self.state_space = policy.state, policy.state_space

    def predict(self, x0, T: int) -> None:
        return None
