"""M1 (SKEL) LASA benchmark: protocol (folds, scaling, resampling), metrics, batched training, CLI smoke."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.interpolate import CubicSpline

from arm_imitation.errors import ConfigError, UnknownShapeError
from arm_imitation.eval.scoring import nse
from arm_imitation.koopman.converse import least_squares_A, shrink_to_schur
from arm_imitation.paper.m1 import protocol
from arm_imitation.paper.m1 import runner as mb
from arm_imitation.paper.m1 import skel as ml
from arm_imitation.paper.m1.methods import get_method
from arm_imitation.task import lasa

ROOT = Path(__file__).resolve().parents[1]
from arm_imitation.paper.m1 import benchmark as bench  # noqa: E402


@pytest.fixture(autouse=True)
def _one_thread():
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


def regenerate(demo, dt=0.05):
    """The docs/method.md recipe, written independently: not-a-knot splines of pos, vel; grid k·dt <= t_end; last 0."""
    t = np.arange(0.0, demo.t[-1] + 1e-12, dt)
    t = t[t <= demo.t[-1]]
    out = np.concatenate(
        [
            CubicSpline(demo.t, demo.pos, bc_type="not-a-knot")(t),
            CubicSpline(demo.t, demo.vel, bc_type="not-a-knot")(t),
        ],
        axis=1,
    )
    out[-1] = 0.0
    return t, out


def test_folds_use_the_regenerated_resampling_exactly(tmp_path):
    shape = lasa.load_shape("Khamesh")
    path = tmp_path / "Khamesh_resampled.npz"
    np.savez(path, *[regenerate(d)[1] for d in shape.demos])  # a resampled file, regenerated and read back
    stored = np.load(path)
    states = [stored[f"arr_{i}"] for i in range(7)]
    fold = protocol.make_fold("Khamesh", 2)
    assert np.array_equal(fold.test, states[2])  # 0.0 difference, not merely close
    for x, ref in zip(fold.train, [s for i, s in enumerate(states) if i != 2]):
        assert np.array_equal(x * fold.scale, ref) or np.abs(x * fold.scale - ref).max() <= 1e-13 * np.abs(ref).max()
    demo, (t, x) = shape.demos[2], regenerate(shape.demos[2])
    assert np.allclose(np.diff(t), 0.05, atol=1e-12) and t[0] == 0.0 and t[-1] <= demo.t[-1] < t[-1] + 0.05
    assert np.array_equal(x[-1], np.zeros(4))
    spline = CubicSpline(demo.t, demo.pos)  # the recipe's invariants: interpolation and not-a-knot
    np.testing.assert_allclose(spline(demo.t), demo.pos, atol=1e-9)
    d3 = spline(demo.t[[1, -2]] + np.array([[-1e-9], [1e-9]]), 3)
    np.testing.assert_allclose(d3[0], d3[1], rtol=1e-6, atol=1e-6 * np.abs(d3).max())


@pytest.mark.parametrize("fold_id", [0, 6])
def test_fold_holds_out_one_demo_and_scales_by_training_max(fold_id):
    fold = protocol.make_fold("Sine", fold_id)
    states = [lasa.state_authors(d) for d in lasa.load_shape("Sine").demos]
    train = [s for i, s in enumerate(states) if i != fold_id]
    assert fold.shape == "Sine" and fold.fold == fold_id and len(fold.train) == 6
    assert np.array_equal(fold.test, states[fold_id])
    np.testing.assert_array_equal(fold.scale, np.abs(np.concatenate(train)).max(0))
    np.testing.assert_array_equal(np.abs(np.concatenate(fold.train)).max(0), np.ones(4))  # scaled to [-1, 1]
    for x, ref in zip(fold.train, train):
        np.testing.assert_allclose(x * fold.scale, ref, rtol=1e-15, atol=0)


def test_scaling_ignores_the_test_demo():
    all7 = np.abs(np.concatenate([lasa.state_authors(d) for d in lasa.load_shape("Angle").demos])).max(0)
    scales = np.array([protocol.make_fold("Angle", k).scale for k in range(7)])
    assert (scales <= all7).all() and (scales < all7).any()


def test_bad_fold_and_shape_are_clear_errors():
    with pytest.raises(ConfigError, match=r"\[0, 1, 2, 3, 4, 5, 6\]"):
        protocol.make_fold("Angle", 7)
    with pytest.raises(UnknownShapeError, match="Angle"):
        protocol.make_fold("angle", 0)
    with pytest.raises(ConfigError, match="valid"):
        ml.SkelConfig(init="converse")
    with pytest.raises(ConfigError, match="skel"):
        get_method("dmd")


def test_metrics_are_exact_on_known_cases():
    rng = np.random.default_rng(0)
    true = rng.normal(size=(50, 4))
    assert nse(true, true) == 0.0
    assert nse(np.zeros_like(true), true) == pytest.approx(1.0, abs=1e-15)  # "predict 0" scores 1
    assert nse(2 * true, true) == pytest.approx(1.0, abs=1e-15)
    shifted = true + np.array([3.0, 4.0, 7.0, -9.0])  # position offset (3, 4) mm -> RMSE 5 mm; vel ignored
    assert protocol.pos_rmse(shifted, true) == pytest.approx(5.0, abs=1e-12)


def test_summarize_matches_numpy():
    rng = np.random.default_rng(1)
    recs = [
        {
            "shape": s,
            "fold": k,
            "nse": float(v),
            "pos_rmse_mm": float(v * 10),
            "train_nse": 0.5 * float(v),
            "spectral_radius": 0.9,
        }
        for s in ("A", "B")
        for k, v in enumerate(rng.lognormal(-3, 1.5, 7))
    ]
    recs[3]["nse"] = 1.5
    agg = mb.summarize(recs)
    v = np.array([r["nse"] for r in recs])
    assert agg["count"] == 14 and agg["n_nse_above_1"] == int((v > 1).sum()) >= 1
    assert agg["nse_median"] == pytest.approx(np.median(v)) and agg["nse_mean"] == pytest.approx(v.mean())
    a = v[:7]
    assert agg["per_shape"]["A"]["q25"] == pytest.approx(np.quantile(a, 0.25))
    assert agg["per_shape"]["A"]["median"] == pytest.approx(np.median(a))


def small_model(folds, **kw):
    cfg = ml.SkelConfig(progress=False, **kw)
    X, mask = ml.pack(folds)
    model = ml.build_model(folds, cfg)
    return cfg, X, mask, model


def test_identity_decoder_is_an_exact_left_inverse():
    folds = protocol.make_folds(["Angle"], [0, 1])
    cfg, X, mask, model = small_model(folds)
    ml.identity_decoder_init(model, cfg.identity_offset)
    x = torch.from_numpy(np.random.default_rng(2).uniform(-2.9, 2.9, size=(2, 500, 4)))
    z = model.encode(x)
    torch.testing.assert_close(model.decode(z), x, rtol=0, atol=1e-14)
    with torch.no_grad():
        assert float(model.loss_terms(X, mask)["re"].abs().max()) < 1e-25


def test_feature_init_scale_scales_the_lifting_exactly():
    folds = protocol.make_folds(["Spoon"], [1])
    X, mask = ml.pack(folds)
    x = X[:, :, :40]
    with torch.no_grad():
        z1 = ml.init_model(folds, ml.SkelConfig(feature_init_scale=1.0, init="random"), X, mask).encode(x)
        z7 = ml.init_model(folds, ml.SkelConfig(feature_init_scale=7.0, init="random"), X, mask).encode(x)
    torch.testing.assert_close(z7[..., :4], x, rtol=0, atol=0)  # φ(x) = [x ; ...]
    torch.testing.assert_close(z7[..., 4:], 7.0 * z1[..., 4:], rtol=1e-12, atol=1e-12)


def test_lstsq_init_reproduces_the_shrunk_least_squares_matrix():
    folds = protocol.make_folds(["Line", "Worm"], [3])
    cfg, X, mask, model = small_model(folds)
    ml.lstsq_init(model, X, mask, cfg.rho_init, cfg.lstsq_norm)
    with torch.no_grad():
        Z = model.encode(X)
        pair = (mask[:, :, 1:] & mask[:, :, :-1]).unsqueeze(-1).double()
        A_ls = least_squares_A((Z[:, :, :-1] * pair).reshape(2, -1, 20), (Z[:, :, 1:] * pair).reshape(2, -1, 20), 1e-9)
        target = shrink_to_schur(A_ls, cfg.rho_init)
        rho = torch.linalg.eigvals(model.A()).abs().amax(-1)
        torch.testing.assert_close(model.A(), target, rtol=0, atol=1e-6)
    assert (rho <= cfg.rho_init + 1e-9).all()


def test_simulate_equals_stepwise_rollout_in_original_units():
    folds = protocol.make_folds(["Sshape"], [0, 4])
    cfg, X, mask, model = small_model(folds)
    x0 = np.stack([[f.test[0], f.test[5]] for f in folds])  # (E=2, B=2, 4) in mm, mm/s
    sim = protocol.simulate(model, folds, x0, 12)
    with torch.no_grad():
        scale = torch.from_numpy(np.stack([f.scale for f in folds]))[:, None, :]
        z = model.encode(torch.from_numpy(x0) / scale)
        for t in range(12):
            np.testing.assert_allclose(sim[:, :, t], (model.decode(z) * scale).numpy(), rtol=1e-10, atol=1e-10)
            z = model.step(z)


def test_fit_is_independent_of_batching_and_deterministic():
    folds = protocol.make_folds(["Angle", "JShape"], [1, 5])
    cfg = ml.SkelConfig(epochs=15, progress=False)
    together = mb.run_skel(folds, cfg).records
    alone = mb.run_skel([folds[2]], cfg).records[0]
    again = mb.run_skel(folds, cfg).records
    assert [r["nse"] for r in together] == [r["nse"] for r in again]  # bitwise repeatable
    for key in ("nse", "train_nse", "spectral_radius"):
        assert alone[key] == pytest.approx(together[2][key], rel=1e-8, abs=1e-12)
    assert together[2]["seed"] == protocol.fit_seed(0, "JShape", 1) != together[3]["seed"]


def test_plan_batches_partitions_folds_by_length():
    folds = protocol.make_folds(["Angle", "Snake", "Line"], range(7))
    batches = mb.plan_batches(folds, 4)
    flat = [i for b in batches for i in b]
    assert sorted(flat) == list(range(21)) and len(batches) == 6 and {len(b) for b in batches} <= {3, 4}
    longest = [max(max(len(x) for x in folds[i].train) for i in b) for b in batches]
    assert longest == sorted(longest, reverse=True)  # grouped by length: padding stays small


def test_ray_workers_give_identical_results(local_ray):
    folds = protocol.make_folds(["Trapezoid"], [0, 6])
    cfg = ml.SkelConfig(epochs=3, batch_size=1, threads=1, progress=False)
    serial = mb.run_skel(folds, cfg)
    parallel = mb.run_skel(folds, ml.SkelConfig(epochs=3, batch_size=1, threads=1, workers=2, progress=False))
    assert [r["nse"] for r in serial.records] == [r["nse"] for r in parallel.records]
    assert [idx for _, idx in parallel.models] == [[0], [1]] or [idx for _, idx in parallel.models] == [[1], [0]]
    torch.testing.assert_close(parallel.models[0][0].A(), serial.models[0][0].A(), rtol=0, atol=0)


def test_short_training_lowers_the_loss_and_stays_stable():
    folds = protocol.make_folds(["Leaf_1"], [2])
    cfg = ml.SkelConfig(epochs=60, warmup_epochs=10, lr=1e-3, progress=False)
    model, history = ml.train_skel(folds, cfg)
    assert history[-1] < 0.8 * history[0]  # below the least-squares initial point
    rec = protocol.score(model, folds)[0]
    assert 0.0 < rec["spectral_radius"] < 1.0 and np.isfinite(rec["nse"]) and rec["nse"] < 1.0
    roll = protocol.perturbed_rollouts(model, folds, 0, half_width_mm=5.0, horizon=5.0)
    assert roll["perturbed"].shape == (9, 5 * len(folds[0].test), 4)
    start = np.linalg.norm(roll["perturbed"][:, 0, :2], axis=-1)
    assert (roll["final_dist_mm"] < 0.2 * start).all()  # every perturbed start heads to the goal


def test_cli_quick_smoke_writes_all_outputs(tmp_path):
    rc = bench.main(["--quick", "--epochs", "5", "--threads", "1", "--no-progress", "--out", str(tmp_path)])
    assert rc == 0
    recs = json.loads((tmp_path / "results.json").read_text())
    assert len(recs) == 4 and {(r["shape"], r["fold"]) for r in recs} == {
        (s, k) for s in ("Angle", "Sine") for k in (0, 3)
    }
    for r in recs:
        assert {"shape", "fold", "nse", "pos_rmse_mm", "spectral_radius", "train_seconds", "train_nse"} <= set(r)
        assert 0 < r["spectral_radius"] < 1 and r["train_seconds"] > 0 and r["set"] == "single"
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["fits"] == 4 and summary["sets"]["single"]["count"] == 4
    for name in ("boxplot_nse.png", "trajectories.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "NSE median" in (tmp_path / "summary.md").read_text()


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--method", "dmd"], "skel"),
        (["--shape", "Sinus"], "Sine"),
        (["--fold", "9"], "0, 1, 2"),
        (["--option", "epoch=3"], "warmup_epochs"),
        (["--option", "lr=fast"], "float"),
        (["--plot-shapes", "Worm"], "Angle"),
        (["--workers", "0"], "workers"),
    ],
)
def test_cli_rejects_bad_input_and_writes_nothing(tmp_path, capsys, argv, needle):
    assert bench.main([*argv, "--quick", "--no-progress", "--out", str(tmp_path / "o")]) == 2
    assert needle in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_cli_options_override_config_fields():
    opts = bench.parse_options(ml.SkelConfig, ["warmup_epochs=7", "feature_init_scale=2.5", "init=random"])
    assert opts == {"warmup_epochs": 7, "feature_init_scale": 2.5, "init": "random"}
    cfg = ml.SkelConfig(**opts)
    assert cfg.warmup_epochs == 7 and ml.lr_factor(0, cfg) == pytest.approx(1 / 7) and ml.lr_factor(6, cfg) == 1.0
    assert ml.lr_factor(cfg.epochs - 1, cfg) == pytest.approx(cfg.lr_final_ratio)


def test_pure_module_imports_no_simulator_or_plotting():
    code = (
        "import sys; import arm_imitation.paper.m1.skel; "
        "print(sorted(m for m in ('mujoco', 'mcap', 'rerun', 'matplotlib') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "[]"


def test_pack_windows_are_exact_suffixes_of_the_training_demos():
    folds = protocol.make_folds(["Angle", "Sine"], [2])
    X1, m1 = ml.pack(folds)
    X3, m3 = ml.pack(folds, starts=(0, 10, 20))
    assert X3.shape[1] == 3 * X1.shape[1] and X3.shape[2] == X1.shape[2]
    for e, f in enumerate(folds):
        for j, x in enumerate(f.train):
            torch.testing.assert_close(X3[e, 3 * j], X1[e, j], rtol=0, atol=0)
            for k, s in enumerate((10, 20)):
                row, mrow = X3[e, 3 * j + k + 1], m3[e, 3 * j + k + 1]
                assert int(mrow.sum()) == len(x) - s and not bool(mrow[len(x) - s :].any())
                np.testing.assert_array_equal(row[: len(x) - s].numpy(), x[s:])
    with pytest.raises(ConfigError, match="window_starts"):
        ml.SkelConfig(window_starts=0)
