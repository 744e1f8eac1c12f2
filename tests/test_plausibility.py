"""Physically impossible (but finite, well-formed) demo values are refused, naming file, topic and step."""

from __future__ import annotations

import numpy as np
import pytest
from hostile_fixtures import clean_demos, rewrite
from train_fixtures import SHAPE, tiny_demos

from arm_imitation.cli.train_policy import main as train_main
from arm_imitation.data.plausibility import PlausibilityLimits, check_record, joint_bounds
from arm_imitation.data.writer import read_demo_dir
from arm_imitation.errors import ConfigError, ImplausibleDataError
from arm_imitation.learn.dataset import DatasetConfig, load_dataset
from arm_imitation.sim.plant import Plant


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("q", 1e6, r"/joint_states position at step 10, joint 'shoulder': 1e\+06 rad"),
        ("qd", -400.0, r"/joint_states velocity at step 10, joint 'shoulder': -400 rad/s"),
        ("tau", 1e200, r"/joint_states effort at step 10, joint 'shoulder': 1e\+200 N·m"),
        ("tau_expert", 13.0, r"/expert/effort effort at step 10, joint 'shoulder': 13 N·m"),
    ],
)
def test_impossible_values_are_refused(tmp_path, field, value, match):
    demos = clean_demos(tmp_path)
    rewrite(demos / "demo_1.mcap", **{field: [((10, 0), value)]})
    with pytest.raises(ImplausibleDataError, match=f"demo_1.mcap: {match} is outside the plausible range"):
        load_dataset(demos, DatasetConfig())


def test_cli_refuses_before_training(tmp_path, capsys):
    demos = clean_demos(tmp_path / "d")
    rewrite(demos / "demo_0.mcap", q=[((3, 1), 1e6)])
    out = tmp_path / "run"
    assert train_main(["--demos", str(demos), "--out", str(out), "--max-iters", "3", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "demo_0.mcap" in err and "step 3" in err and "elbow" in err and "Traceback" not in err
    assert not out.exists()


def test_recorded_demos_are_well_inside_the_bounds():
    records = read_demo_dir(tiny_demos() / SHAPE)
    plant = Plant.from_demo(records[0].mjcf_xml, records[0].metadata)
    bounds = joint_bounds(plant.model, PlausibilityLimits())
    np.testing.assert_allclose(bounds, [[-3.5, 3.5], [0.05 - 0.5, 2.9 + 0.5]])
    for rec in records:
        check_record(rec, plant, "x")
        tight = PlausibilityLimits(angle_margin=1e-9, speed_factor=0.5, torque_factor=1.0)
        check_record(rec, plant, "x", tight)  # even a tight bound holds: the default is a wide margin
    with pytest.raises(ConfigError, match="finite and > 0"):
        PlausibilityLimits(speed_factor=float("nan"))
