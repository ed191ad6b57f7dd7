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

import functools

import numpy as np

__all__ = ["CONFIDENCE", "N_RESAMPLES", "bootstrap_ci", "infeasible", "iqm", "subset_statistics", "suite_statistics"]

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


@functools.lru_cache(maxsize=16)
def _resample_indices(n: int, seed: int) -> np.ndarray:
    """The indices (N_RESAMPLES, n) of ``scipy.stats.bootstrap``'s resamples from ``default_rng(seed)``."""
    indices = np.random.default_rng(seed).integers(0, n, (N_RESAMPLES, n))
    indices.flags.writeable = False
    return indices


def _bootstrap_cis(x: np.ndarray, statistics: dict, seed: int) -> dict[str, list[float] | None]:
    """The 95 % percentile bootstrap interval of each statistic of ``x``, from one set of resamples.

    Exactly ``scipy.stats.bootstrap((x,), f, method="percentile", vectorized=True, n_resamples=N_RESAMPLES,
    rng=default_rng(seed))`` for each ``f`` (a test compares them): every call there draws the same indices
    from its fresh generator, so one draw and one gather serve every statistic and every column of a suite,
    at a tenth of scipy's cost per interval (its input validation and one resample per call).
    """
    if x.size < 2:
        return dict.fromkeys(statistics)
    if np.ptp(x) == 0:  # every resample gives the same value
        return {name: [float(f(x))] * 2 for name, f in statistics.items()}
    resamples = x[_resample_indices(x.size, seed)]
    alpha = np.asarray((1 - CONFIDENCE) / 2)
    interval = np.stack((alpha, 1 - alpha), axis=-1)
    out = {}
    # scipy.stats.quantile (SciPy >= 1.16; its default is the linear method) or, before it, numpy's linear one.
    quantile = getattr(_scipy_stats(), "quantile", None)
    for name, f in statistics.items():
        values = f(resamples, axis=-1)
        low, high = quantile(values, interval, axis=-1) if quantile is not None else np.quantile(values, interval)
        out[name] = [float(low), float(high)]
    return out


def bootstrap_ci(x, statistic, seed: int = 0) -> list[float] | None:
    """The 95 % percentile bootstrap interval of ``statistic(x)``; None for fewer than two values.

    Args:
        x: (n,) values.
        statistic: Vectorised statistic ``f(x, axis=-1)``.
        seed: Seed of the resampling.

    Returns:
        ``[low, high]``, or None when ``n < 2``.
    """
    return _bootstrap_cis(np.asarray(x, dtype=float), {"ci": statistic}, seed)["ci"]


def _summary(x, seed: int, which=("median", "iqm", "mean")) -> dict:
    x = np.asarray(x, dtype=float)
    cis = _bootstrap_cis(x, {name: _STATISTICS[name] for name in which}, seed)
    out = {}
    for name in which:
        out[name] = float(_STATISTICS[name](x))
        out[f"{name}_ci"] = cis[name]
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


def infeasible(tag: dict) -> bool:
    """A reference no tracker within the limits follows exactly: not reachable, or over the speed limits."""
    return not tag["feasible"] or tag["max_speed_ratio"] > 1.0


def subset_statistics(metrics: list[dict], tags: list[dict], seed: int = 0) -> dict:
    """``suite_statistics`` over all references, the hard ones, and the hard ones' two parts.

    *Near-singular*: hard (close to a wrist or elbow singularity) but feasible, where a better controller can
    succeed; *infeasible*: over the speed limits or not exactly reachable (``infeasible``), where only the
    degradation (mean RMS, max error) compares.

    Args:
        metrics: Per-reference metrics (``episode_metrics``).
        tags: The references' tags (``suites.ReferenceTags.as_dict``: ``hard``, ``feasible``,
            ``max_speed_ratio``), in the same order.
        seed: Seed of the bootstrap.

    Returns:
        ``{"all", "hard", "near_singular", "infeasible"}``, each a ``suite_statistics`` result.
    """

    def subset(keep):
        return suite_statistics([m for m, t in zip(metrics, tags, strict=True) if keep(t)], seed)

    return {
        "all": suite_statistics(metrics, seed),
        "hard": subset(lambda t: t["hard"]),
        "near_singular": subset(lambda t: t["hard"] and not infeasible(t)),
        "infeasible": subset(infeasible),
    }
