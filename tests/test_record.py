"""record-demos end to end: real LASA -> MuJoCo expert -> MCAP files read back and checked."""

import json

import mujoco
import numpy as np
import pytest

from arm_imitation.cli.record_demos import build_parser, main
from arm_imitation.data.writer import REQUIRED_METADATA_KEYS, read_demo, read_demo_dir
from arm_imitation.sim.arm import ArmConfig, build_xml
from arm_imitation.task.kinematics import TwoLinkKinematics

KIN = TwoLinkKinematics(0.30, 0.25)
GOAL = np.array([0.30, 0.15])
TAGS = ["clean", "goal0", "goal1", "noise0", "noise1", "perturb0", "perturb1"]


def _run(*args) -> int:
    return main(["--workers", "1", "--no-progress", *map(str, args)])


@pytest.fixture(scope="module")
def sshape(tmp_path_factory):
    out = tmp_path_factory.mktemp("demos")
    assert _run("--shape", "Sshape", "--demo", 2, "--out", out, "--summary-json", out / "s.json") == 0
    return out


def test_files_and_metadata(sshape):
    names = sorted(p.name for p in (sshape / "Sshape").iterdir())
    assert names == sorted([".recording.json", "demo_2.mcap"] + [f"demo_2_{t}.mcap" for t in TAGS[1:]])
    xml = build_xml(ArmConfig())
    for rec in read_demo_dir(sshape / "Sshape"):
        meta = rec.metadata
        assert set(REQUIRED_METADATA_KEYS) <= set(meta)
        assert (meta["shape"], meta["demo_index"], meta["variant"]) == ("Sshape", 2, "vertical")
        assert rec.mjcf_xml == xml and mujoco.MjModel.from_xml_string(rec.mjcf_xml).nu == 2
        np.testing.assert_allclose(meta["q_goal"], KIN.ik(GOAL), atol=1e-15)
        np.testing.assert_allclose(rec.ee, KIN.fk(rec.q), atol=1e-12)  # measured, consistent with q
        assert np.all(np.abs(rec.tau) <= [8, 3]) and np.all(np.abs(rec.tau_expert) <= [8, 3])
        assert np.linalg.norm(rec.ee[-1] - GOAL) < 1e-3 or meta["episode"].startswith("noise")
    summary = json.loads((sshape / "s.json").read_text())
    assert summary["shapes"][0]["shape"] == "Sshape" and summary["shapes"][0]["files"] == 7


def test_clean_demo_tracks_and_settles(sshape):
    rec = read_demo(sshape / "Sshape" / "demo_2.mcap")
    err = np.linalg.norm(rec.ee - rec.ee_ref, axis=1)
    assert np.sqrt(np.mean(err**2)) < 1e-3 and err.max() < 2e-3
    np.testing.assert_array_equal(rec.tau, rec.tau_expert)
    assert rec.metadata["noise_std"] == [0.0, 0.0]
    assert np.abs(rec.ee[-20:] - GOAL).max() < 1e-4  # a settled second at the goal
    np.testing.assert_allclose(rec.ee_ref[-20:], np.tile(GOAL, (20, 1)), atol=1e-15)


def test_excitation_episodes(sshape):
    clean = read_demo(sshape / "Sshape" / "demo_2.mcap")
    std = clean.tau.std(axis=0)
    noise = [read_demo(sshape / "Sshape" / f"demo_2_noise{j}.mcap") for j in range(2)]
    for rec in noise:
        np.testing.assert_allclose(rec.metadata["noise_std"], std, rtol=1e-12)
        injected = rec.tau - rec.tau_expert
        assert np.all(np.abs(injected.std(axis=0) / std - 1) < 0.3)
        np.testing.assert_array_equal(rec.ee_ref, clean.ee_ref)
    assert not np.array_equal(noise[0].tau, noise[1].tau)
    for j in range(2):
        pert = read_demo(sshape / "Sshape" / f"demo_2_perturb{j}.mcap")
        assert 0.01 - 1e-9 <= np.linalg.norm(pert.ee[0] - clean.ee[0]) <= 0.02 + 1e-9
        assert np.allclose(pert.qd[0], 0) and np.linalg.norm(pert.ee[-1] - GOAL) < 1e-3
        goal = read_demo(sshape / "Sshape" / f"demo_2_goal{j}.mcap")
        assert 0.0075 - 1e-9 <= np.linalg.norm(goal.ee[0] - GOAL) <= 0.015 + 1e-9
        assert goal.n_steps == 41 and np.linalg.norm(goal.ee[-1] - GOAL) < 1e-4


def test_parallel_equals_serial_and_seed_matters(tmp_path):
    args = ("--shape", "Line", "--demo", 0, "--demo", 1, "--augment", "noise", "--n-noise", 1)
    assert _run(*args, "--out", tmp_path / "a") == 0
    assert main([*map(str, args), "--out", str(tmp_path / "b"), "--workers", "2", "--no-progress"]) == 0
    assert _run(*args, "--out", tmp_path / "c", "--seed", 1) == 0
    a, b, c = (read_demo_dir(tmp_path / d / "Line") for d in "abc")
    assert len(a) == 4 and all(x.equals(y) for x, y in zip(a, b))
    assert np.array_equal(a[0].q, c[0].q) and np.array_equal(a[0].tau, c[0].tau)  # clean: seed-free
    assert not np.array_equal(a[1].tau, c[1].tau) and a[1].metadata["seed"] != c[1].metadata["seed"]


def test_augment_none_removes_stale_files(tmp_path, capsys):
    assert _run("--shape", "Line", "--demo", 0, "--out", tmp_path) == 0
    assert len(list((tmp_path / "Line").glob("*.mcap"))) == 7
    assert _run("--shape", "Line", "--demo", 0, "--out", tmp_path, "--augment", "none", "--variant", "table") == 0
    assert [p.name for p in (tmp_path / "Line").glob("*.mcap")] == ["demo_0.mcap"]
    assert "6 stale removed" in capsys.readouterr().out
    assert _run("--shape", "Line", "--demo", 1, "--out", tmp_path, "--augment", "none") == 0
    assert sorted(p.name for p in (tmp_path / "Line").glob("*.mcap")) == ["demo_0.mcap", "demo_1.mcap"]
    rec = read_demo(tmp_path / "Line" / "demo_0.mcap")
    assert rec.metadata["variant"] == "table" and 'gravity="0 0 -9.81' in rec.mjcf_xml


def test_unknown_shape_lists_valid_names(tmp_path, capsys):
    assert _run("--shape", "Circle", "--out", tmp_path) == 2
    err = capsys.readouterr().err
    assert "Circle" in err and "valid names" in err and "Multi_Models_4" in err
    assert not any(tmp_path.iterdir())


def test_unreachable_mapping_writes_nothing(tmp_path, capsys):
    assert _run("--shape", "Sshape", "--shape", "Angle", "--scale", 0.01, "--out", tmp_path) == 2
    err = capsys.readouterr().err
    assert "sample" in err and "annulus" in err and "Sshape demo 0" in err
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize(
    "extra, match",
    [
        (("--control-period", "0.0501"), "whole multiple"),
        (("--augment", "shake"), "valid"),
        (("--demo", "9"), "0..6"),
        (("--singularity-margin", "-1"), "singularity_margin"),
        (("--goal", "0.3", "nan"), "goal"),
        (("--workers", "0"), "workers"),
    ],
)
def test_bad_options_exit_2(tmp_path, capsys, extra, match):
    assert _run("--shape", "Line", "--out", tmp_path, *extra) == 2
    assert match in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_parser_usage_errors(capsys):
    assert build_parser().prog == "record-demos"
    assert main(["--all", "--shape", "Line"]) == 2
    assert main([]) == 2
    assert main(["--help"]) == 0
    assert "--variant" in capsys.readouterr().out


def test_generated_options_default_to_the_parts_defaults_and_a_config_file_layers_under_options(tmp_path):
    from arm_imitation.data.settings import RecordConfig, RecordSettings
    from arm_imitation.errors import ConfigError

    assert RecordSettings().record_config() == RecordConfig()
    cfg = tmp_path / "rec.toml"
    cfg.write_text('variant = "table"\nkp = 50.0\ngoal = [0.31, 0.16]\naugment = "noise"\n')
    from arm_imitation.cli.record_demos import build_parser, config_from_args

    rc = config_from_args(build_parser().parse_args(["--shape", "Angle", "--config", str(cfg), "--kp", "60"]))
    assert (rc.arm.variant, rc.expert.kp, rc.workspace.goal) == ("table", 60.0, (0.31, 0.16))
    assert (rc.augment.n_noise, rc.augment.n_perturb, rc.augment.n_goal) == (2, 0, 0)
    with pytest.raises(ConfigError, match="valid"):
        RecordSettings(augment="noise,wind")
