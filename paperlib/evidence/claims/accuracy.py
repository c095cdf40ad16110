"""01_accuracy's claims on the per-run AUC of each model and horizon ("auc_runs": env_id, model, horizon, run,
scope, auc)."""

from __future__ import annotations

from typing import Callable

import numpy as np
import pandas as pd

from ..verdicts import Claim, Sample, wide

SCOPES = ("all episodes", "second half")  # the paper's AUC, and the episodes after the midpoint
# Equivalence: error AUCs within 10% of each other, ln(1.1) on the log-ratio scale.
MARGIN = float(np.log(1.1))
LOG_RATIO = "ln(one-step / multi-step error AUC)"  # > 0: the multi-step model is the more accurate
SHORT_OVER = 4  # Acrobot's "short horizons": 2 <= h <= H // SHORT_OVER


def _log_ratio(
    auc: pd.DataFrame, scope: str, horizons: Callable[[int], list[int]], env_ids: tuple[str, ...] | None = None
) -> dict[str, Sample]:
    """Per run: mean over the horizons in range of log(one-step AUC / multi-step AUC); > 0: multi-step better."""
    out = {}
    for env_id, a in auc[auc["scope"] == scope].groupby("env_id"):
        if env_ids and env_id not in env_ids:
            continue
        H = int(a["horizon"].max())
        hs = [h for h in horizons(H) if h in set(a["horizon"])]
        w = wide(a[a["horizon"].isin(hs)], ["run"], ["model", "horizon"], "auc", f"auc_runs of {env_id}")
        if not hs:
            out[env_id] = Sample(np.array([]), f"no horizon in range at H = {H}")
            continue
        ratio = np.log(w["one_step"][hs].to_numpy() / w["multi_step"][hs].to_numpy()).mean(1)
        out[env_id] = Sample(ratio, f"horizons {hs[0]}..{hs[-1]} of H = {H}", MARGIN)
    return out


def long_horizons(H: int) -> list[int]:
    """The long horizons: h > H/2."""
    return list(range(H // 2 + 1, H + 1))


def short_horizons(H: int) -> list[int]:
    """Acrobot's short horizons, 2 <= h <= H // 4: h = 1 is excluded because there head 1 of the
    multi-step model and the one-step model are the same estimator (same inputs, step size, data)."""
    return list(range(2, H // SHORT_OVER + 1))


_SCOPE_WHY = {
    "all episodes": "the paper's AUC: every episode weighs the same, the first ones included",
    "second half": "the paper's AUC weighs the first episodes, when the longest multi-step functions have "
    "seen few windows of their length, as much as the last; this scope leaves them out",
}


def _accuracy(scope: str) -> tuple[Claim, ...]:
    tag = "all" if scope == "all episodes" else "second_half"
    return (
        Claim(
            claim_id=f"accuracy.long_horizon.{tag}",
            notebook="01_accuracy",
            paper="The multi-step model generally performed better than the one-step model, other than when the "
            "horizon was short in the Acrobot problem.",
            description="multi-step more accurate at long horizons (h > H/2)",
            statistic="mean over h > H/2 of log(AUC one-step / AUC multi-step)",
            unit="run",
            units=LOG_RATIO,
            direction=">",
            measure=lambda t: _log_ratio(t["auc_runs"], scope, long_horizons),
            reads=("auc_runs",),
            scope=scope,
            why=_SCOPE_WHY[scope],
        ),
        Claim(
            claim_id=f"accuracy.acrobot_short.{tag}",
            notebook="01_accuracy",
            paper="... other than when the horizon was short in the Acrobot problem.",
            description="Acrobot: one-step more accurate at short horizons (2 <= h <= H/4)",
            statistic="mean over 2 <= h <= H/4 of log(AUC one-step / AUC multi-step)",
            unit="run",
            units=LOG_RATIO,
            direction="<",
            measure=lambda t: _log_ratio(t["auc_runs"], scope, short_horizons, ("Acrobot-v1",)),
            reads=("auc_runs",),
            scope=scope,
            why=short_horizons.__doc__,
        ),
    )


ACCURACY = _accuracy("all episodes") + _accuracy("second half")
