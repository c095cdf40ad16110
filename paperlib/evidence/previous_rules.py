"""The rules the claims replaced, applied to today's summaries, so every changed verdict is shown beside its old one.

Each rule changed after results under it had been seen; ``previous_verdicts`` states each old rule
and why it was replaced, and ``report.rule_changes`` puts its verdict beside today's.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats as sps

from .claims.accuracy import ACCURACY, SCOPES, long_horizons
from .claims.breakout import BREAKOUT_ENV, EARLY
from .claims.planning import planning_learners, planning_scope
from .stats import LEVEL, seed_of
from .verdicts import Tables, decide
from .verdicts import wide as claims_wide

COLUMNS = ["claim_id", "env_id", "rule", "verdict", "why"]


def _t_interval(v: np.ndarray, level: float) -> tuple[float, float, float]:
    m = float(np.mean(v))
    if len(v) < 2:
        return m, np.nan, np.nan
    half = float(sps.t.ppf((1 + level) / 2, len(v) - 1) * np.std(v, ddof=1) / np.sqrt(len(v)))
    return m, m - half, m + half


def _bca_interval(v: np.ndarray, level: float, seed: int) -> tuple[float, float, float]:
    """The BCa bootstrap interval of the mean the claims used until the studentized bootstrap replaced
    it (the percentile interval where BCa is undefined; a point where all values are equal)."""
    v = np.asarray(v, dtype=float)
    v = v[np.isfinite(v)]
    if len(v) < 3:
        return float(np.mean(v)) if len(v) else np.nan, np.nan, np.nan
    m = float(v.mean())
    if np.all(v == v[0]):
        return m, m, m
    for method in ("BCa", "percentile"):
        with np.errstate(all="ignore"):
            res = sps.bootstrap(
                (v,), np.mean, confidence_level=level, method=method, vectorized=True, rng=np.random.default_rng(seed)
            )
        low, high = float(res.confidence_interval.low), float(res.confidence_interval.high)
        if np.isfinite(low) and np.isfinite(high):
            return m, low, high
    return m, np.nan, np.nan


# --------------------------------------------------------------------------------------------
# 01_accuracy
# --------------------------------------------------------------------------------------------
def _accuracy(tables: Tables) -> list[dict]:
    """Rule 1 (first results): paired per-horizon t intervals of one-step AUC minus multi-step AUC, all
    episodes; "long horizons" holds when the difference is significantly positive at every h > H/2;
    Acrobot's short horizons hold when it is significantly negative at h = 1. Rule 2 (adopted after
    rule 1's results were seen): "long horizons" holds when it is significant at a majority of
    h > H/2 and against at none, tested on all episodes and on the second half. Rule 3 (until the
    audit of the rules): today's statistics with BCa bootstrap intervals."""
    rows = []
    auc = tables["auc_runs"]
    why1 = "one horizon against a pre-set range: a claim about 'long horizons' is a claim about their mean"
    for scope in SCOPES:
        tag = "all" if scope == "all episodes" else "second_half"
        for env_id, a in auc[auc["scope"] == scope].groupby("env_id"):
            wide = claims_wide(a, ["run"], ["model", "horizon"], "auc", f"auc_runs of {env_id}")
            H = int(a["horizon"].max())
            sig = {}
            for h in sorted(set(a["horizon"])):
                _, lo, hi = _t_interval((wide[("one_step", h)] - wide[("multi_step", h)]).to_numpy(), LEVEL)
                sig[h] = 1 if lo > 0 else -1 if hi < 0 else 0
            long = [sig[h] for h in long_horizons(H)]
            claim = f"accuracy.long_horizon.{tag}"
            if scope == "all episodes":
                rows.append(_held(claim, env_id, "1: significant at every h > H/2", all(s == 1 for s in long), why1))
            majority = sum(s == 1 for s in long) > len(long) / 2 and not any(s == -1 for s in long)
            rows.append(
                _held(claim, env_id, "2: significant at a majority of h > H/2, against at none", majority, why1)
            )
            if env_id.startswith("Acrobot"):
                rows.append(
                    _held(
                        f"accuracy.acrobot_short.{tag}",
                        env_id,
                        "1-2: one-step significantly better at h = 1",
                        sig[1] == -1,
                        "at h = 1 both models are the same estimator; 'short horizons' are 2 <= h <= H/4",
                    )
                )
    for claim in ACCURACY:  # rule 3: today's statistics with the BCa interval they had until the audit
        for env_id, sample in claim.measure(tables).items():
            _, lo, hi = _bca_interval(sample.values, LEVEL, seed_of(claim.claim_id, env_id))
            verdict = decide(lo, hi, claim.direction, 0.0) if np.isfinite(lo) else "not testable"
            why = "BCa under-covers at 10 runs (0.89 at nominal 0.95); the studentized bootstrap covers"
            rows.append(
                {
                    "claim_id": claim.claim_id,
                    "env_id": env_id,
                    "rule": "3: BCa bootstrap",
                    "verdict": verdict,
                    "why": why,
                }
            )
    return rows


def _held(claim_id: str, env_id: str, rule: str, held: bool, why: str) -> dict:
    return {
        "claim_id": claim_id,
        "env_id": env_id,
        "rule": rule,
        "verdict": "holds" if held else "does not hold",
        "why": why,
    }


# --------------------------------------------------------------------------------------------
# 02_planning: the statistics before the audit of the rules, under rule 1 (t intervals) and rule 2 (BCa)
# --------------------------------------------------------------------------------------------
_WHY_PLANNING = {
    "planning.multi_beats_td0": "the paper's 'model-free baselines' include the n-step return, now its own rows; "
    "BCa under-covers at 10 runs",
    "planning.multi_beats_one_step": "BCa under-covers at 10 runs (0.89 at nominal 0.95)",
    "planning.one_step_below_td0": "the mean included n = 1, where nothing is composed; BCa under-covers at 10 runs",
    "planning.inverted_u": "a mean of per-run minima has a negative expectation on a flat curve: it leaned toward "
    "'contradicted' as runs grow; now the smaller of the two mean differences, intersection-union",
}


def _old_planning_statistics(tables: Tables) -> list[tuple[str, str, np.ndarray, int, str]]:
    """(today's claim_id, domain, per-run values, comparisons, old claim_id) of the old statistics."""
    out = []
    for env_id, L in planning_learners(tables["auc_runs"]).items():
        ms, os_ = L.horizons("multi_step"), L.horizons("one_step")
        if ms and L.has("model_free"):
            best = max(ms, key=lambda h: L.runs("multi_step", h).mean())
            diff = L.runs("multi_step", best) - L.runs("model_free", 0)
            out.append(("planning.multi_beats_td0", env_id, diff, len(ms), "planning.multi_beats_model_free"))
        scope = planning_scope(env_id, sorted(set(ms) & set(os_))) or []
        if scope:
            diff = np.mean([L.runs("multi_step", h) - L.runs("one_step", h) for h in scope], axis=0)
            out.append(("planning.multi_beats_one_step", env_id, diff, 1, "planning.multi_beats_one_step"))
        if os_ and L.has("model_free"):
            diff = np.mean([L.runs("one_step", h) - L.runs("model_free", 0) for h in os_], axis=0)
            out.append(("planning.one_step_below_td0", env_id, diff, 1, "planning.one_step_below_model_free"))
        if len(ms) >= 3:
            interior = ms[1:-1]
            best = max(interior, key=lambda h: L.runs("multi_step", h).mean())
            col = L.runs("multi_step", best)
            diff = np.minimum(col - L.runs("multi_step", ms[0]), col - L.runs("multi_step", ms[-1]))
            out.append(("planning.inverted_u", env_id, diff, len(interior), "planning.inverted_u"))
    return out


def _planning(tables: Tables) -> list[dict]:
    """Rule 1 (first results): the old statistics with t intervals (Bonferroni over a chosen best
    horizon), "one-step does not beat model-free" holding unless its interval lay above zero.
    Rule 2 (until the audit): the same statistics with BCa bootstrap intervals and one rule."""
    rows = []
    for claim_id, env_id, v, k, old_id in _old_planning_statistics(tables):
        level = 1 - (1 - LEVEL) / k
        direction = "<" if claim_id == "planning.one_step_below_td0" else ">"
        _, lo, hi = _t_interval(v, level)
        held = not lo > 0 if direction == "<" else bool(lo > 0)
        rule1 = "1: t interval" + ("; holds unless above 0" if direction == "<" else "")
        why = _WHY_PLANNING[claim_id]
        why1 = "t intervals" + ("; an undecided interval counted as holding" if direction == "<" else "")
        rows.append(_held(claim_id, env_id, f"{rule1} ({old_id})", held, f"{why1}; then: {why}"))
        _, lo, hi = _bca_interval(v, level, seed_of(old_id, env_id))
        verdict = decide(lo, hi, direction, 0.0) if np.isfinite(lo) else "not testable"
        rows.append(
            {
                "claim_id": claim_id,
                "env_id": env_id,
                "rule": f"2: BCa bootstrap ({old_id})",
                "verdict": verdict,
                "why": why,
            }
        )
    return rows


# --------------------------------------------------------------------------------------------
# 03_breakout: rule 1, until the audit
# --------------------------------------------------------------------------------------------
def _breakout(tables: Tables) -> list[dict]:
    """Rule 1: per held-out episode the statistic's mean over seeds, a BCa interval over episodes; no
    trained check; the ball counted wherever the prediction shows one; growth as a ratio err(n)/err(1)."""
    e = tables["episode_errors"]
    if "seed" not in e:
        e = e.assign(seed=0)
    n = int(e["horizon"].max())
    if min(long_horizons(n)) <= max(EARLY):
        return []
    long = long_horizons(n)
    why_units = "seeds were averaged away: the interval ignored how much a result depends on the training seed"
    why_gate = "a comparison of the two models needs both trained; " + why_units
    stats = {
        "breakout.one_step_good_early": (
            "mse",
            lambda v: v("copy_last", EARLY) - v("one_step", EARLY),
            why_units,
        ),
        "breakout.one_step_degrades": (
            "mse",
            lambda v: (v("one_step", long) - v("copy_last", long)) - (v("one_step", EARLY) - v("copy_last", EARLY)),
            why_units,
        ),
        "breakout.multi_step_lower": (
            "mse",
            lambda v: v("one_step", long) - v("multi_step", long),
            why_gate,
        ),
        "breakout.multi_step_grows_slowly": (
            "mse",
            lambda v: (v("one_step", [n]) - v("one_step", [1])) - (v("multi_step", [n]) - v("multi_step", [1])),
            "a ratio err(n)/err(1) rewards a model whose h = 1 error is worse; " + why_gate,
        ),
        "breakout.paddle_multi_closer": (
            "paddle_error",
            lambda v: v("one_step", long) - v("multi_step", long),
            "BCa over 4 held-out episodes under-covers; " + why_gate,
        ),
        "breakout.ball_multi_found_more": (
            "ball_shown_rate",
            lambda v: v("multi_step", long) - v("one_step", long),
            "a ball shown anywhere counted as found: copying the last frame scored as well; " + why_gate,
        ),
    }
    rows = []
    for claim_id, (value, per_episode, why) in stats.items():
        if value not in e:
            continue
        wide = claims_wide(e, ["seed", "episode"], ["model", "horizon"], value, "episode_errors")
        lift = np.log if value == "mse" else np.asarray
        v = per_episode(lambda model, hs, wide=wide, lift=lift: lift(wide[model][hs].to_numpy()).mean(1))
        per_ep = pd.Series(v, index=wide.index).groupby(level="episode").mean().to_numpy()
        _, lo, hi = _bca_interval(per_ep, LEVEL, seed_of(claim_id, BREAKOUT_ENV))
        verdict = decide(lo, hi, ">", 0.0) if np.isfinite(lo) else "not testable"
        rule = "1: BCa over held-out episodes, seeds averaged" + (
            "; ball anywhere" if value == "ball_shown_rate" else ""
        )
        rows.append({"claim_id": claim_id, "env_id": BREAKOUT_ENV, "rule": rule, "verdict": verdict, "why": why})
    return rows


_RULES = {"01_accuracy": _accuracy, "02_planning": _planning, "03_breakout": _breakout}
_READS = {"01_accuracy": "auc_runs", "02_planning": "auc_runs", "03_breakout": "episode_errors"}


NO_EQUIVALENCE = "three verdicts: no equivalence margin"
NO_EQUIVALENCE_WHY = (
    "an interval inside a small margin around zero (the two learners or models equal within it) read as undecided, "
    "like an interval too wide to tell anything; the margin was added after the paper preset's results were seen"
)


def before_equivalence(table: pd.DataFrame) -> pd.DataFrame:
    """Today's *equivalent* rows under the rule before the equivalence margin: *undecided*."""
    rows = table[table["verdict"] == "equivalent"]
    return pd.DataFrame(
        {
            "claim_id": rows["claim_id"],
            "env_id": rows["env_id"],
            "rule": NO_EQUIVALENCE,
            "verdict": "undecided",
            "why": NO_EQUIVALENCE_WHY,
        },
        columns=COLUMNS,
    )


def previous_verdicts(notebook: str, tables: Tables) -> pd.DataFrame:
    """The verdicts of the rules ``notebook``'s claims replaced, on today's ``tables``: one row per
    (today's claim_id, domain, old rule), with the reason it was replaced (``why``)."""
    rows = _RULES[notebook](tables) if notebook in _RULES and _READS[notebook] in tables else []
    return pd.DataFrame(rows, columns=COLUMNS)
