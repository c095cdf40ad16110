"""Figures of 05_beyond (not the paper's): every model's error by horizon under each observation setting."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from ..evidence.analysis import auc_summary
from . import MODEL_COLOURS, MODEL_LABELS, integer_ticks, label_panels, legend_below, style


def accuracy_figure(errors: pd.DataFrame) -> plt.Figure:
    """AUC (mean over episodes of the error) against horizon for every model, one panel per observation
    setting, mean over runs with a 95% bootstrap interval, on a log scale (the models differ by decades).
    Each panel has its own scale: under positions the error is over the kept components only."""
    style()
    summary = auc_summary(errors)
    settings = [o for o in ("full", "positions") if (summary["observe"] == o).any()]
    fig, axes = plt.subplots(1, len(settings), figsize=(5.5 * len(settings), 4), squeeze=False)
    for ax, observe in zip(axes[0], settings):
        s = summary[summary["observe"] == observe]
        for model, colour in MODEL_COLOURS.items():
            m = s[s["model"] == model].sort_values("horizon")
            if m.empty:
                continue
            ax.plot(m["horizon"], m["mean"], color=colour, marker="o", ms=3, label=MODEL_LABELS[model])
            ax.fill_between(m["horizon"], m["low"], m["high"], color=colour, alpha=0.15, lw=0)
        env_id = s["env_id"].iloc[0]
        ax.set(
            yscale="log",
            xlabel="horizon h",
            ylabel="error AUC (mean over episodes)",
            title=f"{env_id}, {observe} observations: {int(s['runs'].max())} runs",
        )
        integer_ticks(ax)
    label_panels(axes[0])
    legend_below(fig, axes[0][0], ncol=len(MODEL_COLOURS))
    return fig


def long_horizon_figure(table: pd.DataFrame) -> plt.Figure:
    """Each model's long-horizon AUC (``analysis.long_horizon_auc``) under both settings, side by side."""
    style()
    models = [m for m in MODEL_COLOURS if (table["model"] == m).any()]
    settings = [o for o in ("full", "positions") if (table["observe"] == o).any()]
    fig, ax = plt.subplots(figsize=(6, 3.8))
    for i, model in enumerate(models):
        for j, observe in enumerate(settings):
            r = table[(table["model"] == model) & (table["observe"] == observe)]
            x = i + 0.2 * (j - (len(settings) - 1) / 2)
            yerr = np.clip(
                [[float(r["mean"].iloc[0] - r["low"].iloc[0])], [float(r["high"].iloc[0] - r["mean"].iloc[0])]], 0, None
            )
            ax.errorbar(
                x,
                r["mean"],
                yerr=yerr,
                color=MODEL_COLOURS[model],
                marker="os"[j],
                capsize=3,
                mfc="white" if observe == "positions" else MODEL_COLOURS[model],
                ls="none",
                label=observe if i == 0 else None,
            )
    ax.set_xticks(range(len(models)), [MODEL_LABELS[m] for m in models], fontsize=8)
    ax.set(yscale="log", ylabel="mean error AUC over h > H/2", title=f"{table['env_id'].iloc[0]}: long horizons")
    ax.legend(title="observations", fontsize=8)
    fig.tight_layout()
    return fig
