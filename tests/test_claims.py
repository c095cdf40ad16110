"""The claims module: each statistic on synthetic data whose answer is known, the rule, the report."""

import numpy as np
import pandas as pd
import pytest

from paperlib import claims, report
from paperlib.config import repo_root
from paperlib.stats import bootstrap_ci, iqm, performance_profile, stratified_iqm_ci

RUNS = 12


def accuracy_runs(
    env_id: str, log_ratio, H: int = 20, noise: float = 0.05, seed: int = 0, run_effect: float = 0.0
) -> pd.DataFrame:
    """Per-run AUCs where log(one-step / multi-step) at horizon h is log_ratio(h) plus noise, plus
    ±run_effect alternating over runs (a spread between runs whose mean is exactly zero)."""
    rng = np.random.default_rng(seed)
    rows = []
    for scope in claims.SCOPES:
        for run in range(RUNS):
            for h in range(1, H + 1):
                multi = 0.01 * h * np.exp(rng.normal(0, 0.1))
                one = multi * np.exp(log_ratio(h) + run_effect * (-1) ** run + rng.normal(0, noise))
                rows += [
                    dict(env_id=env_id, model="multi_step", horizon=h, run=run, scope=scope, auc=multi),
                    dict(env_id=env_id, model="one_step", horizon=h, run=run, scope=scope, auc=one),
                ]
    return pd.DataFrame(rows)


def verdicts(notebook: str, tables) -> dict[tuple[str, str], str]:
    t = claims.evaluate(notebook, tables)
    return {(r.claim_id, r.env_id): r.verdict for r in t.itertuples()}


@pytest.mark.parametrize(
    "ratio,spread,expected",
    [
        (lambda h: 0.5, 0.0, "holds"),  # multi-step better everywhere
        (lambda h: -0.5, 0.0, "contradicted"),  # one-step better everywhere
        (lambda h: 0.0, 0.5, "undecided"),  # no difference on average, runs far apart
    ],
)
def test_long_horizon_claim_holds_fails_or_is_undecided(ratio, spread, expected):
    v = verdicts("01_accuracy", {"auc_runs": accuracy_runs("CartPole-v1", ratio, run_effect=spread)})
    assert v[("accuracy.long_horizon.all", "CartPole-v1")] == expected
    assert v[("accuracy.long_horizon.second_half", "CartPole-v1")] == expected


def test_long_horizon_statistic_is_the_per_run_mean_log_ratio_over_h_above_half():
    auc = accuracy_runs("CartPole-v1", lambda h: 1.0 if h > 10 else -3.0, noise=0.0)
    row = claims.evaluate("01_accuracy", {"auc_runs": auc}).query("claim_id == 'accuracy.long_horizon.all'").iloc[0]
    assert row.estimate == pytest.approx(1.0) and row.low == pytest.approx(1.0) and row.runs == RUNS
    assert "11..20" in row.detail


def test_acrobot_short_range_can_hold_when_one_step_is_better_there():
    # One-step better at 2 <= h <= 5 (H = 20), a tie at h = 1 (same estimator), multi-step better beyond.
    auc = accuracy_runs("Acrobot-v1", lambda h: 0.0 if h == 1 else -0.4 if h <= 5 else 0.6)
    v = verdicts("01_accuracy", {"auc_runs": auc})
    assert v[("accuracy.acrobot_short.all", "Acrobot-v1")] == "holds"
    assert v[("accuracy.long_horizon.all", "Acrobot-v1")] == "holds"
    # ...which the old rule, h = 1 alone, could not see.
    old = claims.previous_verdicts("01_accuracy", {"auc_runs": auc}).set_index(["claim_id", "rule"])["verdict"]
    assert old[("accuracy.acrobot_short.all", "1-2: one-step significantly better at h = 1")] == "does not hold"
    assert claims.short_horizons(20) == [2, 3, 4, 5] and claims.short_horizons(5) == []
    # The short-range claim is Acrobot's alone.
    assert ("accuracy.acrobot_short.all", "CartPole-v1") not in verdicts(
        "01_accuracy", {"auc_runs": accuracy_runs("CartPole-v1", lambda h: -0.4)}
    )


def planning_runs(env_id: str, means: dict[tuple[str, int], float], spread: float = 1.0) -> pd.DataFrame:
    rng = np.random.default_rng(1)
    return pd.DataFrame(
        [
            dict(env_id=env_id, critic=c, horizon=h, run=run, auc=m + spread * rng.normal())
            for run in range(RUNS)
            for (c, h), m in means.items()
        ]
    )


PLANNING = {
    ("model_free", 0): 10,
    ("one_step", 1): 11,
    ("one_step", 3): 6,
    ("one_step", 10): 4,
    ("multi_step", 1): 11,
    ("multi_step", 3): 30,
    ("multi_step", 10): 20,
}


def test_planning_claims_on_known_data():
    v = verdicts("02_planning", {"auc_runs": planning_runs("CartPole-v1", PLANNING)})
    assert v[("planning.multi_beats_model_free", "CartPole-v1")] == "holds"
    assert v[("planning.multi_beats_one_step", "CartPole-v1")] == "holds"
    assert v[("planning.one_step_below_model_free", "CartPole-v1")] == "holds"
    assert v[("planning.inverted_u", "CartPole-v1")] == "holds"
    flat = {k: 10.0 for k in PLANNING}
    v = verdicts("02_planning", {"auc_runs": planning_runs("CartPole-v1", flat, spread=3.0)})
    assert set(v.values()) == {"undecided"}
    rising = {**PLANNING, ("multi_step", 10): 40, ("one_step", 3): 30, ("one_step", 10): 30}
    v = verdicts("02_planning", {"auc_runs": planning_runs("CartPole-v1", rising)})
    assert v[("planning.inverted_u", "CartPole-v1")] == "contradicted"
    assert v[("planning.one_step_below_model_free", "CartPole-v1")] == "contradicted"


def test_planning_scope_and_selection():
    auc = planning_runs("Acrobot-v1", PLANNING, spread=0.0)
    t = claims.evaluate("02_planning", {"auc_runs": auc}).set_index("claim_id")
    assert t.loc["planning.multi_beats_one_step", "estimate"] == pytest.approx(20 - 4)  # Acrobot: n = 10 only
    assert t.loc["planning.multi_beats_model_free", "estimate"] == pytest.approx(20)  # best n = 3
    assert t.loc["planning.multi_beats_model_free", "level"] == pytest.approx(1 - 0.05 / 3)  # Bonferroni


def breakout_episodes(one, multi, copy, episodes: int = 6, noise: float = 0.05) -> pd.DataFrame:
    """Per-episode errors where a model's pixel error is f(h); its paddle error and ball-found rate
    follow the pixel error (a worse frame places the objects worse)."""
    rng = np.random.default_rng(2)
    rows = []
    for e in range(episodes):
        for h in range(1, 11):
            for m, f in (("one_step", one), ("multi_step", multi), ("copy_last", copy)):
                mse = f(h) * np.exp(noise * rng.normal())
                rows.append(
                    dict(
                        episode=e,
                        model=m,
                        horizon=h,
                        mse=mse,
                        paddle_error=1e4 * mse,
                        ball_found_rate=float(np.exp(-1e3 * mse)),
                        ball_error=1e4 * mse,
                    )
                )
    return pd.DataFrame(rows)


def test_breakout_claims_on_known_data():
    paper_like = breakout_episodes(one=lambda h: 1e-4 * h**2, multi=lambda h: 2e-4 + 1e-5 * h, copy=lambda h: 1e-3 * h)
    v = verdicts("03_breakout", {"episode_errors": paper_like})
    assert set(v.values()) == {"holds"}, v
    swapped = paper_like.replace({"one_step": "multi_step", "multi_step": "one_step"})
    v = verdicts("03_breakout", {"episode_errors": swapped})
    assert v[("breakout.multi_step_lower", claims.BREAKOUT_ENV)] == "contradicted"
    assert v[("breakout.paddle_multi_closer", claims.BREAKOUT_ENV)] == "contradicted"
    assert v[("breakout.ball_multi_found_more", claims.BREAKOUT_ENV)] == "contradicted"
    two = paper_like[paper_like["episode"] < 2]  # two held-out episodes are not an interval estimate
    assert set(verdicts("03_breakout", {"episode_errors": two}).values()) == {"not testable"}


def test_breakout_statistic_is_per_seed_then_averaged_over_seeds_per_episode():
    # Seed 1's one-step model is 4x worse at long horizons than seed 0's: the per-episode statistic is
    # the mean over seeds of each seed's log ratio (log 2 and log 8: mean log 4), and the unit stays the
    # held-out episode (6 of them, not 12 seed-episode pairs).
    seeds = [
        breakout_episodes(
            one=lambda h, k=k: 1e-4 * (k if h > 5 else 1), multi=lambda h: 0.5e-4, copy=lambda h: 1e-3, noise=0.0
        ).assign(seed=s)
        for s, k in ((0, 1), (1, 4))
    ]
    t = claims.evaluate("03_breakout", {"episode_errors": pd.concat(seeds)}).set_index("claim_id")
    row = t.loc["breakout.multi_step_lower"]
    assert row["estimate"] == pytest.approx(np.log(4)) and row["runs"] == 6
    assert "2 seed" in row["detail"]


def test_exact_rule_and_missing_tables():
    gap = pd.DataFrame(
        {
            "stochasticity": [0.0, 0.0],
            "approximation": ["mean", "exact"],
            "max_abs_diff": [0, 1e-3],
            "prob_sum_error": [0, 0],
            "tv_gap": [0, 0],
        }
    )
    t = claims.evaluate("00_theory", {"composition_summary": gap}, available_only=True).set_index("claim_id")
    assert t.loc["theory.deterministic_decomposition", "verdict"] == "contradicted"  # 1e-3 > 1e-12
    assert t.loc["theory.sequence_probabilities", "verdict"] == "holds"
    full = claims.evaluate("00_theory", {"composition_summary": gap})
    assert set(full.loc[full.claim_id == "theory.gamma_n_fixed_point", "verdict"]) == {"missing"}
    assert set(claims.evaluate("01_accuracy", {})["verdict"]) == {"missing"}
    with pytest.raises(ValueError, match="'notebook'"):
        claims.evaluate("05_extra", {})


def test_every_claim_has_its_record():
    ids = [c.claim_id for c in claims.CLAIMS]
    assert len(ids) == len(set(ids))
    for c in claims.CLAIMS:
        assert c.paper and c.statistic and c.reads and c.direction in (">", "<") and c.rule in ("bootstrap", "exact")
    assert claims.format_claims(claims.evaluate("03_breakout", {})).startswith("MISSING")


def test_bootstrap_interval_is_seeded_and_covers_the_mean():
    rng = np.random.default_rng(3)
    x = rng.normal(2.0, 1.0, 50)
    a, b = bootstrap_ci(x, seed=1), bootstrap_ci(x, seed=1)
    assert a == b and a[1] < x.mean() < a[2] and a[1] < 2.0 < a[2]
    assert bootstrap_ci([3.0, 3.0, 3.0]) == (3.0, 3.0, 3.0)
    assert np.isnan(bootstrap_ci([1.0])[1])
    assert iqm(np.arange(8.0)) == pytest.approx(3.5)  # the middle four of 0..7
    est, low, high = stratified_iqm_ci([x, x + 10])
    assert low < est < high
    prof = performance_profile(np.array([1.0, 2.0, 3.0, 4.0]), np.array([0.0, 2.5, 5.0]))
    assert prof["fraction"].tolist() == [1.0, 0.5, 0.0]


def test_report_lists_missing_notebooks(tmp_path):
    base = tmp_path / "quick"
    auc = planning_runs("CartPole-v1", PLANNING)
    (base / "02_planning" / "CartPole-v1").mkdir(parents=True)
    auc.to_csv(base / "02_planning" / "CartPole-v1" / "auc_runs.csv", index=False)
    table, path = report.write_report(base, "quick")
    text = path.read_text()
    assert set(table.loc[table.notebook != "02_planning", "verdict"]) == {"missing"}
    assert set(table.loc[table.notebook == "02_planning", "verdict"]) == {"holds"}
    assert "missing: the notebook has not written this figure" in text and "planning.inverted_u" in text
    assert (base / "claims.csv").exists()


COMMITTED = repo_root() / "outputs" / "quick"


@pytest.mark.skipif(not (COMMITTED / "claims.csv").exists(), reason="no committed quick-preset report")
def test_committed_report_matches_its_summaries():
    """A stale report cannot land: the committed claims are recomputed from the committed summaries."""
    committed = pd.read_csv(COMMITTED / "claims.csv", keep_default_na=False, na_values=[""])
    again = report.claims_table(report.load_summaries(COMMITTED))
    keys = ["claim_id", "env_id"]
    committed["env_id"] = committed["env_id"].fillna("")
    a, b = committed.set_index(keys).sort_index(), again.set_index(keys).sort_index()
    assert a.index.equals(b.index)
    assert (a["verdict"] == b["verdict"]).all()
    for col in ("estimate", "low", "high"):
        np.testing.assert_allclose(a[col].astype(float), b[col].astype(float), rtol=1e-9, equal_nan=True)
    text = (COMMITTED / "REPORT.md").read_text()
    for r in b.reset_index().itertuples():
        assert f"| {r.claim_id} | {r.env_id} |" in text and r.verdict in text
    readme = (repo_root() / "README.md").read_text()
    assert report.with_readme_table(readme, again) == readme, "README's verdict table is stale"
