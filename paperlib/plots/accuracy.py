"""Figures of the accuracy experiment: the paper's Fig. 3 rows, learning curves, target comparison."""
from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from ..analysis import auc_summary, learning_curve
from . import MODEL_COLOURS, MODEL_LABELS, style


def _horizons_to_show(H: int, k: int = 6) -> list[int]:
    return sorted({int(round(h)) for h in np.geomspace(1, H, k)})


def _smooth(y: pd.Series, window: int) -> pd.Series:
    return y.rolling(window, min_periods=1, center=True).mean()


def accuracy_figure(errors: pd.DataFrame, env_id: str, smooth: int | None = None) -> plt.Figure:
    """One row of Fig. 3: error vs episode per horizon for each model, and AUC vs horizon."""
    style()
    data = errors[errors["env_id"] == env_id]
    if smooth is None:  # about 20 points of resolution along the episodes
        smooth = max(1, data["episode"].nunique() // 20)
    H = int(data["horizon"].max())
    shown = _horizons_to_show(H)
    colours = plt.cm.viridis(np.linspace(0, 0.9, len(shown)))
    fig, axes = plt.subplots(1, 3, figsize=(15, 4), gridspec_kw={"width_ratios": [1, 1, 0.8]})
    mean = data.groupby(["model", "horizon", "episode"])["mse"].mean()
    top = mean[np.isfinite(mean)].max()
    for ax, model in zip(axes[:2], ("one_step", "multi_step")):
        for h, c in zip(shown, colours):
            if (model, h) in mean.index:
                curve = mean.loc[(model, h)]
                ax.plot(curve.index, _smooth(curve, smooth), color=c, label=f"h = {h}")
        ax.set(yscale="log", xlabel="episode", ylabel="squared error (mean over runs)",
               title=f"{env_id}: {MODEL_LABELS[model]}", ylim=(None, top * 2))
        ax.legend(fontsize=8, ncol=2)
    auc = auc_summary(data)
    ax = axes[2]
    for model in ("one_step", "multi_step"):
        s = auc[auc["model"] == model].sort_values("horizon")
        ax.plot(s["horizon"], s["mean"], color=MODEL_COLOURS[model], label=MODEL_LABELS[model], marker=".")
        ax.fill_between(s["horizon"], s["mean"] - s["ci95"], s["mean"] + s["ci95"],
                        color=MODEL_COLOURS[model], alpha=0.2)
    ax.set(yscale="log", xlabel="prediction horizon h", ylabel="area under the curve",
           title=f"AUC ± 95% CI over {int(auc['runs'].max())} runs")
    ax.legend()
    fig.tight_layout()
    return fig


def learning_curve_figure(returns: pd.DataFrame, smooth: int = 5) -> plt.Figure:
    """Mean episode return of the actor-critic over runs, with a 95% CI band."""
    style()
    curve = learning_curve(returns)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for env_id, c in curve.groupby("env_id"):
        m = _smooth(c["mean"], smooth)
        ax.plot(c["episode"], m, label=env_id)
        ax.fill_between(c["episode"], m - c["ci95"], m + c["ci95"], alpha=0.2)
    ax.set(xlabel="episode", ylabel="return", title="all-actions actor-critic (MAC)")
    ax.legend()
    fig.tight_layout()
    return fig


def target_comparison_figure(by_target: dict[str, pd.DataFrame]) -> plt.Figure:
    """AUC vs horizon for both models under each regression target (delta vs absolute)."""
    style()
    fig, axes = plt.subplots(1, len(by_target), figsize=(5.5 * len(by_target), 4), sharey=True)
    for ax, (target, errors) in zip(np.atleast_1d(axes), by_target.items()):
        auc = auc_summary(errors)
        for model in ("one_step", "multi_step"):
            s = auc[auc["model"] == model].sort_values("horizon")
            ax.plot(s["horizon"], s["mean"], color=MODEL_COLOURS[model], label=MODEL_LABELS[model])
            ax.fill_between(s["horizon"], s["mean"] - s["ci95"], s["mean"] + s["ci95"],
                            color=MODEL_COLOURS[model], alpha=0.2)
        ax.set(yscale="log", xlabel="prediction horizon h", title=f"target = {target}")
        ax.legend()
    np.atleast_1d(axes)[0].set_ylabel("area under the curve")
    fig.tight_layout()
    return fig
