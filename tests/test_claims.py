"""The claims module: each statistic on synthetic data whose answer is known, the rule, the report."""

import numpy as np
import pandas as pd
import pytest

from paperlib.config import repo_root
from paperlib.evidence import claims, previous_rules, progress, report
from paperlib.evidence.stats import bootstrap_ci, iqm, performance_profile, stratified_iqm_ci
from paperlib.evidence.verdicts import decide
from paperlib.runners import provenance
from paperlib.runners.cli import readme_notes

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
    auc = accuracy_runs("CartPole-v1", lambda h: 1.0 if h > 10 else -3.0, noise=0.01)
    row = claims.evaluate("01_accuracy", {"auc_runs": auc}).query("claim_id == 'accuracy.long_horizon.all'").iloc[0]
    assert row.estimate == pytest.approx(1.0, abs=0.01) and row.low > 0.98 and row.runs == RUNS
    assert "11..20" in row.detail


def test_acrobot_short_range_can_hold_when_one_step_is_better_there():
    # One-step better at 2 <= h <= 5 (H = 20), a tie at h = 1 (same estimator), multi-step better beyond.
    auc = accuracy_runs("Acrobot-v1", lambda h: 0.0 if h == 1 else -0.4 if h <= 5 else 0.6)
    v = verdicts("01_accuracy", {"auc_runs": auc})
    assert v[("accuracy.acrobot_short.all", "Acrobot-v1")] == "holds"
    assert v[("accuracy.long_horizon.all", "Acrobot-v1")] == "holds"
    # ...which the old rule, h = 1 alone, could not see.
    old = previous_rules.previous_verdicts("01_accuracy", {"auc_runs": auc}).set_index(["claim_id", "rule"])["verdict"]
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
    ("model_free_nstep", 1): 10,
    ("model_free_nstep", 3): 12,
    ("model_free_nstep", 10): 9,
    ("one_step", 1): 11,
    ("one_step", 3): 6,
    ("one_step", 10): 4,
    ("multi_step", 1): 11,
    ("multi_step", 3): 30,
    ("multi_step", 10): 20,
}


def test_planning_claims_on_known_data():
    v = verdicts("02_planning", {"auc_runs": planning_runs("CartPole-v1", PLANNING)})
    for claim in (
        "multi_beats_td0",
        "multi_beats_nstep",
        "multi_beats_best_model_free",
        "multi_beats_one_step",
        "multi_beats_one_step.reading_b",
        "one_step_below_td0",
        "one_step_below_nstep",
        "inverted_u",
        "inverted_u_beyond_nstep",
    ):
        assert v[(f"planning.{claim}", "CartPole-v1")] == "holds", claim
    assert v[("planning.one_step_best_beats_td0", "CartPole-v1")] == "undecided"  # 11 vs 10 at n = 1, spread 1
    flat = {k: 10.0 for k in PLANNING}
    v = verdicts("02_planning", {"auc_runs": planning_runs("CartPole-v1", flat, spread=3.0)})
    assert set(v.values()) == {"undecided"}
    rising = {**PLANNING, ("multi_step", 10): 40, ("one_step", 3): 30, ("one_step", 10): 30}
    v = verdicts("02_planning", {"auc_runs": planning_runs("CartPole-v1", rising)})
    assert v[("planning.inverted_u", "CartPole-v1")] == "contradicted"
    assert v[("planning.one_step_below_td0", "CartPole-v1")] == "contradicted"
    assert v[("planning.one_step_best_beats_best_model_free", "CartPole-v1")] == "holds"


def test_planning_scope_and_selection():
    auc = planning_runs("Acrobot-v1", PLANNING, spread=0.01)
    t = claims.evaluate("02_planning", {"auc_runs": auc}).set_index("claim_id")
    est = lambda claim: t.loc[f"planning.{claim}", "estimate"]  # noqa: E731
    assert est("multi_beats_one_step") == pytest.approx(20 - 4, abs=0.02)  # Acrobot: n = 10 only
    assert "planning.multi_beats_one_step.reading_b" not in t.index  # reading B exempts Acrobot
    assert est("multi_beats_td0") == pytest.approx(20, abs=0.02)  # best n = 3
    assert t.loc["planning.multi_beats_td0", "level"] == pytest.approx(1 - 0.05 / 3)  # Bonferroni over n
    assert est("multi_beats_best_model_free") == pytest.approx(30 - 12, abs=0.02)  # vs the n-step return at n = 3
    assert est("one_step_below_td0") == pytest.approx((6 + 4) / 2 - 10, abs=0.02)  # n >= 2 only
    assert est("inverted_u") == pytest.approx(30 - 20, abs=0.02)  # the smaller of the two mean differences
    # A paired difference that is the same in every run (a run effect shared by every learner, no noise)
    # has no spread to estimate: not testable, never a zero-width interval that holds.
    paired = planning_runs("Acrobot-v1", PLANNING, spread=0.0)
    paired["auc"] += paired["run"]
    t = claims.evaluate("02_planning", {"auc_runs": paired}).set_index("claim_id")
    assert t.loc["planning.multi_beats_nstep", "verdict"] == "not testable"


def test_inverted_u_is_a_difference_of_means_not_a_mean_of_minima():
    # Two interior-vs-end differences with opposite signs run by run, each zero on average: a mean of
    # per-run minima would be negative; the smaller of the two mean differences is about zero.
    rng = np.random.default_rng(4)
    noise = rng.normal(0.0, 5.0, RUNS)
    rows = [
        dict(env_id="CartPole-v1", critic="multi_step", horizon=h, run=r, auc=auc)
        for r in range(RUNS)
        for h, auc in ((1, 10 + noise[r]), (3, 10.0), (10, 10 - noise[r]))
    ]
    row = (
        claims.evaluate("02_planning", {"auc_runs": pd.DataFrame(rows)})
        .set_index("claim_id")
        .loc["planning.inverted_u"]
    )
    assert abs(row["estimate"]) < 1.5 and row["verdict"] == "undecided"
    per_run_min = np.minimum(-noise, noise).mean()
    assert per_run_min < -2.5


def test_a_hump_the_n_step_return_shares_is_not_the_models():
    """An inverted U of the multi-step critic that the n-step return has as well holds as the paper's claim
    and not as the model's own; one the n-step return lacks holds as both."""
    shared = {**PLANNING, ("model_free_nstep", 3): 30, ("model_free_nstep", 10): 20, ("model_free_nstep", 1): 11}
    v = verdicts("02_planning", {"auc_runs": planning_runs("CartPole-v1", shared)})
    assert v[("planning.inverted_u", "CartPole-v1")] == "holds"
    assert v[("planning.inverted_u_beyond_nstep", "CartPole-v1")] == "undecided"
    t = claims.evaluate("02_planning", {"auc_runs": planning_runs("CartPole-v1", PLANNING, spread=0.01)})
    row = t.set_index("claim_id").loc["planning.inverted_u_beyond_nstep"]
    assert row["estimate"] == pytest.approx((30 - (11 + 20) / 2) - (12 - (10 + 9) / 2), abs=0.02)


def control_runs(env_id: str, means: dict[str, float], spread: float = 0.5) -> pd.DataFrame:
    rng = np.random.default_rng(5)
    return pd.DataFrame(
        [
            dict(env_id=env_id, real=v, run=run, auc=m + spread * rng.normal())
            for run in range(RUNS)
            for v, m in means.items()
        ]
    )


def test_a_failed_n1_control_confounds_what_a_model_based_critic_loses_to_model_free_learning():
    """Model-based critics far below TD(0): contradicted against model-free learning where the n = 1 control
    passes, confounded (the costliest learned part named) where it fails; model against model unchanged."""
    losing = {**PLANNING, ("multi_step", 1): 1, ("multi_step", 3): 2, ("multi_step", 10): 1, ("one_step", 3): 2}
    auc = planning_runs("CartPole-v1", losing)
    variants = ("none", "s", "r", "done", "s+r", "s+done", "r+done", "s+r+done")
    fails = control_runs("CartPole-v1", {v: 100.0 if "r" in v.split("+") else 70.0 for v in variants})
    passes = control_runs("CartPole-v1", {v: 100.0 - 5 * (v == "none") for v in variants})
    plain = verdicts("02_planning", {"auc_runs": auc})
    ok = claims.evaluate("02_planning", {"auc_runs": auc, "control_runs": passes}).set_index("claim_id")
    bad = claims.evaluate("02_planning", {"auc_runs": auc, "control_runs": fails}).set_index("claim_id")
    for claim in ("planning.multi_beats_td0", "planning.multi_beats_nstep", "planning.multi_beats_best_model_free"):
        assert plain[(claim, "CartPole-v1")] == ok.loc[claim, "verdict"] == "contradicted", claim
        assert bad.loc[claim, "verdict"] == "confounded" and "reward model" in bad.loc[claim, "detail"], claim
        assert "n = 1 control passes" in ok.loc[claim, "detail"]
    assert plain[("planning.one_step_below_td0", "CartPole-v1")] == "holds"  # one-step loses: the "<" claim holds
    assert bad.loc["planning.one_step_below_td0", "verdict"] == "confounded"
    assert (
        bad.loc["planning.multi_beats_one_step", "verdict"] == plain[("planning.multi_beats_one_step", "CartPole-v1")]
    )
    result = claims.control_results(fails)["CartPole-v1"]
    assert not result.passed and result.costliest == "r" and result.fraction == pytest.approx(-0.3, abs=0.02)


def null_planning(env_id: str, runs: int, horizons: list[int], rng, peak: float = 0.0) -> pd.DataFrame:
    """Every learner the same expected AUC (a run effect shared by all, plus unit normal noise); with
    ``peak``, the multi-step critic at the middle horizon higher by that many noise SDs."""
    learners = [("model_free", 0)] + [(c, n) for c in ("model_free_nstep", "one_step", "multi_step") for n in horizons]
    effect = rng.normal(0.0, 1.0, runs)
    mid = horizons[len(horizons) // 2]
    return pd.concat(
        pd.DataFrame(
            {
                "env_id": env_id,
                "critic": c,
                "horizon": n,
                "run": np.arange(runs),
                "auc": effect + rng.normal(0.0, 1.0, runs) + (peak if (c, n) == ("multi_step", mid) else 0.0),
            }
        )
        for c, n in learners
    )


QUICK_HORIZONS, PAPER_HORIZONS = [1, 3, 10], [1, 2, 3, 5, 7, 10]
DATASETS = 200


@pytest.mark.parametrize(
    "runs,horizons,domains",
    [(10, QUICK_HORIZONS, ("CartPole-v1", "Acrobot-v1")), (50, PAPER_HORIZONS, ("CartPole-v1", "Acrobot-v1"))],
    ids=["quick", "paper"],
)
def test_planning_rules_rarely_decide_when_there_is_no_effect(runs, horizons, domains):
    """With no effect anywhere, each planning claim gives a verdict (holds or contradicted) in at most
    about 5% of simulated data sets (the 95% rule: 2.5% on each side for a plain difference; less where a
    best learner is chosen), at the runs and horizons of the two presets whose verdicts are reported.
    2,000 resamples per interval instead of the claims' 9,999, for time."""
    rng = np.random.default_rng(runs + len(horizons))
    decided: dict[tuple[str, str], int] = {}
    for _ in range(DATASETS):
        auc = pd.concat([null_planning(env_id, runs, horizons, rng) for env_id in domains])
        for r in claims.evaluate("02_planning", {"auc_runs": auc}, resamples=2000).itertuples():
            assert r.verdict != "not testable"
            decided[(r.claim_id, r.env_id)] = decided.get((r.claim_id, r.env_id), 0) + (
                r.verdict in ("holds", "contradicted")
            )
    rates = {k: v / DATASETS for k, v in decided.items()}
    assert len(rates) == 11 * len(domains) - ("Acrobot-v1" in domains)  # reading B has no Acrobot row
    per_claim = pd.Series(rates).groupby(level=0).mean()  # over the domains simulated
    # About 5%: every claim at most 7.5% over its domains (5% plus about two Monte Carlo standard errors
    # at 200-400 data sets), no row above 10%, and 5% at most on average.
    assert per_claim.max() <= 0.075 and max(rates.values()) <= 0.10, rates
    assert per_claim.mean() <= 0.05, per_claim


@pytest.mark.parametrize("runs,horizons,peak", [(10, QUICK_HORIZONS, 2.0), (50, PAPER_HORIZONS, 1.0)])
def test_a_true_inverted_u_is_found(runs, horizons, peak):
    """The multi-step critic at the middle horizon ``peak`` noise SDs above every other horizon: the
    inverted U holds in most data sets (10 runs: 2 SD; 50 runs, four interior horizons to choose from: 1 SD)."""
    rng = np.random.default_rng(3)
    found = 0
    for _ in range(DATASETS // 2):
        auc = null_planning("CartPole-v1", runs, horizons, rng, peak=peak)
        row = (
            claims.evaluate("02_planning", {"auc_runs": auc}, resamples=2000)
            .set_index("claim_id")
            .loc["planning.inverted_u"]
        )
        found += row["verdict"] == "holds"
    assert found / (DATASETS // 2) >= 0.75


def crossed_breakout(one, multi, copy, seeds: int = 3, episodes: int = 8, noise: float = 0.05) -> pd.DataFrame:
    """Per seed and held-out episode errors where a model's pixel error is f(h), times a seed effect
    and an episode effect; its paddle error and ball-found rate follow the pixel error."""
    rng = np.random.default_rng(2)
    seed_effect, episode_effect = np.exp(0.1 * rng.normal(size=seeds)), np.exp(0.1 * rng.normal(size=episodes))
    rows = []
    for s in range(seeds):
        for e in range(episodes):
            for h in range(1, 11):
                for m, f in (("one_step", one), ("multi_step", multi), ("copy_last", copy)):
                    k = 1.0 if m == "copy_last" else seed_effect[s]
                    mse = f(h) * k * episode_effect[e] * np.exp(noise * rng.normal())
                    rows.append(
                        dict(
                            seed=s,
                            episode=e,
                            model=m,
                            horizon=h,
                            mse=mse,
                            paddle_error=1e4 * mse,
                            ball_found_rate=float(np.exp(-1e3 * mse)),
                            ball_shown_rate=1.0,
                            ball_error=1e4 * mse,
                        )
                    )
    return pd.DataFrame(rows)


PAPER_LIKE = dict(one=lambda h: 1e-4 * h**2, multi=lambda h: 2e-4 + 1e-5 * h, copy=lambda h: 1e-3 * h)


def test_breakout_claims_on_known_data():
    paper_like = crossed_breakout(**PAPER_LIKE)
    v = verdicts("03_breakout", {"episode_errors": paper_like})
    assert set(v.values()) == {"holds"}, v
    swapped = paper_like.replace({"one_step": "multi_step", "multi_step": "one_step"})
    v = verdicts("03_breakout", {"episode_errors": swapped})
    for claim in ("multi_step_lower", "paddle_multi_closer", "ball_multi_found_more", "multi_step_grows_slowly"):
        assert v[(f"breakout.{claim}", claims.BREAKOUT_ENV)] == "contradicted", claim
    two = paper_like[paper_like["episode"] < 2]  # two held-out episodes are not an interval estimate
    assert set(verdicts("03_breakout", {"episode_errors": two}).values()) == {"not testable"}
    t = claims.evaluate("03_breakout", {"episode_errors": paper_like}).set_index("claim_id")
    assert (t["runs"] == 24).all() and t["method"].str.startswith("two-factor").all()  # 3 seeds x 8 episodes


def test_a_comparison_with_an_untrained_model_is_not_testable():
    # The multi-step model's h = 1 error is 0.6x copying the last frame's: not trained (needs <= 0.5).
    untrained = crossed_breakout(one=lambda h: 1e-4 * h**2, multi=lambda h: 6e-4 + 1e-5 * h, copy=lambda h: 1e-3 * h)
    t = claims.evaluate("03_breakout", {"episode_errors": untrained}).set_index("claim_id")
    for claim in ("multi_step_lower", "multi_step_grows_slowly", "paddle_multi_closer", "ball_multi_found_more"):
        assert t.loc[f"breakout.{claim}", "verdict"] == "not testable"
        assert "multi_step seed 0 h=1 0.6" in t.loc[f"breakout.{claim}", "detail"]
    assert t.loc["breakout.one_step_good_early", "verdict"] == "holds"  # a claim on the one-step model alone


def test_slow_growth_does_not_reward_a_worse_start():
    # Both models' errors grow by the same amount from h = 1 to h = 10; the multi-step model starts twice
    # as high. A ratio err(10)/err(1) would credit it; the absolute growth does not.
    worse_start = crossed_breakout(
        one=lambda h: 1e-4 + 2e-5 * h, multi=lambda h: 2e-4 + 2e-5 * h, copy=lambda h: 1e-3 * h, noise=0.02
    )
    t = claims.evaluate("03_breakout", {"episode_errors": worse_start}).set_index("claim_id")
    assert t.loc["breakout.multi_step_grows_slowly", "verdict"] == "undecided"
    assert abs(t.loc["breakout.multi_step_grows_slowly", "estimate"]) < 0.01
    old = previous_rules.previous_verdicts("03_breakout", {"episode_errors": worse_start}).set_index("claim_id")
    assert old.loc["breakout.multi_step_grows_slowly", "verdict"] == "holds"  # what the ratio said


def test_breakout_statistic_is_per_seed_and_episode():
    # Seed 1's one-step model is 4x worse at long horizons than seed 0's: the estimate is the mean over
    # (seed, episode) units of each unit's log ratio (log 2 and log 8: mean log 4 with the seed effects
    # cancelling in the ratio), and there are 16 units (2 seeds x 8 episodes).
    seeds = [
        crossed_breakout(
            one=lambda h, k=k: 1e-4 * (k if h > 5 else 1),
            multi=lambda h: 0.5e-4,
            copy=lambda h: 1e-3,
            seeds=1,
            noise=0.0,
        ).assign(seed=s)
        for s, k in ((0, 1), (1, 4))
    ]
    t = claims.evaluate("03_breakout", {"episode_errors": pd.concat(seeds)}).set_index("claim_id")
    row = t.loc["breakout.multi_step_lower"]
    assert row["estimate"] == pytest.approx(np.log(4)) and row["runs"] == 16
    assert "2 seeds x 8 episodes" in row["detail"]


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
    table = claims.evaluate("02_planning", {"auc_runs": planning_runs("CartPole-v1", PLANNING)})
    assert table["method"].isin(["studentized bootstrap", "intersection-union of studentized bootstrap bounds"]).all()
    assert report.format_claims(claims.evaluate("03_breakout", {})).startswith("MISSING")


def test_all_equal_or_too_few_units_are_not_testable():
    same = accuracy_runs("CartPole-v1", lambda h: 0.5, noise=0.0)  # every run the same log ratio
    v = verdicts("01_accuracy", {"auc_runs": same})
    assert v[("accuracy.long_horizon.all", "CartPole-v1")] == "not testable"
    few = accuracy_runs("CartPole-v1", lambda h: 0.5)
    v = verdicts("01_accuracy", {"auc_runs": few[few["run"] < 2]})
    assert v[("accuracy.long_horizon.all", "CartPole-v1")] == "not testable"


def test_duplicate_runs_are_refused_not_averaged():
    auc = planning_runs("CartPole-v1", PLANNING)
    with pytest.raises(ValueError, match="appears twice"):
        claims.evaluate("02_planning", {"auc_runs": pd.concat([auc, auc.head(1)])})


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
    assert set(table.loc[table.notebook == "02_planning", "verdict"]) == {"holds", "undecided"}
    assert "missing: the notebook has not written this figure" in text and "planning.inverted_u" in text
    assert (base / "claims.csv").exists()


OUTPUTS = repo_root() / "outputs"


@pytest.mark.parametrize("preset", ["quick", "paper"])
def test_committed_report_matches_its_summaries(preset):
    """A stale report cannot land: the committed claims are recomputed from the committed summaries,
    and the report's account of what is missing from what the preset's folder holds."""
    committed_dir = OUTPUTS / preset
    if not (committed_dir / "claims.csv").exists():
        pytest.skip(f"no committed {preset}-preset report")
    committed = pd.read_csv(committed_dir / "claims.csv", keep_default_na=False, na_values=[""])
    again = report.claims_table(report.load_summaries(committed_dir))
    keys = ["claim_id", "env_id"]
    committed["env_id"] = committed["env_id"].fillna("")
    a, b = committed.set_index(keys).sort_index(), again.set_index(keys).sort_index()
    assert a.index.equals(b.index)
    assert (a["verdict"] == b["verdict"]).all()
    for col in ("estimate", "low", "high"):
        np.testing.assert_allclose(a[col].astype(float), b[col].astype(float), rtol=1e-9, equal_nan=True)
    text = (committed_dir / "REPORT.md").read_text()
    for r in b.reset_index().itertuples():
        assert f"| {r.claim_id} | {r.env_id} |" in text and r.verdict in text
    assert all(section in text for section in report.results_sections(again)), "REPORT.md's results are stale"
    done = progress.completeness(committed_dir)
    assert progress.section_markdown(done) in text, "the report's account of what is missing is stale"
    robust = report.robustness_table(report.load_summaries(committed_dir))
    if len(robust):  # the planning claims with a step size per learner, as committed
        committed_robust = pd.read_csv(committed_dir / "claims_per_learner_lr.csv")
        assert committed_robust["verdict"].tolist() == robust["verdict"].tolist()
        np.testing.assert_allclose(committed_robust["estimate"], robust["estimate"], rtol=1e-9, equal_nan=True)
    origin = provenance.preset_provenance(committed_dir)
    section = text.split(provenance.BEGIN, 1)[1].split(provenance.END, 1)[0]
    for r in origin.itertuples(index=False):  # what computed each result, as today's engine sees it
        row = list(map(str, r))
        if row[-1] == "unknown":  # a clone without the commit's history cannot name the files changed since
            row = row[:-1]
        assert "| " + " | ".join(row) in section, f"REPORT.md's provenance is stale ({r}): paperlib headlines"
    if preset == "quick":  # the README's lines of both presets, once
        readme = (repo_root() / "README.md").read_text()
        tables = {p: provenance.preset_provenance(OUTPUTS / p) for p in ("quick", "paper")}
        again = progress.with_readme_lines(readme, OUTPUTS, readme_notes(tables))
        assert again == readme, "README's lines are stale: paperlib headlines"


def test_the_headlines_command_rewrites_only_the_readmes_headlines(tmp_path, capsys):
    from paperlib.runners.cli import main

    committed = (repo_root() / "README.md").read_text()
    stale = committed.replace(report.HEADLINES_BEGIN + "\n", report.HEADLINES_BEGIN + "\n- an old line\n")
    stale = stale.replace(progress.PAPER_BEGIN + "\n", progress.PAPER_BEGIN + "\n- an old line\n")
    (tmp_path / "README.md").write_text(stale)
    assert main(["headlines", "--readme", str(tmp_path / "README.md"), "--no-reports"]) == 0
    assert (tmp_path / "README.md").read_text() == committed  # the committed README is current (see above)


def test_the_paper_scale_lines_give_a_headline_only_for_a_complete_notebook(tmp_path):
    base = tmp_path / "paper"
    for env_id in ("CartPole-v1", "Acrobot-v1"):
        (base / "02_planning" / env_id).mkdir(parents=True)
        planning_runs(env_id, PLANNING).to_csv(base / "02_planning" / env_id / "auc_runs.csv", index=False)
    (base / "sweep").mkdir()
    pd.DataFrame(
        {
            "notebook": ["02_planning"] * 3 + ["01_accuracy"],
            "job": ["CartPole-v1", "Acrobot-v1", "LunarLander-v3", "Acrobot-v1"],
            "status": ["done", "done", "to do", "to do"],
            "seconds": [3600.0, 1800.0, None, None],
        }
    ).to_csv(base / "sweep" / "tasks.csv", index=False)
    done = progress.completeness(base)
    table = report.claims_table(report.load_summaries(base))
    text = progress.paper_scale_markdown(table, done)
    lines = {line.split("**")[1]: line for line in text.splitlines() if line[:4] == "- **"}
    accuracy = "- **01_accuracy** (paper preset): not complete: 0 of 1 tasks done, 0.0 core-hours so far."
    assert lines["01_accuracy"] == accuracy
    assert lines["02_planning"].startswith(
        "- **02_planning** (paper preset): not complete: 2 of 3 tasks done, 1.5 core-hours so far"
    )
    assert lines["02_planning"].endswith("results for Cart Pole, Acrobot in outputs/paper/REPORT.md.")
    assert progress.missing_domains(done) == {"02_planning": ["LunarLander-v3"]}
    assert "**02_planning** has no results yet for Lunar Lander" in progress.section_markdown(done)
    (base / "02_planning" / "LunarLander-v3").mkdir()
    planning_runs("LunarLander-v3", PLANNING).to_csv(
        base / "02_planning" / "LunarLander-v3" / "auc_runs.csv", index=False
    )
    done = progress.completeness(base)
    table = report.claims_table(report.load_summaries(base))
    text = progress.paper_scale_markdown(table, done)
    runs = int(table.loc[table["notebook"] == "02_planning", "runs"].max())
    assert f"- **02_planning** (paper preset, {runs} runs per learner)\n\n" in text
    assert report.results_markdown(table, "02_planning", primary_only=True) in text and "**In short.**" in text
    text = progress.write_report(base, "paper")[1].read_text()
    assert text.index(progress.SECTION) < text.index("## Claims")
    assert "| 02_planning | LunarLander-v3 | written | 0 | 1 |" in text and "| 03_breakout |  | missing |" in text


def test_the_readmes_results_tables_say_what_the_paper_presets_claims_csv_says():
    readme = (repo_root() / "README.md").read_text()
    block = readme.split(progress.PAPER_BEGIN, 1)[1].split(progress.PAPER_END, 1)[0]
    table = pd.read_csv(OUTPUTS / "paper" / "claims.csv", keep_default_na=False, na_values=[""])
    rows = report.primary(table[table["notebook"].isin(["01_accuracy", "02_planning"])])
    assert len(rows) >= 20
    lines = block.splitlines()
    for r in rows.itertuples():
        row = next(line for line in lines if line.startswith(f"| {r.description} |"))
        assert f"**{r.verdict}** {report._number(r.estimate)}" in row, (r.claim_id, r.env_id)
        assert r.units in row


def _claim_row(claim_id, env_id, verdict, scope="all episodes", detail="", notebook="02_planning"):
    return {
        "notebook": notebook,
        "claim_id": claim_id,
        "env_id": env_id,
        "scope": scope,
        "description": claim_id.split(".")[1].replace("_", " "),
        "verdict": verdict,
        "detail": detail,
        "rule": "bootstrap",
        "paper": "a sentence",
        "estimate": 1.0,
        "low": 0.5,
        "high": float("inf"),
        "level": 0.95,
        "units": "u",
    }


def test_caveats_name_disagreeing_scopes_a_failed_control_and_an_unconfirmed_win():
    rows = [
        _claim_row("accuracy.long_horizon.all", "CartPole-v1", "contradicted", notebook="01_accuracy"),
        _claim_row("accuracy.long_horizon.second_half", "CartPole-v1", "holds", "second half", notebook="01_accuracy"),
        _claim_row("accuracy.long_horizon.all", "Acrobot-v1", "holds", notebook="01_accuracy"),
        _claim_row("accuracy.long_horizon.second_half", "Acrobot-v1", "holds", "second half", notebook="01_accuracy"),
        _claim_row("planning.multi_beats_td0", "Acrobot-v1", "holds"),
        _claim_row("planning.multi_beats_best_model_free", "Acrobot-v1", "undecided"),
        _claim_row(
            "planning.multi_beats_td0",
            "LunarLander-v3",
            "confounded",
            detail="n = 1 control fails: …; its costliest learned part: reward model",
        ),
    ]
    notes = report.caveats(pd.DataFrame(rows))
    assert len(notes) == 3
    assert notes[0].startswith("Cart Pole, long horizon: *contradicted* (all episodes), *holds* (second half)")
    assert "Lunar Lander: the n = 1 control fails (costliest learned part: reward model)" in notes[1]
    assert notes[2].startswith("Acrobot: multi beats td0 holds, but multi beats best model free is *undecided*")
    text = report.results_markdown(pd.DataFrame(rows), "02_planning")
    assert "**holds** 1 [0.5, ∞]" in text and text.count("*Caveat:*") == 2
    summary = report.summary_sentences(pd.DataFrame(rows))
    assert summary.startswith("**Reproduces:** long horizon (Acrobot); multi beats td0 (Acrobot).")
    assert "**Does not:** long horizon (Cart Pole); equal within the claim's margin: none." in summary
    assert "multi beats best model free (Acrobot)" in summary
    counted = report.summary_counts(pd.DataFrame(rows))  # the second half is not a primary scope
    assert counted.startswith("Of 5 verdicts") and "2 reproduce the paper, 1 do not, 0 are equal" in counted
    assert counted.endswith("and 2 cannot be told at this preset.")


def test_accuracy_and_breakout_claims_refuse_duplicates():
    auc = accuracy_runs("CartPole-v1", lambda h: 0.5)
    with pytest.raises(ValueError, match="appears twice"):
        claims.evaluate("01_accuracy", {"auc_runs": pd.concat([auc, auc[auc["horizon"] == 20].head(1)])})
    e = crossed_breakout(**PAPER_LIKE)
    with pytest.raises(ValueError, match="appears twice"):
        claims.evaluate("03_breakout", {"episode_errors": pd.concat([e, e.head(1)])})


def test_equivalence_is_found_without_an_effect_and_rarely_given_at_the_margin():
    """A mean difference of 50 units (SD 1) with margin 0.5: with no effect the interval lies within ±0.5
    in most data sets; at an effect of exactly the margin, equivalence is given in at most about 5%."""
    rng = np.random.default_rng(11)
    found = {0.0: 0, 0.5: 0}
    for effect in found:
        for i in range(DATASETS):
            res = claims.Sample(rng.normal(effect, 1.0, 50), margin=0.5).interval(i, resamples=2000)
            found[effect] += decide(res.low, res.high, ">", 0.0, 0.5) == "equivalent"
    print(f"equivalent found: no effect {found[0.0]}/{DATASETS}, effect at the margin {found[0.5]}/{DATASETS}")
    assert found[0.0] / DATASETS >= 0.8 and found[0.5] / DATASETS <= 0.06, found
