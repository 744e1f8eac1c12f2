"""Names and paths from data or the command line are checked before they touch the file system."""

from __future__ import annotations

import dataclasses
import os

import pytest
from hostile_fixtures import clean_demos, rewrite
from train_fixtures import tiny_settings

from arm_imitation.cli.train_policy import main as train_main
from arm_imitation.errors import DatasetError, OutputError, UnsafePathError
from arm_imitation.learn.training import train
from arm_imitation.paths import MAX_COMPONENT, check_output_dir, check_path, check_slug, inside


def test_slug_rules():
    for good in ("Angle_m2_coupling_s0", "m2_linear-c1=10-n-z=12", "a", "x" * 128, "lr=1e-05+b"):
        assert check_slug(good) == good
    for bad in ("", "..", "a..b", "../x", "/abs", "a/b", ".hidden", "-flag", "x" * 129, "sp ace", "nul\0", 3, None):
        with pytest.raises(UnsafePathError, match="not a safe name"):
            check_slug(bad, "run name")


def test_path_limits_and_containment(tmp_path):
    with pytest.raises(UnsafePathError, match="NUL"):
        check_path("a\0b")
    with pytest.raises(UnsafePathError, match=f"limit is {MAX_COMPONENT}"):
        check_path(tmp_path / ("x" * 300))
    with pytest.raises(UnsafePathError, match="limit is 4096"):
        check_path("/".join(["y" * 200] * 30))
    assert inside(tmp_path, tmp_path / "a" / "b") == tmp_path / "a" / "b"
    (tmp_path / "link").symlink_to(tmp_path.parent)
    for escape in (tmp_path / ".." / "x", tmp_path / "link" / "x", "/etc"):
        with pytest.raises(UnsafePathError, match="outside"):
            inside(tmp_path, escape)


def test_output_dir_must_be_a_writable_folder(tmp_path):
    (tmp_path / "file").write_text("mine")
    for path in (tmp_path / "file", tmp_path / "file" / "sub"):
        with pytest.raises(OutputError, match="is a file"):
            check_output_dir(path)
    assert check_output_dir(tmp_path / "new" / "deeper") == tmp_path / "new" / "deeper"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]  # the checks create nothing


@pytest.mark.parametrize("shape", ["../../../../elsewhere/x", "ABS"])
def test_shape_from_metadata_never_builds_a_path(tmp_path, monkeypatch, shape):
    demos = clean_demos(tmp_path / "demos")
    target = tmp_path / "absolute_target"
    shape = str(target) if shape == "ABS" else shape
    for path in demos.glob("*.mcap"):
        rewrite(path, meta={"shape": shape})
    cwd = tmp_path / "cwd" / "a" / "b" / "c"
    cwd.mkdir(parents=True)
    monkeypatch.chdir(cwd)
    with pytest.raises(DatasetError, match="demo_0.mcap: metadata unknown LASA shape"):
        train(dataclasses.replace(tiny_settings(cwd, demo_dir=demos, max_iters=3), out=None))
    assert train_main(["--demos", str(demos), "--max-iters", "3", "--no-progress"]) == 2
    assert not any(cwd.iterdir()) and not (tmp_path / "cwd" / "elsewhere").exists() and not target.exists()
    assert sorted(os.listdir(tmp_path)) == ["cwd", "demos"]
