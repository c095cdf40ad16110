"""Figures of the theory notebook: composition gap on finite MDPs, compounding error against its bound."""

from __future__ import annotations

import matplotlib.pyplot as plt
import pandas as pd

from . import MODEL_COLOURS, PALETTE, integer_ticks, label_panels, style

# The "multi-step" rows of the compounding table are direct n-step models with error epsilon by construction.
COMPOUNDING_LABELS = {"one_step": "one-step model composed n times", "multi_step": r"direct $\widehat{T}^n$ models"}

APPROXIMATION_TITLES = {
    "exact": "exact: joint Pr(seq, $s_i$) kept",
    "mean": r"mean state $\widehat{T}^i = \mathbb{E}[e_{s_i}]$",
    "mode": r"most likely state $\widehat{T}^i = \arg\max$",
}


def plot_composition_gap(gap: pd.DataFrame) -> plt.Figure:
    """TV(composed T^n, decomposed T^n) against horizon, one panel per approximation, one line per kappa."""
    style()
    approximations = [a for a in APPROXIMATION_TITLES if a in set(gap.approximation)]
    fig, axes = plt.subplots(
        1, len(approximations), figsize=(4.2 * len(approximations), 3.4), sharey=True, squeeze=False
    )
    kappas = sorted(gap.stochasticity.unique())
    colours = [PALETTE[i % len(PALETTE)] for i in range(len(kappas))]
    for ax, approximation in zip(axes[0], approximations):
        sub = gap[gap.approximation == approximation]
        for colour, kappa in zip(colours, kappas):
            by_n = sub[sub.stochasticity == kappa].groupby("horizon").tv_gap
            mean, lo, hi = by_n.mean(), by_n.min(), by_n.max()
            ax.plot(mean.index, mean.values, marker="o", ms=3, color=colour, label=f"$\\kappa$ = {kappa:g}")
            ax.fill_between(mean.index, lo.values, hi.values, color=colour, alpha=0.15, lw=0)
        ax.set_title(APPROXIMATION_TITLES[approximation], fontsize=10)
        ax.set_xlabel("horizon n")
    axes[0, 0].set_ylabel("TV to composed $T^n(s,\\cdot,\\pi)$\n(mean over s; band: MDPs' range)")
    axes[0, -1].legend(fontsize=8, title="stochasticity", title_fontsize=8)
    for ax in axes.flat:
        integer_ticks(ax)
    label_panels(axes)
    fig.tight_layout()
    return fig


def plot_compounding_error(compounding: pd.DataFrame) -> plt.Figure:
    """n-step error of the composed one-step model and of direct models, beside the Lipschitz bound."""
    style()
    systems = list(dict.fromkeys(compounding.system))
    fig, axes = plt.subplots(1, len(systems), figsize=(5 * len(systems), 3.6), squeeze=False)
    for ax, system in zip(axes[0], systems):
        sub = compounding[compounding.system == system]
        for model in ("one_step", "multi_step"):
            m = sub[sub.model == model]
            ax.plot(
                m.horizon,
                m.error,
                color=MODEL_COLOURS[model],
                marker="o",
                ms=3,
                label=f"{COMPOUNDING_LABELS[model]}: mean",
            )
            ax.plot(
                m.horizon,
                m.error_max,
                color=MODEL_COLOURS[model],
                ls="--",
                lw=1,
                label=f"{COMPOUNDING_LABELS[model]}: max",
            )
        bound = sub[sub.model == "one_step"]
        ax.plot(bound.horizon, bound.bound, color="black", ls=":", label=r"bound $\epsilon\sum_{i<n}K^i$")
        ax.set_yscale("log")
        ax.set_title(f"{system} (K = {sub.lipschitz.iloc[0]:.3g})", fontsize=10)
        ax.set_xlabel("horizon n")
    axes[0, 0].set_ylabel(r"$\|\hat s_n - s_n\|_2$")
    axes[0, -1].legend(fontsize=8)
    for ax in axes.flat:
        integer_ticks(ax)
    label_panels(axes)
    fig.tight_layout()
    return fig
