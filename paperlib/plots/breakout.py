"""Figures for notebook 03: held-out error against horizon (Fig. 5), example frames (Fig. 6), training curves."""
from __future__ import annotations

from typing import Any, Mapping

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from . import MODEL_COLOURS, MODEL_LABELS, style

REFERENCE_STYLE = {"color": "0.5", "linestyle": "--", "label": "copy last frame (reference)"}


def error_by_horizon(summary: pd.DataFrame, title: str = "Held-out error on Breakout"):
    """Mean per-pixel squared error against horizon, ±1 s.e. bands, for both models (Fig. 5)."""
    style()
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for model, group in summary.groupby("model", sort=False):
        kw = ({"color": MODEL_COLOURS[model], "label": MODEL_LABELS[model], "marker": "o"}
              if model in MODEL_COLOURS else dict(REFERENCE_STYLE))
        ax.plot(group["horizon"], group["mse"], **kw)
        ax.fill_between(group["horizon"], group["mse"] - group["sem"].fillna(0),
                        group["mse"] + group["sem"].fillna(0), color=kw["color"], alpha=0.2, lw=0)
    ax.set_xlabel("prediction horizon (steps of 4 frames)")
    ax.set_ylabel("mean squared error per pixel")
    ax.set_xticks(sorted(summary["horizon"].unique()))
    ax.set_title(title)
    ax.legend(frameon=False)
    fig.tight_layout()
    return fig


def _image(frame: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
    """(C, H, W) in [0, 1] -> something imshow draws, with its colour map."""
    if frame.shape[0] == 1:
        return frame[0], {"cmap": "gray", "vmin": 0.0, "vmax": 1.0}
    return np.transpose(frame, (1, 2, 0)).clip(0, 1), {}


def examples(ex: Mapping[str, Any]):
    """Rows of (input frame, true frame h steps on, one-step h-step, multi-step h-step) (Fig. 6)."""
    style()
    h = ex["horizon"]
    cols = [("input", "input frame $s_t$"), ("true", f"true frame $s_{{t+{h}}}$"),
            ("one_step", f"one-step, {h}-step rollout"), ("multi_step", f"multi-step, {h}-step")]
    rows = len(ex["start"])
    H, W = ex["input"].shape[-2:]
    fig, axes = plt.subplots(rows, 4, figsize=(4 * 2.2, rows * 2.2 * H / W + 0.4), squeeze=False)
    for r in range(rows):
        for c, (key, label) in enumerate(cols):
            img, kw = _image(ex[key][r])
            ax = axes[r, c]
            ax.imshow(img, interpolation="nearest", **kw)
            ax.set_xticks([])
            ax.set_yticks([])
            ax.grid(False)
            if r == 0:
                ax.set_title(label, fontsize=9)
    fig.tight_layout()
    return fig


def training_curves(results: Mapping[str, Any], window: int = 50):
    """Per model against update: training MSE (normalised units, moving average) and, where measured,
    held-out MSE at h = 1 and averaged over h = 1..n, with copying the last frame as the reference."""
    style()
    curves = {kind: np.asarray(res.held_out) for kind, res in results.items() if len(res.held_out)}
    fig, axes = plt.subplots(1, 1 + bool(curves), figsize=(5.5 * (1 + bool(curves)), 3.6), squeeze=False)
    ax = axes[0, 0]
    for kind, res in results.items():
        losses = pd.Series(res.losses).rolling(window, min_periods=1).mean()
        ax.plot(np.arange(1, len(losses) + 1), losses, color=MODEL_COLOURS[kind], label=MODEL_LABELS[kind])
    ax.set(yscale="log", xlabel="update", ylabel="training MSE (moving average)", title="training")
    ax.legend(frameon=False)
    if curves:
        ax = axes[0, 1]
        for kind, c in curves.items():
            ax.plot(c[:, 0], c[:, 1], color=MODEL_COLOURS[kind], marker=".", label=f"{MODEL_LABELS[kind]}, h = 1")
            ax.plot(c[:, 0], c[:, 2], color=MODEL_COLOURS[kind], ls=":", label=f"{MODEL_LABELS[kind]}, mean over h")
        c = next(iter(curves.values()))
        ax.axhline(c[0, 3], **dict(REFERENCE_STYLE, label="copy last frame, h = 1"))
        ax.axhline(c[0, 4], color="0.5", ls=":", label="copy last frame, mean over h")
        ax.set(yscale="log", xlabel="update", ylabel="held-out MSE per pixel", title="held-out start states")
        ax.legend(frameon=False, fontsize=7)
    fig.tight_layout()
    return fig


OBJECT_PANELS = (("paddle_error", "paddle error (native pixels)"),
                 ("ball_found_rate", "true balls found in the prediction"),
                 ("ball_error", "ball error where found (native pixels)"))


def object_errors(summary: pd.DataFrame) -> plt.Figure:
    """Where the predictions put the paddle and the ball, against horizon: mean over held-out episodes
    with a 95% bootstrap band over episodes (``breakout_experiment.object_summary``)."""
    style()
    fig, axes = plt.subplots(1, len(OBJECT_PANELS), figsize=(5 * len(OBJECT_PANELS), 3.6))
    for ax, (metric, title) in zip(axes, OBJECT_PANELS):
        for model, g in summary[summary["metric"] == metric].groupby("model", sort=False):
            kw = ({"color": MODEL_COLOURS[model], "label": MODEL_LABELS[model], "marker": "o"}
                  if model in MODEL_COLOURS else dict(REFERENCE_STYLE))
            ax.plot(g["horizon"], g["mean"], **kw)
            ax.fill_between(g["horizon"], g["low"], g["high"], color=kw["color"], alpha=0.2, lw=0)
        ax.set(xlabel="prediction horizon (steps of 4 frames)", title=title)
    runs = int(summary["runs"].max()) if len(summary) else 0
    axes[0].legend(frameon=False, fontsize=8)
    fig.suptitle(f"Objects in the predicted frames, {runs} held-out episodes")
    fig.tight_layout()
    return fig
