"""Summaries of experiment data: area under the curve, confidence intervals over runs, the paper's claims."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd


def t_critical(df: int, level: float = 0.95) -> float:
    """Two-sided Student-t critical value, by bisection on a numerically integrated CDF."""
    if df < 1:
        return float("nan")
    log_c = math.lgamma((df + 1) / 2) - math.lgamma(df / 2) - 0.5 * math.log(df * math.pi)

    def cdf_from_zero(x: float) -> float:
        grid = np.linspace(0.0, x, 4001)
        pdf = np.exp(log_c - (df + 1) / 2 * np.log1p(grid ** 2 / df))
        return float(np.trapezoid(pdf, grid))

    goal, lo, hi = level / 2, 0.0, 1000.0
    for _ in range(80):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if cdf_from_zero(mid) < goal else (lo, mid)
    return (lo + hi) / 2


def mean_ci(values: pd.Series, level: float = 0.95) -> pd.Series:
    """Mean and the half-width of its t confidence interval over independent runs."""
    v = values.dropna().to_numpy(dtype=float)
    n = len(v)
    half = t_critical(n - 1, level) * v.std(ddof=1) / math.sqrt(n) if n > 1 else float("nan")
    return pd.Series({"mean": v.mean() if n else float("nan"), "ci95": half, "runs": n})


def area_under_curve(errors: pd.DataFrame) -> pd.DataFrame:
    """The paper's "area under the curve": per run, the mean over episodes of each horizon's error."""
    keys = ["env_id", "model", "horizon", "run"]
    return errors.groupby(keys, as_index=False)["mse"].mean().rename(columns={"mse": "auc"})


def auc_summary(errors: pd.DataFrame) -> pd.DataFrame:
    """AUC per (env, model, horizon): mean over runs with a 95% confidence interval."""
    auc = area_under_curve(errors)
    return (auc.groupby(["env_id", "model", "horizon"])["auc"].apply(mean_ci).unstack().reset_index())


def paired_difference(errors: pd.DataFrame) -> pd.DataFrame:
    """Per (env, horizon): one-step AUC minus multi-step AUC, paired by run, with a 95% CI.

    Positive means the multi-step model is more accurate.
    """
    auc = area_under_curve(errors).pivot_table(index=["env_id", "horizon", "run"], columns="model",
                                               values="auc").reset_index()
    auc["diff"] = auc["one_step"] - auc["multi_step"]
    out = auc.groupby(["env_id", "horizon"])["diff"].apply(mean_ci).unstack().reset_index()
    out["better"] = np.select([out["mean"] - out["ci95"] > 0, out["mean"] + out["ci95"] < 0],
                              ["multi_step", "one_step"], "neither")
    return out


def crossing_horizon(diff: pd.DataFrame) -> float:
    """Where the mean curves cross: the smallest h from which the multi-step model's mean AUC is
    below the one-step model's at every horizon ≥ h (NaN if it is not below at the longest)."""
    d = diff.sort_values("horizon")
    below = (d["mean"] > 0).to_numpy()
    if not below[-1]:
        return float("nan")
    i = len(below) - 1
    while i > 0 and below[i - 1]:
        i -= 1
    return float(d["horizon"].iloc[i])


def second_half(errors: pd.DataFrame) -> pd.DataFrame:
    """The rows of the later half of the episodes (the models' accuracy once data has accumulated)."""
    first, last = errors["episode"].min(), errors["episode"].max()
    return errors[errors["episode"] > (first + last) / 2]


def accuracy_claims(errors: pd.DataFrame, scope: str = "all episodes") -> pd.DataFrame:
    """The paper's Fig. 3 claims, tested on the data, one row per (env, claim).

    "Multi-step more accurate at long horizons" holds when, over the horizons h > H/2, the paired
    difference is significantly in the multi-step model's favour at most of them and significantly
    against it at none. The paper's AUC averages over every episode, so it weighs the first
    episodes, when the models have seen little data, as much as the last; ``scope`` labels which
    episodes ``errors`` holds.
    """
    rows = []
    for env_id, diff in paired_difference(errors).groupby("env_id"):
        diff = diff.sort_values("horizon")
        H = int(diff["horizon"].max())
        long = diff[diff["horizon"] > H / 2]
        wins, losses = int((long["better"] == "multi_step").sum()), int((long["better"] == "one_step").sum())
        first = diff.iloc[0]
        cross = crossing_horizon(diff)
        rows.append({
            "env_id": env_id, "scope": scope,
            "claim": f"multi-step more accurate at long horizons (h > {H // 2})",
            "held": bool(wins > len(long) / 2 and losses == 0),
            "evidence": f"significantly better at {wins}, worse at {losses} of {len(long)} long horizons; "
                        + (f"mean curves cross at h = {cross:g}" if not math.isnan(cross)
                           else "multi-step mean not below one-step at the longest horizon")})
        rows.append({
            "env_id": env_id, "scope": scope,
            "claim": "one-step more accurate at the shortest horizon (paper: only on Acrobot)",
            "held": bool(first["better"] == "one_step"),
            "evidence": f"h = 1: one-step minus multi-step AUC = {first['mean']:.3g} ± {first['ci95']:.2g}"})
    return pd.DataFrame(rows)


def all_accuracy_claims(errors: pd.DataFrame) -> pd.DataFrame:
    """The claims on all episodes (the paper's AUC), and again on the second half of training."""
    return pd.concat([accuracy_claims(errors, "all episodes"),
                      accuracy_claims(second_half(errors), "second half")], ignore_index=True)


def learning_curve(returns: pd.DataFrame) -> pd.DataFrame:
    """Mean return per episode over runs with a 95% CI."""
    return returns.groupby(["env_id", "episode"])["return"].apply(mean_ci).unstack().reset_index()


def final_performance(returns: pd.DataFrame, last: int = 50) -> pd.DataFrame:
    """Mean return over each run's last ``last`` episodes, then mean and CI over runs."""
    cut = returns[returns["episode"] >= returns["episode"].max() - last + 1]
    per_run = cut.groupby(["env_id", "run"], as_index=False)["return"].mean()
    return per_run.groupby("env_id")["return"].apply(mean_ci).unstack().reset_index()


def describe_claims(claims: pd.DataFrame, preset: str) -> str:
    """A plain-language verdict for each claim, written from the data."""
    lines = []
    for row in claims.itertuples():
        verdict = "HOLDS" if row.held else "DOES NOT HOLD"
        lines.append(f"[{row.env_id}, {row.scope}] {row.claim}: {verdict} at preset {preset!r} ({row.evidence}).")
    return "\n".join(lines)
