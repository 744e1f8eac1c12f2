"""tools/compare_m1_baselines.py on real (tiny) SKEL / LKIS / SOC benchmark runs."""

import csv
import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
TOOL = ROOT / "tools" / "compare_m1_baselines.py"
METHODS = ("skel", "lkis", "soc")


def load_tool():
    spec = importlib.util.spec_from_file_location("compare_m1_baselines", TOOL)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="session")
def bench_runs(tmp_path_factory) -> dict[str, Path]:
    """Real lasa_m1_benchmark.py runs: Angle, folds 0 and 1, 5 epochs, one folder per method."""
    base = tmp_path_factory.mktemp("m1_runs")
    procs = {
        m: subprocess.Popen(
            [
                sys.executable,
                str(ROOT / "tools" / "lasa_m1_benchmark.py"),
                "--method",
                m,
                "--quick",
                "--shape",
                "Angle",
                "--fold",
                "0",
                "1",
                "--epochs",
                "5",
                "--no-plots",
                "--no-progress",
                "--workers",
                "1",
                "--out",
                str(base / m),
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for m in METHODS
    }
    for m, p in procs.items():
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, f"{m}: {err[-2000:]}"
    return {m: base / m for m in METHODS}


def run_args(runs: dict[str, Path], out: Path) -> list[str]:
    return [a for m, d in runs.items() for a in ("--run", f"{m}={d}")] + ["--out", str(out), "--n-boot", "2000"]


@pytest.fixture(scope="session")
def compared(bench_runs, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("cmp")
    res = subprocess.run([sys.executable, str(TOOL), *run_args(bench_runs, out)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert "Paper's claims vs ours" in res.stdout
    return out


def test_outputs_match_the_records(bench_runs, compared):
    doc = json.loads((compared / "comparison.json").read_text())
    recs = {
        m: {(r["shape"], r["fold"]): r for r in json.loads((d / "results.json").read_text())}
        for m, d in bench_runs.items()
    }
    keys = sorted(recs["skel"])
    assert doc["n_pairs"] == len(keys) == 2
    for m in METHODS:
        for split, key in (("test", "nse"), ("train", "train_nse")):
            v = np.array([recs[m][k][key] for k in keys])
            s = doc["methods"][m][split]
            assert s["median"] == pytest.approx(np.median(v), rel=1e-12)
            assert s["mean"] == pytest.approx(v.mean(), rel=1e-12)
            assert s["max"] == pytest.approx(v.max(), rel=1e-12)
            assert s["n_above_1"] == int((v > 1).sum()) and s["n"] == 2
    for m in ("lkis", "soc"):
        d = np.array([recs[m][k]["nse"] - recs["skel"][k]["nse"] for k in keys])
        p = doc["paired"][m]
        assert p["median"] == pytest.approx(np.median(d), rel=1e-12)
        assert d.min() - 1e-12 <= p["lo"] <= p["hi"] <= d.max() + 1e-12
        assert 0 < p["wilcoxon_p"] <= 1


def test_claims_csv_md_png(compared):
    doc = json.loads((compared / "comparison.json").read_text())
    by_claim = {c["claim"]: c for c in doc["claims"]}
    skel = by_claim["SKEL has 1 of 182 test NSE > 1"]
    assert skel["ours"] == doc["methods"]["skel"]["test"]["n_above_1"] and skel["agree"] == (skel["ours"] == 1)
    meds = {m: doc["methods"][m]["test"]["median"] for m in METHODS}
    assert by_claim["SKEL has the lowest median test NSE"]["agree"] == (min(meds, key=meds.get) == "skel")
    rows = list(csv.DictReader((compared / "comparison.csv").open()))
    assert [(r["method"], r["split"]) for r in rows] == [(m, s) for m in METHODS for s in ("test", "train")]
    assert float(rows[0]["median"]) == pytest.approx(doc["methods"]["skel"]["test"]["median"])
    md = (compared / "comparison.md").read_text()
    assert md.count("AGREE") + md.count("DISAGREE") >= 4 and "lkis - skel" in md and "Wilcoxon" in md
    assert (compared / "boxplot_nse.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_pairing_is_by_shape_and_fold_not_order(bench_runs, compared, tmp_path):
    shuffled = tmp_path / "lkis_rev"
    shuffled.mkdir()
    recs = json.loads((bench_runs["lkis"] / "results.json").read_text())
    (shuffled / "results.json").write_text(json.dumps(recs[::-1]))
    tool = load_tool()
    assert tool.main(run_args({**bench_runs, "lkis": shuffled}, tmp_path / "out")) == 0
    a = json.loads((compared / "comparison.json").read_text())["paired"]["lkis"]
    b = json.loads((tmp_path / "out" / "comparison.json").read_text())["paired"]["lkis"]
    assert (a["median"], a["lo"], a["hi"], a["wilcoxon_p"]) == (b["median"], b["lo"], b["hi"], b["wilcoxon_p"])


def test_missing_pairs_and_folders_are_clear_errors(bench_runs, tmp_path, capsys):
    tool = load_tool()
    partial = tmp_path / "soc_partial"
    partial.mkdir()
    recs = json.loads((bench_runs["soc"] / "results.json").read_text())
    (partial / "results.json").write_text(json.dumps([r for r in recs if r["fold"] == 0]))
    out = tmp_path / "out"
    assert tool.main(run_args({**bench_runs, "soc": partial}, out)) == 2
    err = capsys.readouterr().err
    assert "soc lacks 1: Angle/fold 1" in err
    assert not out.exists()  # nothing written on bad input
    empty = tmp_path / "empty"
    empty.mkdir()
    assert tool.main(run_args({**bench_runs, "lkis": empty}, out)) == 2
    err = capsys.readouterr().err
    assert "results.json' is missing" in err and "lasa_m1_benchmark.py --out" in err
    assert tool.main(run_args({**bench_runs, "lkis": tmp_path / "nowhere"}, out)) == 2
    assert "does not exist" in capsys.readouterr().err
    assert tool.main(["--run", "lkis=" + str(bench_runs["lkis"]), "--out", str(out)]) == 2
    assert "--reference 'skel' is not among the runs ['lkis']" in capsys.readouterr().err


def test_copy_of_a_run_gives_zero_difference(bench_runs, tmp_path):
    clone = tmp_path / "clone"
    shutil.copytree(bench_runs["skel"], clone)
    tool = load_tool()
    assert (
        tool.main(["--run", f"skel={bench_runs['skel']}", "--run", f"copy={clone}", "--out", str(tmp_path / "o")]) == 0
    )
    p = json.loads((tmp_path / "o" / "comparison.json").read_text())["paired"]["copy"]
    assert (p["median"], p["lo"], p["hi"], p["wilcoxon_p"]) == (0.0, 0.0, 0.0, 1.0)
