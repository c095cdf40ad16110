"""Interval methods by their measured coverage at the unit counts the presets have (4, 10 and 50 units)."""

import numpy as np
import pytest

from paperlib.evidence.stats import crossed_bounds, resample_counts, studentized_bounds

REPS = 1000  # simulated samples per case: a coverage of 0.95 is measured to about ±0.007
RESAMPLES = 2000  # per interval; the claims use 9999 (fewer only add Monte Carlo noise to the quantiles)
DISTRIBUTIONS = {
    "normal": (lambda rng, shape: rng.normal(0.0, 1.0, shape), 0.0),
    "gamma(4), skewness 1": (lambda rng, shape: rng.gamma(4.0, 1.0, shape), 4.0),
}


def coverage(units: int, draw, mean: float, seed: int) -> float:
    rng = np.random.default_rng(seed)
    x = draw(rng, (units, REPS))  # REPS samples as columns: one studentized interval per column
    low, high = studentized_bounds(x, resample_counts(units, RESAMPLES, seed), 0.95)
    return float(((low <= mean) & (mean <= high)).mean())


@pytest.mark.parametrize("units", [4, 10, 50])
@pytest.mark.parametrize("name", list(DISTRIBUTIONS))
def test_studentized_bootstrap_covers_at_the_presets_unit_counts(units, name):
    draw, mean = DISTRIBUTIONS[name]
    # Every column shares one set of resamples here, as the columns of one claim row do; each column is
    # its own sample, so the coverage over columns is the method's coverage.
    assert coverage(units, draw, mean, seed=units) >= 0.93


def test_bca_would_not_cover_at_ten_units():
    """Why the claims left BCa: at 10 normal units it covers well below its nominal 0.95."""
    from scipy import stats as sps

    rng = np.random.default_rng(7)
    hits = 0
    for _ in range(300):
        x = rng.normal(0.0, 1.0, 10)
        ci = sps.bootstrap((x,), np.mean, n_resamples=RESAMPLES, method="BCa", rng=rng).confidence_interval
        hits += ci.low <= 0.0 <= ci.high
    assert hits / 300 < 0.92


def test_studentized_interval_is_paired_and_exact_for_constant_columns():
    x = np.column_stack([np.arange(10.0), np.full(10, 3.0)])
    low, high = studentized_bounds(x, resample_counts(10, 500, 0))
    assert low[0] < 4.5 < high[0] and low[1] == high[1] == 3.0
    again = studentized_bounds(x, resample_counts(10, 500, 0))
    assert np.array_equal(low, again[0]) and np.array_equal(high, again[1])  # seeded: the same interval


@pytest.mark.parametrize(
    "seed_sd,episode_sd,cell_sd", [(1.0, 0.3, 0.3), (0.3, 1.0, 0.3), (0.5, 0.5, 0.5), (0.2, 0.2, 1.0)]
)
def test_two_factor_bootstrap_covers_a_crossed_design(seed_sd, episode_sd, cell_sd):
    """3 training seeds x 8 held-out episodes, seeds and episodes random effects (the quick preset's
    Breakout units): measured coverage 0.92-0.97 over these variance mixes."""
    rng = np.random.default_rng(11)
    hits, reps = 0, 300
    for r in range(reps):
        y = seed_sd * rng.normal(size=(3, 1)) + episode_sd * rng.normal(size=(1, 8)) + cell_sd * rng.normal(size=(3, 8))
        _, low, high = crossed_bounds(y, 0.95, seed=r, resamples=1000)
        hits += low <= 0.0 <= high
    assert hits / reps >= 0.9
