"""Figures of the accuracy experiment: the paper's Fig. 3 rows, learning curves, target comparison."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from ..evidence.analysis import auc_summary, learning_curve, log_ratio_by_stage
from . import MODEL_COLOURS, MODEL_LABELS, integer_ticks, label_panels, style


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
        ax.set(
            yscale="log",
            xlabel="episode",
            ylabel=f"squared error (mean over {data['run'].nunique()} runs)",
            title=f"{env_id}: {MODEL_LABELS[model]}",
            ylim=(None, top * 2),
        )
        ax.legend(fontsize=8, ncol=2)
    auc = auc_summary(data)
    ax = axes[2]
    for model in ("one_step", "multi_step"):
        s = auc[auc["model"] == model].sort_values("horizon")
        ax.plot(s["horizon"], s["mean"], color=MODEL_COLOURS[model], label=MODEL_LABELS[model], marker=".")
        ax.fill_between(s["horizon"], s["low"], s["high"], color=MODEL_COLOURS[model], alpha=0.2)
    ax.set(
        yscale="log",
        xlabel="prediction horizon h",
        ylabel="area under the curve",
        title=f"AUC, 95% bootstrap CI, {int(auc['runs'].max())} runs",
    )
    ax.legend()
    for a in axes:
        integer_ticks(a)
    label_panels(axes)
    fig.tight_layout()
    return fig


def learning_curve_figure(returns: pd.DataFrame) -> plt.Figure:
    """The actor-critic's return: interquartile mean over runs per block of episodes, 95% bootstrap band."""
    style()
    curve = learning_curve(returns)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for env_id, c in curve.groupby("env_id"):
        ax.plot(c["episode"], c["iqm"], label=f"{env_id} ({int(c['runs'].max())} runs)")
        ax.fill_between(c["episode"], c["low"], c["high"], alpha=0.2)
    ax.set(xlabel="episode", ylabel="return (IQM over runs)", title="all-actions actor-critic (MAC)")
    ax.legend()
    fig.tight_layout()
    return fig


def stage_figure(errors: pd.DataFrame) -> plt.Figure:
    """The long-horizon comparison through training: per block of episodes, the mean over h > H/2 of
    log(one-step / multi-step error), mean over runs with a 95% bootstrap band; above zero the
    multi-step model is more accurate."""
    style()
    stage = log_ratio_by_stage(errors)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for env_id, s in stage.groupby("env_id"):
        ax.plot(s["block_start"], s["mean"], marker=".", label=f"{env_id} ({int(s['runs'].max())} runs)")
        ax.fill_between(s["block_start"], s["low"], s["high"], alpha=0.2)
    ax.axhline(0, color="k", lw=0.8)
    ax.set(
        xlabel="first episode of the block",
        ylabel="log(one-step / multi-step error)",
        title="long horizons (h > H/2), by stage of training",
    )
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
            ax.fill_between(s["horizon"], s["low"], s["high"], color=MODEL_COLOURS[model], alpha=0.2)
        ax.set(yscale="log", xlabel="prediction horizon h", title=f"target = {target}, {int(auc['runs'].max())} runs")
        ax.legend()
    np.atleast_1d(axes)[0].set_ylabel("area under the curve")
    fig.tight_layout()
    return fig
