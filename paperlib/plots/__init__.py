"""Figures for the notebooks: one module per notebook, sharing the style set here."""

from __future__ import annotations


def style() -> None:
    """The package's figure style (seaborn whitegrid, colour-blind palette)."""
    import seaborn as sns

    sns.set_theme(context="notebook", style="whitegrid", palette="colorblind")


MODEL_COLOURS = {"one_step": "#d55e00", "multi_step": "#0072b2", "unrolled": "#cc79a7", "linear": "#009e73"}
MODEL_LABELS = {
    "one_step": "one-step model",
    "multi_step": "multi-step model",
    "unrolled": "unrolled one-step (multi-step loss)",
    "linear": "linear one-step (least squares)",
}

# Okabe-Ito, without its yellow (too faint on white): lines told apart by colour, e.g. horizons or kappas.
PALETTE = ("#0072b2", "#d55e00", "#009e73", "#cc79a7", "#56b4e9", "#e69f00", "#000000")


def label_panels(axes) -> None:
    """(a), (b), … at the top left of each panel, so that a caption or a reader can name one."""
    axes = list(getattr(axes, "flat", axes))
    if len(axes) < 2:
        return
    for i, ax in enumerate(axes):
        ax.text(-0.1, 1.02, f"({chr(ord('a') + i)})", transform=ax.transAxes, fontweight="bold", va="bottom")


def integer_ticks(ax) -> None:
    """Ticks at whole numbers only (horizons, episodes): never at 2.5 or 7.5."""
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))


def legend_below(fig, ax, ncol: int) -> None:
    """One legend under the panels (from ``ax``'s lines), so that none covers a curve."""
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=ncol, frameon=False, fontsize=8)
    fig.tight_layout(rect=(0, 0.1, 1, 1))
