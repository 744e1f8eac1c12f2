"""tools/closed_loop_study.py: method-spec parsing, and a real --quick smoke (record, train, roll out)."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from arm_imitation.errors import ConfigError
from arm_imitation.learn.training import finished_training
from arm_imitation.paper.closed_loop.report import paired_vs
from arm_imitation.paper.closed_loop.study import (
    Job,
    MethodSpec,
    StudyConfig,
    jobs,
    parse_method,
    train_settings,
    untimed,
)

ROOT = Path(__file__).resolve().parents[1]


def _tool():
    from arm_imitation.paper.closed_loop import run

    return run


def test_parse_method_specs_map_to_train_settings():
    assert parse_method("bc") == MethodSpec("bc", "bc", ())
    spec = parse_method("m2_linear:c1=10,n-z=12,s-max=none")
    assert spec.name == "m2_linear" and spec.options == (("c1", 10.0), ("n_z", 12), ("s_max", None))
    assert spec.slug == "m2_linear-c1=10-n-z=12-s-max=none"
    long = parse_method("m2_paper:" + ",".join(f"c{i}=1" for i in (1, 2, 3, 4)) + ",val_every=7" * 12)
    assert len(long.slug) == 128 and long.slug.startswith("m2_paper-c1=1-c2=1")  # a hash ends the folder name
    job = Job("Angle", "vertical", spec, 3, 5)
    s = train_settings(job, Path("W/demos/vertical/Angle"), StudyConfig(("Angle",), ("vertical",), (spec,)))
    assert (s.method, s.alpha, s.c1, s.n_z, s.s_max, s.holdout, s.seed) == ("m2", "linear", 10.0, 12, None, (5,), 3)
    assert s.out == Path("W/runs/vertical/Angle/m2_linear-c1=10-n-z=12-s-max=none/s3_f5")


@pytest.mark.parametrize("bad", ["m3", "bc:c9=1", "m2_linear:c1", "bc:seed=2"])
def test_parse_method_rejects_bad_specs_listing_choices(bad):
    with pytest.raises(ConfigError, match="valid|key one of"):
        parse_method(bad)


def test_jobs_cover_the_full_product():
    ms = tuple(parse_method(m) for m in ("bc", "m2_coupling"))
    js = jobs(StudyConfig(("Angle", "Sine"), ("vertical", "table"), ms, (0, 1), (5, 6)))
    assert len(js) == 2 * 2 * 2 * 2 * 2 == len(set(js))
    with pytest.raises(ConfigError, match="0..6"):
        StudyConfig(("Angle",), ("vertical",), ms, folds=(7,))


def test_fig5_draws_the_first_m2_and_the_plain_bc_method_of_any_study():
    from arm_imitation.paper.closed_loop.figures import fig5_methods

    names = lambda specs: [m.name for m in fig5_methods(tuple(map(parse_method, specs)))]  # noqa: E731
    assert names(["bc_aggregated", "m2_linear", "bc", "m2_coupling"]) == ["m2_linear", "bc"]
    assert names(["bc_aggregated"]) == ["bc_aggregated"] and names(["m2_coupling:c1=2"]) == ["m2_coupling"]


def test_quick_smoke_writes_results_table_and_figures(local_ray, tmp_path, capsys):
    env = {**os.environ, "MUJOCO_GL": "egl", "RERUN_TELEMETRY_ENABLED": "false"}
    out, work = tmp_path / "out", tmp_path / "work"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "arm_imitation.paper.closed_loop.run",
            "--quick",
            "--methods",
            "m2_coupling",
            "bc",
            "--work",
            str(work),
            "--out",
            str(out),
            "--serial",
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=170,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    for name in ("results.json", "table.md", "fig4c_closed_loop_nse.png", "fig5_trajectories.png"):
        assert (out / name).stat().st_size > 0, name
    res = json.loads((out / "results.json").read_text())
    methods = [r["method"] for r in res["records"]]
    assert res["meta"]["complete"] and methods == ["m2_coupling", "m2_coupling+handover", "bc"]
    for rec in res["records"]:
        assert {"shape", "variant", "method", "seed", "fold", "train_s", "scenarios", "plant_check"} <= set(rec)
        assert set(rec["scenarios"]) == {"nominal", "perturbed", "pushes", "mismatch"}
        assert rec["scenarios"]["perturbed"]["n"] == 3 and rec["scenarios"]["pushes"]["n"] == 2
        assert {"rho_plant", "passed"} <= set(rec["plant_check"])
        for s in rec["scenarios"].values():
            assert 0 <= s["converged"] <= s["n"] and 0 <= s["diverged"] <= s["n"]
    m2 = next(r for r in res["records"] if r["method"] == "m2_coupling")
    assert m2["scenarios"]["nominal"]["lyapunov_checked"] == 1 and m2["plant_check"]["rho_model"] < 1
    nominal = m2["scenarios"]["nominal"]
    assert nominal["lyapunov_checked_converged"] == nominal["converged"]
    (demo,) = m2["plant_certificate"]["demo_V"]
    assert 0 <= demo["rising_fraction"] <= 1
    table = (out / "table.md").read_text()
    assert "V monotone (converged)" in table and "V rise along demo (monotone)" in table
    assert f"{100 * demo['max_rel_increase']:.2g} % ({int(demo['max_rel_increase'] <= 1e-3)}/1)" in table
    assert "| Angle | vertical | bc |" in table and "all/m2_coupling" in table
    assert res["paired_vs_bc"]["m2_coupling"]["n"] == 1 and "Paired against BC" in table
    handover = res["records"][1]["scenarios"]
    assert all(0 <= s["handovers"] <= s["n"] for s in handover.values()) and "handed over" in table
    assert res["paired_vs_bc"]["m2_coupling+handover"]["n"] == 1
    # a second invocation (in-process) reuses every cached job (no retraining): records are identical
    tool = _tool()
    assert (
        tool.main(["--quick", "--methods", "m2_coupling", "bc", "--work", str(work), "--out", str(out), "--no-plots"])
        == 0
    )
    assert json.loads((out / "results.json").read_text())["records"] == res["records"]
    assert "2 finished jobs reused, 0 run" in capsys.readouterr().err
    bc_only = tmp_path / "bc_only"  # Fig. 5 of a study without an M2 method draws its BC run
    assert tool.main(["--quick", "--methods", "bc", "--work", str(work), "--out", str(bc_only)]) == 0
    assert (bc_only / "fig5_trajectories.png").stat().st_size > 0
    assert "1 finished jobs reused" in capsys.readouterr().err
    # an evaluation-only change runs both jobs again but reuses their trainings
    argv = ["--quick", "--methods", "m2_coupling", "bc", "--work", str(work), "--no-plots", "--n-pushes", "1"]
    assert tool.main([*argv, "--out", str(tmp_path / "fewer_pushes")]) == 0
    assert "0 finished jobs reused, 2 run" in capsys.readouterr().err
    fewer = json.loads((tmp_path / "fewer_pushes" / "results.json").read_text())["records"]
    assert [r["training_reused"] for r in fewer] == [True, True, True] and not res["records"][0]["training_reused"]
    assert [r["train_s"] for r in fewer] == [r["train_s"] for r in res["records"]]
    assert all(r["scenarios"]["pushes"]["n"] == 1 for r in fewer)
    cfg = tool.study_config(tool.build_parser().parse_args(argv))
    job = next(j for j in jobs(cfg) if j.method.name == "bc")
    folder = work / "demos" / job.variant / job.shape
    settings = train_settings(job, folder, cfg)
    assert finished_training(settings)["status"] == fewer[2]["status"]
    assert finished_training(dataclasses.replace(settings, seed=7)) is None  # other settings: train
    assert finished_training(dataclasses.replace(settings, out=tmp_path / "none")) is None
    metrics_file = Path(settings.out) / "metrics.json"  # a run trained by other source code: train
    kept = metrics_file.read_text()
    metrics_file.write_text(json.dumps({**json.loads(kept), "source": "0" * 64}))
    assert finished_training(settings) is None
    metrics_file.write_text(kept)
    # Ray tasks (a fresh work folder) give the same numbers as the serial path of the command above
    via_ray = tmp_path / "ray"
    argv = ["--quick", "--methods", "m2_coupling", "bc", "--workers", "2", "--no-plots", "--no-progress"]
    assert tool.main([*argv, "--work", str(via_ray / "work"), "--out", str(via_ray / "out")]) == 0
    again = json.loads((via_ray / "out" / "results.json").read_text())["records"]
    assert untimed(again) == untimed(res["records"])
    assert tool.main(["--quick", "--methods", "m9", "--work", str(work), "--out", str(tmp_path / "o2")]) == 2
    assert "valid" in capsys.readouterr().err


def _rec(method, shape, seed, nse):
    return {
        "method": method,
        "shape": shape,
        "variant": "vertical",
        "seed": seed,
        "fold": 6,
        "scenarios": {"nominal": {"nse_task_median": nse}},
    }


def test_paired_vs_bc_pairs_by_job_and_treats_double_failures_as_ties():
    recs = [
        _rec("bc", "A", 0, 0.3),
        _rec("m2", "A", 0, 0.1),
        _rec("bc", "B", 0, None),
        _rec("m2", "B", 0, None),
        _rec("bc", "C", 1, 0.2),
        _rec("m2", "C", 1, None),
        _rec("m2", "D", 0, 0.5),
    ]  # D: no BC partner
    c = paired_vs(recs)["m2"]
    assert c["n"] == 3 and c["median"] == 0.0 and c["fraction_values_lower"] == pytest.approx(1 / 3)
    assert paired_vs([r for r in recs if r["method"] == "m2"]) == {}


def test_every_bc_method_of_a_study_is_a_paired_reference():
    from arm_imitation.paper.closed_loop.report import bc_labels

    specs = ("m2_coupling", "bc", "bc_aggregated", "m2_paper:c1=100", "bc_paper:lr=0.003")
    cfg = StudyConfig(("Angle",), ("vertical",), tuple(parse_method(m) for m in specs))
    assert bc_labels(cfg) == ["bc", "bc_aggregated", "bc_paper:lr=0.003"]
