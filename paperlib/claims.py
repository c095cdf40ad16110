"""The paper's claims as data: one statistic per unit, a bootstrap interval, a rule fixed before any data.

Each ``Claim`` names the sentence of the paper it tests, the notebook and scope it reads, the
statistic computed once per independent unit (a run, a held-out episode), the paper's direction and
the decision rule. ``evaluate`` turns a notebook's per-unit summaries into one row per (claim,
domain) with the same columns for every notebook, and ``format_claims`` prints them.

Decision rule ("bootstrap"): the 95% BCa bootstrap interval over units of the statistic's mean
(``paperlib.stats.bootstrap_ci``; Bonferroni-widened where the statistic picks the best of k
horizons from the same data). The claim *holds* when the interval lies on the paper's side of the
threshold (zero), is *contradicted* when it lies on the other side, and is *undecided* when it
contains the threshold. Fewer than ``MIN_UNITS`` units: *not testable*. Rule "exact" (the theory
notebook's exact arithmetic): the largest (or smallest) value over the units against a tolerance.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np
import pandas as pd
from scipy import stats as sps

from .stats import LEVEL, bootstrap_ci, seed_of

MIN_UNITS = 3  # a bootstrap over fewer units is not an interval estimate
VERDICTS = ("holds", "undecided", "contradicted", "not testable", "missing")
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
SMALL_PLANNING_HORIZON = 3  # Acrobot's "small values of horizon" in planning: n <= 3


@dataclass(frozen=True)
class Sample:
    """One domain's evidence for a claim: the statistic's value per unit, and how it was chosen."""

    values: np.ndarray
    detail: str = ""
    comparisons: int = 1  # the statistic is the best of this many candidates: Bonferroni over them


Tables = Mapping[str, pd.DataFrame]


@dataclass(frozen=True)
class Claim:
    claim_id: str
    notebook: str
    paper: str  # the paper's sentence (quoted), or in brackets the section or step of its argument
    description: str  # the claim as tested here
    statistic: str  # computed once per unit
    unit: str  # what the interval resamples
    direction: str  # ">" or "<": the side of ``threshold`` the paper's claim puts the statistic on
    measure: Callable[[Tables], dict[str, Sample]] = field(repr=False)
    reads: tuple[str, ...] = ()  # the summary tables ``measure`` reads
    scope: str = "all episodes"
    rule: str = "bootstrap"  # or "exact"
    threshold: float = 0.0
    why: str = ""  # why this statistic, scope or range

    def evaluate(self, tables: Tables) -> pd.DataFrame:
        """One row per domain; one row with verdict "missing" if a table it reads is absent."""
        absent = [name for name in self.reads if name not in tables]
        if absent:
            row = {c: np.nan for c in COLUMNS} | self._row("", Sample(np.array([])))
            rows = [{**row, "verdict": "missing", "detail": f"no results: {', '.join(absent)}"}]
        else:
            rows = [self._row(env_id, sample) for env_id, sample in self.measure(tables).items()]
        return pd.DataFrame(rows, columns=COLUMNS)

    def _row(self, env_id: str, s: Sample) -> dict:
        v = np.asarray(s.values, dtype=float)
        # An exact check counts an infinite value (e.g. no fixed point) against the claim.
        v = v[~np.isnan(v)] if self.rule == "exact" else v[np.isfinite(v)]
        base = {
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
            "runs": len(v),
            "detail": s.detail,
            "why": self.why,
            "paper": self.paper,
        }
        if self.rule == "exact":
            if len(v) == 0:
                return {
                    **base,
                    "level": np.nan,
                    "estimate": np.nan,
                    "low": np.nan,
                    "high": np.nan,
                    "verdict": "not testable",
                    "holds": False,
                }
            est = float(v.max() if self.direction == "<" else v.min())
            ok = est < self.threshold if self.direction == "<" else est > self.threshold
            return {
                **base,
                "level": np.nan,
                "estimate": est,
                "low": est,
                "high": est,
                "verdict": "holds" if ok else "contradicted",
                "holds": bool(ok),
            }
        level = 1 - (1 - LEVEL) / s.comparisons
        est, low, high = bootstrap_ci(v, level=level, seed=seed_of(self.claim_id, env_id))
        if len(v) < MIN_UNITS:
            low = high = np.nan
        verdict = decide(low, high, self.direction, self.threshold, len(v))
        return {
            **base,
            "level": level,
            "estimate": est,
            "low": low,
            "high": high,
            "verdict": verdict,
            "holds": verdict == "holds",
        }


def decide(low: float, high: float, direction: str, threshold: float, units: int) -> str:
    """The rule: holds when the interval lies on the paper's side of the threshold."""
    if units < MIN_UNITS or not (np.isfinite(low) and np.isfinite(high)):
        return "not testable"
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
        wide = a[a["horizon"].isin(hs)].pivot_table(index="run", columns=["model", "horizon"], values="auc")
        if not hs:
            out[env_id] = Sample(np.array([]), f"no horizon in range at H = {H}")
            continue
        ratio = np.log(wide["one_step"][hs].to_numpy() / wide["multi_step"][hs].to_numpy()).mean(1)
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
# --------------------------------------------------------------------------------------------
def _planning_tables(auc: pd.DataFrame):
    for env_id, a in auc.groupby("env_id"):
        table = a.pivot_table(index="run", columns=["critic", "horizon"], values="auc")
        hs = {c: sorted(h for cc, h in table.columns if cc == c) for c in {c for c, _ in table.columns}}
        yield env_id, table, hs


def _multi_vs_model_free(t: Tables) -> dict[str, Sample]:
    out = {}
    for env_id, table, hs in _planning_tables(t["auc_runs"]):
        ms = hs.get("multi_step", [])
        if not ms or "model_free" not in hs:
            out[env_id] = Sample(np.array([]), "needs multi_step and model_free")
            continue
        best = max(ms, key=lambda h: table[("multi_step", h)].mean())
        out[env_id] = Sample(
            (table[("multi_step", best)] - table[("model_free", 0)]).to_numpy(),
            f"best multi-step n = {best} of {ms}",
            comparisons=len(ms),
        )
    return out


def planning_scope(env_id: str, horizons: list[int]) -> list[int]:
    """Horizons where multi-step and one-step planning are compared: n >= 2 (at n = 1 both plan with the
    same one-step estimator), and on Acrobot n > 3 (the paper's exception at small horizons)."""
    lowest = SMALL_PLANNING_HORIZON + 1 if env_id.startswith("Acrobot") else 2
    return [h for h in horizons if h >= lowest]


def _multi_vs_one(t: Tables) -> dict[str, Sample]:
    out = {}
    for env_id, table, hs in _planning_tables(t["auc_runs"]):
        scope = planning_scope(env_id, sorted(set(hs.get("multi_step", [])) & set(hs.get("one_step", []))))
        if not scope:
            out[env_id] = Sample(np.array([]), "no horizon in scope")
            continue
        diff = np.mean([table[("multi_step", h)] - table[("one_step", h)] for h in scope], axis=0)
        out[env_id] = Sample(diff, f"horizons {scope}")
    return out


def _one_vs_model_free(t: Tables) -> dict[str, Sample]:
    out = {}
    for env_id, table, hs in _planning_tables(t["auc_runs"]):
        os_ = hs.get("one_step", [])
        if not os_ or "model_free" not in hs:
            out[env_id] = Sample(np.array([]), "needs one_step and model_free")
            continue
        diff = np.mean([table[("one_step", h)] - table[("model_free", 0)] for h in os_], axis=0)
        out[env_id] = Sample(diff, f"horizons {os_}")
    return out


def _inverted_u(t: Tables) -> dict[str, Sample]:
    out = {}
    for env_id, table, hs in _planning_tables(t["auc_runs"]):
        ms = hs.get("multi_step", [])
        interior = ms[1:-1]
        if not interior:
            out[env_id] = Sample(np.array([]), "needs at least 3 multi-step horizons")
            continue
        best = max(interior, key=lambda h: table[("multi_step", h)].mean())  # noqa: B023 (used at once)
        col = lambda h: table[("multi_step", h)].to_numpy()  # noqa: E731, B023 (used at once)
        out[env_id] = Sample(
            np.minimum(col(best) - col(ms[0]), col(best) - col(ms[-1])),
            f"best interior n* = {best}; ends n = {ms[0]}, {ms[-1]}",
            comparisons=len(interior),
        )
    return out


_PLANNING_SENTENCE = (
    "planning with the multi-step model was clearly more effective than model-free baselines, "
    "and outperformed the one-step model except in the Acrobot domain and for small values of "
    "horizon."
)
PLANNING = (
    Claim(
        "planning.multi_beats_model_free",
        "02_planning",
        _PLANNING_SENTENCE,
        "multi-step planning beats model-free",
        "AUC(multi_step, best n) - AUC(model_free)",
        "run",
        ">",
        _multi_vs_model_free,
        reads=("auc_runs",),
        why="the best n is picked from the same data: Bonferroni over the horizons",
    ),
    Claim(
        "planning.multi_beats_one_step",
        "02_planning",
        _PLANNING_SENTENCE,
        "multi-step planning beats one-step planning (n >= 2; Acrobot n > 3)",
        "mean over n in scope of AUC(multi_step, n) - AUC(one_step, n)",
        "run",
        ">",
        _multi_vs_one,
        reads=("auc_runs",),
        why=planning_scope.__doc__,
    ),
    Claim(
        "planning.one_step_below_model_free",
        "02_planning",
        "When planning with a one-step model, it was difficult to even outperform model-free learners, unless "
        "when we carefully chose the prediction horizon.",
        "one-step planning below model-free (mean over horizons)",
        "mean over n of AUC(one_step, n) - AUC(model_free)",
        "run",
        "<",
        _one_vs_model_free,
        reads=("auc_runs",),
        why="the paper's sentence is a claim of absence: an undecided verdict does not contradict it, an interval "
        "above zero does; it holds only where one-step planning is measurably worse",
    ),
    Claim(
        "planning.inverted_u",
        "02_planning",
        "We also observed an inverted-U shape with respect to prediction horizon.",
        "multi-step AUC is an inverted U in n",
        "min(AUC(n*) - AUC(n_min), AUC(n*) - AUC(n_max)), n* the best interior horizon",
        "run",
        ">",
        _inverted_u,
        reads=("auc_runs",),
        why="n* is picked from the same data: Bonferroni over the interior horizons",
    ),
)


# --------------------------------------------------------------------------------------------
# 03_breakout: per seed and held-out episode mean errors ("episode_errors": seed, episode, model, horizon, ...).
# --------------------------------------------------------------------------------------------
BREAKOUT_ENV = "ALE/Breakout-v5"
EARLY = [1, 2, 3]  # "performs well for the first 3 time steps"
BREAKOUT_SENTENCE = (
    "the one-step model performs well for the first 3 time steps, but then becomes inaccurate very "
    "quickly. ... The multi-step models' error is much lower than that of the one-step model, "
    "although the models increase in error slightly as the horizon increases."
)
OBJECTS_SENTENCE = (
    "Rollouts using the one-step model did not accurately capture ball and paddle location ... "
    "the multi-step model accurately predicted the location of the paddle (and sometimes the ball)."
)
LogError = Callable[[str, list[int]], np.ndarray]  # (model, horizons) -> per episode mean (log) value


def _good_early(log_error: LogError, n: int) -> np.ndarray:
    return log_error("copy_last", EARLY) - log_error("one_step", EARLY)


def _degrades(log_error: LogError, n: int) -> np.ndarray:
    long = long_horizons(n)
    return (log_error("one_step", long) - log_error("copy_last", long)) - (
        log_error("one_step", EARLY) - log_error("copy_last", EARLY)
    )


def _multi_lower(log_error: LogError, n: int) -> np.ndarray:
    return log_error("one_step", long_horizons(n)) - log_error("multi_step", long_horizons(n))


def _grows_slowly(log_error: LogError, n: int) -> np.ndarray:
    return (log_error("one_step", [n]) - log_error("one_step", [1])) - (
        log_error("multi_step", [n]) - log_error("multi_step", [1])
    )


def _paddle_closer(mean: LogError, n: int) -> np.ndarray:
    return mean("one_step", long_horizons(n)) - mean("multi_step", long_horizons(n))


def _ball_found_more(mean: LogError, n: int) -> np.ndarray:
    return mean("multi_step", long_horizons(n)) - mean("one_step", long_horizons(n))


def _breakout_claim(
    claim_id: str,
    description: str,
    statistic: str,
    per_episode: Callable[[LogError, int], np.ndarray],
    value: str = "mse",
    paper: str = BREAKOUT_SENTENCE,
) -> Claim:
    """A claim on per-episode means of ``value`` (``mse``: of its log) over sets of horizons."""

    def measure(t: Tables) -> dict[str, Sample]:
        e = t["episode_errors"]
        n = int(e["horizon"].max())
        if min(long_horizons(n)) <= max(EARLY):  # the long horizons must not overlap h = 1..3: n >= 6
            return {BREAKOUT_ENV: Sample(np.array([]), f"needs long horizons beyond h = {max(EARLY)}; n = {n}")}
        if value not in e:
            return {BREAKOUT_ENV: Sample(np.array([]), f"no column {value!r} in the summary")}
        # The statistic per (seed, episode), then its mean over the seeds: one value per held-out episode.
        keys = ["seed", "episode"] if "seed" in e else ["episode"]
        wide = e.pivot_table(index=keys, columns=["model", "horizon"], values=value, dropna=False)
        lift = np.log if value == "mse" else np.asarray
        values = per_episode(lambda model, hs: lift(wide[model][hs].to_numpy()).mean(1), n)
        values = pd.Series(values, index=wide.index).groupby(level="episode").mean().to_numpy()
        seeds = e["seed"].nunique() if "seed" in e else 1
        return {BREAKOUT_ENV: Sample(values, f"n = {n}; long horizons {n // 2 + 1}..{n}; mean over {seeds} seed(s)")}

    return Claim(
        f"breakout.{claim_id}",
        "03_breakout",
        paper,
        description,
        statistic,
        "held-out episode",
        ">",
        measure,
        reads=("episode_errors",),
        scope="held-out episodes",
    )


BREAKOUT = (
    _breakout_claim(
        "one_step_good_early",
        "one-step model beats copying the last frame at h = 1..3",
        "mean over h = 1..3 of log(copy-last error / one-step error)",
        _good_early,
    ),
    _breakout_claim(
        "one_step_degrades",
        "one-step error relative to copy-last rises from h = 1..3 to long horizons",
        "mean over h > n/2 of log(one-step / copy-last) minus the same over h = 1..3",
        _degrades,
    ),
    _breakout_claim(
        "multi_step_lower",
        "multi-step error lower than one-step at long horizons (h > n/2)",
        "mean over h > n/2 of log(one-step error / multi-step error)",
        _multi_lower,
    ),
    _breakout_claim(
        "multi_step_grows_slowly",
        "multi-step error grows less from h = 1 to h = n than one-step",
        "log(one-step(n) / one-step(1)) - log(multi-step(n) / multi-step(1))",
        _grows_slowly,
    ),
    _breakout_claim(
        "paddle_multi_closer",
        "multi-step predictions put the paddle closer to where it is (h > n/2)",
        "mean over h > n/2 of one-step minus multi-step paddle error (native pixels)",
        _paddle_closer,
        value="paddle_error",
        paper=OBJECTS_SENTENCE,
    ),
    _breakout_claim(
        "ball_multi_found_more",
        "multi-step predictions show the ball more often (h > n/2)",
        "mean over h > n/2 of multi-step minus one-step fraction of true balls found in the prediction",
        _ball_found_more,
        value="ball_found_rate",
        paper=OBJECTS_SENTENCE,
    ),
)

CLAIMS: tuple[Claim, ...] = THEORY + ACCURACY + PLANNING + BREAKOUT
NOTEBOOKS = ("00_theory", "01_accuracy", "02_planning", "03_breakout")


def claims_for(notebook: str) -> tuple[Claim, ...]:
    if notebook not in NOTEBOOKS:
        raise ValueError(f"parameter 'notebook' = {notebook!r} is not allowed: expected one of {NOTEBOOKS}")
    return tuple(c for c in CLAIMS if c.notebook == notebook)


def evaluate(notebook: str, tables: Tables, available_only: bool = False) -> pd.DataFrame:
    """Every claim of ``notebook`` on its summaries: one row per (claim, domain). A claim whose tables
    are absent gets a "missing" row, or is left out with ``available_only`` (a notebook's section
    that has computed only some of its tables so far)."""
    frames = [
        c.evaluate(tables)
        for c in claims_for(notebook)
        if not available_only or all(name in tables for name in c.reads)
    ]
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=COLUMNS)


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


# --------------------------------------------------------------------------------------------
# The rules used before this module, kept so that every changed verdict is shown beside its old one.
# --------------------------------------------------------------------------------------------
def _t_interval(v: np.ndarray, level: float) -> tuple[float, float, float]:
    m = float(np.mean(v))
    if len(v) < 2:
        return m, np.nan, np.nan
    half = float(sps.t.ppf((1 + level) / 2, len(v) - 1) * np.std(v, ddof=1) / np.sqrt(len(v)))
    return m, m - half, m + half


def previous_verdicts(notebook: str, tables: Tables) -> pd.DataFrame:
    """The verdicts of the rules these claims replaced, by claim_id and domain (columns ``rule`` and
    ``verdict``: holds / does not hold).

    01_accuracy, rule 1 (first results): paired per-horizon t intervals of one-step AUC minus
    multi-step AUC, all episodes; "long horizons" holds when the difference is significantly
    positive at every h > H/2; Acrobot's short horizons hold when it is significantly negative at
    h = 1. Rule 2 (adopted after rule 1's results were seen): "long horizons" holds when it is
    significant at a majority of h > H/2 and against at none, tested on all episodes and on the
    second half. 02_planning, rule 1 (issue 8): the same statistics as now with t intervals, and
    "one-step does not beat model-free" holding unless its interval lies above zero.
    """
    rows = []
    if notebook == "01_accuracy":
        auc = tables["auc_runs"]
        for scope in SCOPES:
            tag = "all" if scope == "all episodes" else "second_half"
            for env_id, a in auc[auc["scope"] == scope].groupby("env_id"):
                wide = a.pivot_table(index="run", columns=["model", "horizon"], values="auc")
                H = int(a["horizon"].max())
                sig = {}
                for h in sorted(set(a["horizon"])):
                    _, lo, hi = _t_interval((wide[("one_step", h)] - wide[("multi_step", h)]).to_numpy(), LEVEL)
                    sig[h] = 1 if lo > 0 else -1 if hi < 0 else 0
                long = [sig[h] for h in long_horizons(H)]
                if scope == "all episodes":
                    rows.append(
                        {
                            "claim_id": f"accuracy.long_horizon.{tag}",
                            "env_id": env_id,
                            "rule": "1: significant at every h > H/2",
                            "held": all(s == 1 for s in long),
                        }
                    )
                rows.append(
                    {
                        "claim_id": f"accuracy.long_horizon.{tag}",
                        "env_id": env_id,
                        "rule": "2: significant at a majority of h > H/2, against at none",
                        "held": sum(s == 1 for s in long) > len(long) / 2 and not any(s == -1 for s in long),
                    }
                )
                if env_id.startswith("Acrobot"):
                    rows.append(
                        {
                            "claim_id": f"accuracy.acrobot_short.{tag}",
                            "env_id": env_id,
                            "rule": "1-2: one-step significantly better at h = 1",
                            "held": sig[1] == -1,
                        }
                    )
    elif notebook == "02_planning":
        for claim, holds_if in (
            (PLANNING[0], "above"),
            (PLANNING[1], "above"),
            (PLANNING[2], "not above"),
            (PLANNING[3], "above"),
        ):
            for env_id, s in claim.measure(tables).items():
                if len(s.values) < 2:
                    continue
                _, lo, _ = _t_interval(np.asarray(s.values, float), 1 - (1 - LEVEL) / s.comparisons)
                rows.append(
                    {
                        "claim_id": claim.claim_id,
                        "env_id": env_id,
                        "rule": "1: t interval" + ("; holds unless above 0" if holds_if == "not above" else ""),
                        "held": bool(lo > 0) if holds_if == "above" else not lo > 0,
                    }
                )
    out = pd.DataFrame(rows, columns=["claim_id", "env_id", "rule", "held"])
    out["verdict"] = np.where(out["held"].astype(bool), "holds", "does not hold")
    return out.drop(columns="held")
