"""Suite statistics: median, IQM and mean of per-episode errors and the success rate, with bootstrap CIs.

The confidence intervals are 95 % percentile bootstrap intervals over the episodes (references) of a suite,
from ``scipy.stats.bootstrap`` (the percentile method, as rliable's interval estimates), with a fixed
generator: the same episodes give the same intervals. The IQM is the interquartile mean (the mean of the
middle 50 %, ``scipy.stats.trim_mean(x, 0.25)``), which Agarwal et al. (2021, rliable) recommend over the
mean (outlier-sensitive) and the median (statistically inefficient). A sample maximum has no sound bootstrap
interval (the bootstrap of an extreme is inconsistent), so the max error is summarised by the median of the
per-episode maxima, with its interval, beside the worst episode.
"""

from __future__ import annotations

import numpy as np

__all__ = ["CONFIDENCE", "N_RESAMPLES", "bootstrap_ci", "iqm", "suite_statistics"]

CONFIDENCE = 0.95
N_RESAMPLES = 2000


def _scipy_stats():
    try:
        from scipy import stats
    except ImportError as err:  # pragma: no cover - depends on the install
        raise ImportError('suite statistics need scipy: pip install "ur3-gym[stats]"') from err
    return stats


def iqm(x, axis: int = -1):
    """Interquartile mean: the mean of the middle 50 % of ``x`` along ``axis``."""
    return _scipy_stats().trim_mean(x, 0.25, axis=axis)


def _median(x, axis: int = -1):
    return np.median(x, axis=axis)


def _mean(x, axis: int = -1):
    return np.mean(x, axis=axis)


_STATISTICS = {"median": _median, "iqm": iqm, "mean": _mean}


def bootstrap_ci(x, statistic, seed: int = 0) -> list[float] | None:
    """The 95 % percentile bootstrap interval of ``statistic(x)``; None for fewer than two values.

    Args:
        x: (n,) values.
        statistic: Vectorised statistic ``f(x, axis=-1)``.
        seed: Seed of the resampling.

    Returns:
        ``[low, high]``, or None when ``n < 2``.
    """
    x = np.asarray(x, dtype=float)
    if x.size < 2:
        return None
    if np.ptp(x) == 0:  # every resample gives the same value
        v = float(statistic(x))
        return [v, v]
    res = _scipy_stats().bootstrap(
        (x,),
        statistic,
        confidence_level=CONFIDENCE,
        n_resamples=N_RESAMPLES,
        method="percentile",
        vectorized=True,
        rng=np.random.default_rng(seed),
    )
    return [float(res.confidence_interval.low), float(res.confidence_interval.high)]


def _summary(x, seed: int, which=("median", "iqm", "mean")) -> dict:
    out = {}
    for name in which:
        f = _STATISTICS[name]
        out[name] = float(f(np.asarray(x, dtype=float)))
        out[f"{name}_ci"] = bootstrap_ci(x, f, seed)
    return out


def suite_statistics(metrics: list[dict], seed: int = 0) -> dict:
    """Statistics of the per-episode metrics of one policy on a suite (or a subset of it).

    Args:
        metrics: ``episode_metrics`` results, one per episode (reference).
        seed: Seed of the bootstrap.

    Returns:
        ``{"n", "rms_position_error_m", "rms_orientation_error_rad": {median, iqm, mean and their *_ci},
        "max_position_error_m": {median, median_ci, worst}, "success_rate": {value, ci}}``; the values are
        None for an empty subset.
    """
    n = len(metrics)
    if n == 0:
        return {
            "n": 0,
            "rms_position_error_m": None,
            "rms_orientation_error_rad": None,
            "max_position_error_m": None,
            "success_rate": None,
        }
    col = {
        key: np.array([m[key] for m in metrics], dtype=float)
        for key in ("rms_position_error_m", "rms_orientation_error_rad", "max_position_error_m", "success")
    }
    max_err = _summary(col["max_position_error_m"], seed, ("median",))
    max_err["worst"] = float(col["max_position_error_m"].max())
    return {
        "n": n,
        "rms_position_error_m": _summary(col["rms_position_error_m"], seed),
        "rms_orientation_error_rad": _summary(col["rms_orientation_error_rad"], seed),
        "max_position_error_m": max_err,
        "success_rate": {"value": float(col["success"].mean()), "ci": bootstrap_ci(col["success"], _mean, seed)},
    }
