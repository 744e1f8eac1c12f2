"""Evaluation: --strict makes a failed plant check an error (the study evaluates strictly), runs that
share a label are never pooled, and --serve says where it serves."""

from __future__ import annotations

import json
import shutil
import socket

import pytest
from rollout_fixtures import bc_run, demo_dir, m2_run

from arm_imitation.cli.rollout_policy import _observer, build_parser
from arm_imitation.cli.rollout_policy import main as rollout_main
from arm_imitation.paper.closed_loop.study import StudyConfig, _evaluate, parse_method, summarize_metrics

NOMINAL = ["--demos", str(demo_dir()), "--no-rrd", "--no-figures", "--scenario", "nominal"]


def test_strict_makes_a_failed_plant_check_exit_1_after_writing_metrics(tmp_path, capsys):
    out = tmp_path / "eval"
    assert rollout_main([str(bc_run()), *NOMINAL, "--out", str(out)]) == 0  # the tiny BC fails its plant check
    assert "plant check FAILED" in capsys.readouterr().out
    assert rollout_main([str(bc_run()), *NOMINAL, "--out", str(out), "--strict", "--overwrite"]) == 1
    assert "rollout-policy: strict: plant check FAILED" in capsys.readouterr().err
    check = json.loads((out / "metrics.json").read_text())["plant_check"]["bc_s0"]
    assert check["passed"] is False and check["rho_plant"] > 1
    assert rollout_main([str(m2_run()), *NOMINAL, "--out", str(tmp_path / "m2"), "--strict"]) == 0


def test_the_study_evaluates_strictly(tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(bc_run(), run)
    cfg = StudyConfig(("Angle",), ("vertical",), (parse_method("bc"),), scenarios=("nominal",))
    metrics = _evaluate(run, demo_dir(), cfg)
    assert "plant check FAILED" in metrics["strict_failure"] and "plant check FAILED" in capsys.readouterr().err
    assert summarize_metrics(metrics)["strict_failure"] == metrics["strict_failure"]
    assert json.loads((run / "eval" / "metrics.json").read_text())["strict_failure"] == metrics["strict_failure"]


def test_runs_that_share_a_label_are_not_pooled(tmp_path):
    other = tmp_path / "other"
    shutil.copytree(m2_run(), other)  # a second run with the same method tag and seed
    assert rollout_main([str(m2_run()), str(other), *NOMINAL, "--out", str(tmp_path / "eval")]) == 0
    metrics = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    names = ["m2-coupling_s0", "m2-coupling_s0+handover", "m2-coupling_s0_2", "m2-coupling_s0_2+handover"]
    assert metrics["policies"] == names
    assert [a["n"] for a in metrics["aggregate"]["nominal"].values()] == [1, 1, 1, 1]


def _port_free(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) != 0


def test_serve_prints_its_address(tmp_path, capsys):
    if not _port_free(9876):
        pytest.skip("the default serve port 9876 is in use")
    args = build_parser().parse_args(["run", "--out", str(tmp_path), "--serve"])
    observer = _observer(args)
    try:
        assert "serving the recording at rerun+http://127.0.0.1:9876/proxy" in capsys.readouterr().out
    finally:
        observer.close()
