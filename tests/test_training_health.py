"""Divergent and no-op training is detected, reported and not written; valid runs are untouched by it."""

from __future__ import annotations

import json

import pytest
from train_fixtures import SHAPE, tiny_demos, tiny_settings, trained_run

from arm_imitation.cli.train_policy import main as train_main
from arm_imitation.errors import TrainingDivergedError
from arm_imitation.learn import health
from arm_imitation.learn.training import train


def test_huge_learning_rate_diverges_and_writes_nothing(tmp_path):
    out = tmp_path / "run"
    with pytest.raises(TrainingDivergedError, match="the loss grew from .* held-out torque RMSE rose from") as err:
        train(tiny_settings(out, lr=1e6, warmup=0, max_iters=20))
    assert "Nothing was written" in str(err.value)
    assert not out.exists() and not list(tmp_path.iterdir())


def test_overflowing_loss_weight_is_a_no_op_and_the_old_run_survives(tmp_path, capsys):
    out = tmp_path / "run"
    assert train(tiny_settings(out, max_iters=5))[0] == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    with pytest.raises(TrainingDivergedError, match="no parameter changed"):
        train(tiny_settings(out, max_iters=5, c4=1e300), overwrite=True)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    # the paper's one loop: every parameter sits in the overflowing term (with the default rounds,
    # the on-policy identification episodes still move the embedding)
    args = ["--demos", str(tiny_demos()), "--shape", SHAPE, "--n-z", "8", "--preset", "m2_paper", "--no-progress"]
    assert train_main([*args, "--max-iters", "5", "--c4", "1e300", "--out", str(tmp_path / "cli")]) == 1
    err = capsys.readouterr().err
    assert "train-policy: training failed: training after 5 iterations is unusable: no parameter changed" in err
    # the defaults: the rounds' identification episodes still move part of the model; the loss's size is caught
    argv = ["--demos", str(tiny_demos()), "--shape", SHAPE, "--n-z", "8", "--no-progress", "--c4", "1e300"]
    assert train_main([*argv, "--max-iters", "4", "--round-iters", "2", "--out", str(tmp_path / "cli2")]) == 1
    assert "beyond what float64 gradients carry" in capsys.readouterr().err and not (tmp_path / "cli2").exists()


def test_a_normal_run_passes_and_records_its_start():
    for name in ("m2_coupling", "rollout_bc"):
        run = trained_run(name, method="bc") if name == "rollout_bc" else trained_run(name)
        start = json.loads((run / "resume.json").read_text())["health"]["initial_heldout_rmse_nm"]
        m = json.loads((run / "metrics.json").read_text())
        final = m["imitation"]["heldout"]["all"]["rmse_nm"]
        assert 0 < final < health.HealthLimits().heldout_growth * start
        history = [row["total"] for row in m["loss_history"]]
        assert history[-1] < health.HealthLimits().loss_growth * history[0]
