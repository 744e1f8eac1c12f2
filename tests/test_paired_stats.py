"""Paired statistics for the Fig. 4 baseline comparison: bootstrap CI of the median difference, Wilcoxon."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from arm_imitation.errors import ConfigError, DataShapeError
from arm_imitation.eval.stats import bootstrap_median_ci, paired_comparison, paired_differences, wilcoxon_p


def shifted_pairs(shift: float, n: int = 182, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Reference ~ lognormal (like NSE), values = reference + shift + noise that is exactly symmetric
    (antithetic pairs ±e), so the sample median of the differences is exactly ``shift``."""
    rng = np.random.default_rng(seed)
    ref = rng.lognormal(-2.5, 1.0, n)
    e = rng.normal(0.0, 0.02, n // 2)
    return ref + shift + rng.permutation(np.concatenate([e, -e])), ref


def test_ci_covers_known_shift_and_excludes_zero():
    vals, ref = shifted_pairs(0.1)
    out = paired_comparison(vals, ref, n_boot=4000, seed=0)
    assert out["n"] == 182
    assert out["median"] == pytest.approx(0.1, abs=1e-12)
    assert out["lo"] < 0.1 < out["hi"]
    assert out["hi"] - out["lo"] < 0.02  # noise sd 0.02, n = 182: CI width ~ 2·1.25·0.02/√182 ≈ 0.004
    assert out["ci_excludes_zero"] and out["lo"] > 0
    assert out["wilcoxon_p"] < 1e-20
    assert out["fraction_values_lower"] < 0.01


def test_coverage_over_many_seeded_datasets():
    """The 95 % CI contains the true median shift in roughly 95 % of independent datasets."""
    hits = 0
    for s in range(100):
        rng = np.random.default_rng(100 + s)
        d = 0.3 + rng.normal(0.0, 1.0, 60)  # true median 0.3
        ci = bootstrap_median_ci(d, n_boot=1000, seed=s)
        hits += ci.lo <= 0.3 <= ci.hi
    assert 85 <= hits <= 100


def test_zero_difference():
    ref = np.linspace(0.01, 2.0, 30)
    out = paired_comparison(ref.copy(), ref, n_boot=500)
    assert (out["median"], out["lo"], out["hi"]) == (0.0, 0.0, 0.0)
    assert not out["ci_excludes_zero"]
    assert out["wilcoxon_p"] == 1.0


def test_symmetric_noise_not_significant():
    rng = np.random.default_rng(7)
    ref = rng.lognormal(-2.0, 1.0, 100)
    out = paired_comparison(ref + rng.normal(0, 0.05, 100), ref, n_boot=2000)
    assert out["lo"] < 0 < out["hi"]
    assert out["wilcoxon_p"] > 0.01


def test_seeded_determinism():
    vals, ref = shifted_pairs(0.05, n=40)
    d = paired_differences(vals, ref)
    a, b = bootstrap_median_ci(d, n_boot=3000, seed=11), bootstrap_median_ci(d, n_boot=3000, seed=11)
    assert a == b
    assert a.median == float(np.median(d)) and a.seed == 11
    few = [bootstrap_median_ci(d, n_boot=20, seed=s) for s in range(5)]  # few resamples: seeds show
    assert len({(c.lo, c.hi) for c in few}) > 1


def test_chunked_bootstrap_matches_definition():
    """The memory-chunked loop draws the same indices as one (n_boot, n) draw would."""
    d = np.random.default_rng(3).normal(size=25)
    ci = bootstrap_median_ci(d, n_boot=700, level=0.9, seed=5)
    meds = np.median(d[np.random.default_rng(5).integers(0, d.size, size=(700, d.size))], axis=1)
    lo, hi = np.quantile(meds, [0.05, 0.95], method="inverted_cdf")
    assert (ci.lo, ci.hi) == (lo, hi)


def test_wilcoxon_matches_scipy_and_handles_inf():
    from scipy import stats

    d = np.array([0.5, -0.2, 1.3, 0.8, -0.1, 2.0, 0.7, 0.4])
    assert wilcoxon_p(d) == pytest.approx(stats.wilcoxon(d).pvalue)
    d_inf = d.copy()
    d_inf[5] = np.inf  # still the largest positive difference: same ranks, same p
    assert wilcoxon_p(d_inf) == pytest.approx(wilcoxon_p(d))


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-10, 10, allow_nan=False), min_size=1, max_size=40), st.integers(0, 2**31))
def test_ci_brackets_sample_median(xs, seed):
    """For any data: lo <= hi and both lie within [min, max] of the differences."""
    d = np.array(xs)
    ci = bootstrap_median_ci(d, n_boot=200, seed=seed)
    assert d.min() <= ci.lo <= ci.hi <= d.max()


def test_errors():
    with pytest.raises(DataShapeError, match="equal lengths"):
        paired_differences([1.0, 2.0], [1.0])
    with pytest.raises(DataShapeError, match="empty"):
        paired_differences([], [])
    with pytest.raises(DataShapeError, match="NaN"):
        paired_differences([np.nan], [1.0])
    with pytest.raises(DataShapeError, match="1-D"):
        paired_differences(np.ones((2, 2)), np.ones((2, 2)))
    with pytest.raises(ConfigError, match="level"):
        bootstrap_median_ci([1.0, 2.0], level=1.5)
    with pytest.raises(DataShapeError):
        paired_comparison([1.0, 2.0, 3.0], [1.0, 2.0])
