"""Figures for the notebooks: one module per notebook, sharing the style set here."""

from __future__ import annotations


def style() -> None:
    """The package's figure style (seaborn whitegrid, colour-blind palette)."""
    import seaborn as sns

    sns.set_theme(context="notebook", style="whitegrid", palette="colorblind")


MODEL_COLOURS = {"one_step": "#d55e00", "multi_step": "#0072b2"}
MODEL_LABELS = {"one_step": "one-step model", "multi_step": "multi-step model"}
