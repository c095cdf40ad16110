"""A claim as data: one statistic per unit, an interval, a rule fixed before any data, and its verdict.

Each ``Claim`` names the sentence of the paper it tests, the notebook and scope it reads, the
statistic computed once per independent unit (a run; a training seed × held-out episode), the
paper's direction and the decision rule. ``Claim.evaluate`` turns the per-unit summaries into one
row per domain with the same columns for every claim; each notebook's claims are in
``paperlib.evidence.claims``, and ``report.format_claims`` prints them.

Decision rule ("bootstrap"): a 95% interval of the statistic; the claim *holds* when it lies on the
paper's side of the threshold (zero), is *contradicted* when it lies on the other side, and is
*undecided* when it contains the threshold. Each row records its interval method:

* ``Sample`` — the mean over units of a per-unit value: the studentized bootstrap
  (``stats.studentized_bounds``), chosen because it covers at 4, 10 and 50 units where BCa does not.
* ``BestOf`` — the best of one set of learners against the best of another (max over a of E[a]
  minus max over b of E[b]), units paired: an intersection–union construction from studentized
  bounds of paired differences. It holds only if the chosen best a beats *every* b (lower bounds
  at level 1 − 0.05/|A|: the choice of a among |A| is corrected), and is contradicted only if one b
  beats every a (upper bounds at 1 − 0.05/|B|). The estimate is a difference of means, never a mean
  of per-unit minima, whose expectation leans below zero.
* ``Crossed`` — units are (training seed, held-out episode) pairs of a crossed design: the
  two-factor studentized bootstrap over seeds and episodes (``stats.crossed_bounds``).

*Equivalent*: a claim whose evidence states a margin δ (a difference too small to matter, fixed with the
claim: ``claims.accuracy.MARGIN``, ``claims.planning.MARGIN_OF_TD0``) and whose interval lies within ±δ of
the threshold.

*Not testable*: fewer than ``MIN_UNITS`` units, a statistic equal on every unit (no spread to
estimate), or a gate the claim names (Breakout: both models trained). Rule "exact" (the theory
notebook's exact arithmetic): the largest (or smallest) value over the units against a tolerance.
The rules these replaced, and their verdicts, are in ``paperlib.evidence.previous_rules``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np
import pandas as pd

from .stats import LEVEL, RESAMPLES, crossed_bounds, resample_counts, seed_of, studentized_bounds

MIN_UNITS = 3  # fewer units give no interval estimate
VERDICTS = ("holds", "equivalent", "undecided", "contradicted", "confounded", "not testable", "missing")
COLUMNS = [
    "notebook",
    "claim_id",
    "env_id",
    "scope",
    "description",
    "statistic",
    "units",
    "unit",
    "direction",
    "threshold",
    "margin",
    "rule",
    "method",
    "level",
    "estimate",
    "low",
    "high",
    "runs",
    "verdict",
    "holds",
    "detail",
    "why",
    "paper",
]


@dataclass(frozen=True)
class Interval:
    """A claim row's estimate and interval, the level of its bounds, its unit count and method."""

    estimate: float
    low: float
    high: float
    level: float
    units: int
    method: str
    detail: str = ""


@dataclass(frozen=True)
class Sample:
    """The statistic's value per unit; the estimate is their mean (studentized bootstrap). ``margin``: the
    equivalence margin δ its claim states (None: no equivalence verdict)."""

    values: np.ndarray
    detail: str = ""
    margin: float | None = None

    def interval(self, seed: int, resamples: int = RESAMPLES) -> Interval | str:
        v = np.asarray(self.values, dtype=float)
        v = v[np.isfinite(v)]
        if len(v) < MIN_UNITS:
            return f"{len(v)} units: needs {MIN_UNITS}"
        if np.all(v == v[0]):
            return "every unit has the same value: no spread to estimate"
        low, high = studentized_bounds(v[:, None], resample_counts(len(v), resamples, seed), LEVEL)
        return Interval(float(v.mean()), float(low[0]), float(high[0]), LEVEL, len(v), "studentized bootstrap")


@dataclass(frozen=True)
class BestOf:
    """max over a of E[a] − max over b of E[b], per-unit values paired by unit (runs with the same seed).

    Holds only if the best a (chosen on the data: level 1 − α/|A|) is above every b; contradicted
    only if the best b (level 1 − α/|B|) is above every a. A single a against a single b is a plain
    paired difference.
    """

    a: Mapping[str, np.ndarray]
    b: Mapping[str, np.ndarray]
    detail: str = ""

    def interval(self, seed: int, resamples: int = RESAMPLES) -> Interval | str:
        if not self.a or not self.b:
            return "no learner to compare"
        x = np.column_stack([np.asarray(v, dtype=float) for v in (*self.a.values(), *self.b.values())])
        x = x[np.isfinite(x).all(1)]  # units (runs) present in every learner
        if len(x) < MIN_UNITS:
            return f"{len(x)} paired units: needs {MIN_UNITS}"
        k = len(self.a)
        xa, xb = x[:, :k], x[:, k:]
        ia, ib = int(xa.mean(0).argmax()), int(xb.mean(0).argmax())
        if np.all(xa[:, ia] - xb[:, ib] == xa[0, ia] - xb[0, ib]):
            return "the compared difference is the same on every unit: no spread to estimate"
        counts = resample_counts(len(x), resamples, seed)
        level_a, level_b = 1 - (1 - LEVEL) / k, 1 - (1 - LEVEL) / xb.shape[1]
        low, _ = studentized_bounds(xa[:, [ia]] - xb, counts, level_a)
        _, high = studentized_bounds(xa - xb[:, [ib]], counts, level_b)
        names_a, names_b = list(self.a), list(self.b)
        pairs = k * xb.shape[1]
        method = "studentized bootstrap" if pairs == 1 else "intersection-union of studentized bootstrap bounds"
        levels = "" if pairs == 1 else f"; bounds at {level_a:.4g} (low) and {level_b:.4g} (high)"
        where = f"best {names_a[ia]} of {names_a}" if k > 1 else names_a[0]
        against = f"best {names_b[ib]} of {names_b}" if xb.shape[1] > 1 else names_b[0]
        detail = "; ".join(d for d in (self.detail, f"{where} vs {against}{levels}") if d)
        est = float(xa[:, ia].mean() - xb[:, ib].mean())
        return Interval(est, float(low.min()), float(high.max()), level_a, len(x), method, detail)


@dataclass(frozen=True)
class Crossed:
    """The statistic per (training seed, held-out episode) of a crossed design: (seeds, episodes)."""

    values: np.ndarray
    detail: str = ""
    blocked: str = ""  # a gate that failed: why the claim is not testable

    def interval(self, seed: int, resamples: int = RESAMPLES) -> Interval | str:
        if self.blocked:
            return self.blocked
        y = np.asarray(self.values, dtype=float)
        y = y[:, np.isfinite(y).all(0)] if y.size else y.reshape(0, 0)  # episodes scored for every seed
        if y.shape[0] < 1 or y.shape[1] < MIN_UNITS:
            return f"{y.shape[0]} seeds x {y.shape[1]} episodes: needs {MIN_UNITS} episodes"
        if np.all(y == y.flat[0]):
            return "every unit has the same value: no spread to estimate"
        if y.shape[0] == 1:  # one seed's models: its held-out episodes are the units
            low, high = studentized_bounds(y[0][:, None], resample_counts(y.shape[1], resamples, seed), LEVEL)
            method = "studentized bootstrap over episodes (one seed)"
            return Interval(float(y.mean()), float(low[0]), float(high[0]), LEVEL, y.size, method, self.detail)
        est, low, high = crossed_bounds(y, LEVEL, seed, resamples)
        if np.isnan(low) or np.isnan(high):
            return "no spread between seeds or episodes to estimate"
        method = "two-factor studentized bootstrap (seeds x episodes)"
        detail = "; ".join(d for d in (self.detail, f"{y.shape[0]} seeds x {y.shape[1]} episodes") if d)
        return Interval(est, low, high, LEVEL, y.size, method, detail)


Tables = Mapping[str, pd.DataFrame]


class Summaries(dict):
    """The summaries one ``evaluate`` reads, with what several of its claims derive from them made once."""

    def derived(self, name: str, make: Callable[[], object]) -> object:
        cache = self.__dict__.setdefault("_derived", {})
        if name not in cache:
            cache[name] = make()
        return cache[name]


def derived(t: Tables, name: str, make: Callable[[], object]):
    """What several claims derive from the same tables, made once per ``evaluate``."""
    return t.derived(name, make) if isinstance(t, Summaries) else make()


def wide(table: pd.DataFrame, index: list[str], columns: list[str], values: str, what: str) -> pd.DataFrame:
    """``values`` with ``index`` as rows and ``columns`` as columns. A key given twice is refused, never
    averaged: two runs of one learner (or one seed's episode) mixed into one table would be counted as one."""
    keys = [*index, *columns]
    twice = table[table.duplicated(keys, keep=False)]
    if len(twice):
        raise ValueError(
            f"{what} holds {len(twice)} rows whose {keys} appears twice, e.g. {twice[keys].iloc[0].tolist()}: "
            "results of two runs were mixed; rerun into a clean folder"
        )
    return table.set_index(keys)[values].unstack(columns)


@dataclass(frozen=True, kw_only=True)
class Claim:
    """One claim (the paper's, or beyond it), built with named fields only."""

    claim_id: str
    notebook: str
    paper: str  # the paper's sentence (quoted), or in brackets the section or step of its argument
    description: str  # the claim as tested here
    statistic: str  # computed once per unit
    unit: str  # what the interval resamples
    units: str = ""  # what the statistic is measured in, as a reader is told it
    direction: str  # ">" or "<": the side of ``threshold`` the paper's claim puts the statistic on
    measure: Callable[[Tables], dict[str, Sample | BestOf | Crossed]] = field(repr=False)
    reads: tuple[str, ...] = ()  # the summary tables ``measure`` reads
    scope: str = "all episodes"
    rule: str = "bootstrap"  # or "exact"
    threshold: float = 0.0
    why: str = ""  # why this statistic, scope or range

    def evaluate(self, tables: Tables, resamples: int = RESAMPLES) -> pd.DataFrame:
        """One row per domain; one row with verdict "missing" if a table it reads is absent."""
        absent = [name for name in self.reads if name not in tables]
        if absent:
            row = {c: np.nan for c in COLUMNS} | self._base("", f"no results: {', '.join(absent)}")
            rows = [{**row, "verdict": "missing", "holds": False, "runs": 0}]
        else:
            rows = [self._row(env_id, ev, resamples) for env_id, ev in self.measure(tables).items()]
        return pd.DataFrame(rows, columns=COLUMNS)

    def _base(self, env_id: str, detail: str) -> dict:
        return {
            "notebook": self.notebook,
            "claim_id": self.claim_id,
            "env_id": env_id,
            "scope": self.scope,
            "description": self.description,
            "statistic": self.statistic,
            "units": self.units,
            "unit": self.unit,
            "direction": self.direction,
            "threshold": self.threshold,
            "rule": self.rule,
            "detail": detail,
            "why": self.why,
            "paper": self.paper,
        }

    def _row(self, env_id: str, ev, resamples: int) -> dict:
        nan = {"level": np.nan, "estimate": np.nan, "low": np.nan, "high": np.nan}
        if self.rule == "exact":
            v = np.asarray(ev.values, dtype=float)
            v = v[~np.isnan(v)]  # an exact check counts an infinite value (e.g. no fixed point) against the claim
            base = {**self._base(env_id, ev.detail), "method": "exact", "runs": len(v)}
            if len(v) == 0:
                return {**base, **nan, "verdict": "not testable", "holds": False}
            est = float(v.max() if self.direction == "<" else v.min())
            ok = est < self.threshold if self.direction == "<" else est > self.threshold
            verdict = "holds" if ok else "contradicted"
            return {**base, "level": np.nan, "estimate": est, "low": est, "high": est, "verdict": verdict, "holds": ok}
        res = ev.interval(seed_of(self.claim_id, env_id), resamples)
        if isinstance(res, str):
            detail = "; ".join(d for d in (ev.detail, res) if d)
            return {
                **self._base(env_id, detail),
                **nan,
                "method": "",
                "runs": _units(ev),
                "verdict": "not testable",
                "holds": False,
            }
        margin = getattr(ev, "margin", None)
        verdict = decide(res.low, res.high, self.direction, self.threshold, margin)
        return {
            **self._base(env_id, res.detail or ev.detail),
            "margin": np.nan if margin is None else margin,
            "method": res.method,
            "level": res.level,
            "estimate": res.estimate,
            "low": res.low,
            "high": res.high,
            "runs": res.units,
            "verdict": verdict,
            "holds": verdict == "holds",
        }


def _units(ev) -> int:
    v = np.asarray(ev.values if not isinstance(ev, BestOf) else next(iter(ev.a.values()), []), dtype=float)
    return int(np.isfinite(v).sum())


def decide(low: float, high: float, direction: str, threshold: float, margin: float | None = None) -> str:
    """The rule: holds when the interval lies on the paper's side of the threshold (an infinite bound
    is on neither side), contradicted when it lies on the other side; else *equivalent* when the claim
    states a margin δ and the interval lies within threshold ± δ (no difference of that size either
    way: at an effect of δ the upper bound falls below it in at most 2.5% of data sets), else undecided."""
    above, below = low > threshold, high < threshold
    if direction == ">":
        verdict = "holds" if above else "contradicted" if below else "undecided"
    else:
        verdict = "holds" if below else "contradicted" if above else "undecided"
    if verdict == "undecided" and margin is not None and threshold - margin < low and high < threshold + margin:
        return "equivalent"
    return verdict
