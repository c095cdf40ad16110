"""Figures of the planning experiment: the paper's Fig. 4 (returns, AUC against horizon) and diagnostics."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from ..critics import CRITIC_RECORDS
from ..evidence.analysis import curve, planning_auc_summary
from . import PALETTE, integer_ticks, label_panels, style

CRITIC_COLOURS = {c.name: c.colour for c in CRITIC_RECORDS.values()}  # views of critics.CRITIC_RECORDS
CRITIC_LABELS = {c.name: c.label for c in CRITIC_RECORDS.values()}


def _mean_curve(df: pd.DataFrame, column: str, smooth: int) -> pd.Series:
    """Mean over runs per episode, then a centred rolling mean over ``smooth`` episodes."""
    return df.groupby("episode")[column].mean().rolling(smooth, min_periods=1, center=True).mean()


def _runs(df: pd.DataFrame) -> int:
    return int(df["run"].nunique())


def _at_best(data: pd.DataFrame, env_id: str, best: dict[tuple[str, str], int]):
    """(critic, its best horizon, its rows of ``data``) for each critic of ``env_id`` in ``best``."""
    for critic in CRITIC_COLOURS:
        if (env_id, critic) in best:
            h = best[(env_id, critic)]
            yield critic, h, data[(data["critic"] == critic) & (data["horizon"] == h)]


def _panels(frame: pd.DataFrame, width: float, height: float):
    """A figure with one panel per env_id of ``frame``: (figure, [(axes, env_id), ...])."""
    env_ids = sorted(frame["env_id"].unique())
    fig, axes = plt.subplots(1, len(env_ids), figsize=(width * len(env_ids), height), squeeze=False)
    return fig, list(zip(axes[0], env_ids))


def _band(ax, x, mid, low, high, critic: str, label: str, alpha: float = 0.1) -> None:
    """A curve and its band, the band's edges drawn thin so that overlapping bands stay apart."""
    colour = CRITIC_COLOURS[critic]
    ax.plot(x, mid, color=colour, label=label, lw=1.8)
    ax.fill_between(x, low, high, color=colour, alpha=alpha, lw=0)
    for edge in (low, high):
        ax.plot(x, edge, color=colour, lw=0.6, alpha=0.6)


def _label(critic: str, horizon: int) -> str:
    return CRITIC_LABELS[critic] + ("" if critic == "model_free" else f", n = {horizon}")


def returns_figure(returns: pd.DataFrame, best: dict[tuple[str, str], int], points: int = 25) -> plt.Figure:
    """Fig. 4, left: return against episode for each critic at its best horizon: the interquartile mean
    over runs of each block of episodes, with a 95% bootstrap band over runs."""
    style()
    fig, panels = _panels(returns, 6.5, 4)
    for ax, env_id in panels:
        data = returns[returns["env_id"] == env_id]
        for critic, h, sel in _at_best(data, env_id, best):
            c = curve(sel, "return", points=points)
            _band(ax, c["episode"], c["iqm"], c["low"], c["high"], critic, _label(critic, h))
        ax.set(
            xlabel="episode",
            ylabel="return (IQM over runs)",
            title=f"{env_id}: each critic at its best horizon, {_runs(data)} runs",
        )
        integer_ticks(ax)
        ax.legend(fontsize=8)
    label_panels([ax for ax, _ in panels])
    fig.tight_layout()
    return fig


def profiles_figure(profiles: pd.DataFrame) -> plt.Figure:
    """Performance profiles: the fraction of runs whose return AUC exceeds τ, per critic at its best
    horizon, with a 95% bootstrap band over runs (Agarwal et al. 2021)."""
    style()
    fig, panels = _panels(profiles, 5.5, 3.8)
    for ax, env_id in panels:
        p = profiles[profiles["env_id"] == env_id]
        for (critic, h), c in p.groupby(["critic", "horizon"], sort=False):
            _band(ax, c["tau"], c["fraction"], c["low"], c["high"], critic, _label(critic, h), alpha=0.12)
        ax.set(
            xlabel="return AUC τ",
            ylabel="fraction of runs with AUC > τ",
            title=f"{env_id}: performance profile, {int(p['runs'].max())} runs",
        )
        ax.legend(fontsize=8)
    label_panels([ax for ax, _ in panels])
    fig.tight_layout()
    return fig


def auc_figure(returns: pd.DataFrame) -> plt.Figure:
    """Fig. 4, right: return AUC against horizon for each critic (95% bootstrap CI over runs); model-free TD(0)
    has no horizon and is the horizontal reference line."""
    style()
    summary = planning_auc_summary(returns)
    fig, panels = _panels(summary, 5.5, 4)
    for ax, env_id in panels:
        s = summary[summary["env_id"] == env_id]
        horizons = sorted(h for h in s["horizon"].unique() if h > 0)
        position = {h: i for i, h in enumerate(horizons)}  # horizons evenly spaced, labelled by n
        shown = [c for c in CRITIC_COLOURS if c != "model_free" and (s["critic"] == c).any()]
        for critic in CRITIC_COLOURS:
            c = s[s["critic"] == critic].sort_values("horizon")
            if c.empty:
                continue
            colour = CRITIC_COLOURS[critic]
            if critic == "model_free":
                m, low, high = (float(c[k].iloc[0]) for k in ("mean", "low", "high"))
                ax.axhline(m, color=colour, ls="--", label=CRITIC_LABELS[critic])
                if horizons and np.isfinite(low):
                    ax.axhspan(low, high, color=colour, alpha=0.06)
                continue
            dodge = 0.12 * (shown.index(critic) - (len(shown) - 1) / 2)  # side by side, never on top
            x = [position[h] + dodge for h in c["horizon"]]
            yerr = np.clip(np.vstack([c["mean"] - c["low"], c["high"] - c["mean"]]), 0, None)
            ax.errorbar(x, c["mean"], yerr=yerr, color=colour, marker="o", capsize=3, label=CRITIC_LABELS[critic])
        ax.set(
            xlabel="horizon n",
            ylabel="return AUC (mean over episodes)",
            title=f"{env_id}: AUC, 95% bootstrap CI, {int(s['runs'].max())} runs",
        )
        if horizons:
            ax.set_xticks(range(len(horizons)), [str(h) for h in horizons])
        ax.legend(fontsize=8)
    label_panels([ax for ax, _ in panels])
    fig.tight_layout()
    return fig


def diagnostics_figure(
    diagnostics: pd.DataFrame, best: dict[tuple[str, str], int], smooth: int | None = None
) -> plt.Figure:
    """Per critic at its best horizon, by episode: the critic's mean Q(s_t, a_t) (solid) against the
    true mean discounted return of the episode (dashed), and the models' held-out errors."""
    style()
    panels = [
        ("termination_auroc", "termination AUROC", "linear"),
        ("termination_brier", "termination Brier score", "log"),
        ("reward_mse", "reward model squared error", "log"),
        ("transition_mse", "transition error at the critic's n", "log"),
    ]
    env_ids = sorted(diagnostics["env_id"].unique())
    fig, axes = plt.subplots(
        len(env_ids), 1 + len(panels), figsize=(4.2 * (1 + len(panels)), 3.4 * len(env_ids)), squeeze=False
    )
    for row, env_id in zip(axes, env_ids):
        d = diagnostics[diagnostics["env_id"] == env_id]
        k = smooth or max(1, d["episode"].nunique() // 20)
        for critic, h, sel in _at_best(d, env_id, best):
            colour, label = CRITIC_COLOURS[critic], _label(critic, h)
            for ax, col, ls in ((row[0], "value_mean", "-"), (row[0], "return_mean", "--")):
                c = _mean_curve(sel, col, k)
                ax.plot(c.index, c, color=colour, ls=ls, label=label if ls == "-" else None)
            for ax, (col, _, _) in zip(row[1:], panels):
                if col in sel and sel[col].notna().any():
                    c = _mean_curve(sel.dropna(subset=[col]), col, k)
                    ax.plot(c.index, c, color=colour, label=label)
        row[0].set(
            xlabel="episode", ylabel=env_id, title=f"critic Q (solid), true return (dashed); mean of {_runs(d)} runs"
        )
        row[0].legend(fontsize=7)
        for ax, (_, title, scale) in zip(row[1:], panels):
            ax.set(xlabel="episode", title=title, yscale=scale)
    for ax in axes.flat:
        integer_ticks(ax)
    label_panels(axes)
    fig.tight_layout()
    return fig


def step_size_figure(evidence: pd.DataFrame, chosen: float | None = None) -> plt.Figure:
    """Return AUC against critic step size from the committed tuning sweeps (mean ± 1 standard error over
    runs): one panel per protocol and critic, a line per horizon; ``chosen``, the domain's step size,
    as a dotted line."""
    style()
    if evidence.empty:
        fig, ax = plt.subplots(figsize=(5, 1.5))
        ax.axis("off")
        ax.text(0.5, 0.5, "no committed tuning evidence for this domain", ha="center", va="center")
        return fig
    panels = [
        (p, c)
        for p in ("domain", "learner")
        for c in CRITIC_COLOURS
        if ((evidence["protocol"] == p) & (evidence["critic"] == c)).any()
    ]
    fig, axes = plt.subplots(1, len(panels), figsize=(3.6 * len(panels), 3.4), squeeze=False)
    for ax, (protocol, critic) in zip(axes[0], panels):
        e = evidence[(evidence["protocol"] == protocol) & (evidence["critic"] == critic)]
        for i, (h, g) in enumerate(e.groupby("horizon")):
            g = g.sort_values("critic_lr")
            label = "TD(0)" if critic == "model_free" else f"n = {h}"
            colour = CRITIC_COLOURS[critic] if critic == "model_free" else PALETTE[i % len(PALETTE)]
            ax.errorbar(g["critic_lr"], g["auc"], yerr=g["auc_sem"], marker="o", capsize=3, label=label, color=colour)
        if chosen is not None:
            ax.axvline(chosen, color="#555555", ls=":", lw=1)
        lrs = sorted(e["critic_lr"].unique())
        ax.set_xscale("log")
        ax.set_xticks(lrs, [f"{lr:g}" for lr in lrs])
        ax.minorticks_off()
        runs, episodes = int(e["runs"].iloc[0]), int(e["episodes"].iloc[0])
        note = " (n = 1: one-step's)" if critic == "multi_step" else ""
        ax.set(
            xlabel="critic step size",
            ylabel="return AUC (tuning seeds)",
            title=f"{protocol}: {CRITIC_LABELS[critic]}{note}\n{runs} runs x {episodes} episodes per value",
        )
        ax.legend(fontsize=7)
    label_panels(axes)
    fig.tight_layout()
    return fig


CONTROL_LABELS = {"s": "s′", "r": "r", "done": "done"}


def control_label(real: str) -> str:
    """A control variant as read: which parts are real ("none": the learned one-step critic)."""
    if real == "none":
        return "all learned (one-step, n = 1)"
    parts = " + ".join(CONTROL_LABELS[p] for p in real.split("+"))
    return "all real (TD(0))" if real == "s+r+done" else f"real {parts}"


def control_figure(ladder: pd.DataFrame) -> plt.Figure:
    """The n = 1 control: per domain, each variant's return AUC minus that of every part real (TD(0)),
    mean over runs with a 95% interval, paired by run; a bar short of zero is what the parts still
    learned in that variant cost."""
    style()
    fig, panels = _panels(ladder, 5.2, 3.6)
    for ax, env_id in panels:
        d = ladder[ladder["env_id"] == env_id].reset_index(drop=True)
        y = np.arange(len(d))[::-1]
        colours = [CRITIC_COLOURS["one_step"] if r == "none" else "#7f7f7f" for r in d["real"]]
        ax.barh(y, d["gap"], color=colours, alpha=0.7)
        shown = np.isfinite(d["gap_low"]) & np.isfinite(d["gap_high"])  # 3 runs: the bootstrap has no interval
        ax.errorbar(
            d["gap"][shown],
            y[shown],
            xerr=[(d["gap"] - d["gap_low"])[shown], (d["gap_high"] - d["gap"])[shown]],
            fmt="none",
            color="k",
        )
        ax.axvline(0, color=CRITIC_COLOURS["model_free"], lw=1)
        ref = d.loc[d["real"] == "s+r+done", "auc"].iloc[0]
        ax.axvline(-0.1 * abs(ref), color="#555555", ls=":", lw=1)
        ax.set_yticks(y, [control_label(r) for r in d["real"]], fontsize=8)
        bars = "95% intervals" if shown.any() else "no interval: too few runs"
        ax.set_xlabel("return AUC minus TD(0)'s")
        title = f"{env_id}: TD(0)'s AUC {ref:.1f}\n{int(d['runs'].iloc[0])} runs, {bars}; dotted: -10% of it"
        ax.set_title(title, fontsize=9, loc="right")
    label_panels([ax for ax, _ in panels])
    fig.tight_layout()
    return fig


def swing_figure(scan: pd.DataFrame, sensitivity: pd.DataFrame) -> plt.Figure:
    """Acrobot: (a) the episode at which runs of the n-step return leave the 500-step limit, by n (median
    and each run), (b) how much the first action moves the tip's height n steps later."""
    style()
    fig, (a, b) = plt.subplots(1, 2, figsize=(9.5, 3.4))
    a.scatter(scan["horizon"], scan["escape"], s=10, color="#7f7f7f", alpha=0.6, label="a run")
    med = scan.groupby("horizon")["escape"].median()
    a.plot(med.index, med.values, "o-", color=CRITIC_COLOURS["model_free_nstep"], label="median")
    a.set(xlabel="n", ylabel="escape episode", title=f"n-step return, {scan['run'].nunique()} runs per n")
    a.legend(fontsize=7)
    b.plot(sensitivity["horizon"], sensitivity["height"], "o-", color="#000000")
    b.set(xlabel="n", ylabel="mean |Δ height(sₙ)|", title="the first action's effect on the height n steps on")
    for ax in (a, b):
        integer_ticks(ax)
    label_panels([a, b])
    fig.tight_layout()
    return fig
