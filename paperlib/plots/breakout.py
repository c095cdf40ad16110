"""Figures for notebook 03: held-out error against horizon (Fig. 5), example frames (Fig. 6), training curves."""

from __future__ import annotations

from typing import Any, Mapping

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.lines import Line2D

from ..breakout.objects import NATIVE, locate
from . import MODEL_COLOURS, MODEL_LABELS, integer_ticks, label_panels, legend_below, style

REFERENCE_STYLE = {"color": "0.5", "linestyle": "--", "label": "copy last frame (reference)"}


def _counts(summary: pd.DataFrame) -> str:
    """'S seeds, E held-out episodes' from a summary's ``seeds`` and ``runs`` columns."""
    seeds = int(summary["seeds"].max()) if "seeds" in summary and len(summary) else 1
    runs = int(summary["runs"].max()) if len(summary) else 0
    return f"{seeds} seed{'s' * (seeds != 1)}, {runs} held-out episodes"


def error_by_horizon(summary: pd.DataFrame, title: str = "Held-out error on Breakout"):
    """Mean per-pixel squared error against horizon with 95% bootstrap bands over held-out episodes,
    for both models (Fig. 5; ``breakout.experiment.summarise``)."""
    style()
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for model, group in summary.groupby("model", sort=False):
        kw = (
            {"color": MODEL_COLOURS[model], "label": MODEL_LABELS[model], "marker": "o"}
            if model in MODEL_COLOURS
            else dict(REFERENCE_STYLE)
        )
        ax.plot(group["horizon"], group["mean"], **kw)
        ax.fill_between(group["horizon"], group["low"], group["high"], color=kw["color"], alpha=0.2, lw=0)
    ax.set_xlabel("prediction horizon (steps of 4 frames)")
    ax.set_ylabel("mean squared error per pixel")
    ax.set_xticks(sorted(summary["horizon"].unique()))
    ax.set_title(f"{title}\n{_counts(summary)}", fontsize=10)
    legend_below(fig, ax, ncol=3)
    return fig


# Grey levels drawn with this gamma: an area-averaged ball is a dim pixel or two, and γ < 1 brightens dim
# pixels far more than bright ones, so the ball shows while the walls and bricks keep their order.
GAMMA = 0.5
TRUE_COLOUR, PREDICTED_COLOUR = "#33cc33", "#ff3333"


def _image(frame: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
    """(C, H, W) in [0, 1] -> something imshow draws (grey levels to the power ``GAMMA``), with its colour map."""
    img = frame.clip(0, 1) ** GAMMA
    if frame.shape[0] == 1:
        return img[0], {"cmap": "gray", "vmin": 0.0, "vmax": 1.0}
    return np.transpose(img, (1, 2, 0)), {}


def _mark_objects(ax, frame: np.ndarray, marker: str, colour: str) -> bool:
    """Mark where ``breakout.objects.locate`` puts the paddle (a bar under the frame) and the ball
    (``marker``) in a frame, in that frame's pixels; whether it found a ball."""
    H, W = frame.shape[-2:]
    at = locate(frame[None]).iloc[0]
    col = lambda x: (x + 0.5) * W / NATIVE[1] - 0.5  # noqa: E731
    row = lambda y: (y + 0.5) * H / NATIVE[0] - 0.5  # noqa: E731
    if np.isfinite(at["paddle_x"]):
        ax.plot([col(at["paddle_x"])] * 2, [H + 0.5, H + 2.5], color=colour, lw=4, solid_capstyle="butt", clip_on=False)
    if at["ball_found"]:
        ax.plot(col(at["ball_x"]), row(at["ball_y"]), marker, color=colour, ms=11, mew=1.8, mfc="none")
    return bool(at["ball_found"])


def _legend_handles() -> list[Line2D]:
    ball = {"ls": "none", "ms": 9, "mew": 1.8, "mfc": "none"}
    bar = {"lw": 4, "solid_capstyle": "butt"}
    return [
        Line2D([], [], marker="o", color=TRUE_COLOUR, label="true ball at the frame's time", **ball),
        Line2D([], [], color=TRUE_COLOUR, label="true paddle (bar under the frame)", **bar),
        Line2D([], [], marker="x", color=PREDICTED_COLOUR, label="ball in the prediction", **ball),
        Line2D([], [], color=PREDICTED_COLOUR, label="paddle in the prediction", **bar),
    ]


def examples(ex: Mapping[str, Any]):
    """Rows of (input frame, true frame h steps on, one-step h-step, multi-step h-step) (Fig. 6), enlarged
    (nearest neighbour, grey levels to the power ``GAMMA``), with the true paddle and ball of the
    frame's own time marked (green: time t on the input frame, t + h elsewhere) and each prediction's
    own (red), or "no ball" where a prediction shows none."""
    style()
    h = ex["horizon"]
    cols = [
        ("input", "input frame $s_t$"),
        ("true", f"true frame $s_{{t+{h}}}$"),
        ("one_step", f"one-step model, {h}-step rollout"),
        ("multi_step", f"multi-step model, $T^{{{h}}}$"),
    ]
    rows = len(ex["start"])
    H, W = ex["input"].shape[-2:]
    size = 3.4  # inches per frame: a one-pixel ball stays visible
    fig, axes = plt.subplots(rows, 4, figsize=(4 * size, rows * size * H / W + 1.2), squeeze=False)
    for r in range(rows):
        for c, (key, label) in enumerate(cols):
            img, kw = _image(ex[key][r])
            ax = axes[r, c]
            ax.imshow(img, interpolation="nearest", **kw)
            ax.set_ylim(H + 3, -0.5)
            _mark_objects(ax, ex["input" if key == "input" else "true"][r], "o", TRUE_COLOUR)
            if key in MODEL_COLOURS and not _mark_objects(ax, ex[key][r], "x", PREDICTED_COLOUR):
                ax.text(
                    0.97, 0.05, "no ball shown", transform=ax.transAxes, ha="right", color=PREDICTED_COLOUR, fontsize=9
                )
            ax.set_xticks([])
            ax.set_yticks([])
            ax.grid(False)
            if r == 0:
                ax.set_title(label, fontsize=10)
    label_panels(axes[:, 0])
    fig.legend(handles=_legend_handles(), loc="lower center", ncol=4, frameon=False, fontsize=9)
    fig.suptitle(
        f"held-out examples, the models of seed {ex['seed']} ({H}×{W} frames, grey levels to the power {GAMMA})",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    return fig


def training_curves(results: Mapping[str, Any], window: int = 50):
    """Per model and seed against update: training MSE (normalised units, moving average) and, where
    measured, held-out MSE at h = 1 and averaged over h = 1..n, with copying the last frame as the
    reference (its value on the same start states)."""
    style()
    curves = {
        kind: pd.DataFrame(res.held_out, columns=["update", "seed", "h1", "mean", "ref_h1", "ref_mean"])
        for kind, res in results.items()
        if len(res.held_out)
    }
    panels = 1 + 2 * bool(curves)
    fig, axes = plt.subplots(1, panels, figsize=(4.6 * panels, 3.6), squeeze=False)
    ax = axes[0, 0]
    for kind, res in results.items():
        losses = pd.DataFrame(res.losses).rolling(window, min_periods=1).mean()
        for s in losses.columns:
            ax.plot(
                np.arange(1, len(losses) + 1),
                losses[s],
                color=MODEL_COLOURS[kind],
                lw=1,
                label=MODEL_LABELS[kind] if s == 0 else None,
            )
    seeds = len(next(iter(results.values())).seeds)
    ax.set(
        yscale="log",
        xlabel="update",
        ylabel="training MSE (moving average)",
        title=f"training, {seeds} seed{'s' * (seeds != 1)} per model",
    )
    ax.legend(frameon=False)
    for ax, (col, ref, title) in zip(
        axes[0, 1:], [("h1", "ref_h1", "held-out, h = 1"), ("mean", "ref_mean", "held-out, mean over h = 1..n")]
    ):
        for kind, c in curves.items():
            for i, (_, g) in enumerate(c.groupby("seed")):
                ax.plot(
                    g["update"],
                    g[col],
                    color=MODEL_COLOURS[kind],
                    marker=".",
                    lw=1,
                    label=MODEL_LABELS[kind] if i == 0 else None,
                )
        c = next(iter(curves.values()))
        ax.axhline(c[ref].iloc[0], **REFERENCE_STYLE)
        ax.set(yscale="log", xlabel="update", ylabel="held-out MSE per pixel", title=title)
        ax.legend(frameon=False, fontsize=7)
    for a in axes.flat:
        integer_ticks(a)
    label_panels(axes)
    fig.tight_layout()
    return fig


OBJECT_PANELS = (
    ("paddle_error", "paddle error (native pixels)", 1.0),
    ("ball_found_rate", "% of true balls found within 4 native pixels", 100.0),
    ("ball_error", "ball error where both show one (native pixels)", 1.0),
)


def object_errors(summary: pd.DataFrame) -> plt.Figure:
    """Where the predictions put the paddle and the ball, against horizon: mean over held-out episodes
    with a 95% bootstrap band over episodes (``breakout.experiment.object_summary``); the curves are set
    side by side at each horizon, so equal ones stay visible."""
    style()
    fig, axes = plt.subplots(1, len(OBJECT_PANELS), figsize=(5 * len(OBJECT_PANELS), 3.6))
    models = list(summary["model"].unique())
    for ax, (metric, title, scale) in zip(axes, OBJECT_PANELS):
        for i, (model, g) in enumerate(summary[summary["metric"] == metric].groupby("model", sort=False)):
            kw = (
                {"color": MODEL_COLOURS[model], "label": MODEL_LABELS[model], "marker": "os"[i % 2]}
                if model in MODEL_COLOURS
                else {**REFERENCE_STYLE, "marker": "^"}
            )
            x = g["horizon"] + 0.12 * (models.index(model) - (len(models) - 1) / 2)
            ax.errorbar(
                x,
                g["mean"] * scale,
                yerr=[(g["mean"] - g["low"]) * scale, (g["high"] - g["mean"]) * scale],
                ms=5,
                lw=1.2,
                capsize=0,
                **kw,
            )
        ax.set(xlabel="prediction horizon (steps of 4 frames)", title=title)
        ax.set_xticks(sorted(summary["horizon"].unique()))
        ax.set_ylim(bottom=0)
    label_panels(axes)
    fig.suptitle(f"Objects in the predicted frames, {_counts(summary)}")
    legend_below(fig, axes[0], ncol=3)
    return fig
