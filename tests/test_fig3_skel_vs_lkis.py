"""tools/fig3_skel_vs_lkis.py: quick smoke run (real LASA data, real SKEL and LKIS training)."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TOOL = ROOT / "tools" / "fig3_skel_vs_lkis.py"


def test_quick_run_writes_png_json_md(tmp_path):
    res = subprocess.run(
        [sys.executable, str(TOOL), "--quick", "--epochs", "3", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    assert (tmp_path / "fig3_skel_vs_lkis.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    doc = json.loads((tmp_path / "fig3.json").read_text())
    assert doc["shapes"] == ["Angle"] and doc["fold"] == 0 and doc["epochs"] == 3
    assert [f["method"] for f in doc["fits"]] == ["skel", "lkis"]
    rolls = doc["rollouts"]
    assert len(rolls) == 2 * 10  # per method: demo start + 3 × 3 grid
    for m in ("skel", "lkis"):
        rs = [r for r in rolls if r["method"] == m]
        assert [r["start"] for r in rs] == ["demo"] + ["perturbed"] * 9
        starts = np.array([r["start_xy_mm"] for r in rs[1:]])
        centre = np.array(rs[0]["start_xy_mm"])
        assert np.allclose(starts.mean(0), centre)  # symmetric grid around the demo start
        for r in rs:
            d = r["final_dist_mm"]
            assert r["diverged"] == (d is None or d > math.hypot(*r["start_xy_mm"]))
    skel = [r for r in rolls if r["method"] == "skel"]
    assert not any(r["diverged"] for r in skel)  # Schur-stable A: every rollout decays towards the goal
    assert "| Angle | skel |" in (tmp_path / "fig3.md").read_text()


def test_bad_shape_is_a_clear_error(tmp_path):
    res = subprocess.run(
        [sys.executable, str(TOOL), "--shapes", "Nope", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 2
    assert "Nope" in res.stderr and "Angle" in res.stderr  # lists the valid names
    assert not any(tmp_path.iterdir())
