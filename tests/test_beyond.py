"""05_beyond: its parameters, its smoke run's tables, its claims and its section of the report."""

import numpy as np
import pandas as pd
import pytest

from paperlib.config import ParameterError
from paperlib.control import beyond
from paperlib.control.experiments import MODELS
from paperlib.control.planning import ALL_CRITICS
from paperlib.evidence import claims, report


def test_oracle_critics_are_refused_where_the_simulator_is_not_in_torch():
    with pytest.raises(ParameterError, match="parameter 'critics'.*CartPole-v1"):
        beyond.SPEC.resolve({"preset": "quick", "env_id": "LunarLander-v3", "critics": ["model_free", "oracle"]})
    with pytest.raises(ParameterError, match="parameter 'observations'.*full.*positions"):
        beyond.SPEC.resolve({"preset": "quick", "observations": ["velocities"]})
    with pytest.raises(ParameterError, match="parameter 'seed'"):
        beyond.SPEC.resolve({"preset": "quick", "seed": 9})
    # Lunar Lander's presets plan only with the critics it can run.
    for preset in ("quick", "paper"):
        p = beyond.SPEC.resolve({"preset": preset, "env_id": "LunarLander-v3"})
        assert "oracle" not in p.critics and "unrolled" in p.critics


def test_the_sweep_splits_a_job_into_settings_and_populations():
    p = beyond.SPEC.resolve({"preset": "paper", "env_id": "Acrobot-v1"})
    blocks = beyond.SPEC.blocks(p, 25)
    accuracy = [b for b in blocks if b.parameters["parts"] == ["accuracy"]]
    planning = [b for b in blocks if b.parameters["parts"] == ["planning"]]
    assert len(accuracy) == 2 * 2  # two settings, two blocks of runs
    # TD(0), n-step and one-step and one-step-true-r-and-done over all horizons, oracle too; three per-horizon critics
    assert len(planning) == 2 * (5 + 3 * 6)
    covered = {
        (b.parameters["critics"][0], n, r)
        for b in planning
        for n in b.parameters["horizons"]
        for r in range(b.parameters["first_run"], b.parameters["first_run"] + b.parameters["runs"])
    }
    assert len(covered) == 50 * (6 * 7 + 6)  # seven critics at six horizons; TD(0)'s one population


def test_the_smoke_run_writes_every_model_setting_and_critic(beyond_run):
    out = beyond_run
    errors = pd.read_csv(out / "accuracy.csv")
    assert set(errors["observe"]) == {"full", "positions"} and set(errors["model"]) == set(MODELS)
    assert errors["horizon"].max() == 4 and np.isfinite(errors["mse"]).all() and errors["mse"].ge(0).all()
    assert set(errors["run"]) == {0, 1}
    auc = pd.read_csv(out / "auc_runs.csv")
    assert set(auc["scope"]) == set(claims.SCOPES)
    # every (setting, model, horizon, run) once per scope
    assert not auc.duplicated(["observe", "scope", "model", "horizon", "run"]).any()
    returns = pd.read_csv(out / "returns.csv")
    assert len(returns) == 2 * 2 * 3  # settings x runs x episodes
    plan = pd.read_csv(out / "planning_auc_runs.csv")
    assert set(plan["critic"]) == set(ALL_CRITICS)
    assert set(plan.loc[plan["critic"] != "model_free", "horizon"]) == {1, 3}
    assert len(plan) == 2 * (1 + 7 * 2)
    table = pd.read_csv(out / "claims.csv")
    assert set(table["notebook"]) == {"05_beyond"}
    assert table["paper"].str.startswith(claims.BEYOND_NOTE).all()
    assert set(table["claim_id"]) == {c.claim_id for c in claims.BEYOND}
    assert set(table["verdict"]) == {"not testable"}  # two runs: fewer than MIN_UNITS
    for name in ("accuracy.png", "long_horizon.png", "auc.png"):
        assert (out / name).stat().st_size > 10_000, name


def _auc_runs(effect: float, runs: int, rng) -> pd.DataFrame:
    """Synthetic 05 accuracy summaries: log AUCs with unit noise, the unrolled model ``effect`` below one-step."""
    rows = []
    for r in range(runs):
        for observe in ("full", "positions"):
            base = rng.normal(size=4)
            for h in range(1, 11):
                for model, shift in (("one_step", 0.0), ("unrolled", -effect), ("multi_step", 0.0), ("linear", 0.0)):
                    rows.append(
                        dict(
                            env_id="CartPole-v1",
                            observe=observe,
                            scope=claims.SCOPES[0],
                            model=model,
                            horizon=h,
                            run=r,
                            auc=float(np.exp(base[h % 4] + shift + 0.3 * rng.normal())),
                        )
                    )
    return pd.DataFrame(rows)


def test_with_no_effect_the_accuracy_rule_rarely_gives_a_verdict():
    rng = np.random.default_rng(5)
    claim = next(c for c in claims.BEYOND if c.claim_id == "beyond.unrolled_beats_one_step")
    verdicts = [
        claim.evaluate({"auc_runs": _auc_runs(0.0, 10, rng)}, resamples=400)["verdict"].iloc[0] for _ in range(60)
    ]
    assert sum(v != "undecided" for v in verdicts) <= 8  # level 5%: about 3 of 60
    strong = claim.evaluate({"auc_runs": _auc_runs(1.0, 10, rng)}, resamples=400)
    assert strong["verdict"].iloc[0] == "holds" and strong["estimate"].iloc[0] == pytest.approx(1.0, abs=0.3)


def test_the_report_gives_the_beyond_claims_a_section_of_their_own(beyond_run, tmp_path):
    summaries = {
        "05_beyond": {
            "auc_runs": pd.read_csv(beyond_run / "auc_runs.csv"),
            "planning_auc_runs": pd.read_csv(beyond_run / "planning_auc_runs.csv"),
        }
    }
    table = report.claims_table(summaries)
    assert set(table.loc[table["notebook"] == "05_beyond", "claim_id"]) == {c.claim_id for c in claims.BEYOND}
    text = report.markdown("smoke", table, pd.DataFrame(), pd.DataFrame(), tmp_path)
    paper_part, beyond_part = text.split("## Beyond the paper (not its claims)")
    assert "beyond." not in paper_part.split("## Claims")[1]
    assert "beyond.oracle_beats_td0" in beyond_part
    assert report.results_markdown(table, "05_beyond") in beyond_part  # its results table, claim by claim
