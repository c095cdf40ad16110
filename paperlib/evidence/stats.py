"""Interval estimates over independent units (runs, held-out episodes): the studentized bootstrap, IQM, profiles.

The mean's interval is the studentized bootstrap (bootstrap-t): BCa under-covers at the unit counts
the presets have. Measured on simulated data at nominal 0.95 (``tests/test_stats.py`` repeats it):
BCa covers 0.82 / 0.89 / 0.93 of normal samples of 4 / 10 / 50 units; the studentized bootstrap
0.96 / 0.94 / 0.95, and 0.95 / 0.95 / 0.96 of gamma(4) samples (skewness 1).
"""

from __future__ import annotations

import zlib
from typing import Callable, Sequence

import numpy as np
import pandas as pd
from scipy import stats as sps

LEVEL = 0.95
RESAMPLES = 9999  # scipy's default: for claims
CURVE_RESAMPLES = 2000  # for figure bands, computed at many points


def seed_of(*key: object) -> int:
    """A stable seed for a bootstrap from a key such as (claim_id, env_id): the same CI on every run."""
    return zlib.crc32(repr(key).encode())


def iqm(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """Interquartile mean (Agarwal et al. 2021): the mean of the middle 50%, as rliable computes it."""
    return sps.trim_mean(x, 0.25, axis=axis)


def resample_counts(units: int, resamples: int = RESAMPLES, seed: int = 0) -> np.ndarray:
    """How often each unit appears in each bootstrap resample: (resamples, units), rows summing to ``units``."""
    idx = np.random.default_rng(seed).integers(0, units, size=(resamples, units))
    flat = (idx + units * np.arange(resamples)[:, None]).ravel()
    return np.bincount(flat, minlength=resamples * units).reshape(resamples, units).astype(float)


def studentized_bounds(x: np.ndarray, counts: np.ndarray, level: float = LEVEL) -> tuple[np.ndarray, np.ndarray]:
    """Studentized bootstrap (bootstrap-t) intervals of the mean of each column of ``x`` (units, k), all
    from the same resamples (``resample_counts``): the columns stay paired by unit in every resample.

    A column whose values are all equal gets the point interval [mean, mean]. A resample whose
    standard error is zero gives t = ±inf (or 0), which only widens the interval.
    """
    x = np.asarray(x, dtype=float).reshape(len(x), -1)
    n = len(x)
    mean = x.mean(0)
    c = x - mean  # centred: the resampled moments below lose no digits
    m = counts @ c / n
    var = np.clip(counts @ (c * c) / n - m * m, 0.0, None) * n / (n - 1)
    se = np.sqrt(var / n)
    sd = x.std(0, ddof=1) / np.sqrt(n)
    with np.errstate(divide="ignore", invalid="ignore"):
        # A resample whose spread is rounding noise (all its units alike) has no standard error: t = ±inf.
        t = np.where(se > 1e-9 * sd, m / se, np.sign(m) * np.inf)
    t_low, t_high = _t_quantiles(t, level)
    with np.errstate(invalid="ignore", over="ignore"):
        low, high = mean - t_high * sd, mean - t_low * sd
    flat = sd == 0
    return np.where(flat, mean, low), np.where(flat, mean, high)


def _t_quantiles(t: np.ndarray, level: float) -> tuple[np.ndarray, np.ndarray]:
    """The two tail quantiles of bootstrap t values (along the first axis); a quantile that reaches an
    infinite t (resamples with no spread) is infinite, and so is that side of the interval."""
    t = np.clip(np.nan_to_num(t, nan=0.0, posinf=np.inf, neginf=-np.inf), -_HUGE, _HUGE)
    tail = (1 - level) / 2
    q = np.quantile(t, [tail, 1 - tail], axis=0)
    q = np.where(np.abs(q) >= _HUGE / 2, np.copysign(np.inf, q), q)
    return q[0], q[1]


_HUGE = 1e300


def bootstrap_ci(
    values: Sequence[float],
    statistic: Callable = np.mean,
    level: float = LEVEL,
    seed: int = 0,
    resamples: int = RESAMPLES,
) -> tuple[float, float, float]:
    """(estimate, low, high): ``statistic`` of the values and its bootstrap interval at ``level``.

    The mean: the studentized bootstrap (``studentized_bounds``), no interval (NaN) from fewer than
    three values or where a bound is infinite. Another statistic (IQM): BCa (``scipy.stats.bootstrap``'s
    default), the percentile interval where BCa is undefined. All values equal: the interval is that
    value. Fewer than two values: no interval (NaN).
    """
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return float("nan"), float("nan"), float("nan")
    est = float(statistic(v, axis=-1))
    if len(v) < 2:
        return est, float("nan"), float("nan")
    if np.all(v == v[0]):
        return est, est, est
    if statistic is np.mean:
        if len(v) < 3:  # two units: half the resamples have no spread; no interval estimate
            return est, float("nan"), float("nan")
        low, high = studentized_bounds(v[:, None], resample_counts(len(v), resamples, seed), level)
        finite = np.isfinite(low[0]) and np.isfinite(high[0])
        return (est, float(low[0]), float(high[0])) if finite else (est, float("nan"), float("nan"))
    for method in ("BCa", "percentile"):
        with np.errstate(all="ignore"):
            res = sps.bootstrap(
                (v,),
                statistic,
                confidence_level=level,
                n_resamples=resamples,
                method=method,
                vectorized=True,
                rng=np.random.default_rng(seed),
            )
        low, high = float(res.confidence_interval.low), float(res.confidence_interval.high)
        if np.isfinite(low) and np.isfinite(high):
            return est, low, high
    return est, float("nan"), float("nan")


def crossed_bounds(
    y: np.ndarray, level: float = LEVEL, seed: int = 0, resamples: int = RESAMPLES
) -> tuple[float, float, float]:
    """(mean, low, high) of a crossed two-factor sample y (S, E), e.g. S training seeds each evaluated on
    the same E held-out episodes: both factors are random, so both are resampled, independently
    (the two-factor or "pigeonhole" bootstrap, Owen 2007), and studentized by the method-of-moments
    standard error of a crossed design, sqrt(s²_S/S + s²_E/E − s²_SE/(S·E)).

    Measured at 3 seeds × 8 episodes with normal seed, episode and interaction effects: coverage
    0.92–0.97 at nominal 0.95 over the variance mixes of ``tests/test_stats.py`` (the percentile
    version of the same resampling: 0.77–0.90 where seeds or episodes vary).
    """
    y = np.asarray(y, dtype=float)
    S, E = y.shape
    rng = np.random.default_rng(seed)
    si, ei = rng.integers(0, S, (resamples, S)), rng.integers(0, E, (resamples, E))
    yb = y[si[:, :, None], ei[:, None, :]]  # (resamples, S, E)
    est, mb = float(y.mean()), yb.mean((1, 2))
    se, seb = _crossed_se(y), _crossed_se(yb)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(seb > 1e-9 * se, (mb - est) / seb, np.sign(mb - est) * np.inf)
    t_low, t_high = _t_quantiles(t, level)
    if se == 0:
        return est, float("nan"), float("nan")
    return est, float(est - t_high * se), float(est - t_low * se)


def _crossed_se(y: np.ndarray) -> np.ndarray:
    """The standard error of the grand mean of crossed samples (..., S, E) by the method of moments."""
    S, E = y.shape[-2:]
    grand = y.mean((-2, -1), keepdims=True)
    rows, cols = y.mean(-1, keepdims=True), y.mean(-2, keepdims=True)
    var_s = ((rows - grand) ** 2).sum((-2, -1)) / (S - 1)
    var_e = ((cols - grand) ** 2).sum((-2, -1)) / (E - 1)
    resid = ((y - rows - cols + grand) ** 2).sum((-2, -1)) / ((S - 1) * (E - 1))
    # Floored at the variance of a mean of S·E independent cells, which the estimate can undercut by chance.
    return np.sqrt(np.maximum(var_s / S + var_e / E - resid / (S * E), resid / (S * E)))


def stratified_iqm_ci(
    strata: Sequence[Sequence[float]], level: float = LEVEL, seed: int = 0, resamples: int = CURVE_RESAMPLES
) -> tuple[float, float, float]:
    """IQM of all units pooled over strata (e.g. domains), with a stratified bootstrap interval: each
    stratum's units are resampled within it (scipy's multi-sample bootstrap), as rliable does over tasks."""
    groups = [g[np.isfinite(g)] for g in (np.asarray(s, dtype=float) for s in strata)]
    pooled = np.concatenate(groups)
    if len(pooled) == 0:
        return float("nan"), float("nan"), float("nan")
    est = float(iqm(pooled))
    if np.all(pooled == pooled[0]):
        return est, est, est
    if min(len(g) for g in groups) < 2:
        return est, float("nan"), float("nan")
    res = sps.bootstrap(
        tuple(groups),
        lambda *xs, axis: iqm(np.concatenate(xs, axis=axis), axis=axis),
        confidence_level=level,
        n_resamples=resamples,
        method="percentile",
        vectorized=True,
        rng=np.random.default_rng(seed),
    )
    return est, float(res.confidence_interval.low), float(res.confidence_interval.high)


def interval_table(
    df: pd.DataFrame, keys: Sequence[str], value: str, statistic: str = "mean", resamples: int = RESAMPLES
) -> pd.DataFrame:
    """Per group of ``keys``: the statistic ("mean" or "iqm") of ``value`` over its rows (one per
    independent unit), its bootstrap interval (``low``, ``high``) and the number of units (``runs``)."""
    fn = {"mean": np.mean, "iqm": iqm}[statistic]
    rows = []
    for key, g in df.groupby(list(keys), sort=True):
        key = key if isinstance(key, tuple) else (key,)
        est, low, high = bootstrap_ci(g[value].to_numpy(), fn, seed=seed_of(*key), resamples=resamples)
        rows.append(
            {
                **dict(zip(keys, key)),
                statistic: est,
                "low": low,
                "high": high,
                "runs": int(np.isfinite(g[value].to_numpy(dtype=float)).sum()),
            }
        )
    return pd.DataFrame(rows)


def performance_profile(
    scores: np.ndarray, taus: np.ndarray, seed: int = 0, resamples: int = CURVE_RESAMPLES
) -> pd.DataFrame:
    """Fraction of runs whose score exceeds τ, for each τ, with a bootstrap band over runs
    (the run-score distribution of Agarwal et al. 2021)."""
    scores = np.asarray(scores, dtype=float)
    scores = scores[np.isfinite(scores)]
    if len(scores) == 0:
        nan = np.full(len(taus), np.nan)
        return pd.DataFrame({"tau": taus, "fraction": nan, "low": nan, "high": nan, "runs": 0})
    rng = np.random.default_rng(seed)
    boot = scores[rng.integers(0, len(scores), size=(resamples, len(scores)))]
    frac = (scores[None, :] > taus[:, None]).mean(1)
    boot_frac = (boot[:, None, :] > taus[None, :, None]).mean(2)
    low, high = np.quantile(boot_frac, [(1 - LEVEL) / 2, (1 + LEVEL) / 2], axis=0)
    return pd.DataFrame({"tau": taus, "fraction": frac, "low": low, "high": high, "runs": len(scores)})
