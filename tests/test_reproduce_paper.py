"""tools/reproduce_paper.py: step selection errors, running a step, the report, skipping on rerun."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TOOL = ROOT / "tools" / "reproduce_paper.py"


def reproduce(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(TOOL), *args], capture_output=True, text=True, timeout=300, cwd=ROOT)


def test_bad_step_name_lists_valid_steps(tmp_path):
    res = reproduce("--only", "fig4ab", "fig9", "--out", str(tmp_path / "o"))
    assert res.returncode == 2
    assert "unknown step(s) ['fig9']" in res.stderr
    assert "valid steps: ['fig4ab', 'fig3', 'fig4c_fig5', 'fig6']" in res.stderr
    assert not (tmp_path / "o").exists()


def test_wrapper_script_is_executable():
    wrapper = ROOT / "tools" / "reproduce_paper"
    assert wrapper.stat().st_mode & 0o111
    res = subprocess.run([str(wrapper), "--only", "nope"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "valid steps" in res.stderr


def seed_benchmark(folder: Path, method: str, nse: np.ndarray) -> None:
    """A results.json in lasa_m1_benchmark.py's per-fit record format (values chosen by the test)."""
    folder.mkdir(parents=True)
    recs = [
        {
            "shape": "Angle",
            "fold": k,
            "set": "single",
            "method": method,
            "nse": float(v),
            "train_nse": float(v) / 2,
            "pos_rmse_mm": 5.0,
            "spectral_radius": 0.99,
            "n_test_samples": 50,
            "seed": k,
            "epochs": 5,
            "batch": 0,
            "batch_size": 7,
            "train_seconds": 0.1,
            "final_loss": 0.1,
        }
        for k, v in enumerate(nse)
    ]
    (folder / "results.json").write_text(json.dumps(recs))


def test_fig4ab_step_report_and_skip(tmp_path):
    """Benchmark outputs present → those commands are skipped; compare runs; REPORT.md embeds its table."""
    out = tmp_path / "paper"
    base = np.array([0.05, 0.06, 0.07, 0.04, 0.08, 0.05, 0.06])
    seed_benchmark(out / "fig4ab" / "skel", "skel", base)
    seed_benchmark(out / "fig4ab" / "lkis", "lkis", base + np.array([0.1, 2, 0.3, 3, 0.2, 0.1, 0.4]))
    seed_benchmark(out / "fig4ab" / "soc", "soc", base + 0.2)
    res = reproduce("--quick", "--only", "fig4ab", "--out", str(out))
    assert res.returncode == 0, res.stderr[-2000:]
    assert "[reproduce] fig4ab/skel: skipped" in res.stdout and "[reproduce] fig4ab/compare: done" in res.stdout
    report = (out / "REPORT.md").read_text()
    assert "![boxplot_nse.png](fig4ab/boxplot_nse.png)" in report and (out / "fig4ab" / "boxplot_nse.png").is_file()
    assert "| method | split | n | median | mean | max | NSE > 1 |" in report
    assert "| lkis | test | 7 | 0.3700 |" in report  # median of base + shift, computed by hand
    assert "LKIS has 15 of 182 test NSE > 1: paper 15, ours 2 of 7 (ours fewer) → **DISAGREE**" in report
    assert "LKIS alone has the most test NSE > 1" in report and "ours lkis (2) → **agree**" in report
    assert "-m arm_imitation.paper.m1.compare --run skel=" in report and "Not run yet." in report  # other steps
    log = json.loads((out / "fig4ab" / "reproduce_log.json").read_text())
    assert log["compare"]["status"] == "ran" and log["skel"]["status"] == "skipped"
    wall = log["compare"]["wall_s"]

    again = reproduce("--quick", "--only", "fig4ab", "--out", str(out))
    assert again.returncode == 0
    assert "[reproduce] fig4ab/compare: skipped" in again.stdout and "start:" not in again.stdout
    log = json.loads((out / "fig4ab" / "reproduce_log.json").read_text())
    assert log["compare"]["status"] == "skipped" and log["compare"]["wall_s"] == wall  # earlier timing kept
    assert "| method | split |" in (out / "REPORT.md").read_text()
