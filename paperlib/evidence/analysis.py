"""Summaries of experiment data: area under the curve per run, intervals over runs, learning curves."""

from __future__ import annotations

import numpy as np
import pandas as pd

from .claims.accuracy import SCOPES, long_horizons
from .stats import (
    CURVE_RESAMPLES,
    LEVEL,
    bootstrap_ci,
    interval_table,
    iqm,
    performance_profile,
    resample_counts,
    seed_of,
    studentized_bounds,
)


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


def components_runs(diagnostics: pd.DataFrame) -> pd.DataFrame:
    """Per (env, learner, run), over the second half of its episodes, how each learned part did on the
    episodes it had not trained on: the critic's value bias (mean Q(sₜ, aₜ) minus the mean true discounted
    return of the same states, and that over |the return|); the reward model's squared error over the
    rewards' variance (1: no better than each episode's mean reward; NaN where the rewards do not vary,
    Cart Pole's, then ``reward_mse`` alone says it); the termination model's Brier skill (1 − Brier over
    that of predicting the terminal rate; 1 is perfect, 0 no better than the rate), its mean probability
    over the terminal rate (1: calibrated on average) and AUROC; the transition model's error at the
    learner's own n. Learners without a model have only the value columns."""
    keys = ["env_id", "critic", *(["real"] if "real" in diagnostics else []), "horizon", "run"]
    late = second_half(diagnostics)
    g = late.groupby(keys)
    out = pd.DataFrame({"value_bias": g["value_mean"].mean() - g["return_mean"].mean()})
    out["value_bias_fraction"] = out["value_bias"] / g["return_mean"].mean().abs()
    if "reward_mse" in late:
        out["reward_mse"] = g["reward_mse"].mean()
    if "reward_var" in late:  # diagnostics of an older engine lack the variance and the terminal rate
        var = g["reward_var"].mean()
        out["reward_error_over_variance"] = (out["reward_mse"] / var).where(var > 0)
    if "terminal_rate" in late:
        rate = g["terminal_rate"].mean()
        out["termination_brier_skill"] = 1 - g["termination_brier"].mean() / (rate * (1 - rate))
        out["termination_p_over_rate"] = g["termination_p_mean"].mean() / rate
    for column in ("termination_auroc", "transition_mse"):
        if column in late:
            out[column] = g[column].mean()
    return out.reset_index()


# --------------------------------------------------------------------------------------------
# The n = 1 control of 02_planning: the one-step critic with its learned parts replaced by the real ones.
# --------------------------------------------------------------------------------------------
CONTROL_REFERENCE = "s+r+done"  # every part real: TD(0)'s target


def control_auc(returns: pd.DataFrame) -> pd.DataFrame:
    """Per (env, variant of real parts, run), the return AUC: the mean over episodes."""
    keys = ["env_id", "real", "run"]
    return returns.groupby(keys, as_index=False)["return"].mean().rename(columns={"return": "auc"})


def control_ladder(auc_runs: pd.DataFrame, resamples: int = CURVE_RESAMPLES) -> pd.DataFrame:
    """Per (env, variant): its mean return AUC and its gap to every part real (TD(0)'s target), paired by
    run, with a 95% studentized bootstrap interval, and the gap as a fraction of |AUC(TD(0))|: how much of
    the model-based critic's shortfall at n = 1 the parts still learned cost."""
    rows = []
    for env_id, a in auc_runs.groupby("env_id"):
        wide = a.pivot(index="run", columns="real", values="auc")
        ref = wide[CONTROL_REFERENCE]
        for variant in wide.columns:
            gap = (wide[variant] - ref).to_numpy(dtype=float)
            if np.all(gap == gap[0]):
                low = high = float(gap[0])
            else:
                counts = resample_counts(len(gap), resamples, seed_of(env_id, variant))
                lo, hi = studentized_bounds(gap[:, None], counts, LEVEL)
                low, high = float(lo[0]), float(hi[0])
            learned = [p for p in ("s", "r", "done") if p not in variant.split("+")]
            rows.append(
                {
                    "env_id": env_id,
                    "real": variant,
                    "learned": " + ".join(learned) or "nothing",
                    "auc": float(wide[variant].mean()),
                    "gap": float(gap.mean()),
                    "gap_low": low,
                    "gap_high": high,
                    "gap_fraction": float(gap.mean() / abs(ref.mean())),
                    "runs": len(gap),
                }
            )
    order = {v: i for i, v in enumerate(("none", "s", "r", "done", "s+r", "s+done", "r+done", "s+r+done"))}
    out = pd.DataFrame(rows)
    return out.sort_values(["env_id", "real"], key=lambda c: c.map(order) if c.name == "real" else c).reset_index(
        drop=True
    )


# The learners that compute the same estimator: TD(0) is the n-step return at n = 1, and at n = 1 the
# one-step and the multi-step critic both plan with one network of one step.
IDENTITY_PAIRS = ((("model_free", 0), ("model_free_nstep", 1)), (("one_step", 1), ("multi_step", 1)))


def identity_pairs(auc_runs: pd.DataFrame) -> pd.DataFrame:
    """Per domain and pair of ``IDENTITY_PAIRS`` present: the runs whose return AUC is the same float in
    both learners, of the runs both have, and the largest difference."""
    rows = []
    for env_id, a in auc_runs.groupby("env_id"):
        for first, second in IDENTITY_PAIRS:
            x, y = (a[(a["critic"] == c) & (a["horizon"] == n)].set_index("run")["auc"] for c, n in (first, second))
            common = x.index.intersection(y.index)
            if len(common):
                d = (x[common] - y[common]).abs()
                rows.append(
                    {
                        "env_id": env_id,
                        "learner": f"{first[0]} n={first[1]}",
                        "same estimator as": f"{second[0]} n={second[1]}",
                        "runs equal": int((d == 0).sum()),
                        "runs": len(common),
                        "largest difference": float(d.max()),
                    }
                )
    return pd.DataFrame(rows)
