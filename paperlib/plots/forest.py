"""The forest plot: every claim's estimate and interval by domain, one panel per claim, both presets."""

from __future__ import annotations

import textwrap
from typing import Mapping

import numpy as np
import pandas as pd

from ..domains import label
from . import style

VERDICT_COLOURS = {
    "holds": "#009e73",
    "equivalent": "#0072b2",
    "contradicted": "#d55e00",
    "undecided": "#7f7f7f",
    "confounded": "#e69f00",
}
PRESET_MARKERS = {"quick": "o", "paper": "s"}


def forest_rows(tables: Mapping[str, pd.DataFrame]) -> pd.DataFrame:
    """The rows a forest plot draws: each preset's claims with an interval (rule "bootstrap"), in the
    first table's order of claims, with the preset named."""
    parts = [t.assign(preset=p) for p, t in tables.items() if len(t)]
    if not parts:
        return pd.DataFrame(columns=["preset", "claim_id", "env_id", "estimate", "low", "high", "verdict"])
    rows = pd.concat(parts, ignore_index=True)
    rows = rows[(rows["rule"] == "bootstrap") & rows["estimate"].notna()]
    order = {c: i for i, c in enumerate(dict.fromkeys(rows["claim_id"]))}
    return rows.sort_values(["claim_id"], key=lambda s: s.map(order), kind="stable").reset_index(drop=True)


def forest(tables: Mapping[str, pd.DataFrame], columns: int = 3):
    """One panel per claim: a row per (domain, preset) with the estimate, its interval at the level it
    was computed at, coloured by the verdict, and the claim's threshold as a line. An infinite bound
    (a one-sided interval) runs to the panel's edge, drawn as an arrow."""
    import matplotlib.pyplot as plt

    style()
    rows = forest_rows(tables)
    claims = list(dict.fromkeys(rows["claim_id"]))
    n_rows = max(1, -(-len(claims) // columns))
    fig, axes = plt.subplots(n_rows, columns, figsize=(5.2 * columns, 2.1 * n_rows), squeeze=False)
    for ax, claim in zip(axes.flat, claims):
        _panel(ax, rows[rows["claim_id"] == claim])
    for ax in list(axes.flat)[len(claims) :]:
        ax.set_visible(False)
    handles = [plt.Line2D([], [], color=c, marker="o", ls="", label=v) for v, c in VERDICT_COLOURS.items()]
    handles += [
        plt.Line2D([], [], color="k", marker=m, ls="", mfc="none", label=f"{p} preset")
        for p, m in PRESET_MARKERS.items()
    ]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), frameon=False, fontsize=8)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    return fig


def _panel(ax, rows: pd.DataFrame) -> None:
    first = rows.iloc[0]
    finite = np.concatenate([rows["estimate"], rows["low"], rows["high"], [first["threshold"]]]).astype(float)
    finite = finite[np.isfinite(finite)]
    span = max(float(finite.max() - finite.min()), 1e-12)
    left, right = finite.min() - 0.08 * span, finite.max() + 0.08 * span
    ys, names = [], []
    for i, r in enumerate(rows.itertuples()):
        y = -i
        colour = VERDICT_COLOURS.get(r.verdict, "#bbbbbb")
        low, high = (left if np.isneginf(r.low) else r.low), (right if np.isposinf(r.high) else r.high)
        ax.plot([low, high], [y, y], color=colour, lw=2)
        for bound, edge, sign in ((r.low, left, -1), (r.high, right, 1)):
            if np.isinf(bound):
                ax.annotate(
                    "", (edge, y), (edge - sign * 0.06 * span, y), arrowprops={"arrowstyle": "->", "color": colour}
                )
        ax.plot(r.estimate, y, marker=PRESET_MARKERS.get(r.preset, "o"), color=colour, ms=6)
        ys.append(y)
        names.append(f"{label(r.env_id) or 'all'} · {r.preset}")
    ax.axvline(first["threshold"], color="k", lw=0.8, ls="--")
    ax.set_xlim(left, right)
    ax.set_yticks(ys, names, fontsize=7)
    ax.set_ylim(min(ys) - 0.7, 0.7)
    scope = "" if first["scope"] in ("all episodes", "held-out episodes") else f" [{first['scope']}]"
    ax.set_title("\n".join(textwrap.wrap(f"{first['description']}{scope}", 58)), fontsize=8)
    ax.set_xlabel("\n".join(textwrap.wrap(str(first["statistic"]), 70)), fontsize=7)
    ax.tick_params(axis="x", labelsize=7)
