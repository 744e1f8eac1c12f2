"""Recording keeps a manifest and never removes or replaces a file it did not write; training refuses
incomplete, tampered or leaking demo folders; Ctrl-C and kill -9 leave a recognisable state, and a
recording task stops writing once its driver is gone."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hostile_fixtures import clean_demos, rewrite
from train_fixtures import SHAPE

from arm_imitation.cli.record_demos import main as record_main
from arm_imitation.data.augment import AugmentConfig
from arm_imitation.data.manifest import MANIFEST
from arm_imitation.data.recorder import DemoRecorder
from arm_imitation.data.recording import driver_alive, record_demo
from arm_imitation.data.settings import RecordConfig
from arm_imitation.errors import DatasetError
from arm_imitation.learn.dataset import DatasetConfig, load_dataset

REPO = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(REPO), MUJOCO_GL="egl", RERUN_TELEMETRY_ENABLED="false")


def _record(out, *extra) -> int:
    return record_main(["--shape", "Line", "--demo", "0", "--workers", "1", "--no-progress", "--out", str(out), *extra])


def _manifest(folder: Path) -> dict:
    return json.loads((folder / MANIFEST).read_text())


def test_user_files_are_never_removed_or_replaced(tmp_path, capsys):
    line = tmp_path / "Line"
    line.mkdir()
    (line / "demo_0_mine.mcap").write_bytes(b"user data")
    assert _record(tmp_path, "--augment", "noise", "--n-noise", "1") == 0
    assert (line / "demo_0_mine.mcap").read_bytes() == b"user data" and "0 stale removed" in capsys.readouterr().out
    assert _manifest(line)["status"] == "complete" and set(_manifest(line)["files"]) == {
        "demo_0.mcap",
        "demo_0_noise0.mcap",
    }
    assert _record(tmp_path, "--augment", "none") == 0  # its own noise0 is stale now; the user's file is not
    assert sorted(p.name for p in line.glob("*.mcap")) == ["demo_0.mcap", "demo_0_mine.mcap"]
    (line / "demo_0.mcap").write_bytes(b"edited by hand")  # no longer what the recording wrote
    assert _record(tmp_path, "--augment", "none") == 2
    assert "did not write: ['demo_0.mcap']" in capsys.readouterr().err
    assert (line / "demo_0.mcap").read_bytes() == b"edited by hand"
    (tmp_path / "notes.json").write_text("mine")
    assert _record(tmp_path / "other", "--augment", "none", "--summary-json", str(tmp_path / "notes.json")) == 2
    assert "is not a file this command wrote" in capsys.readouterr().err
    assert (tmp_path / "notes.json").read_text() == "mine" and not (tmp_path / "other").exists()


def test_a_folder_recorded_before_manifests_is_adopted(tmp_path, capsys):
    assert _record(tmp_path, "--augment", "noise", "--n-noise", "1") == 0
    (tmp_path / "Line" / MANIFEST).unlink()
    assert _record(tmp_path, "--augment", "none") == 0
    assert "1 stale removed" in capsys.readouterr().out
    assert sorted(p.name for p in (tmp_path / "Line").glob("*.mcap")) == ["demo_0.mcap"]


def test_training_refuses_tampered_or_leaking_folders(tmp_path):
    for name, edit, match in (
        (
            "dup",
            lambda d: rewrite(d / "demo_0.mcap", d / "demo_2.mcap", meta={"demo_index": 2}),
            "is a copy of training",
        ),
        ("name", lambda d: (d / "demo_1.mcap").rename(d / "demo_5.mcap"), "name says demo 5 'clean' but its metadata"),
        ("tag", lambda d: shutil.copy(d / "demo_1.mcap", d / "demo_1_noise0.mcap"), "demo 1 'noise0'"),
    ):
        demos = clean_demos(tmp_path / name)
        edit(demos)
        with pytest.raises(DatasetError, match=match):
            load_dataset(demos, DatasetConfig())


def test_files_added_after_a_recording_are_refused(tmp_path):
    assert _record(tmp_path, "--augment", "none", "--demo", "1", "--demo", "2") == 0
    load_dataset(tmp_path / "Line", DatasetConfig())  # the recording itself trains
    shutil.copy(tmp_path / "Line" / "demo_1.mcap", tmp_path / "Line" / "demo_1_perturb0.mcap")
    with pytest.raises(DatasetError, match=r"\['demo_1_perturb0.mcap'\] were not written by the recording"):
        load_dataset(tmp_path / "Line", DatasetConfig())


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(args: list[str], cwd: Path) -> subprocess.Popen:
    """The command in its own process group, as a terminal runs it (Ctrl-C reaches the whole group),
    with Ctrl-C's default disposition: a test run started in the background of a shell without job
    control inherits SIGINT ignored, and the command would never see the signal."""
    cmd = [sys.executable, "-m", *args]
    pipes = dict(stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return subprocess.Popen(cmd, env=ENV, cwd=cwd, start_new_session=True, preexec_fn=_default_sigint, **pipes)


def _wait_for_files(folder: Path, proc: subprocess.Popen, n: int = 1) -> None:
    deadline = time.monotonic() + 90
    while len(list(folder.glob("demo_*.mcap"))) < n and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert proc.poll() is None, proc.communicate()[1][-2000:]


def test_kill_9_leaves_an_incomplete_folder_that_training_refuses(tmp_path):
    folder = tmp_path / SHAPE
    args = ["arm_imitation.cli.record_demos", "--shape", SHAPE, "--workers", "1", "--no-progress", "--out", "."]
    proc = _start(args, tmp_path)
    _wait_for_files(folder, proc)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=30)
    files = sorted(p.name for p in folder.glob("demo_*.mcap"))
    assert 0 < len(files) < 49 and _manifest(folder)["status"] == "recording"
    with pytest.raises(DatasetError, match="did not complete"):
        load_dataset(folder, DatasetConfig())


def test_a_recording_task_writes_nothing_once_its_driver_is_gone(tmp_path):
    """Ray workers outlive a killed driver: each task checks, before each file, that it still exists."""
    gone = subprocess.Popen(["true"])
    gone.wait()  # exited and reaped: its pid names no process
    zombie = subprocess.Popen(["sleep", "30"])
    zombie.kill()  # killed, not yet reaped
    time.sleep(0.2)
    host = socket.gethostname()
    assert driver_alive((host, os.getpid())) and driver_alive(("another-host", gone.pid))
    assert not driver_alive((host, gone.pid)) and not driver_alive((host, zombie.pid))
    zombie.wait()
    cfg = RecordConfig(augment=AugmentConfig.only(()))
    xml = DemoRecorder(cfg).plant.xml
    assert record_demo(cfg, xml, "Line", 0, str(tmp_path), (host, gone.pid)) == []
    assert not (tmp_path / "Line").exists() or not any((tmp_path / "Line").iterdir())
    assert [r.tag for r in record_demo(cfg, xml, "Line", 0, str(tmp_path), (host, os.getpid()))] == ["clean"]


def _ctrl_c_after_the_first_file(out: Path) -> tuple[subprocess.Popen, str]:
    args = ["arm_imitation.cli.record_demos", "--shape", "Line", "--workers", "1", "--no-progress", "--out", "."]
    args += ["--n-noise", "20", "--n-perturb", "20"]  # ~300 files: the signal lands while they are written
    out.mkdir()
    proc = _start(args, out)
    _wait_for_files(out / "Line", proc)
    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C, as a terminal sends it: to the whole process group
    _, err = proc.communicate(timeout=60)
    return proc, err


def test_ctrl_c_while_recording_or_starting_is_a_clean_exit(tmp_path):
    for attempt in range(3):  # on a loaded machine the recording may complete before the signal lands
        out = tmp_path / f"attempt{attempt}"
        proc, err = _ctrl_c_after_the_first_file(out)
        if not (proc.returncode == 0 and _manifest(out / "Line")["status"] == "complete"):
            break
    assert proc.returncode == 130 and "interrupted" in err and "Traceback" not in err, err[-2000:]
    assert _manifest(out / "Line")["status"] == "recording"
    proc = _start(["arm_imitation.cli.train_policy", "--demos", str(out), "--shape", "Line"], out)
    time.sleep(1.0)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    # 130, or death by SIGINT after the same clean report (a shell shows 130 for both): CPython ends the
    # process with SIGINT when the interrupt landed inside exec() of a string, as scipy's imports run
    assert proc.returncode in (130, -signal.SIGINT) and "interrupted" in err and "Traceback" not in err, err[-2000:]


def test_ctrl_c_during_a_c_extension_import_is_reported_as_an_interruption(capsys):
    """Ctrl-C while a C extension initialises reaches Python as that module's ImportError."""
    import argparse

    from arm_imitation.cli.common import EXIT_INTERRUPTED, run_command

    def interrupted_import(_args):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise ImportError("initialization failed") from exc

    def broken_import(_args):
        raise ImportError("no module named nothing")

    parser = argparse.ArgumentParser(prog="cmd")
    assert run_command(parser, [], interrupted_import) == EXIT_INTERRUPTED
    assert "cmd: interrupted" in capsys.readouterr().err
    with pytest.raises(ImportError, match="no module"):
        run_command(parser, [], broken_import)
