"""Paired comparisons of two methods scored on the same fits (pure numpy / scipy).

Used for Fig. 4(a): a baseline's test NSE minus SKEL's, fit by fit (same shape, same fold), with a
seeded percentile-bootstrap CI of the median difference and the Wilcoxon signed-rank p-value.
Values are dimensionless (NSE); every array is 1-D with one entry per paired fit.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from arm_imitation.errors import ConfigError, DataShapeError


@dataclass(frozen=True)
class MedianCI:
    """Median of the paired differences and its percentile-bootstrap CI [lo, hi] at ``level``."""

    median: float
    lo: float
    hi: float
    level: float
    n_boot: int
    seed: int

    def excludes_zero(self) -> bool:
        """True when 0 lies outside [lo, hi] (the median difference is significant at ``level``)."""
        return bool(self.lo > 0 or self.hi < 0)


def paired_differences(a, b) -> np.ndarray:
    """a − b, element by element, for (n,) arrays of the same length n >= 1 (finite or ±inf).

    DataShapeError on different lengths, non-1-D input, empty input or NaN entries.
    """
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.ndim != 1 or b.ndim != 1:
        raise DataShapeError(f"paired values must be 1-D arrays, got shapes {a.shape} and {b.shape}")
    if a.shape != b.shape:
        raise DataShapeError(f"paired values need equal lengths, got {a.size} and {b.size}")
    if a.size == 0:
        raise DataShapeError("paired values are empty: need at least one pair")
    if np.isnan(a).any() or np.isnan(b).any():
        raise DataShapeError("paired values contain NaN")
    d = a - b
    if np.isnan(d).any():
        raise DataShapeError("a pair has +inf in both values (difference undefined)")
    return d


def bootstrap_median_ci(diffs, n_boot: int = 10_000, level: float = 0.95, seed: int = 0) -> MedianCI:
    """Percentile bootstrap of the median of ``diffs`` (n,): resample n pairs with replacement
    ``n_boot`` times (numpy default_rng(seed)), take each resample's median, report the
    (1 − level)/2 and (1 + level)/2 quantiles (no interpolation, so ±inf entries are safe)."""
    d = np.asarray(diffs, dtype=np.float64)
    if d.ndim != 1 or d.size == 0:
        raise DataShapeError(f"diffs must be a non-empty 1-D array, got shape {d.shape}")
    if not (0 < level < 1) or n_boot < 1:
        raise ConfigError(f"need 0 < level < 1 and n_boot >= 1, got level={level}, n_boot={n_boot}")
    rng = np.random.default_rng(seed)
    meds = np.empty(n_boot)
    chunk = max(1, 2_000_000 // d.size)  # bound memory: chunk × n indices at a time
    for start in range(0, n_boot, chunk):
        k = min(chunk, n_boot - start)
        meds[start : start + k] = np.median(d[rng.integers(0, d.size, size=(k, d.size))], axis=1)
    a = (1.0 - level) / 2.0
    lo, hi = np.quantile(meds, [a, 1.0 - a], method="inverted_cdf")
    return MedianCI(float(np.median(d)), float(lo), float(hi), float(level), int(n_boot), int(seed))


def wilcoxon_p(diffs) -> float:
    """Two-sided Wilcoxon signed-rank p-value of ``diffs`` (n,) against a zero median.

    Zero differences are dropped (zero_method="wilcox"); all-zero input gives p = 1.0. Infinite
    differences are ranked as the largest of their sign (replaced by ±(max finite |d| + 1)).
    """
    d = np.asarray(diffs, dtype=np.float64)
    if d.ndim != 1 or d.size == 0 or np.isnan(d).any():
        raise DataShapeError(f"diffs must be a non-empty 1-D array without NaN, got shape {d.shape}")
    if not np.any(d != 0):
        return 1.0
    finite = np.abs(d[np.isfinite(d)])
    big = (finite.max() if finite.size else 0.0) + 1.0
    d = np.where(np.isfinite(d), d, np.sign(d) * big)
    from scipy import stats  # imported here: loading the scores module stays cheap

    return float(stats.wilcoxon(d, zero_method="wilcox", alternative="two-sided").pvalue)


def paired_comparison(values, reference, n_boot: int = 10_000, level: float = 0.95, seed: int = 0) -> dict:
    """Summary of ``values − reference`` over n paired fits: n, median difference with its bootstrap
    CI (``MedianCI`` fields), whether the CI excludes 0, fraction of pairs where values < reference,
    and the Wilcoxon signed-rank p-value. JSON-ready (plain floats)."""
    d = paired_differences(values, reference)
    ci = bootstrap_median_ci(d, n_boot=n_boot, level=level, seed=seed)
    return {
        "n": int(d.size),
        **asdict(ci),
        "ci_excludes_zero": ci.excludes_zero(),
        "fraction_values_lower": float(np.mean(d < 0)),
        "wilcoxon_p": wilcoxon_p(d),
    }
