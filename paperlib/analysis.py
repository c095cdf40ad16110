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
    """Smallest h from which the multi-step model is significantly better at every horizon ≥ h."""
    d = diff.sort_values("horizon")
    better = (d["better"] == "multi_step").to_numpy()
    if not better[-1]:
        return float("nan")
    i = len(better) - 1
    while i > 0 and better[i - 1]:
        i -= 1
    return float(d["horizon"].iloc[i])


def accuracy_claims(errors: pd.DataFrame) -> pd.DataFrame:
    """The paper's Fig. 3 claims, tested on the data, one row per (env, claim)."""
    rows = []
    for env_id, diff in paired_difference(errors).groupby("env_id"):
        diff = diff.sort_values("horizon")
        H = int(diff["horizon"].max())
        long = diff[diff["horizon"] > H / 2]
        first = diff.iloc[0]
        cross = crossing_horizon(diff)
        rows.append({
            "env_id": env_id,
            "claim": f"multi-step more accurate at long horizons (all h > {H // 2})",
            "held": bool((long["better"] == "multi_step").all()),
            "evidence": f"multi-step significantly better at {int((long['better'] == 'multi_step').sum())}"
                        f" of {len(long)} long horizons; from h = {cross:g} on" if not math.isnan(cross)
                        else "multi-step not significantly better at the longest horizon"})
        rows.append({
            "env_id": env_id,
            "claim": "one-step more accurate at the shortest horizon (paper: only on Acrobot)",
            "held": bool(first["better"] == "one_step"),
            "evidence": f"h = 1: one-step minus multi-step AUC = {first['mean']:.3g} ± {first['ci95']:.2g}"})
    return pd.DataFrame(rows)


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
        lines.append(f"[{row.env_id}] {row.claim}: {verdict} at preset {preset!r} ({row.evidence}).")
    return "\n".join(lines)
