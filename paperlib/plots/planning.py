"""Figures of the planning experiment: the paper's Fig. 4 (returns, AUC against horizon) and diagnostics."""
from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from ..analysis import mean_ci, planning_auc_summary
from . import style

CRITIC_COLOURS = {"model_free": "#000000", "model_free_nstep": "#999999", "one_step": "#d55e00",
                  "multi_step": "#0072b2"}
CRITIC_LABELS = {"model_free": "model-free TD(0)", "model_free_nstep": "model-free n-step",
                 "one_step": "one-step model", "multi_step": "multi-step model"}


def _curve(df: pd.DataFrame, column: str, smooth: int) -> pd.DataFrame:
    """Mean over runs per episode with a 95% CI, then a centred rolling mean over ``smooth`` episodes."""
    c = df.groupby("episode")[column].apply(mean_ci).unstack()
    return c[["mean", "ci95"]].rolling(smooth, min_periods=1, center=True).mean()


def _at_best(data: pd.DataFrame, env_id: str, best: dict[tuple[str, str], int]):
    """(critic, its best horizon, its rows of ``data``) for each critic of ``env_id`` in ``best``."""
    for critic in CRITIC_COLOURS:
        if (env_id, critic) in best:
            h = best[(env_id, critic)]
            yield critic, h, data[(data["critic"] == critic) & (data["horizon"] == h)]


def _label(critic: str, horizon: int) -> str:
    return CRITIC_LABELS[critic] + ("" if critic == "model_free" else f", n = {horizon}")


def returns_figure(returns: pd.DataFrame, best: dict[tuple[str, str], int], smooth: int | None = None) -> plt.Figure:
    """Fig. 4, left: return against episode for each critic at its best horizon (mean over runs, 95% CI)."""
    style()
    env_ids = sorted(returns["env_id"].unique())
    fig, axes = plt.subplots(1, len(env_ids), figsize=(6.5 * len(env_ids), 4), squeeze=False)
    for ax, env_id in zip(axes[0], env_ids):
        data = returns[returns["env_id"] == env_id]
        k = smooth or max(1, data["episode"].nunique() // 20)
        for critic, h, sel in _at_best(data, env_id, best):
            c = _curve(sel, "return", k)
            ax.plot(c.index, c["mean"], color=CRITIC_COLOURS[critic], label=_label(critic, h))
            ax.fill_between(c.index, c["mean"] - c["ci95"], c["mean"] + c["ci95"], color=CRITIC_COLOURS[critic],
                            alpha=0.15)
        ax.set(xlabel="episode", ylabel="return", title=f"{env_id}: each critic at its best horizon")
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def auc_figure(returns: pd.DataFrame) -> plt.Figure:
    """Fig. 4, right: return AUC against horizon for each critic (95% CI over runs); model-free TD(0)
    has no horizon and is the horizontal reference line."""
    style()
    summary = planning_auc_summary(returns)
    env_ids = sorted(summary["env_id"].unique())
    fig, axes = plt.subplots(1, len(env_ids), figsize=(5.5 * len(env_ids), 4), squeeze=False)
    for ax, env_id in zip(axes[0], env_ids):
        s = summary[summary["env_id"] == env_id]
        horizons = sorted(h for h in s["horizon"].unique() if h > 0)
        for critic in CRITIC_COLOURS:
            c = s[s["critic"] == critic].sort_values("horizon")
            if c.empty:
                continue
            colour = CRITIC_COLOURS[critic]
            if critic == "model_free":
                m, ci = float(c["mean"].iloc[0]), float(c["ci95"].iloc[0])
                ax.axhline(m, color=colour, ls="--", label=CRITIC_LABELS[critic])
                if horizons and np.isfinite(ci):
                    ax.axhspan(m - ci, m + ci, color=colour, alpha=0.08)
                continue
            ax.errorbar(c["horizon"], c["mean"], yerr=c["ci95"], color=colour, marker="o", capsize=3,
                        label=CRITIC_LABELS[critic])
        ax.set(xlabel="horizon n", ylabel="return AUC (mean over episodes)", title=f"{env_id}: AUC ± 95% CI")
        if horizons:
            ax.set_xticks(horizons)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def diagnostics_figure(diagnostics: pd.DataFrame, best: dict[tuple[str, str], int],
                       smooth: int | None = None) -> plt.Figure:
    """Per critic at its best horizon, by episode: the critic's mean Q(s_t, a_t) (solid) against the
    true mean discounted return of the episode (dashed), and the models' held-out errors."""
    style()
    panels = [("termination_auroc", "termination AUROC", "linear"),
              ("termination_brier", "termination Brier score", "log"),
              ("reward_mse", "reward model squared error", "log"),
              ("transition_mse", "transition error at the critic's n", "log")]
    env_ids = sorted(diagnostics["env_id"].unique())
    fig, axes = plt.subplots(len(env_ids), 1 + len(panels), figsize=(4.2 * (1 + len(panels)), 3.4 * len(env_ids)),
                             squeeze=False)
    for row, env_id in zip(axes, env_ids):
        d = diagnostics[diagnostics["env_id"] == env_id]
        k = smooth or max(1, d["episode"].nunique() // 20)
        for critic, h, sel in _at_best(d, env_id, best):
            colour, label = CRITIC_COLOURS[critic], _label(critic, h)
            for ax, col, ls in ((row[0], "value_mean", "-"), (row[0], "return_mean", "--")):
                c = _curve(sel, col, k)
                ax.plot(c.index, c["mean"], color=colour, ls=ls, label=label if ls == "-" else None)
            for ax, (col, _, _) in zip(row[1:], panels):
                if col in sel and sel[col].notna().any():
                    c = _curve(sel.dropna(subset=[col]), col, k)
                    ax.plot(c.index, c["mean"], color=colour, label=label)
        row[0].set(xlabel="episode", ylabel=env_id, title="critic Q (solid), true return (dashed)")
        row[0].legend(fontsize=7)
        for ax, (_, title, scale) in zip(row[1:], panels):
            ax.set(xlabel="episode", title=title, yscale=scale)
    fig.tight_layout()
    return fig
