"""The paper's claims as data: one statistic per unit, an interval, a rule fixed before any data.

Each ``Claim`` names the sentence of the paper it tests, the notebook and scope it reads, the
statistic computed once per independent unit (a run; a training seed × held-out episode), the
paper's direction and the decision rule. ``evaluate`` turns a notebook's per-unit summaries into
one row per (claim, domain) with the same columns for every notebook, and ``format_claims`` prints them.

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
VERDICTS = ("holds", "undecided", "contradicted", "confounded", "not testable", "missing")
COLUMNS = [
    "notebook",
    "claim_id",
    "env_id",
    "scope",
    "description",
    "statistic",
    "unit",
    "direction",
    "threshold",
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
SCOPES = ("all episodes", "second half")  # 01_accuracy: the paper's AUC, and the episodes after the midpoint
SHORT_OVER = 4  # Acrobot's "short horizons": 2 <= h <= H // SHORT_OVER
SMALL_PLANNING_HORIZON = 3  # "small values of horizon" in planning: n <= 3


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
    """The statistic's value per unit; the estimate is their mean (studentized bootstrap)."""

    values: np.ndarray
    detail: str = ""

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


class _Summaries(dict):
    """The summaries one ``evaluate`` reads, with what several of its claims derive from them made once."""

    def derived(self, name: str, make: Callable[[], object]) -> object:
        cache = self.__dict__.setdefault("_derived", {})
        if name not in cache:
            cache[name] = make()
        return cache[name]


def _derived(t: Tables, name: str, make: Callable[[], object]):
    return t.derived(name, make) if isinstance(t, _Summaries) else make()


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


@dataclass(frozen=True)
class Claim:
    claim_id: str
    notebook: str
    paper: str  # the paper's sentence (quoted), or in brackets the section or step of its argument
    description: str  # the claim as tested here
    statistic: str  # computed once per unit
    unit: str  # what the interval resamples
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
        verdict = decide(res.low, res.high, self.direction, self.threshold)
        return {
            **self._base(env_id, res.detail or ev.detail),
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


def decide(low: float, high: float, direction: str, threshold: float) -> str:
    """The rule: holds when the interval lies on the paper's side of the threshold (an infinite bound
    is on neither side)."""
    above, below = low > threshold, high < threshold
    if direction == ">":
        return "holds" if above else "contradicted" if below else "undecided"
    return "holds" if below else "contradicted" if above else "undecided"


# --------------------------------------------------------------------------------------------
# 00_theory: exact checks on the theory tables.
# --------------------------------------------------------------------------------------------
EXACT_TOL = 1e-12


# The composition claims read theory.composition_summary: one row per (kappa, approximation, horizon),
# maxima over the MDPs and the TV gap averaged over them.
def _composition_deterministic(t: Tables) -> dict[str, Sample]:
    det = t["composition_summary"].query("stochasticity == 0")
    return {"": Sample(det["max_abs_diff"].to_numpy(), "rows with kappa = 0")}


def _probabilities(t: Tables) -> dict[str, Sample]:
    return {"": Sample(t["composition_summary"]["prob_sum_error"].to_numpy())}


def _stochastic_gap(t: Tables) -> dict[str, Sample]:
    g = t["composition_summary"]
    sto = g[(g.stochasticity > 0) & g.approximation.isin(["mean", "mode"])]
    per_kappa = sto.groupby("stochasticity")["tv_gap"].max()
    return {"": Sample(per_kappa.to_numpy(), "; ".join(f"kappa={k:g}: {v:.3g}" for k, v in per_kappa.items()))}


def _exact_joint(t: Tables) -> dict[str, Sample]:
    g = t["composition_summary"]
    return {"": Sample(g.loc[g.approximation == "exact", "max_abs_diff"].to_numpy())}


def _within_bound(t: Tables) -> dict[str, Sample]:
    c = t["compounding_error"]
    return {"": Sample((c["error_max"] - c["bound"] * (1 + EXACT_TOL)).to_numpy(), "error_max - bound")}


def _composed_exceeds(t: Tables) -> dict[str, Sample]:
    c = t["compounding_error"]
    last = c[c.horizon == c.horizon.max()].pivot(index="system", columns="model", values="error")
    gap = last["one_step"] - last["multi_step"]
    return {"": Sample(gap.to_numpy(), "; ".join(f"{s}: {v:.3g}" for s, v in gap.items()))}


def _gamma_n(t: Tables) -> dict[str, Sample]:
    f = t["bootstrap_fixed_points"]
    return {"": Sample(f.loc[f.bootstrap == "gamma_n", "max_abs_gap"].to_numpy())}


def _paper_exponent(t: Tables) -> dict[str, Sample]:
    f = t["bootstrap_fixed_points"]
    return {"": Sample(f.loc[(f.bootstrap == "paper") & (f.horizon >= 2), "max_abs_gap"].to_numpy())}


def _no_termination(t: Tables) -> dict[str, Sample]:
    d = t["termination"].query("termination_model == 'none'")
    return {"": Sample((d["q_mean"] * (1 - d["gamma"]) - 1).abs().to_numpy())}


def _survival_weighted(t: Tables) -> dict[str, Sample]:
    return {"": Sample(t["termination"].query("termination_model == 'exact'")["max_rel_error"].to_numpy())}


def _theory(
    claim_id: str,
    paper: str,
    description: str,
    statistic: str,
    unit: str,
    direction: str,
    threshold: float,
    measure,
    reads: str,
) -> Claim:
    return Claim(
        f"theory.{claim_id}",
        "00_theory",
        paper,
        description,
        statistic,
        unit,
        direction,
        measure,
        reads=(reads,),
        scope="exact arithmetic",
        rule="exact",
        threshold=threshold,
    )


THEORY = (
    _theory(
        "deterministic_decomposition",
        "(Section 3.2) the multi-step decomposition equals the composition T^n(s, s', pi) in a deterministic MDP",
        "deterministic MDPs: multi-step decomposition = composition",
        "max |decomposition - composition|",
        "approximation x horizon",
        "<",
        EXACT_TOL,
        _composition_deterministic,
        "composition_summary",
    ),
    _theory(
        "sequence_probabilities",
        "(Section 3.2) Pr(a_0..a_{n-1} | s, pi) is a distribution over action sequences",
        "Pr(a_0..a_n-1 | s, pi) sums to 1 over action sequences",
        "max |sum - 1|",
        "kappa x approximation x horizon",
        "<",
        EXACT_TOL,
        _probabilities,
        "composition_summary",
    ),
    _theory(
        "stochastic_gap",
        "(Section 3.2) the decomposition is an approximation ('≈') when T is stochastic",
        "stochastic MDPs: a deterministic-model decomposition has a gap at every kappa > 0",
        "smallest over kappa > 0 of the largest TV gap (mean over MDPs)",
        "kappa",
        ">",
        1e-6,
        _stochastic_gap,
        "composition_summary",
    ),
    _theory(
        "exact_joint",
        "(Section 3.2) keeping the joint Pr(sequence, s_i | s) makes the sum exact",
        "the sum over action sequences is exact with the joint kept",
        "max |diff|",
        "kappa x horizon",
        "<",
        EXACT_TOL,
        _exact_joint,
        "composition_summary",
    ),
    _theory(
        "compounding_bound",
        "(Section 1) errors of a composed one-step model compound: e_n <= eps sum K^i",
        "composed one-step error <= eps * sum_{i<n} K^i",
        "max (error - bound)",
        "system x horizon",
        "<",
        1e-15,
        _within_bound,
        "compounding_error",
    ),
    _theory(
        "composed_exceeds_direct",
        "(Section 1) a composed one-step model is worse than direct n-step models of the same one-step error",
        "composed one-step error > direct models' error at the largest horizon",
        "one-step error - multi-step error",
        "system",
        ">",
        0.0,
        _composed_exceeds,
        "compounding_error",
    ),
    _theory(
        "gamma_n_fixed_point",
        "(Algorithm 1, our derivation) a gamma^n bootstrap has Q^pi as fixed point",
        "gamma^n bootstrap: the fixed point is Q^pi",
        "max |fixed point - Q^pi|",
        "horizon",
        "<",
        EXACT_TOL,
        _gamma_n,
        "bootstrap_fixed_points",
    ),
    _theory(
        "paper_exponent_biased",
        "(Algorithm 1 as printed) G = sum gamma^i r_i + gamma^(n-1) Q(s_n, a_n)",
        "the printed gamma^(n-1) bootstrap does not have Q^pi as fixed point for n >= 2",
        "min |fixed point - Q^pi|",
        "horizon",
        ">",
        1e-6,
        _paper_exponent,
        "bootstrap_fixed_points",
    ),
    _theory(
        "no_termination_runaway",
        "(not in the paper) rollouts without a termination model",
        "without termination the fixed point is 1/(1-gamma) for every (s, a)",
        "max |Q (1-gamma) - 1|",
        "horizon",
        "<",
        1e-8,
        _no_termination,
        "termination",
    ),
    _theory(
        "survival_weighted",
        "(not in the paper) rollouts weighted by survival (1 - p_terminate)",
        "survival-weighted bootstrap: the fixed point is Q^pi",
        "max relative error",
        "horizon",
        "<",
        1e-9,
        _survival_weighted,
        "termination",
    ),
)


# --------------------------------------------------------------------------------------------
# 01_accuracy: per-run AUC of each model and horizon ("auc_runs": env_id, model, horizon, run, scope, auc).
# --------------------------------------------------------------------------------------------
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
        out[env_id] = Sample(ratio, f"horizons {hs[0]}..{hs[-1]} of H = {H}")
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
            f"accuracy.long_horizon.{tag}",
            "01_accuracy",
            "The multi-step model generally performed better than the one-step model, other than when the "
            "horizon was short in the Acrobot problem.",
            "multi-step more accurate at long horizons (h > H/2)",
            "mean over h > H/2 of log(AUC one-step / AUC multi-step)",
            "run",
            ">",
            lambda t: _log_ratio(t["auc_runs"], scope, long_horizons),
            reads=("auc_runs",),
            scope=scope,
            why=_SCOPE_WHY[scope],
        ),
        Claim(
            f"accuracy.acrobot_short.{tag}",
            "01_accuracy",
            "... other than when the horizon was short in the Acrobot problem.",
            "Acrobot: one-step more accurate at short horizons (2 <= h <= H/4)",
            "mean over 2 <= h <= H/4 of log(AUC one-step / AUC multi-step)",
            "run",
            "<",
            lambda t: _log_ratio(t["auc_runs"], scope, short_horizons, ("Acrobot-v1",)),
            reads=("auc_runs",),
            scope=scope,
            why=short_horizons.__doc__,
        ),
    )


ACCURACY = _accuracy("all episodes") + _accuracy("second half")


# --------------------------------------------------------------------------------------------
# 02_planning: per-run return AUC ("auc_runs": env_id, critic, horizon, run, auc; model_free at horizon 0).
# Runs are paired: run r has the same seed in every learner.
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Learners:
    """One domain's per-run AUC of every learner (critic, n), as columns of runs."""

    table: pd.DataFrame  # index run, columns (critic, horizon)

    def horizons(self, critic: str) -> list[int]:
        return sorted(h for c, h in self.table.columns if c == critic)

    def has(self, *critics: str) -> bool:
        return all(self.horizons(c) for c in critics)

    def runs(self, critic: str, n: int) -> np.ndarray:
        return self.table[(critic, n)].to_numpy(dtype=float)

    def by_n(self, critic: str, horizons: list[int], name: str) -> dict[str, np.ndarray]:
        return {f"{name} n={n}": self.runs(critic, n) for n in horizons}

    def model_free(self) -> dict[str, np.ndarray]:
        """Every model-free learner: TD(0) and the n-step return at each of its horizons."""
        return {
            "TD(0)": self.runs("model_free", 0),
            **self.by_n("model_free_nstep", self.horizons("model_free_nstep"), "n-step"),
        }


def planning_learners(auc: pd.DataFrame) -> dict[str, Learners]:
    """Per domain, the per-run AUCs as columns (a key given twice is refused: ``wide``)."""
    return {
        env_id: Learners(wide(a, ["run"], ["critic", "horizon"], "auc", f"auc_runs of {env_id}"))
        for env_id, a in auc.groupby("env_id")
    }


def planning_scope(env_id: str, horizons: list[int], reading: str = "A") -> list[int] | None:
    """Horizons where multi-step and one-step planning are compared. n = 1 never: there both critics
    plan with the same one-step estimator. "...outperformed the one-step model except in the Acrobot
    domain and for small values of horizon" has two readings: A (primary, named before any data of
    this comparison): the exception is Acrobot at small n, so n >= 2 elsewhere and n > 3 on Acrobot;
    B: Acrobot and small n everywhere are two exceptions, so n > 3 and no Acrobot (None: exempt)."""
    if reading == "B" and env_id.startswith("Acrobot"):
        return None
    small = reading == "B" or env_id.startswith("Acrobot")
    lowest = SMALL_PLANNING_HORIZON + 1 if small else 2
    return [h for h in horizons if h >= lowest]


def _planning(
    critics: tuple[str, ...], evidence: Callable[[str, Learners], Sample | BestOf | None]
) -> Callable[[Tables], dict]:
    """A planning claim's measure: ``evidence`` per domain that has the learners it needs."""

    def measure(t: Tables) -> dict:
        out = {}
        for env_id, learners in _derived(t, "learners", lambda: planning_learners(t["auc_runs"])).items():
            if not learners.has(*critics):
                out[env_id] = Sample(np.array([]), f"needs {', '.join(critics)}")
                continue
            ev = evidence(env_id, learners)
            if ev is not None:
                out[env_id] = ev
        return out

    return measure


def _mean_difference(a: str, b: str, scope: Callable[[str, list[int]], list[int]]):
    """Per run: the mean over n in scope of AUC(a, n) − AUC(b, n) (b = model_free: TD(0) at every n)."""

    def evidence(env_id: str, learners: Learners) -> Sample | None:
        common = (
            learners.horizons(a) if b == "model_free" else sorted(set(learners.horizons(a)) & set(learners.horizons(b)))
        )
        hs = scope(env_id, common)
        if hs is None:  # the reading exempts this domain: no row
            return None
        if not hs:
            return Sample(np.array([]), "no horizon in scope")
        other = (lambda n: learners.runs("model_free", 0)) if b == "model_free" else (lambda n: learners.runs(b, n))
        diff = np.mean([learners.runs(a, n) - other(n) for n in hs], axis=0)
        return Sample(diff, f"horizons {hs}")

    return evidence


def _two_or_more(env_id: str, horizons: list[int]) -> list[int]:
    return [h for h in horizons if h >= 2]


def _every(env_id: str, horizons: list[int]) -> list[int]:
    return horizons


def _best_against(critic: str, name: str, against: str):
    """BestOf: ``critic`` at its best n against TD(0) ("td0") or every model-free learner ("model_free")."""

    def evidence(env_id: str, learners: Learners) -> BestOf:
        b = learners.model_free() if against == "model_free" else {"TD(0)": learners.runs("model_free", 0)}
        return BestOf(learners.by_n(critic, learners.horizons(critic), name), b)

    return evidence


def _inverted_u(env_id: str, learners: Learners) -> Sample | BestOf:
    ms = learners.horizons("multi_step")
    if len(ms) < 3:
        return Sample(np.array([]), "needs at least 3 multi-step horizons")
    return BestOf(
        learners.by_n("multi_step", ms[1:-1], "multi-step"),
        learners.by_n("multi_step", [ms[0], ms[-1]], "multi-step"),
        f"interior n = {ms[1:-1]}; ends n = {ms[0]}, {ms[-1]}",
    )


def _curvature(learners: Learners, critic: str, hs: list[int]) -> np.ndarray:
    """Per run: the mean AUC over the interior horizons minus the mean of the two ends' (> 0: a hump)."""
    interior = np.mean([learners.runs(critic, n) for n in hs[1:-1]], axis=0)
    return interior - (learners.runs(critic, hs[0]) + learners.runs(critic, hs[-1])) / 2


def _model_inverted_u(env_id: str, learners: Learners) -> Sample:
    hs = sorted(set(learners.horizons("multi_step")) & set(learners.horizons("model_free_nstep")))
    if len(hs) < 3:
        return Sample(np.array([]), "needs at least 3 horizons of both the multi-step critic and the n-step return")
    diff = _curvature(learners, "multi_step", hs) - _curvature(learners, "model_free_nstep", hs)
    return Sample(diff, f"interior n = {hs[1:-1]}; ends n = {hs[0]}, {hs[-1]}")


_PLANNING_SENTENCE = (
    "planning with the multi-step model was clearly more effective than model-free baselines, "
    "and outperformed the one-step model except in the Acrobot domain and for small values of "
    "horizon."
)
_ONE_STEP_SENTENCE = (
    "When planning with a one-step model, it was difficult to even outperform model-free learners, unless "
    "when we carefully chose the prediction horizon."
)
_BEST_WHY = (
    "the best n is chosen on the same data: its bounds are Bonferroni-corrected over the horizons, and it must "
    "beat every learner it is compared with"
)
_ABSENCE_WHY = (
    "a claim of absence over n >= 2 (at n = 1 nothing is composed): it holds only where one-step planning is "
    "measurably worse, and an undecided verdict does not contradict it"
)


def _planning_claim(
    claim_id, paper, description, statistic, direction, critics, evidence, scope="all episodes", why=""
):
    return Claim(
        f"planning.{claim_id}",
        "02_planning",
        paper,
        description,
        statistic,
        "run",
        direction,
        _planning(critics, evidence),
        reads=("auc_runs",),
        scope=scope,
        why=why,
    )


PLANNING = (
    _planning_claim(
        "multi_beats_td0",
        _PLANNING_SENTENCE,
        "multi-step planning at its best n beats TD(0)",
        "AUC(multi_step, best n) - AUC(TD(0))",
        ">",
        ("multi_step", "model_free"),
        _best_against("multi_step", "multi-step", "td0"),
        why=_BEST_WHY,
    ),
    _planning_claim(
        "multi_beats_nstep",
        _PLANNING_SENTENCE,
        "multi-step planning beats the n-step return from real experience at the same n",
        "mean over n of AUC(multi_step, n) - AUC(n-step, n)",
        ">",
        ("multi_step", "model_free_nstep"),
        _mean_difference("multi_step", "model_free_nstep", _every),
        why="the n-step return is the model-free counterpart of a horizon-n rollout: the same n, real states and "
        "rewards instead of predicted ones",
    ),
    _planning_claim(
        "multi_beats_best_model_free",
        _PLANNING_SENTENCE,
        "multi-step planning at its best n beats the best model-free learner",
        "AUC(multi_step, best n) - AUC(best of TD(0) and n-step at every n)",
        ">",
        ("multi_step", "model_free", "model_free_nstep"),
        _best_against("multi_step", "multi-step", "model_free"),
        why=_BEST_WHY + "; the best model-free learner is chosen on the same data too",
    ),
    _planning_claim(
        "multi_beats_one_step",
        _PLANNING_SENTENCE,
        "multi-step planning beats one-step planning (reading A: n >= 2; Acrobot n > 3)",
        "mean over n in scope of AUC(multi_step, n) - AUC(one_step, n)",
        ">",
        ("multi_step", "one_step"),
        _mean_difference("multi_step", "one_step", planning_scope),
        scope="reading A (primary)",
        why=planning_scope.__doc__,
    ),
    _planning_claim(
        "multi_beats_one_step.reading_b",
        _PLANNING_SENTENCE,
        "multi-step planning beats one-step planning (reading B: n > 3; Acrobot exempt)",
        "mean over n in scope of AUC(multi_step, n) - AUC(one_step, n)",
        ">",
        ("multi_step", "one_step"),
        _mean_difference("multi_step", "one_step", lambda env_id, hs: planning_scope(env_id, hs, "B")),
        scope="reading B",
        why=planning_scope.__doc__,
    ),
    _planning_claim(
        "one_step_below_td0",
        _ONE_STEP_SENTENCE,
        "one-step planning below TD(0) (mean over n >= 2)",
        "mean over n >= 2 of AUC(one_step, n) - AUC(TD(0))",
        "<",
        ("one_step", "model_free"),
        _mean_difference("one_step", "model_free", _two_or_more),
        why=_ABSENCE_WHY,
    ),
    _planning_claim(
        "one_step_below_nstep",
        _ONE_STEP_SENTENCE,
        "one-step planning below the n-step return at the same n (mean over n >= 2)",
        "mean over n >= 2 of AUC(one_step, n) - AUC(n-step, n)",
        "<",
        ("one_step", "model_free_nstep"),
        _mean_difference("one_step", "model_free_nstep", _two_or_more),
        why=_ABSENCE_WHY,
    ),
    _planning_claim(
        "one_step_best_beats_td0",
        "... unless when we carefully chose the prediction horizon.",
        "one-step planning at its best n beats TD(0)",
        "AUC(one_step, best n) - AUC(TD(0))",
        ">",
        ("one_step", "model_free"),
        _best_against("one_step", "one-step", "td0"),
        why=_BEST_WHY,
    ),
    _planning_claim(
        "one_step_best_beats_best_model_free",
        "... unless when we carefully chose the prediction horizon.",
        "one-step planning at its best n beats the best model-free learner",
        "AUC(one_step, best n) - AUC(best of TD(0) and n-step at every n)",
        ">",
        ("one_step", "model_free", "model_free_nstep"),
        _best_against("one_step", "one-step", "model_free"),
        why=_BEST_WHY + "; the best model-free learner is chosen on the same data too",
    ),
    _planning_claim(
        "inverted_u",
        "We also observed an inverted-U shape with respect to prediction horizon.",
        "multi-step AUC is an inverted U in n",
        "AUC(multi_step, n*) - max(AUC(n_min), AUC(n_max)), n* the best interior horizon",
        ">",
        ("multi_step",),
        _inverted_u,
        why="intersection-union: the best interior n* (Bonferroni over the interior horizons) must beat both ends; "
        "the estimate is the smaller of its two mean differences, not a mean of per-run minima",
    ),
    _planning_claim(
        "inverted_u_beyond_nstep",
        "[not the paper's claim] The paper explains its inverted U by model error: 'for very large prediction "
        "horizon look-aheads can be misleading due to large error'. The n-step return from real experience has "
        "no model and its own trade-off in n.",
        "the multi-step critic's hump in n exceeds the n-step return's",
        "per run: [mean AUC over interior n - mean AUC at the two ends] of multi_step minus that of the n-step return",
        ">",
        ("multi_step", "model_free_nstep"),
        _model_inverted_u,
        why="the curvature of each critic's AUC in n, without choosing a best n, paired by run: what the model adds "
        "to an inverted U that real n-step returns show too (an undecided or contradicted row: the hump is not "
        "specific to the model)",
    ),
)

# The n = 1 control (02_planning's "control_runs": env_id, real, run, auc). At n = 1 the one-step critic
# computes TD(0)'s estimator with learned next state, reward and termination; the variant with all three
# real ("s+r+done") is TD(0), bit for bit. The rule, fixed before the control's data after the fix: it
# passes on a domain when the all-learned critic's mean return AUC is at least TD(0)'s minus
# CONTROL_TOLERANCE of |TD(0)'s|. Where it fails, a comparison of a model-based critic with a
# model-free learner measures the learned parts as well as the model: the verdict that has the
# model-based critic lose ("contradicted" of a ">" claim, "holds" of a "<" one: one-step planning
# below model-free) is "confounded", naming the part whose real counterpart alone recovers the most.
CONTROL_TOLERANCE = 0.10
CONTROL_REAL_ALL = "s+r+done"
CONTROL_PARTS = {"s": "transition model (next state)", "r": "reward model", "done": "termination model"}
MODEL_VS_MODEL_FREE = tuple(
    f"planning.{c}"
    for c in (
        "multi_beats_td0",
        "multi_beats_nstep",
        "multi_beats_best_model_free",
        "one_step_below_td0",
        "one_step_below_nstep",
        "one_step_best_beats_td0",
        "one_step_best_beats_best_model_free",
    )
)


@dataclass(frozen=True)
class ControlResult:
    """A domain's n = 1 control: the all-learned critic's gap to TD(0) as a fraction of |TD(0)|."""

    env_id: str
    fraction: float
    passed: bool
    costliest: str  # the learned part whose real counterpart alone recovers the most
    runs: int

    @property
    def detail(self) -> str:
        how = "passes" if self.passed else "fails"
        text = (
            f"n = 1 control {how}: the one-step critic's return AUC at n = 1 is TD(0)'s {self.fraction:+.1%} of "
            f"|TD(0)'s| ({self.runs} runs; at least -{CONTROL_TOLERANCE:.0%} passes)"
        )
        return text if self.passed else f"{text}; its costliest learned part: {CONTROL_PARTS[self.costliest]}"


def control_results(control_runs: pd.DataFrame) -> dict[str, ControlResult]:
    """The rule above, per domain of ``control_runs``."""
    out = {}
    for env_id, a in control_runs.groupby("env_id"):
        w = wide(a, ["run"], ["real"], "auc", f"control_runs of {env_id}")
        ref = float(w[CONTROL_REAL_ALL].mean())
        fraction = float((w["none"] - w[CONTROL_REAL_ALL]).mean()) / abs(ref)
        costliest = max(CONTROL_PARTS, key=lambda part: float(w[part].mean()))
        out[env_id] = ControlResult(env_id, fraction, fraction >= -CONTROL_TOLERANCE, costliest, len(w))
    return out


def _confound(table: pd.DataFrame, tables: Tables) -> pd.DataFrame:
    """02_planning's rows comparing a model-based critic with model-free learning, with the domain's n = 1
    control in their detail; the verdict that has the model-based critic lose becomes "confounded" where
    the control fails."""
    if "control_runs" not in tables or table.empty:
        return table
    results = control_results(tables["control_runs"])
    table = table.copy()
    for i, r in table.iterrows():
        res = results.get(r["env_id"])
        if r["claim_id"] not in MODEL_VS_MODEL_FREE or res is None:
            continue
        table.at[i, "detail"] = "; ".join(d for d in (r["detail"], res.detail) if isinstance(d, str) and d)
        loses = "contradicted" if r["direction"] == ">" else "holds"
        if r["verdict"] == loses and not res.passed:
            table.at[i, "verdict"], table.at[i, "holds"] = "confounded", False
    return table


# --------------------------------------------------------------------------------------------
# 03_breakout: per seed and held-out episode means ("episode_errors": seed, episode, model, horizon, ...).
# --------------------------------------------------------------------------------------------
BREAKOUT_ENV = "ALE/Breakout-v5"
EARLY = [1, 2, 3]  # "performs well for the first 3 time steps"
TRAINED = 0.5  # a model is trained when its held-out h = 1 error is at most this fraction of copy-last's
BREAKOUT_SENTENCE = (
    "the one-step model performs well for the first 3 time steps, but then becomes inaccurate very "
    "quickly. ... The multi-step models' error is much lower than that of the one-step model, "
    "although the models increase in error slightly as the horizon increases."
)
OBJECTS_SENTENCE = (
    "Rollouts using the one-step model did not accurately capture ball and paddle location ... "
    "the multi-step model accurately predicted the location of the paddle (and sometimes the ball)."
)
Value = Callable[[str, list[int]], np.ndarray]  # (model, horizons) -> per (seed, episode) mean over them
# For "mse" the value is the mean over the horizons of log(error).


def _good_early(log_error: Value, n: int) -> np.ndarray:
    return log_error("copy_last", EARLY) - log_error("one_step", EARLY)


def _degrades(log_error: Value, n: int) -> np.ndarray:
    long = long_horizons(n)
    return (log_error("one_step", long) - log_error("copy_last", long)) - (
        log_error("one_step", EARLY) - log_error("copy_last", EARLY)
    )


def _multi_lower(log_error: Value, n: int) -> np.ndarray:
    return log_error("one_step", long_horizons(n)) - log_error("multi_step", long_horizons(n))


def _grows_slowly(log_error: Value, n: int) -> np.ndarray:
    """The growth of each model's error from h = 1 to h = n in pixel error, not as a ratio (a ratio
    err(n)/err(1) rewards a model whose h = 1 error is worse), scaled by copy-last's error at h = n
    so that every unit weighs alike."""
    mse = lambda m, h: np.exp(log_error(m, [h]))  # noqa: E731
    growth = lambda m: mse(m, n) - mse(m, 1)  # noqa: E731
    return (growth("one_step") - growth("multi_step")) / mse("copy_last", n)


def _paddle_closer(mean: Value, n: int) -> np.ndarray:
    return mean("one_step", long_horizons(n)) - mean("multi_step", long_horizons(n))


def _ball_found_more(mean: Value, n: int) -> np.ndarray:
    return mean("multi_step", long_horizons(n)) - mean("one_step", long_horizons(n))


def trained_table(episodes: pd.DataFrame) -> pd.DataFrame:
    """Per model and seed: held-out error at h = 1 (mean over episodes) over copying the last frame's,
    and whether it reaches ``TRAINED`` (at most half of it)."""
    at1 = episodes[episodes["horizon"] == 1].groupby(["seed", "model"])["mse"].mean().unstack()
    rows = [
        {"model": kind, "seed": seed, "h1_vs_copy_last": at1.loc[seed, kind] / at1.loc[seed, "copy_last"]}
        for kind in ("one_step", "multi_step")
        for seed in at1.index
    ]
    out = pd.DataFrame(rows)
    return out.assign(trained=out["h1_vs_copy_last"] <= TRAINED)


def _breakout_claim(
    claim_id: str,
    description: str,
    statistic: str,
    per_unit: Callable[[Value, int], np.ndarray],
    value: str = "mse",
    paper: str = BREAKOUT_SENTENCE,
    compares: bool = True,
    why: str = "",
) -> Claim:
    """A claim on per (seed, held-out episode) means of ``value`` over sets of horizons; a claim that
    ``compares`` the two models is not testable unless every seed of both passes ``trained_check``."""

    def measure(t: Tables) -> dict[str, Crossed]:
        e = t["episode_errors"]
        if "seed" not in e:
            e = e.assign(seed=0)
        n = int(e["horizon"].max())
        if min(long_horizons(n)) <= max(EARLY):  # the long horizons must not overlap h = 1..3: n >= 6
            return {BREAKOUT_ENV: Crossed(np.empty((0, 0)), blocked=f"needs long horizons beyond h = 3; n = {n}")}
        if value not in e:
            return {BREAKOUT_ENV: Crossed(np.empty((0, 0)), blocked=f"no column {value!r} in the summary")}
        blocked = ""
        if compares:
            check = trained_table(e)
            failed = check[~check["trained"]]
            if len(failed):
                blocked = (
                    "not both models trained: "
                    + ", ".join(
                        f"{r.model} seed {r.seed} h=1 {r.h1_vs_copy_last:.2f}x copy-last" for r in failed.itertuples()
                    )
                    + f" (needs <= {TRAINED})"
                )
        w = wide(e, ["seed", "episode"], ["model", "horizon"], value, "episode_errors")
        lift = np.log if value == "mse" else np.asarray
        values = per_unit(lambda model, hs: lift(w[model][hs].to_numpy()).mean(1), n)
        grid = pd.Series(values, index=w.index).unstack("episode")  # (seeds, episodes)
        detail = f"n = {n}; long horizons {n // 2 + 1}..{n}"
        return {BREAKOUT_ENV: Crossed(grid.to_numpy(), detail, blocked)}

    return Claim(
        f"breakout.{claim_id}",
        "03_breakout",
        paper,
        description,
        statistic,
        "seed x held-out episode",
        ">",
        measure,
        reads=("episode_errors",),
        scope="held-out episodes",
        why=why,
    )


_GATE_WHY = f"compares the two models: not testable unless both are trained (h = 1 error <= {TRAINED}x copy-last)"
BREAKOUT = (
    _breakout_claim(
        "one_step_good_early",
        "one-step model beats copying the last frame at h = 1..3",
        "mean over h = 1..3 of log(copy-last error / one-step error)",
        _good_early,
        compares=False,
    ),
    _breakout_claim(
        "one_step_degrades",
        "one-step error relative to copy-last rises from h = 1..3 to long horizons",
        "mean over h > n/2 of log(one-step / copy-last) minus the same over h = 1..3",
        _degrades,
        compares=False,
    ),
    _breakout_claim(
        "multi_step_lower",
        "multi-step error lower than one-step at long horizons (h > n/2)",
        "mean over h > n/2 of log(one-step error / multi-step error)",
        _multi_lower,
        why=_GATE_WHY,
    ),
    _breakout_claim(
        "multi_step_grows_slowly",
        "multi-step error grows less from h = 1 to h = n than one-step (absolute growth)",
        "[(one-step(n) - one-step(1)) - (multi-step(n) - multi-step(1))] / copy-last(n)",
        _grows_slowly,
        why=(_grows_slowly.__doc__ or "").replace("\n    ", " ") + "; " + _GATE_WHY,
    ),
    _breakout_claim(
        "paddle_multi_closer",
        "multi-step predictions put the paddle closer to where it is (h > n/2)",
        "mean over h > n/2 of one-step minus multi-step paddle error (native pixels)",
        _paddle_closer,
        value="paddle_error",
        paper=OBJECTS_SENTENCE,
        why=_GATE_WHY,
    ),
    _breakout_claim(
        "ball_multi_found_more",
        "multi-step predictions find the ball more often (within 4 native pixels, h > n/2)",
        "mean over h > n/2 of multi-step minus one-step fraction of true balls found within 4 px",
        _ball_found_more,
        value="ball_found_rate",
        paper=OBJECTS_SENTENCE,
        why="a ball counts only near its true position (breakout.objects.FOUND_WITHIN), so copying the last frame "
        "does not find a moving ball; " + _GATE_WHY,
    ),
)


# --------------------------------------------------------------------------------------------
# 05_beyond, not the paper's claims: questions its readers ask next, each stated (statistic, direction,
# rule) before any of its data was computed. Accuracy reads "auc_runs" (01's columns plus observe);
# planning reads "planning_auc_runs" (02's columns). Runs are paired by seed across models and learners.
# --------------------------------------------------------------------------------------------
BEYOND_NOTE = "[not the paper's claim]"
_LOSS_SENTENCE = (
    BEYOND_NOTE + " Is it the model or the loss? A one-step model trained through its own rollouts with the "
    "multi-step loss (the standard remedy: Abbeel et al. 2005, Talvitie 2014, Venkatraman et al. 2015) changes "
    "only the objective of the paper's comparison."
)
_OBSERVE_SENTENCE = (
    BEYOND_NOTE + " Somalwar, Lee, Pappas & Matni (2025) prove for linear systems that a well-specified, fully "
    "observed one-step model has the lower asymptotic error, and that direct multi-step predictors win when "
    "partial observability makes the one-step model misspecified."
)
_CEILING_SENTENCE = (
    BEYOND_NOTE + " Are learned models the bottleneck of Algorithm 1, or is the algorithm? Planning with the "
    "simulator itself (the oracle), and with each learned transition model given the true reward and termination."
)


def _model_log_ratio(worse: str, better: str, observe: str, horizons: Callable[[int], list[int]] = long_horizons):
    """Per run, under ``observe``: mean over the horizons in range of log(AUC ``worse`` / AUC ``better``)
    (all episodes); > 0: ``better`` is the more accurate model."""

    def measure(t: Tables) -> dict[str, Sample]:
        out = {}
        auc = t["auc_runs"]
        auc = auc[(auc["scope"] == SCOPES[0]) & (auc["observe"] == observe)]
        for env_id, a in auc.groupby("env_id"):
            if not {worse, better} <= set(a["model"]):
                out[env_id] = Sample(np.array([]), f"needs {worse} and {better} under {observe}")
                continue
            H = int(a["horizon"].max())
            hs = [h for h in horizons(H) if h in set(a["horizon"])]
            w = wide(a[a["horizon"].isin(hs)], ["run"], ["model", "horizon"], "auc", f"auc_runs of {env_id}")
            ratio = np.log(w[worse][hs].to_numpy() / w[better][hs].to_numpy()).mean(1)
            out[env_id] = Sample(ratio, f"{observe} observations, horizons {hs[0]}..{hs[-1]} of H = {H}")
        return out

    return measure


def _positions_widen(t: Tables) -> dict[str, Sample]:
    """Per run: 01's long-horizon log ratio log(one-step / multi-step) under positions minus under full."""
    full = _model_log_ratio("one_step", "multi_step", "full")(t)
    part = _model_log_ratio("one_step", "multi_step", "positions")(t)
    out = {}
    for env_id in sorted(set(full) & set(part)):
        a, b = part[env_id].values, full[env_id].values
        if len(a) != len(b) or not len(a):
            out[env_id] = Sample(np.array([]), "needs both observation settings for every run")
            continue
        out[env_id] = Sample(a - b, "runs paired by seed: positions minus full")
    return out


def _beyond_accuracy_claim(claim_id, paper, description, statistic, measure, why=""):
    return Claim(
        f"beyond.{claim_id}",
        "05_beyond",
        paper,
        description,
        statistic,
        "run",
        ">",
        measure,
        reads=("auc_runs",),
        why=why,
    )


def _beyond_planning(critics: tuple[str, ...], evidence: Callable[[str, Learners], Sample | BestOf | None]):
    """A planning claim's measure on 05's per-run return AUCs ("planning_auc_runs"); a domain that did not
    run these critics (the oracle's need the simulator in torch) has no row."""

    def measure(t: Tables) -> dict:
        out = {}
        for env_id, learners in planning_learners(t["planning_auc_runs"]).items():
            if learners.has(*critics):
                out[env_id] = evidence(env_id, learners)
        return out

    return measure


def _best_of(a: str, a_name: str, b: str, b_name: str):
    """BestOf: ``a`` at its best n against ``b`` at its best n (model_free: TD(0), no n)."""

    def evidence(env_id: str, learners: Learners) -> BestOf:
        against = (
            {"TD(0)": learners.runs("model_free", 0)}
            if b == "model_free"
            else learners.by_n(b, learners.horizons(b), b_name)
        )
        return BestOf(learners.by_n(a, learners.horizons(a), a_name), against)

    return evidence


def _beyond_planning_claim(claim_id, description, statistic, critics, evidence, paper=_CEILING_SENTENCE, why=""):
    return Claim(
        f"beyond.{claim_id}",
        "05_beyond",
        paper,
        description,
        statistic,
        "run",
        ">",
        _beyond_planning(critics, evidence),
        reads=("planning_auc_runs",),
        why=why,
    )


BEYOND = (
    _beyond_accuracy_claim(
        "unrolled_beats_one_step",
        _LOSS_SENTENCE,
        "unrolled (multi-step loss) more accurate than one-step at long horizons (h > H/2), full observations",
        "mean over h > H/2 of log(AUC one-step / AUC unrolled)",
        _model_log_ratio("one_step", "unrolled", "full"),
        why="with the next row: the unrolled model's long-horizon error lies between the one-step and the "
        "multi-step model's when both hold",
    ),
    _beyond_accuracy_claim(
        "multi_beats_unrolled",
        _LOSS_SENTENCE,
        "multi-step more accurate than unrolled at long horizons (h > H/2), full observations",
        "mean over h > H/2 of log(AUC unrolled / AUC multi-step)",
        _model_log_ratio("unrolled", "multi_step", "full"),
        why="the same loss, another model class: what the multi-step model's n functions add beyond its objective",
    ),
    _beyond_accuracy_claim(
        "positions_widen_gap",
        _OBSERVE_SENTENCE,
        "the multi-step model's long-horizon advantage over one-step is larger under positions than full",
        "log(AUC one-step / AUC multi-step) over h > H/2, positions minus full",
        _positions_widen,
        why="01's long-horizon statistic, per run under each setting; the theory predicts partial observability "
        "favours the direct multi-step predictor",
    ),
    _beyond_accuracy_claim(
        "linear_beats_multi_full",
        _OBSERVE_SENTENCE,
        "a linear one-step model (closed form) more accurate than the multi-step network at long horizons, full",
        "mean over h > H/2 of log(AUC multi-step / AUC linear)",
        _model_log_ratio("multi_step", "linear", "full"),
        why="the fully observed one-step model of the theory; a check made while this package was reviewed found "
        "it far more accurate than every network on Cart Pole (that check's seeds are not these)",
    ),
    _beyond_accuracy_claim(
        "multi_beats_linear_positions",
        _OBSERVE_SENTENCE,
        "the multi-step network more accurate than the linear one-step model at long horizons, positions",
        "mean over h > H/2 of log(AUC linear / AUC multi-step)",
        _model_log_ratio("linear", "multi_step", "positions"),
        why="the theory's prediction when the one-step model is misspecified by hidden velocities",
    ),
    _beyond_planning_claim(
        "multi_beats_unrolled_planning",
        "multi-step planning at its best n beats unrolled planning at its best n",
        "AUC(multi_step, best n) - AUC(unrolled, best n)",
        ("multi_step", "unrolled"),
        _best_of("multi_step", "multi-step", "unrolled", "unrolled"),
        paper=_LOSS_SENTENCE,
        why=_BEST_WHY,
    ),
    _beyond_planning_claim(
        "oracle_beats_td0",
        "Algorithm 1 with the simulator at its best n beats TD(0)",
        "AUC(oracle, best n) - AUC(TD(0))",
        ("oracle", "model_free"),
        _best_of("oracle", "oracle", "model_free", ""),
        why=_BEST_WHY + "; if it does not, no learned model can make Algorithm 1 beat TD(0) at this budget",
    ),
    _beyond_planning_claim(
        "oracle_beats_nstep",
        "Algorithm 1 with the simulator beats the n-step return from real experience at the same n",
        "mean over n of AUC(oracle, n) - AUC(n-step, n)",
        ("oracle", "model_free_nstep"),
        _mean_difference("oracle", "model_free_nstep", _every),
        why="both targets use true transitions; the oracle's actions follow the current policy, the n-step "
        "return's the behaviour policies stored in the buffer",
    ),
    _beyond_planning_claim(
        "oracle_beats_multi",
        "Algorithm 1 with the simulator beats it with the learned multi-step model at the same n",
        "mean over n of AUC(oracle, n) - AUC(multi_step, n)",
        ("oracle", "multi_step"),
        _mean_difference("oracle", "multi_step", _every),
        why="what a perfect model would gain over the multi-step model",
    ),
    _beyond_planning_claim(
        "true_rt_helps_multi",
        "the multi-step critic plans better given the true reward and termination",
        "mean over n of AUC(multi_step_true_rt, n) - AUC(multi_step, n)",
        ("multi_step_true_rt", "multi_step"),
        _mean_difference("multi_step_true_rt", "multi_step", _every),
        why="the learned reward and termination models' share of the gap to the oracle",
    ),
    _beyond_planning_claim(
        "true_rt_helps_one_step",
        "the one-step critic plans better given the true reward and termination",
        "mean over n of AUC(one_step_true_rt, n) - AUC(one_step, n)",
        ("one_step_true_rt", "one_step"),
        _mean_difference("one_step_true_rt", "one_step", _every),
        why="the learned reward and termination models' share of the gap to the oracle",
    ),
)

CLAIMS: tuple[Claim, ...] = THEORY + ACCURACY + PLANNING + BREAKOUT + BEYOND
NOTEBOOKS = ("00_theory", "01_accuracy", "02_planning", "03_breakout", "05_beyond")
PAPER_NOTEBOOKS = NOTEBOOKS[:4]  # the notebooks whose claims are the paper's


def claims_for(notebook: str) -> tuple[Claim, ...]:
    if notebook not in NOTEBOOKS:
        raise ValueError(f"parameter 'notebook' = {notebook!r} is not allowed: expected one of {NOTEBOOKS}")
    return tuple(c for c in CLAIMS if c.notebook == notebook)


def evaluate(notebook: str, tables: Tables, available_only: bool = False, resamples: int = RESAMPLES) -> pd.DataFrame:
    """Every claim of ``notebook`` on its summaries: one row per (claim, domain). A claim whose tables
    are absent gets a "missing" row, or is left out with ``available_only`` (a notebook's section
    that has computed only some of its tables so far). ``resamples``: bootstrap resamples per interval."""
    tables = _Summaries(tables)
    frames = [
        c.evaluate(tables, resamples)
        for c in claims_for(notebook)
        if not available_only or all(name in tables for name in c.reads)
    ]
    frames = [f for f in frames if len(f)]  # a claim with no row here (reading B on Acrobot alone)
    table = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=COLUMNS)
    return _confound(table, tables) if notebook == "02_planning" else table


def check(notebook: str, numbers: bool = False, **tables: pd.DataFrame) -> str:
    """The formatted verdicts of the claims of ``notebook`` that read only the given tables."""
    return format_claims(evaluate(notebook, tables, available_only=True), numbers=numbers)


def format_claims(table: pd.DataFrame, numbers: bool = True) -> str:
    """One line per claim row. ``numbers=False`` leaves out the estimates: stable text for nbval."""
    lines = []
    for r in table.itertuples():
        where = f"[{r.env_id}] " if r.env_id else ""
        scope = f" ({r.scope})" if r.rule == "bootstrap" else ""
        line = f"{r.verdict.upper():<13} {where}{r.description}{scope}"
        if numbers and r.verdict not in ("not testable", "missing"):
            if r.rule == "exact":
                line += f": {r.statistic} = {r.estimate:.3g} ({r.direction} {r.threshold:g})"
            else:
                line += (
                    f": {r.statistic} = {r.estimate:.3g}, {r.level:.1%} CI [{r.low:.3g}, {r.high:.3g}] over "
                    f"{r.runs} {r.unit}s"
                )
        elif numbers:
            line += f": {r.runs} {r.unit}s{'; ' + r.detail if r.detail else ''}"
        lines.append(line)
    return "\n".join(lines)
