"""Interval estimates over independent units (runs, held-out episodes): scipy's bootstrap, IQM, profiles."""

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


def bootstrap_ci(
    values: Sequence[float],
    statistic: Callable = np.mean,
    level: float = LEVEL,
    seed: int = 0,
    resamples: int = RESAMPLES,
) -> tuple[float, float, float]:
    """(estimate, low, high): ``statistic`` of the values and its bootstrap interval at ``level``.

    BCa (``scipy.stats.bootstrap``'s default); the percentile interval where BCa is undefined. All
    values equal: the interval is that value. Fewer than two values: no interval (NaN).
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
