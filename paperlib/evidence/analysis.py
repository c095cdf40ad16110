"""Summaries of experiment data: area under the curve per run, intervals over runs, learning curves."""

from __future__ import annotations

import numpy as np
import pandas as pd

from .claims import SCOPES, long_horizons
from .stats import CURVE_RESAMPLES, bootstrap_ci, interval_table, iqm, performance_profile, seed_of


def area_under_curve(errors: pd.DataFrame) -> pd.DataFrame:
    """The paper's "area under the curve": per run, the mean over episodes of each horizon's error."""
    return errors.groupby(_model_keys(errors) + ["run"], as_index=False)["mse"].mean().rename(columns={"mse": "auc"})


def _model_keys(errors: pd.DataFrame) -> list[str]:
    """What names one model's error curve: env_id, the observation setting where recorded (05), model, horizon."""
    return ["env_id", *(["observe"] if "observe" in errors else []), "model", "horizon"]


def second_half(errors: pd.DataFrame) -> pd.DataFrame:
    """The rows of the later half of the episodes (the models' accuracy once data has accumulated)."""
    first, last = errors["episode"].min(), errors["episode"].max()
    return errors[errors["episode"] > (first + last) / 2]


def accuracy_auc_runs(errors: pd.DataFrame) -> pd.DataFrame:
    """Per (env, model, horizon, run) the AUC over all episodes and over the second half (``scope``):
    the per-run summary the accuracy claims are computed from."""
    parts = [
        area_under_curve(errors).assign(scope=SCOPES[0]),
        area_under_curve(second_half(errors)).assign(scope=SCOPES[1]),
    ]
    return pd.concat(parts, ignore_index=True)


def auc_summary(errors: pd.DataFrame) -> pd.DataFrame:
    """AUC per (env, model, horizon): mean over runs with a 95% bootstrap interval."""
    return interval_table(area_under_curve(errors), _model_keys(errors), "auc", resamples=CURVE_RESAMPLES)


def long_horizon_auc(auc_runs: pd.DataFrame, scope: str = SCOPES[0]) -> pd.DataFrame:
    """Per (env, observation setting, model): each run's mean AUC over h > H/2, mean over runs with a 95%
    bootstrap interval (05's table of every model under both settings)."""
    a = auc_runs[auc_runs["scope"] == scope]
    H = int(a["horizon"].max())
    keys = [k for k in _model_keys(a) if k != "horizon"]
    per_run = a[a["horizon"].isin(long_horizons(H))].groupby(keys + ["run"], as_index=False)["auc"].mean()
    return interval_table(per_run, keys, "auc", resamples=CURVE_RESAMPLES)


def paired_difference(auc_runs: pd.DataFrame, scope: str = SCOPES[0]) -> pd.DataFrame:
    """Per (env, horizon): log(one-step AUC / multi-step AUC), paired by run, mean and 95% bootstrap
    interval. Positive means the multi-step model is more accurate."""
    a = (
        auc_runs[auc_runs["scope"] == scope]
        .pivot_table(index=["env_id", "horizon", "run"], columns="model", values="auc")
        .reset_index()
    )
    a["log_ratio"] = np.log(a["one_step"] / a["multi_step"])
    return interval_table(a, ["env_id", "horizon"], "log_ratio", resamples=CURVE_RESAMPLES)


def log_ratio_by_stage(errors: pd.DataFrame, blocks: int = 10) -> pd.DataFrame:
    """The long-horizon accuracy comparison through training: per block of episodes and run, the mean
    over h > H/2 of log(one-step error / multi-step error) of the block's mean errors, with a 95%
    bootstrap interval over runs. Shows which episodes the paper's all-episode AUC is made of."""
    H = int(errors["horizon"].max())
    e = errors[errors["horizon"].isin(long_horizons(H))].copy()
    first, last = e["episode"].min(), e["episode"].max()
    size = max(1, int(np.ceil((last - first + 1) / blocks)))
    e["block_start"] = first + (e["episode"] - first) // size * size
    m = e.groupby(["env_id", "block_start", "run", "horizon", "model"])["mse"].mean().unstack("model")
    m["log_ratio"] = np.log(m["one_step"] / m["multi_step"])
    per_run = m.groupby(["env_id", "block_start", "run"])["log_ratio"].mean().reset_index()
    return interval_table(per_run, ["env_id", "block_start"], "log_ratio", resamples=CURVE_RESAMPLES)


def curve(
    df: pd.DataFrame, value: str, keys: tuple[str, ...] = ("env_id",), statistic: str = "iqm", points: int = 25
) -> pd.DataFrame:
    """A learning curve: per block of episodes (each run's mean over the block, ``episode`` = the block's
    centre), the interquartile mean (or mean) over runs with a 95% bootstrap interval over runs, in the
    manner of rliable (Agarwal et al. 2021)."""
    r = df.copy()
    first, last = r["episode"].min(), r["episode"].max()
    size = max(1, int(np.ceil((last - first + 1) / points)))
    r["episode"] = first + (r["episode"] - first) // size * size + (size - 1) / 2
    per_run = r.groupby([*keys, "episode", "run"], as_index=False)[value].mean()
    return interval_table(per_run, [*keys, "episode"], value, statistic=statistic, resamples=CURVE_RESAMPLES)


def learning_curve(returns: pd.DataFrame, keys: tuple[str, ...] = ("env_id",)) -> pd.DataFrame:
    """The actor-critic's return: IQM over runs per block of episodes, with a 95% bootstrap interval."""
    return curve(returns, "return", keys)


def final_performance(returns: pd.DataFrame, last: int = 50) -> pd.DataFrame:
    """Each run's mean return over its last ``last`` episodes; their IQM and mean over runs, each
    with a 95% bootstrap interval."""
    cut = returns[returns["episode"] >= returns["episode"].max() - last + 1]
    per_run = cut.groupby(["env_id", "run"], as_index=False)["return"].mean()
    rows = []
    for env_id, g in per_run.groupby("env_id"):
        v = g["return"].to_numpy()
        (m, ml, mh), (q, ql, qh) = bootstrap_ci(v, seed=seed_of(env_id)), bootstrap_ci(v, iqm, seed=seed_of(env_id))
        rows.append(
            {
                "env_id": env_id,
                "episodes": last,
                "iqm": q,
                "iqm_low": ql,
                "iqm_high": qh,
                "mean": m,
                "mean_low": ml,
                "mean_high": mh,
                "runs": len(v),
            }
        )
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------------------------
# Planning (paper Fig. 4): return AUC by critic and horizon, and the paper's claims about it.
# --------------------------------------------------------------------------------------------


def planning_auc(returns: pd.DataFrame) -> pd.DataFrame:
    """The paper's "area under the curve" of returns: per (env, critic, horizon, run), the mean over episodes
    (with the run's critic step size where the returns record it)."""
    keys = ["env_id", "critic", "horizon", "run"] + (["critic_lr"] if "critic_lr" in returns else [])
    return returns.groupby(keys, as_index=False)["return"].mean().rename(columns={"return": "auc"})


def planning_auc_summary(returns: pd.DataFrame) -> pd.DataFrame:
    """Return AUC per (env, critic, horizon): mean over runs with a 95% bootstrap interval."""
    return interval_table(planning_auc(returns), ["env_id", "critic", "horizon"], "auc", resamples=CURVE_RESAMPLES)


def planning_profiles(auc_runs: pd.DataFrame, best: dict[tuple[str, str], int], points: int = 60) -> pd.DataFrame:
    """Performance profiles (Agarwal et al. 2021): per env and critic at its best horizon, the fraction of
    runs whose return AUC exceeds τ, over a grid of τ spanning every run's AUC, with a bootstrap band."""
    rows = []
    for env_id, a in auc_runs.groupby("env_id"):
        taus = np.linspace(a["auc"].min(), a["auc"].max(), points)
        for (e, critic), h in best.items():
            if e != env_id:
                continue
            scores = a[(a["critic"] == critic) & (a["horizon"] == h)]["auc"].to_numpy()
            rows.append(
                performance_profile(scores, taus, seed=seed_of(env_id, critic)).assign(
                    env_id=env_id, critic=critic, horizon=h
                )
            )
    return pd.concat(rows, ignore_index=True)


def best_horizons(returns: pd.DataFrame) -> dict[tuple[str, str], int]:
    """(env, critic) -> the horizon with the highest mean return AUC (model_free: 0)."""
    s = planning_auc_summary(returns)
    best = s.loc[s.groupby(["env_id", "critic"])["mean"].idxmax()]
    return {(r.env_id, r.critic): int(r.horizon) for r in best.itertuples()}


def diagnostics_summary(diagnostics: pd.DataFrame) -> pd.DataFrame:
    """Per (env, critic, horizon), over the second half of the episodes and all runs: the critic's mean
    value against the mean true discounted return, and each model's held-out error."""
    late = second_half(diagnostics)
    cols = [
        c
        for c in (
            "value_mean",
            "return_mean",
            "reward_mse",
            "termination_auroc",
            "termination_brier",
            "termination_p_mean",
            "transition_mse",
        )
        if c in late
    ]
    out = late.groupby(["env_id", "critic", "horizon"])[cols].mean().reset_index()
    out["value_over_return"] = out["value_mean"] / out["return_mean"]
    return out
