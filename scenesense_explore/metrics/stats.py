"""Bootstrap confidence intervals for comparing methods run on the same houses and seeds.

Episodes are paired: index i of ``new`` and ``old`` is the same house and seed, so the paired
functions resample pairs together, which removes the house-to-house spread from the comparison.
"""

from __future__ import annotations

import numpy as np


def bootstrap_mean_ci(
    x: np.ndarray, level: float = 0.95, n_boot: int = 10_000, seed: int = 0
) -> tuple[float, float, float]:
    """(mean, low, high): the mean of ``x`` and its percentile-bootstrap interval at ``level``."""
    (x,) = _check(level, n_boot, x=x)
    means = x[_resample(len(x), n_boot, seed)].mean(axis=1)
    return (float(x.mean()), *_percentile_interval(means, level))


def paired_difference_ci(
    new: np.ndarray, old: np.ndarray, level: float = 0.95, n_boot: int = 10_000, seed: int = 0
) -> tuple[float, float, float]:
    """(mean, low, high) of the paired difference ``new - old``, percentile bootstrap over pairs."""
    new, old = _check(level, n_boot, new=new, old=old)
    return bootstrap_mean_ci(new - old, level=level, n_boot=n_boot, seed=seed)


def paired_ratio_ci(
    new: np.ndarray, old: np.ndarray, level: float = 0.95, n_boot: int = 10_000, seed: int = 0
) -> tuple[float, float, float]:
    """(ratio, low, high) for mean(new) / mean(old) over paired episodes.

    The bootstrap resamples pairs together; resamples whose ``old`` mean is 0 are dropped. When
    mean(old) is 0 the ratio is undefined and all three values are nan.
    """
    new, old = _check(level, n_boot, new=new, old=old)
    if old.mean() == 0:
        return (np.nan, np.nan, np.nan)
    idx = _resample(len(new), n_boot, seed)
    num, den = new[idx].mean(axis=1), old[idx].mean(axis=1)
    keep = den != 0
    ratio = float(new.mean() / old.mean())
    if not keep.any():
        return (ratio, np.nan, np.nan)
    return (ratio, *_percentile_interval(num[keep] / den[keep], level))


def _resample(n: int, n_boot: int, seed: int) -> np.ndarray:
    """(n_boot, n) bootstrap indices, one resample per row."""
    return np.random.default_rng(seed).integers(0, n, size=(n_boot, n))


def _percentile_interval(values: np.ndarray, level: float) -> tuple[float, float]:
    tail = 100.0 * (1.0 - level) / 2.0
    low, high = np.percentile(values, [tail, 100.0 - tail])
    return float(low), float(high)


def _check(level: float, n_boot: int, **arrays: np.ndarray) -> list[np.ndarray]:
    """Validate the inputs: finite, non-empty, 1-D and of one length; level in (0, 1)."""
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level}")
    if int(n_boot) != n_boot or n_boot < 1:
        raise ValueError(f"n_boot must be a positive integer, got {n_boot}")
    out = []
    for name, a in arrays.items():
        a = np.asarray(a, dtype=float)
        if a.ndim != 1:
            raise ValueError(f"{name} must be 1-D, got shape {a.shape}")
        if len(a) == 0:
            raise ValueError(f"{name} is empty")
        if not np.isfinite(a).all():
            raise ValueError(f"{name} has non-finite values (nan or inf)")
        out.append(a)
    lengths = {name: len(a) for name, a in zip(arrays, out, strict=True)}
    if len(set(lengths.values())) > 1:
        raise ValueError(f"paired arrays must have equal length, got {lengths}")
    return out
