"""Excitation plan: tags, per-episode seeds, offsets and noise (deterministic, independent)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from arm_imitation.data.augment import (
    AugmentConfig,
    disc_offset,
    episode_seed,
    split_tag,
    start_offset,
    torque_noise,
)
from arm_imitation.errors import ConfigError


def test_tags_and_only():
    assert AugmentConfig().tags() == ["clean", "noise0", "noise1", "perturb0", "perturb1", "goal0", "goal1"]
    assert AugmentConfig.only(()).tags() == ["clean"]
    assert AugmentConfig.only(("goal",), n_goal=3).tags() == ["clean", "goal0", "goal1", "goal2"]
    with pytest.raises(ConfigError, match="valid"):
        AugmentConfig.only(("shake",))
    for tag in AugmentConfig(n_noise=11).tags():
        kind, j = split_tag(tag)
        assert (kind if kind == "clean" else f"{kind}{j}") == tag
    with pytest.raises(ConfigError):
        split_tag("noise")


def test_seeds_are_deterministic_and_distinct():
    tags = AugmentConfig().tags()
    seeds = {(s, k, t): episode_seed(0, s, k, t) for s in range(30) for k in range(7) for t in tags}
    assert len(set(seeds.values())) == len(seeds)
    assert episode_seed(0, 3, 2, "noise1") == seeds[(3, 2, "noise1")]
    assert episode_seed(1, 3, 2, "noise1") != seeds[(3, 2, "noise1")]


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), radius=st.floats(1e-3, 0.1))
def test_disc_offsets_have_bounded_length(seed, radius):
    r = np.linalg.norm(disc_offset(np.random.default_rng(seed), radius))
    assert 0.5 * radius - 1e-15 <= r <= radius + 1e-15


def test_start_offsets_per_kind():
    cfg = AugmentConfig(perturb_radius=0.02, goal_radius=0.01)
    assert np.all(start_offset(cfg, "clean", 5) == 0) and np.all(start_offset(cfg, "noise0", 5) == 0)
    assert 0.01 <= np.linalg.norm(start_offset(cfg, "perturb0", 5)) <= 0.02
    assert 0.005 <= np.linalg.norm(start_offset(cfg, "goal0", 5)) <= 0.01
    np.testing.assert_array_equal(start_offset(cfg, "goal0", 5), start_offset(cfg, "goal0", 5))


def test_torque_noise_statistics_and_determinism():
    std = np.array([0.3, 0.05])
    noise = torque_noise(7, 200_000, std)
    np.testing.assert_allclose(noise.std(axis=0), std, rtol=0.01)
    assert np.all(np.abs(noise.mean(axis=0)) < 4 * std / np.sqrt(200_000))
    assert abs(np.corrcoef(noise.T)[0, 1]) < 0.01
    np.testing.assert_array_equal(torque_noise(7, 10, std), noise[:10])
    assert not np.array_equal(torque_noise(8, 10, std), noise[:10])
    with pytest.raises(ConfigError):
        torque_noise(0, 10, np.array([-1.0, 0.0]))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"n_noise": -1},
        {"n_goal": 1.5},
        {"noise_scale": 0.0},
        {"perturb_radius": -0.01},
        {"goal_duration": float("inf")},
    ],
)
def test_bad_config(kwargs):
    with pytest.raises(ConfigError):
        AugmentConfig(**kwargs)
