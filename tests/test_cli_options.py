"""Command lines: help on every option with its default stated once, no heavy import for --help,
repeated list options accumulate, generated options layer defaults < --config file < command line."""

import argparse
import subprocess
import sys
from pathlib import Path

import pytest

from arm_imitation.cli import record_demos, rollout_policy, train_policy
from arm_imitation.paper.m1.benchmark import parse_args as m1_args

TOOLS = Path(__file__).resolve().parents[1] / "tools"
PARSERS = {"record-demos": record_demos, "train-policy": train_policy, "rollout-policy": rollout_policy}


@pytest.mark.parametrize("name", PARSERS)
def test_every_option_has_help_and_states_its_default_once(name):
    parser = PARSERS[name].build_parser()
    text = parser.format_help()
    for action in parser._actions:
        if action.help == argparse.SUPPRESS or isinstance(action, argparse._HelpAction):
            continue
        assert action.help, f"{name} {action.option_strings or action.dest} has no help"
    for block in text.split("\n  -")[1:]:
        assert block.count("default") <= 1, block


def test_help_imports_no_torch_mujoco_scipy_or_viewer():
    code = (
        "import sys\n"
        "from arm_imitation.cli import record_demos, rollout_policy, train_policy\n"
        "for m in (record_demos, train_policy, rollout_policy):\n"
        "    assert m.main(['--help']) == 0\n"
        "print(sorted(k for k in ('torch', 'mujoco', 'dm_control', 'scipy', 'matplotlib', 'rerun', 'mcap') "
        "if k in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]"


def test_repeated_list_options_accumulate():
    args = m1_args(["--shape", "Angle", "--shape", "Sine", "CShape", "--fold", "1", "--fold", "2", "--out", "x"])
    assert args.shape == ["Angle", "Sine", "CShape"] and args.fold == [1, 2]
    from arm_imitation.paper.closed_loop.run import build_parser

    assert build_parser().parse_args([]).seeds == [0]  # the default stays until the option is given
    assert build_parser().parse_args(["--seeds", "1", "--seeds", "2"]).seeds == [1, 2]
    holdout = train_policy.build_parser().parse_args(["--holdout", "1", "--holdout", "2"])
    assert train_policy.settings_from_args(holdout.__class__(**{**vars(holdout), "demos": Path("d")})).holdout == (1, 2)


def test_bench_policy_help_is_help():
    out = subprocess.run([sys.executable, str(TOOLS / "bench_policy.py"), "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "usage:" in out.stdout and "RUN_DIR" in out.stdout


def test_bench_plant_sim_prints_each_timing_and_the_ratios():
    cmd = [sys.executable, str(TOOLS / "bench_plant_sim.py"), "--windows", "3", "--horizon", "2", "--reps", "1"]
    out = subprocess.run([*cmd, "--drawn", "2"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "K per control period" in out.stdout and "K once per pass" in out.stdout and "x faster" in out.stdout
    assert "2 drawn windows" in out.stdout and "faster than all" in out.stdout


def test_bench_lyapunov_fit_prints_both_fits_and_their_ratio():
    cmd = [sys.executable, str(TOOLS / "bench_lyapunov_fit.py"), "--rollouts", "3", "--length", "20", "--tube", "64"]
    out = subprocess.run([*cmd, "--repeats", "1"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "adam fit:" in out.stdout and "lp fit (from it):" in out.stdout and "lp / adam =" in out.stdout


def test_optional_numbers_take_none_on_the_command_line():
    parser = train_policy.build_parser()
    args = parser.parse_args(["--val-demo", "none", "--s-max", "none"])
    assert args.val_demo is None and args.s_max is None
    assert parser.parse_args(["--val-demo", "3"]).val_demo == 3
    with pytest.raises(SystemExit):
        parser.parse_args(["--val-demo", "2.5"])
