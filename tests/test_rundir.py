"""Run directories: committed as a whole, under an exclusive lock, into a checked folder; an
evaluation never replaces a training run's files."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import threading
import time
from pathlib import Path

import pytest
from rollout_fixtures import demo_dir, m2_run
from train_fixtures import SHAPE, tiny_demos

from arm_imitation.atomic import folder_mode
from arm_imitation.cli.record_demos import main as record_main
from arm_imitation.cli.rollout_policy import main as rollout_main
from arm_imitation.cli.train_policy import main as train_main
from arm_imitation.errors import ConfigError, OutputError
from arm_imitation.learn.deploy import load_policy
from arm_imitation.rundir import RunCommit

TINY = ["--n-z", "6", "--max-iters", "3", "--no-progress"]


def _train(out, *extra) -> int:
    return train_main(["--demos", str(tiny_demos()), "--shape", SHAPE, *TINY, "--out", str(out), *extra])


def _write_run(folder: Path, tag: str) -> None:
    for name in ("config.json", "metrics.json", "policy.safetensors"):
        (folder / name).write_text(tag)


def test_new_run_appears_whole_with_usual_permissions(tmp_path):
    out = tmp_path / "run"
    with RunCommit(out) as commit:
        _write_run(commit.stage(), "new")
        assert out.is_dir() and not any(out.iterdir())  # locked, still empty
    assert sorted(p.name for p in out.iterdir()) == ["config.json", "metrics.json", "policy.safetensors"]
    assert (out.stat().st_mode & 0o777) == folder_mode() and sorted(os.listdir(tmp_path)) == ["run"]


def test_failure_leaves_the_previous_run_and_carries_other_files(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    _write_run(out, "old")
    (out / "eval").mkdir()
    (out / "eval" / "metrics.json").write_text("study's")
    with pytest.raises(RuntimeError, match="crash"), RunCommit(out, "overwrite") as commit:
        _write_run(commit.stage(), "half")
        raise RuntimeError("crash between the writes")
    assert {p.name: p.read_text() for p in out.glob("*.*")} == {
        n: "old" for n in ("config.json", "metrics.json", "policy.safetensors")
    }
    assert sorted(os.listdir(tmp_path)) == ["run"]  # no stage left behind
    with RunCommit(out, "overwrite") as commit:
        _write_run(commit.stage(), "new")
    assert (out / "config.json").read_text() == "new" and (out / "eval" / "metrics.json").read_text() == "study's"
    assert sorted(os.listdir(tmp_path)) == ["run"]


def test_modes_and_refusals(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    _write_run(out, "old")
    with pytest.raises(ConfigError, match="already holds a run"), RunCommit(out):
        pass
    with pytest.raises(ConfigError, match="missing resume.json"), RunCommit(out, "resume"):
        pass
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    with pytest.raises(OutputError, match=r"not empty and holds no train-policy run \(found notes.txt\)"):
        RunCommit(mine, "overwrite").__enter__()
    with RunCommit(out, "overwrite"), pytest.raises(OutputError, match="being written by another process"):
        RunCommit(out, "overwrite").__enter__()
    assert (mine / "notes.txt").read_text() == "keep" and (out / "config.json").read_text() == "old"


def test_train_into_a_folder_that_is_not_a_run_refuses(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "metrics.json").write_text('{"mine": 1}')
    for extra in ((), ("--overwrite",)):
        assert _train(out, *extra) == 2
        assert "holds no train-policy run" in capsys.readouterr().err
    assert [p.name for p in out.iterdir()] == ["metrics.json"] and (out / "metrics.json").read_text() == '{"mine": 1}'


def test_concurrent_runs_into_one_out_exactly_one_succeeds(tmp_path, capsys):
    """Two train-policy runs at once (the first in a thread: flock excludes every other open of the
    folder, in this process or another): one trains, the other is refused at once; one whole run."""
    out = tmp_path / "run"
    first: list[int] = []
    worker = threading.Thread(target=lambda: first.append(_train(out, "--max-iters", "100", "--patience", "0")))
    worker.start()
    try:
        deadline = time.monotonic() + 60
        while not out.exists() and worker.is_alive() and time.monotonic() < deadline:
            time.sleep(0.005)
        time.sleep(0.05)  # the folder exists from just before its lock is taken
        assert worker.is_alive(), "the first run ended before the second started"
        assert _train(out, "--method", "bc") == 2
        assert "being written by another process" in capsys.readouterr().err
    finally:
        worker.join(timeout=120)
    assert first == [0]
    policy = load_policy(out)  # one whole run: weights, config and certificate belong together
    assert policy.method == "m2" and policy.certificate["certified"] and policy.config["hyper"]["max_iters"] == 100


@pytest.fixture
def read_only(tmp_path):
    """An existing empty folder nothing can write into (root: the immutable attribute; else mode 555)."""
    folder = tmp_path / "ro"
    folder.mkdir()
    root = os.geteuid() == 0
    if root:
        if shutil.which("chattr") is None or subprocess.run(["chattr", "+i", str(folder)]).returncode != 0:
            pytest.skip("running as root without chattr +i support")
    else:
        folder.chmod(0o555)
    yield folder
    subprocess.run(["chattr", "-i", str(folder)]) if root else folder.chmod(0o755)


def test_read_only_out_fails_before_any_work(read_only, capsys):
    t0 = time.perf_counter()
    assert _train(read_only) == 2
    err = capsys.readouterr().err
    assert "is not writable" in err and "Traceback" not in err and time.perf_counter() - t0 < 2.0
    assert record_main(["--shape", "Line", "--demo", "0", "--augment", "none", "--out", str(read_only)]) == 2
    assert rollout_main([str(m2_run()), "--out", str(read_only), "--no-rrd"]) == 2
    assert capsys.readouterr().err.count("is not writable") == 2


def test_out_that_is_a_file_or_too_long_is_a_typed_error(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("mine")
    long = tmp_path / ("x" * 300)
    for out, match in ((afile, "is a file, not a folder"), (long, "the limit is 255")):
        assert _train(out) == 2
        assert record_main(["--shape", "Line", "--demo", "0", "--augment", "none", "--out", str(out)]) == 2
        assert rollout_main([str(m2_run()), "--out", str(out), "--no-rrd"]) == 2
        assert capsys.readouterr().err.count(match) == 3
    assert train_main(["--demos", str(tiny_demos()), "--shape", "x" * 300, "--out", str(tmp_path / "r")]) == 2
    assert "unknown LASA shape" in capsys.readouterr().err
    assert afile.read_text() == "mine" and sorted(os.listdir(tmp_path)) == ["afile"]


def test_rollout_never_writes_into_a_training_run(tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(m2_run(), run)
    before = {p.name: p.read_bytes() for p in run.iterdir()}
    assert rollout_main([str(run), "--demos", str(demo_dir()), "--out", str(run), "--no-rrd"]) == 2
    assert "is a train-policy run directory" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in run.iterdir()} == before
    args = [str(run), "--demos", str(demo_dir()), "--out", str(run / "eval"), "--no-rrd", "--no-figures"]
    args += ["--scenario", "nominal"]
    assert rollout_main(args) == 0  # beside the run files, asked for by name
    assert json.loads((run / "metrics.json").read_text())["status"] == "max_iters"
    assert rollout_main([*args, "--overwrite"]) == 0  # its own earlier evaluation is replaced
    (run / "eval" / "metrics.json").write_text('{"mine": 1}')
    assert rollout_main([*args, "--overwrite"]) == 2 and "is not a file this command wrote" in capsys.readouterr().err
    assert (run / "eval" / "metrics.json").read_text() == '{"mine": 1}'
