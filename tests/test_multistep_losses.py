"""Bounded α (exact inverse, limits by construction, one formula in torch and numpy), the masked batch,
the multi-step closed-loop / identification losses against hand-rolled loops, the round schedule and
the loop's check hook."""

import dataclasses
import math

import numpy as np
import pytest
import torch

from arm_imitation.errors import ConfigError
from arm_imitation.koopman.alpha import Alpha, AlphaConfig
from arm_imitation.koopman.fit import LoopConfig, LoopState, run
from arm_imitation.koopman.m2 import M2, M2Config
from arm_imitation.koopman.multistep import StepLosses, closed_loop_windows, identification_windows, loss_terms
from arm_imitation.koopman.nets import make_generators
from arm_imitation.learn.batches import BatchConfig, lead_length, masked_batch, to_torch
from arm_imitation.learn.config import TrainSettings
from arm_imitation.learn.dataset import Normalizer

U_MAX = (2.5, 1.2)
NORM = Normalizer(np.ones(4), np.ones(2))


def _bounded(kind, E=2):
    a = Alpha(AlphaConfig(kind=kind, u_max=U_MAX), E, 4, 2, make_generators(range(E)))
    a.set_u_eq(torch.tensor([1.9, -0.4], dtype=torch.float64))
    return a


@pytest.mark.parametrize("kind", ["coupling", "linear"])
def test_bounded_alpha_round_trip_and_limits(kind):
    a = _bounded(kind)
    g = torch.Generator().manual_seed(0)
    x = torch.randn(2, 50, 4, generator=g, dtype=torch.float64)
    um = torch.tensor(U_MAX, dtype=torch.float64)
    u = (torch.rand(2, 50, 2, generator=g, dtype=torch.float64) * 2 - 1) * 0.98 * um  # inside the margin
    assert torch.allclose(a(x, a.inverse(x, u)), u, rtol=0, atol=1e-12)
    assert bool((a(x, 1e6 * torch.randn(2, 50, 2, generator=g, dtype=torch.float64)).abs() <= um).all())
    x0, v0 = torch.zeros(2, 1, 4, dtype=torch.float64), torch.zeros(2, 1, 2, dtype=torch.float64)
    assert torch.allclose(a(x0, v0)[:, 0], a.u_eq, atol=1e-14)  # anchored: α(0, 0) = u_eq
    assert bool(torch.isfinite(a.inverse(x, um.expand(2, 50, 2))).all())  # a label at the limit: finite v


def test_bounded_alpha_numpy_path_is_the_torch_formula():
    from arm_imitation.learn import policies
    from arm_imitation.learn.policies import m2

    alpha = {"kind": "coupling", "hidden": [8], "u_max": list(U_MAX)}
    model_cfg = {"n_models": 1, "n_x": 4, "n_u": 2, "n_z": 8, "hidden": [16], "alpha": alpha, "reduction": "mean"}
    config = {"method": "m2", "u_eq_n": [0.5, -0.2], "model": model_cfg}
    model = m2.build(config)
    fast = m2.fast_policy(config, model)
    assert policies.verify_fast(config, model, fast) < 1e-12
    u, _ = fast(np.random.default_rng(0).normal(size=(100, 4)) * 50)
    assert np.all(np.abs(u) <= np.asarray(U_MAX))


def _episodes(rng, kinds=("clean", "noise", "perturb", "rest", "dagger")):
    eps = []
    for j, kind in enumerate(kinds):
        T = 12 + 3 * j
        x, u, ul = rng.normal(size=(T, 4)), rng.normal(size=(T, 2)), rng.normal(size=(T, 2))
        eps.append({"x": x, "u": u, "u_expert": ul, "demo": j, "clean": kind == "clean", "kind": kind})
    return eps


def test_batch_masks_follow_the_episode_kinds():
    eps = _episodes(np.random.default_rng(1))
    b = masked_batch(eps, NORM, BatchConfig(cl_windows=(2, 5), id_horizon=4, id_stride=3))
    starts = np.cumsum([0] + [len(e["x"]) + 1 for e in eps[:-1]])
    for s, e in zip(starts, eps):
        L = len(e["x"])
        assert b["ident"][0, s : s + L - 1].all() and not b["ident"][0, s + L - 1]
        assert b["cl"][0, s : s + L - 1].all() == (e["kind"] in ("clean", "perturb"))
        assert b["labelled"][0, s : s + L].all() == (e["kind"] != "rest")
    assert set(b["cl_win_idx"][:, 0].tolist()) == {starts[0], starts[0] + 5, starts[2], starts[2] + 5}
    for row in b["id_win_idx"]:  # every identification window stays inside one episode
        assert b["mask"][0, row].all() and (np.diff(row) == 1).all()
    sim = masked_batch(eps, NORM, BatchConfig(cl_mask="all", sim_windows=(4, 3)))["sim_win_idx"]
    want = [
        s + j for s, e in zip(starts, eps) if e["kind"] in ("clean", "perturb") for j in range(0, len(e["x"]) - 4, 3)
    ]
    assert sim[:, 0].tolist() == want and (sim == sim[:, :1] + np.arange(5)).all()  # expert-torque episodes only
    assert b["sim_win_idx"].shape == (0, 1)
    every = masked_batch(eps, NORM, BatchConfig(cl_mask="all"))
    assert every["cl"][0].sum() == every["ident"][0].sum()
    recorded = [{**e, "tag": t} for e, t in zip(eps[:3], ("clean", "noise0", "goal1"))]
    for e in recorded:
        e.pop("kind")
    assert masked_batch(recorded, NORM)["cl"][0].sum() == len(eps[0]["x"]) - 1 + len(eps[2]["x"]) - 1


def test_the_lead_of_a_recorded_episode_leaves_only_the_closed_loop_imitation_and_simulation_terms():
    """A demo that holds its start for 4 samples: with lead_tol its first 3 samples (whose transitions
    do not move the state) leave cl / labelled / the window starts, not ident / mask; kinds outside
    LEAD_KINDS (here dagger) and lead_tol 0 keep everything."""
    rng = np.random.default_rng(5)
    eps = _episodes(rng, kinds=("clean", "dagger"))
    for e in eps:
        e["x"][1:4] = e["x"][0] + 1e-4 * rng.normal(size=(3, 4))
        e["x"][4:] += 1.0  # far from the start from sample 4 on
    assert [lead_length(e["x"], 0.01) for e in eps] == [3, 3] and lead_length(eps[0]["x"], 0.0) == 0
    assert lead_length(np.zeros((6, 4)), 0.01) == 6 and lead_length(eps[0]["x"][3:], 0.01) == 0
    cfg = BatchConfig(cl_mask="all", cl_windows=(2, 5), id_horizon=4, id_stride=3, sim_windows=(4, 3))
    keep = masked_batch(eps, NORM, cfg)
    cut = masked_batch(eps, NORM, dataclasses.replace(cfg, lead_tol=0.01))
    s1 = len(eps[0]["x"]) + 1
    assert not cut["cl"][0, :3].any() and not cut["labelled"][0, :3].any() and cut["labelled"][0, 3]
    assert (cut["cl"][0, 3:] == keep["cl"][0, 3:]).all() and (cut["labelled"][0, 3:] == keep["labelled"][0, 3:]).all()
    for k in ("ident", "mask", "id_win_idx"):
        assert (cut[k] == keep[k]).all()
    assert cut["cl_win_idx"][:, 0].tolist() == [3, 8, s1, s1 + 5]  # the dagger episode keeps its windows
    assert cut["sim_win_idx"][:, 0].tolist() == list(range(3, len(eps[0]["x"]) - 4, 3))
    for bad in (lambda: BatchConfig(lead_tol=-0.1), lambda: TrainSettings(demo_dir="d", lead_tol=float("nan"))):
        with pytest.raises(ConfigError, match="lead_tol >= 0"):
            bad()


def test_a_departing_lead_keeps_its_samples_labelled_with_the_first_moving_torque():
    """lead_label depart: the lead's samples stay in the imitation terms, each labelled with the torque
    of sample 3 (the first whose transition moves); the closed-loop terms still leave them out, the
    episode's other samples and the applied torque keep their values, and unknown modes are refused."""
    rng = np.random.default_rng(6)
    eps = _episodes(rng, kinds=("clean",))
    e = eps[0]
    e["x"][1:4] = e["x"][0] + 1e-4 * rng.normal(size=(3, 4))
    e["x"][4:] += 1.0
    cfg = BatchConfig(lead_tol=0.01)
    drop, depart = masked_batch(eps, NORM, cfg), masked_batch(eps, NORM, dataclasses.replace(cfg, lead_label="depart"))
    assert depart["labelled"][0, : len(e["x"])].all() and not drop["labelled"][0, :3].any()
    np.testing.assert_array_equal(depart["U_label"][0, :3], np.repeat(drop["U_label"][0, 3:4], 3, axis=0))
    for k in ("cl", "U", "X", "ident"):
        np.testing.assert_array_equal(depart[k], drop[k])
    np.testing.assert_array_equal(depart["U_label"][0, 3:], drop["U_label"][0, 3:])
    with pytest.raises(ConfigError, match="lead_label"):
        BatchConfig(lead_label="hold")
    with pytest.raises(ConfigError, match="lead_label"):
        TrainSettings(demo_dir="d", lead_label="hold")


def _model(E=2):
    cfg = M2Config(n_models=E, n_x=4, n_u=2, n_z=8, hidden=(16,), c4=1.0, reduction="mean", seed=3,
                   alpha=AlphaConfig(kind="coupling", hidden=(8,)))  # fmt: skip
    return M2(cfg)


def test_closed_loop_windows_equal_a_hand_rolled_loop():
    model = _model()
    b = to_torch(masked_batch(_episodes(np.random.default_rng(2)), NORM, BatchConfig(cl_windows=(3, 4))), 2)
    with torch.no_grad():
        A_cl, Z = model.matrices()[3], model.encode(b["X"])[:, 0]
        got = closed_loop_windows(A_cl, Z, b["cl_win_idx"], b["cl_win_mask"])
        idx, wm = b["cl_win_idx"].numpy(), b["cl_win_mask"].numpy()
        for e in range(2):
            per = []
            for w in range(idx.shape[0]):
                z, errs = Z[e, idx[w, 0]].clone(), []
                for t in range(int(wm[w].sum())):
                    errs.append(float(((Z[e, idx[w, t]] - z) ** 2).sum()))
                    z = A_cl[e] @ z
                per.append(np.mean(errs))
            assert float(got[e]) == pytest.approx(np.mean(per), rel=1e-12)


def test_identification_windows_equal_a_hand_rolled_loop():
    model = _model()
    b = to_torch(masked_batch(_episodes(np.random.default_rng(3)), NORM, BatchConfig(id_horizon=5, id_stride=2)), 2)
    with torch.no_grad():
        A, B, _, _ = model.matrices()
        Z, V = model.encode(b["X"])[:, 0], model.alpha.inverse(b["X"], b["U"])[:, 0]
        got = identification_windows(A, B, Z, V, b["id_win_idx"])
        for e in range(2):
            tot = []
            for row in b["id_win_idx"].numpy():
                z = Z[e, row[0]].clone()
                for j in range(5):
                    z = A[e] @ z + B[e] @ V[e, row[j]]
                    tot.append(float(((Z[e, row[j + 1]] - z) ** 2).sum()))
            assert float(got[e]) == pytest.approx(np.mean(tot), rel=1e-10)


def test_one_step_masked_loss_is_the_paper_loss_and_the_label_mask_changes_only_the_closed_loop():
    model = _model()
    eps = _episodes(np.random.default_rng(4), kinds=("clean", "noise", "perturb"))
    b = to_torch(masked_batch(eps, NORM, BatchConfig(cl_mask="all")), 2)
    new = loss_terms(model, b)
    old = model.loss_terms(b["X"], b["mask"], U=b["U"], U_label=b["U_label"])
    for k in old:
        assert torch.allclose(new[k], old[k], rtol=1e-12, atol=0), k
    lab = loss_terms(model, to_torch(masked_batch(eps, NORM), 2))
    assert not torch.allclose(lab["sl_dyn"], old["sl_dyn"])  # the noise episode left the closed-loop term
    for k in ("se", "sl_imit", "re", "u_imit"):
        assert torch.allclose(lab[k], old[k], rtol=1e-12, atol=0)
    both = loss_terms(model, b, StepLosses("both", "both", 2.0, 3.0))
    assert {"sl_ms", "se_ms"} <= set(both) and torch.all(both["total"] > new["total"])
    multi = loss_terms(model, b, StepLosses("multi_step", "multi_step"))
    assert {"sl_ms", "se_ms"} <= set(multi) and not {"sl_dyn", "se"} & set(multi)


def test_a_decoder_at_the_exact_left_inverse_is_left_off_the_graph_with_the_same_gradients():
    """A learned decoder started as the exact left inverse of φ reconstructs exactly (re = 0), so re's
    gradient is exactly 0: loss_terms returns it off the graph, the decoder gets no gradient, and every
    other parameter's gradient is bitwise that of the loss with re on the graph. A random decoder's re
    stays on the graph."""
    from arm_imitation.learn.policies.m2 import init_decoder_as_projection

    model, losses = _model(), StepLosses("both", "both")
    b = to_torch(masked_batch(_episodes(np.random.default_rng(6)), NORM, BatchConfig(cl_windows=(2, 5))), 2)
    random_re = loss_terms(model, b, losses)["re"]
    assert random_re.requires_grad and bool((random_re > 0).all())
    assert init_decoder_as_projection(model)
    c = model.config.c3 * model.config.alpha_rec

    def grads(on_graph: bool) -> dict:
        model.zero_grad(set_to_none=True)
        t = loss_terms(model, b, losses)
        total = t["total"].sum()
        if on_graph:
            err = ((b["X"] - model.decode(model.encode(b["X"]))) ** 2).sum(-1)
            total = total + c * (err * b["mask"]).sum()
        total.backward()
        assert not t["re"].requires_grad and torch.equal(t["re"], torch.zeros(2, dtype=torch.float64))
        return {k: p.grad for k, p in model.named_parameters()}

    off, on = grads(False), grads(True)
    for k, g in on.items():
        if k.startswith("decoder."):
            assert off[k] is None and torch.equal(g, torch.zeros_like(g)), k
        else:
            assert torch.equal(off[k], g), k


def test_round_schedule_is_a_cosine_per_round():
    from arm_imitation.learn.config import TrainSettings
    from arm_imitation.learn.rounds import round_schedule

    s = TrainSettings(demo_dir="d", lr_schedule="cosine", lr_final_ratio=0.05, round_lr_ratio=0.3, warmup=10)
    first, later = round_schedule(s, 0, 0, 110), round_schedule(s, 1, 110, 160)
    assert first(0) == pytest.approx(0.1) and first(10) == pytest.approx(1.0) and first(109) == pytest.approx(0.05)
    assert later(110) == pytest.approx(0.3) and later(159) == pytest.approx(0.05)
    assert later(135) == pytest.approx(0.05 + 0.125 * (1 + math.cos(math.pi * 25 / 49)))
    assert round_schedule(TrainSettings(demo_dir="d", lr_schedule="constant"), 0, 0, 100) is None  # the loop's warm-up


def test_loop_check_runs_every_k_steps_and_at_the_end_and_stops_as_converged():
    w = torch.nn.Parameter(torch.ones(3, dtype=torch.float64))
    seen = []
    cfg = LoopConfig(lr=1e-2, max_iters=23, patience=0, progress=False, check=lambda st: seen.append(st.step) or False,
                     check_every=5)  # fmt: skip
    state = run(w, torch.optim.Adam([w]), lambda: (w**2).sum(), LoopState(), cfg)
    assert seen == [5, 10, 15, 20, 23] and state.status == "max_iters" and state.step == 23
    stop = LoopConfig(lr=1e-2, max_iters=50, patience=0, progress=False, check=lambda st: st.step >= 10, check_every=5)
    state = run(w, torch.optim.Adam([w]), lambda: (w**2).sum(), LoopState(), stop)
    assert state.status == "converged" and state.step == 10
