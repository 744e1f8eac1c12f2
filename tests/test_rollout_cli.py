"""`rollout-policy` end to end on real recorded demos and real trained runs (tiny budget)."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rerun_fixtures import read_rrd, temporal
from rollout_fixtures import bc_run, demo_dir, m2_run

from arm_imitation.cli.rollout_policy import build_parser, eval_config, main, scenario_list
from arm_imitation.learn.handover import HandoverConfig

REQUIRED = {
    "nse_state",
    "nse_task",
    "path_rms_mm",
    "dtw_mm",
    "final_dist_mm",
    "converged",
    "diverged",
    "max_torque_ratio",
    "wall_time_s",
    "sim_failed",
    "name",
    "scenario",
    "label",
    "demo",
}


def test_cli_subprocess_m2_vs_bc(tmp_path):
    out = tmp_path / "eval"
    env = dict(os.environ, MUJOCO_GL="egl", RERUN_TELEMETRY_ENABLED="false")
    cmd = [
        sys.executable,
        "-m",
        "arm_imitation.cli.rollout_policy",
        str(m2_run()),
        str(bc_run()),
        "--demos",
        str(demo_dir().parent),
        "--out",
        str(out),
        "--n-perturbed",
        "2",
        "--n-pushes",
        "2",
        "--extra-time",
        "0.5",
        "--threads",
        "2",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "m2-coupling" in proc.stdout and "bc" in proc.stdout and "rerun " in proc.stdout
    rows = {line.split()[0]: line for line in proc.stdout.splitlines() if line.startswith(("m2-", "bc ", "expert "))}
    assert {"m2-coupling", "m2-coupling+handover", "bc", "expert"} <= set(rows) and "model nse (plant)" in proc.stdout
    assert "m2-coupling+handover: rollouts handed to the goal regulator: nominal " in proc.stdout
    assert " (why: " in proc.stdout
    assert "plant cert" in proc.stdout and rows["m2-coupling"].split("|")[-1].strip() != "-"
    assert "V monotone" in proc.stdout and rows["bc"].split("|")[-3].strip() == "-"  # BC has no V
    k, n = map(int, rows["m2-coupling"].split("|")[-3].split("/"))
    assert 0 <= k <= n
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics["scenarios"]) == {"nominal", "perturbed", "pushes", "mismatch"}
    counts = {"nominal": 1, "perturbed": 2, "pushes": 2, "mismatch": 4}
    for scen, recs in metrics["scenarios"].items():
        assert len(recs) == 3 * counts[scen]  # two runs, one held-out demo each; M2 also under the handover
        for rec in recs:
            assert REQUIRED <= set(rec), REQUIRED - set(rec)
        handed = [r["handover_step"] >= 0 for r in recs if r["label"] == "m2-coupling+handover"]
        supervised = metrics["aggregate"][scen]["m2-coupling+handover"]
        assert supervised["handovers"] == sum(handed) == sum(supervised["handover_reasons"].values())
        for label in ("m2-coupling", "m2-coupling+handover", "bc"):
            agg = metrics["aggregate"][scen][label]
            assert agg["n"] == counts[scen]
            assert agg["converged"] == sum(r["converged"] for r in recs if r["label"] == label)
    assert all("lyapunov_monotone" in r for r in metrics["scenarios"]["nominal"] if r["label"] == "m2-coupling")
    checks = metrics["plant_check"]
    assert set(checks) == {"m2-coupling_s0", "bc_s0"}
    assert isinstance(checks["m2-coupling_s0"]["plant_certificate"]["passed"], bool)
    if not checks["m2-coupling_s0"]["plant_certificate"]["passed"]:  # a failing plant section is in the summary
        assert "plant certificate FAILED for ['m2-coupling_s0']" in proc.stdout
    assert metrics["expert"]["policies"] == ["expert"] and metrics["expert"]["aggregate"]["nominal"]["expert"]["n"] == 1
    assert checks["m2-coupling_s0"]["rho_model"] is not None and checks["bc_s0"]["rho_model"] is None
    comparison = json.loads((out / "comparison.json").read_text())
    assert comparison["policies"] == ["m2-coupling", "m2-coupling+handover", "bc"]
    assert metrics["rrd"] == str(out / "rollouts.rrd")
    entities = read_rrd(out / "rollouts.rrd")  # Rerun's own reader: every rollout has its subtree
    for rec in metrics["scenarios"]["perturbed"]:
        label = rec["label"].replace("+handover", "_s0_handover") if "+" in rec["label"] else f"{rec['label']}_s0"
        root = f"/rollouts/{label}/{rec['name']}"
        steps, times, q = temporal(entities[f"{root}/joints/q"], "Scalars:scalars")
        assert list(steps) == list(range(rec["n_samples"])) and q.shape == (rec["n_samples"], 2)
        np.testing.assert_allclose(times, 0.05 * steps, atol=1e-9)
        np.testing.assert_allclose(q[0], rec["start_q"], rtol=0, atol=1e-12)


def test_cli_errors_and_options(tmp_path, capsys):
    assert main([str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2
    assert "no config.json" in capsys.readouterr().err
    # a held-out demo that is not the file the run was trained beside is refused
    demos = tmp_path / "demos" / "Angle"
    shutil.copytree(demo_dir(), demos)
    with open(demos / "demo_2.mcap", "ab") as fh:
        fh.write(b"\0")
    code = main([str(m2_run()), "--demos", str(demos.parent), "--out", str(tmp_path / "o2"), "--no-rrd"])
    assert code == 2 and "SHA-256" in capsys.readouterr().err
    code = main([str(m2_run()), "--demos", str(tmp_path / "empty"), "--out", str(tmp_path / "o3")])
    assert code == 2 and "--demos" in capsys.readouterr().err
    out = tmp_path / "o4"
    args = [str(m2_run()), "--demos", str(demo_dir()), "--out", str(out), "--no-rrd", "--scenario", "nominal"]
    assert main([*args, "--no-handover"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert list(metrics["scenarios"]) == ["nominal"] and metrics["rrd"] is None
    assert metrics["policies"] == ["m2-coupling"]
    assert not (out / "rollouts.rrd").exists() and not (out / "comparison.json").exists()
    assert main(["--help"]) == 0


def test_parser_and_scenario_selection():
    args = build_parser().parse_args(["r", "--out", "o", "--scenario", "pushes", "--scenario", "nominal"])
    assert scenario_list(args.scenario) == ("nominal", "pushes")
    assert scenario_list(None) is None and scenario_list(["all"]) == ("nominal", "perturbed", "pushes", "mismatch")
    assert eval_config(args).scenario.n_perturbed == 20 and args.rrd is None and not args.no_rrd
    assert eval_config(args).scenarios == ("nominal", "pushes") and eval_config(args).supervisor.kappa == 3.0
    args = build_parser().parse_args(["r", "--out", "o", "--handover-kappa", "2", "--handover-arm", "0.01"])
    assert eval_config(args).supervisor == HandoverConfig(kappa=2.0, arm_terminal=0.01)
    with pytest.raises(SystemExit):
        build_parser().parse_args(["r", "--out", "o", "--rrd", "x.rrd", "--no-rrd"])
    assert Path(build_parser().parse_args(["r", "--out", "o", "--connect"]).connect).name == "proxy"


def test_an_earlier_evaluation_is_kept_and_settings_json_reproduces_it(tmp_path, capsys):
    out, small = tmp_path / "eval", ["--n-perturbed", "1", "--n-pushes", "1", "--extra-time", "0.2", "--threads", "1"]
    base = [str(m2_run()), "--demos", str(demo_dir()), "--no-rrd"]
    assert main([*base, "--out", str(out), *small, "--scenario", "nominal", "--scenario", "pushes"]) == 0
    first = (out / "metrics.json").read_bytes()
    assert main([*base, "--out", str(out)]) == 2  # refused: nothing replaced
    assert "--overwrite" in capsys.readouterr().err and (out / "metrics.json").read_bytes() == first
    for name in ("trajectories.png", "scores.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG"
    settings = json.loads((out / "settings.json").read_text())
    assert settings["scenarios"] == ["nominal", "pushes"] and settings["scenario"]["n_pushes"] == 1
    again = tmp_path / "again"
    assert main([*base, "--out", str(again), "--config", str(out / "settings.json"), "--no-figures"]) == 0
    a, b = (json.loads((d / "metrics.json").read_text())["scenarios"] for d in (out, again))
    timing = {"wall_time_s", "batch_wall_time_s"}
    assert [{k: v for k, v in r.items() if k not in timing} for s in a for r in a[s]] == [
        {k: v for k, v in r.items() if k not in timing} for s in b for r in b[s]
    ]
    assert not (again / "scores.png").exists()
    (tmp_path / "eval.toml").write_text(
        'scenarios = ["nominal"]\n[scenario]\nextra_time = 0.1\n[criteria]\ntol_mm = 7.5\n'
    )
    assert main([*base, "--out", str(out), "--overwrite", "--config", str(tmp_path / "eval.toml")]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert list(metrics["scenarios"]) == ["nominal"] and metrics["config"]["criteria"]["tol_mm"] == 7.5
    (tmp_path / "typo.toml").write_text("[scenario]\nn_pushez = 3\n")
    assert main([*base, "--out", str(tmp_path / "t"), "--config", str(tmp_path / "typo.toml")]) == 2
    assert "n_pushez" in capsys.readouterr().err
