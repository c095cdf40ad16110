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
        verdict = ("NOT TESTABLE" if not getattr(row, "testable", True) else
                   "HOLDS" if row.held else "DOES NOT HOLD")
        lines.append(f"[{row.env_id}, {row.scope}] {row.claim}: {verdict} at preset {preset!r} ({row.evidence}).")
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# Planning (paper Fig. 4): return AUC by critic and horizon, and the paper's claims about it.
# --------------------------------------------------------------------------------------------
SMALL_HORIZON = 3  # "small values of horizon" in the paper's Acrobot exception: n <= 3, stated before any run


def planning_auc(returns: pd.DataFrame) -> pd.DataFrame:
    """The paper's "area under the curve" of returns: per (env, critic, horizon, run), the mean over episodes."""
    keys = ["env_id", "critic", "horizon", "run"]
    return returns.groupby(keys, as_index=False)["return"].mean().rename(columns={"return": "auc"})


def planning_auc_summary(returns: pd.DataFrame) -> pd.DataFrame:
    """Return AUC per (env, critic, horizon): mean over runs with a 95% confidence interval."""
    auc = planning_auc(returns)
    return auc.groupby(["env_id", "critic", "horizon"])["auc"].apply(mean_ci).unstack().reset_index()


def best_horizons(returns: pd.DataFrame) -> dict[tuple[str, str], int]:
    """(env, critic) -> the horizon with the highest mean return AUC (model_free: 0)."""
    s = planning_auc_summary(returns)
    best = s.loc[s.groupby(["env_id", "critic"])["mean"].idxmax()]
    return {(r.env_id, r.critic): int(r.horizon) for r in best.itertuples()}


def diagnostics_summary(diagnostics: pd.DataFrame) -> pd.DataFrame:
    """Per (env, critic, horizon), over the second half of the episodes and all runs: the critic's mean
    value against the mean true discounted return, and each model's held-out error."""
    late = second_half(diagnostics)
    cols = [c for c in ("value_mean", "return_mean", "reward_mse", "termination_auroc", "termination_brier",
                        "termination_p_mean", "transition_mse") if c in late]
    out = late.groupby(["env_id", "critic", "horizon"])[cols].mean().reset_index()
    out["value_over_return"] = out["value_mean"] / out["return_mean"]
    return out


def _interval(values: np.ndarray, level: float) -> tuple[float, float, float]:
    s = mean_ci(pd.Series(values), level)
    return float(s["mean"]), float(s["mean"] - s["ci95"]), float(s["mean"] + s["ci95"])


def _claim_row(env_id: str, claim: str, statistic: str, per_run: np.ndarray | None, level: float,
               holds_if: str, evidence: str) -> dict:
    """One claim: the per-run statistic's mean and its t interval at ``level``; ``holds_if`` is
    "above" (the interval lies above 0) or "not above" (it does not)."""
    row = {"env_id": env_id, "scope": "all episodes", "claim": claim, "statistic": statistic, "level": level}
    if per_run is None or len(per_run) < 2:
        return {**row, "estimate": np.nan, "ci_low": np.nan, "ci_high": np.nan, "held": False, "testable": False,
                "evidence": evidence or "not testable here: fewer than 2 runs or no horizon in scope"}
    est, lo, hi = _interval(per_run, level)
    held = lo > 0 if holds_if == "above" else not lo > 0
    return {**row, "estimate": est, "ci_low": lo, "ci_high": hi, "held": bool(held), "testable": True,
            "evidence": f"{evidence}; mean {est:.4g}, {level:.1%} CI [{lo:.4g}, {hi:.4g}] over {len(per_run)} runs"}


def planning_claims(returns: pd.DataFrame, small_horizon: int = SMALL_HORIZON) -> pd.DataFrame:
    """The paper's Fig. 4 claims, one row per (env, claim), each one statistic per run (paired by run
    seed) with a t confidence interval over runs; fixed before any data was seen:

    1. multi-step planning beats model-free: AUC(multi_step, n*) − AUC(model_free), n* the multi-step
       horizon of highest mean AUC; the interval is Bonferroni-corrected over the N horizons
       (level 1 − 0.05/N) because n* is picked from the same data. Holds if it lies above 0.
    2. multi-step beats one-step planning, except on Acrobot at small horizons: the mean over the
       horizons in scope of AUC(multi_step, n) − AUC(one_step, n); in scope are n >= 2 (at n = 1
       both plan with the same one-step estimator T̂¹), and on Acrobot n > ``small_horizon``. 95%;
       above 0.
    3. one-step planning rarely beats model-free: the mean over all horizons of
       AUC(one_step, n) − AUC(model_free). Holds unless its 95% interval lies above 0 (a claim of
       absence: few runs make it easier to hold).
    4. the multi-step AUC is an inverted U in n: with n* the interior horizon (neither the smallest
       nor the largest) of highest mean AUC, the per-run minimum of AUC(n*) − AUC(n_min) and
       AUC(n*) − AUC(n_max); Bonferroni over the interior horizons. Holds if it lies above 0.
    """
    auc = planning_auc(returns)
    rows = []
    for env_id, a in auc.groupby("env_id"):
        table = a.pivot_table(index="run", columns=["critic", "horizon"], values="auc")
        has = {c for c, _ in table.columns}
        ms = sorted(h for c, h in table.columns if c == "multi_step")
        os_ = sorted(h for c, h in table.columns if c == "one_step")

        def col(critic: str, h: int) -> np.ndarray:
            return table[(critic, h)].to_numpy()

        mf = col("model_free", 0) if "model_free" in has else None
        # 1.
        if ms and mf is not None:
            best = max(ms, key=lambda h: col("multi_step", h).mean())
            rows.append(_claim_row(env_id, "multi-step planning beats model-free",
                                   "AUC(multi_step, best n) - AUC(model_free)", col("multi_step", best) - mf,
                                   1 - 0.05 / len(ms), "above", f"best multi-step horizon n = {best}"))
        else:
            rows.append(_claim_row(env_id, "multi-step planning beats model-free", "", None, 0.95, "above", ""))
        # 2.
        lowest = small_horizon + 1 if env_id.startswith("Acrobot") else 2
        scope = [h for h in ms if h in os_ and h >= lowest]
        diff = (np.mean([col("multi_step", h) - col("one_step", h) for h in scope], axis=0) if scope else None)
        rows.append(_claim_row(env_id, "multi-step planning beats one-step planning (paper: except on Acrobot at "
                                       "small horizons)", "mean over n in scope of AUC(multi_step) - AUC(one_step)",
                               diff, 0.95, "above", f"horizons in scope: {scope}" if scope else ""))
        # 3.
        diff = np.mean([col("one_step", h) - mf for h in os_], axis=0) if os_ and mf is not None else None
        rows.append(_claim_row(env_id, "one-step planning rarely beats model-free",
                               "mean over n of AUC(one_step) - AUC(model_free)", diff, 0.95, "not above",
                               f"horizons {os_}; holds unless the interval lies above 0" if os_ else ""))
        # 4.
        interior = ms[1:-1]
        if interior:
            best = max(interior, key=lambda h: col("multi_step", h).mean())
            per_run = np.minimum(col("multi_step", best) - col("multi_step", ms[0]),
                                 col("multi_step", best) - col("multi_step", ms[-1]))
            rows.append(_claim_row(env_id, "multi-step AUC is an inverted U in the horizon",
                                   f"min(AUC(n*) - AUC(n={ms[0]}), AUC(n*) - AUC(n={ms[-1]}))", per_run,
                                   1 - 0.05 / len(interior), "above", f"best interior horizon n* = {best}"))
        else:
            rows.append(_claim_row(env_id, "multi-step AUC is an inverted U in the horizon", "", None, 0.95, "above",
                                   "not testable here: needs at least 3 multi-step horizons"))
    return pd.DataFrame(rows)
