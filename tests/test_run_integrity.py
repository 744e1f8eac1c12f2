"""Loading a run recomputes what can be recomputed and refuses a certificate or config that disagrees."""

from __future__ import annotations

import json
import shutil

import pytest
from rollout_fixtures import demo_dir, m2_run

from arm_imitation.cli.rollout_policy import main as rollout_main
from arm_imitation.cli.train_policy import main as train_main
from arm_imitation.errors import CheckpointError
from arm_imitation.learn.checkpoint import DIGEST_KEY, seal
from arm_imitation.learn.deploy import load_policy


@pytest.fixture
def run(tmp_path):
    out = tmp_path / "run"
    shutil.copytree(m2_run(), out)
    return out


def _edit(path, change, reseal=False):
    obj = json.loads(path.read_text())
    change(obj)
    path.write_text(json.dumps(seal(obj) if reseal else obj))


@pytest.mark.parametrize(
    "key, value, match",
    [
        ("spectral_radius", 0.1, r"spectral_radius: stored 0.1, recomputed 0.9"),
        ("certified", False, "certified: stored False, recomputed True"),
        ("P_min_eig", 1e3, "P_min_eig: stored 1000.0"),
        ("A_plus_BK_minus_A_CL_norm", 0.5, "A_plus_BK_minus_A_CL_norm: stored 0.5"),
    ],
)
def test_edited_certificate_numbers_are_refused(run, key, value, match):
    _edit(run / "certificate.json", lambda c: c.__setitem__(key, value))
    with pytest.raises(CheckpointError, match=f"was edited.*{match}"):
        load_policy(run)


def test_certificate_matrices_and_residuals_are_recomputed(run):
    def scale_p(c):
        c["P"] = [[2 * v for v in row] for row in c["P"]]

    _edit(run / "certificate.json", scale_p)
    with pytest.raises(
        CheckpointError, match=r"P differs from the weights' P; its P does not solve P − A_CLᵀ P A_CL = I"
    ):
        load_policy(run)
    (run / "certificate.json").unlink()
    with pytest.raises(CheckpointError, match="certificate not found"):
        load_policy(run)


def test_config_digest_refuses_an_edit(run, capsys):
    cfg = run / "config.json"
    _edit(cfg, lambda c: c["normalization"].__setitem__("x_scale", [0, 0, 0, 0]))
    with pytest.raises(CheckpointError, match="was edited or corrupted: its content does not match its config_sha256"):
        load_policy(run)
    assert rollout_main([str(run), "--demos", str(demo_dir()), "--out", str(run.parent / "ev"), "--no-rrd"]) == 2
    assert "config_sha256" in capsys.readouterr().err
    _edit(cfg, lambda c: None, reseal=True)  # even with a matching digest the zero scales are refused
    with pytest.raises(
        CheckpointError, match=r"normalization.x_scale: \[0, 0, 0, 0\] \(expected 4 finite numbers > 0\)"
    ):
        load_policy(run)
    _edit(cfg, lambda c: c.pop(DIGEST_KEY))
    with pytest.raises(CheckpointError, match="carries no config_sha256: it was written before"):
        load_policy(run)


@pytest.mark.parametrize(
    "change, match",
    [
        (lambda c: c.pop("normalization"), "normalization.x_scale: missing"),
        (lambda c: c["normalization"].__setitem__("u_scale", "abc"), "normalization.u_scale: 'abc'"),
        (lambda c: c.__setitem__("plant", 5), "plant.shape: missing"),
        (
            lambda c: c["plant"].__setitem__("shape", "../../x"),
            "plant.shape: '../../x' \\(expected a LASA shape name\\)",
        ),
        (lambda c: c["data"].__setitem__("holdout", [True]), "data.holdout"),
        (lambda c: c["hyper"].__setitem__("seed", 0.5), "hyper.seed"),
    ],
)
def test_bad_config_fields_are_typed_errors(run, change, match):
    _edit(run / "config.json", change, reseal=True)
    with pytest.raises(CheckpointError, match=f"invalid fields: .*{match}"):
        load_policy(run)


def test_deeply_nested_json_is_a_typed_error(run, capsys):
    for name in ("config.json", "certificate.json"):
        (run / name).write_text("[" * 100_000 + "]" * 100_000)
        with pytest.raises(CheckpointError, match="nested too deeply"):
            load_policy(run)
        shutil.copy(m2_run() / name, run / name)
    deep = run.parent / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    assert train_main(["--config", str(deep), "--demos", str(demo_dir()), "--out", str(run.parent / "t")]) == 2
    assert rollout_main([str(run), "--config", str(deep), "--out", str(run.parent / "e")]) == 2
    err = capsys.readouterr().err
    assert err.count("is nested too deeply to be a table of settings") == 2 and "Traceback" not in err
