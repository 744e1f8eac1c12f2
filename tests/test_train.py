"""train.py on a real recording: loss decreases, certificate, determinism, interrupt/resume, CLI."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from train_fixtures import SHAPE, tiny_demos, tiny_settings, trained_run

from arm_imitation.cli.train_policy import main
from arm_imitation.errors import CheckpointError, ConfigError
from arm_imitation.learn.checkpoint import RESUME_FILE, WEIGHTS_FILE
from arm_imitation.learn.training import EXIT_INTERRUPTED, train

REPO = Path(__file__).resolve().parents[1]


def _metrics(run: Path) -> dict:
    return json.loads((run / "metrics.json").read_text())


def test_m2_loss_decreases_and_certificate_holds():
    rand = _metrics(trained_run("m2_random_init", init="random"))["loss_history"]
    assert rand[-1]["total"] < 0.2 * rand[0]["total"]
    assert all(b["total"] < a["total"] for a, b in zip(rand[:-1], rand[1:]))
    run = trained_run("m2_coupling")  # least-squares start: already near the optimum of the linear part
    ls = _metrics(run)["loss_history"]
    assert ls[-1]["step"] == 29 and ls[0]["total"] < 1e-3 * rand[0]["total"] and ls[-1]["total"] < 1.1 * ls[0]["total"]
    cert = json.loads((run / "certificate.json").read_text())
    A, B, K, Acl, P = (np.array(cert[k]) for k in ("A", "B", "K", "A_CL", "P"))
    assert cert["certified"] and cert["spectral_radius"] < 1
    assert np.max(np.abs(np.linalg.eigvals(Acl))) == pytest.approx(cert["spectral_radius"], rel=1e-12)
    assert np.linalg.norm(A + B @ K - Acl, 2) < 1e-10 and cert["A_plus_BK_minus_A_CL_norm"] < 1e-10
    assert np.linalg.eigvalsh(P).min() == pytest.approx(cert["P_min_eig"], rel=1e-9) and cert["P_min_eig"] > 0
    D = P - Acl.T @ P @ Acl
    assert np.allclose(D, np.eye(len(P)), atol=1e-8)  # the Lyapunov equation P − A_CLᵀ P A_CL = I


def test_metrics_report_torque_imitation_on_train_and_heldout():
    m = _metrics(trained_run("m2_coupling"))
    assert m["status"] == "max_iters" and m["iterations"] == 30 and m["wall_time_s"] > 0
    for split in ("train", "heldout"):
        rec = m["imitation"][split]["all"]
        assert rec["n"] > 0 and np.isfinite(rec["rmse_nm"]) and len(rec["rmse_per_joint_nm"]) == 2


def test_same_seed_same_bytes(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for out in (a, b):
        assert train(tiny_settings(out, max_iters=15))[0] == 0
    for name in (WEIGHTS_FILE, "config.json", "certificate.json"):
        assert (a / name).read_bytes() == (b / name).read_bytes()
    c = tmp_path / "c"
    train(tiny_settings(c, max_iters=15, seed=1))
    assert (a / WEIGHTS_FILE).read_bytes() != (c / WEIGHTS_FILE).read_bytes()


@pytest.mark.parametrize("method", ["m2", "bc"])
def test_interrupted_then_resumed_equals_uninterrupted(tmp_path, method):
    full, part = tmp_path / "full", tmp_path / "part"
    assert train(tiny_settings(full, method=method, max_iters=24))[0] == 0
    code, m = train(tiny_settings(part, method=method, max_iters=24, stop_after=11))
    assert code == EXIT_INTERRUPTED and m["status"] == "interrupted" and m["iterations"] == 11
    with pytest.raises(ConfigError, match="already holds a run"):
        train(tiny_settings(part, method=method, max_iters=24))
    with pytest.raises(CheckpointError, match=r"hyper\.lr"):
        train(tiny_settings(part, method=method, max_iters=24, lr=1e-2), resume=True)
    assert train(tiny_settings(part, method=method, max_iters=24), resume=True)[0] == 0
    assert (full / WEIGHTS_FILE).read_bytes() == (part / WEIGHTS_FILE).read_bytes()
    assert (full / RESUME_FILE).read_bytes() != b""
    assert _metrics(full)["loss_history"] == _metrics(part)["loss_history"]


def test_sigterm_saves_a_resumable_checkpoint(tmp_path):
    out = tmp_path / "run"
    before = signal.getsignal(signal.SIGTERM)  # SIG_DFL, or Ray's where an earlier test started Ray here
    timer = threading.Timer(3.0, os.kill, (os.getpid(), signal.SIGTERM))
    timer.start()
    try:
        code, m = train(tiny_settings(out, max_iters=10**6))
    finally:
        timer.cancel()
    assert code == EXIT_INTERRUPTED and 0 <= m["iterations"] < 10**6  # 0 when start-up is slow
    assert signal.getsignal(signal.SIGTERM) == before  # handlers restored
    code, m2 = train(tiny_settings(out, max_iters=m["iterations"] + 3), resume=True)
    assert code == 0 and m2["iterations"] == m["iterations"] + 3


def test_cli_smoke_and_errors(tmp_path, capsys):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    out = tmp_path / "cli"
    cmd = [
        sys.executable,
        "-m",
        "arm_imitation.cli.train_policy",
        "--demos",
        str(tiny_demos()),
        "--shape",
        SHAPE,
        "--method",
        "m2",
        "--alpha",
        "linear",
        "--n-z",
        "6",
        "--max-iters",
        "5",
        "--round-iters",
        "2",
        "--val-every",
        "2",
        "--no-progress",
        "--out",
        str(out),
    ]
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=REPO, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "held-out torque RMSE" in res.stdout
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["method"] == "m2" and cfg["alpha"] == "linear" and cfg["linear_offset"] is True
    assert cfg["training"]["rounds"] == 2 and cfg["data"]["validation"] == [1]  # the defaults: rounds, validation
    assert main(cmd[3:]) == 2  # same command again: refuses to overwrite the run
    assert "--resume to continue it or --overwrite" in capsys.readouterr().err
    assert main(["--demos", str(tiny_demos()), "--method", "dagger"]) == 2
    assert main(["--demos", str(tmp_path / "missing"), "--out", str(tmp_path / "x")]) == 2


def test_unknown_choice_lists_valid_ones(capsys):
    assert main(["--demos", "d", "--alpha", "cubic"]) == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'cubic'" in err and "'coupling'" in err and "'linear'" in err


def test_config_file_then_options_and_settings_json_reproduces_the_run(tmp_path, capsys):
    """--config (TOML) < options given; the run's settings.json trains the same bytes again."""
    from safetensors.numpy import load_file

    (tmp_path / "run.toml").write_text(
        f'demo_dir = "{tiny_demos() / SHAPE}"\nn_z = 6\nmax_iters = 9\nround_iters = 3\nlr = 0.5\n'
    )
    first = tmp_path / "first"
    argv = ["--config", str(tmp_path / "run.toml"), "--lr", "0.003", "--no-progress", "--out", str(first)]
    assert main(argv) == 0
    settings = json.loads((first / "settings.json").read_text())
    assert (settings["n_z"], settings["max_iters"], settings["lr"]) == (6, 9, 0.003)  # the option beat the file
    assert (first / "loss.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    again = tmp_path / "again"
    assert main(["--config", str(first / "settings.json"), "--out", str(again)]) == 0
    a, b = load_file(first / "policy.safetensors"), load_file(again / "policy.safetensors")
    assert a.keys() == b.keys() and all(a[k].tobytes() == b[k].tobytes() for k in a)
    (tmp_path / "bad.toml").write_text("n_zz = 6\n")
    assert main(["--config", str(tmp_path / "bad.toml"), "--demos", str(tiny_demos() / SHAPE)]) == 2
    assert "unknown settings ['n_zz']" in capsys.readouterr().err
    assert main(["--config", str(tmp_path / "run.yaml")]) == 2
    assert ".json or .toml" in capsys.readouterr().err
