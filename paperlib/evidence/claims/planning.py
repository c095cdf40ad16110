"""02_planning's claims on the per-run return AUC ("auc_runs": env_id, critic, horizon, run, auc; model_free at
horizon 0), and its n = 1 control. Runs are paired: run r has the same seed in every learner."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import pandas as pd

from ..verdicts import BestOf, Claim, Sample, Tables, derived, wide

# Equivalence: two learners' return AUCs within 5% of |TD(0)'s mean AUC| on the domain.
MARGIN_OF_TD0 = 0.05
RETURN_AUC = "mean return per episode"  # the paper's area under the return curve, per episode
SMALL_PLANNING_HORIZON = 3  # "small values of horizon" in planning: n <= 3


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

    def margin(self) -> float | None:
        """The equivalence margin of a difference of return AUCs: MARGIN_OF_TD0 of |TD(0)'s mean AUC|."""
        if not self.has("model_free"):
            return None
        return MARGIN_OF_TD0 * abs(float(np.nanmean(self.runs("model_free", 0))))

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
        for env_id, learners in derived(t, "learners", lambda: planning_learners(t["auc_runs"])).items():
            if not learners.has(*critics):
                out[env_id] = Sample(np.array([]), f"needs {', '.join(critics)}")
                continue
            ev = evidence(env_id, learners)
            if ev is not None:
                out[env_id] = ev
        return out

    return measure


def mean_difference(a: str, b: str, scope: Callable[[str, list[int]], list[int]]):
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
        return Sample(diff, f"horizons {hs}", learners.margin())

    return evidence


def _two_or_more(env_id: str, horizons: list[int]) -> list[int]:
    return [h for h in horizons if h >= 2]


def every(env_id: str, horizons: list[int]) -> list[int]:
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
    return Sample(diff, f"interior n = {hs[1:-1]}; ends n = {hs[0]}, {hs[-1]}", learners.margin())


_PLANNING_SENTENCE = (
    "planning with the multi-step model was clearly more effective than model-free baselines, "
    "and outperformed the one-step model except in the Acrobot domain and for small values of "
    "horizon."
)
_ONE_STEP_SENTENCE = (
    "When planning with a one-step model, it was difficult to even outperform model-free learners, unless "
    "when we carefully chose the prediction horizon."
)
BEST_WHY = (
    "the best n is chosen on the same data: its bounds are Bonferroni-corrected over the horizons, and it must "
    "beat every learner it is compared with"
)
_ABSENCE_WHY = (
    "a claim of absence over n >= 2 (at n = 1 nothing is composed): it holds only where one-step planning is "
    "measurably worse, and an undecided verdict does not contradict it"
)


def _planning_claim(
    *, claim_id: str, critics: tuple[str, ...], evidence: Callable[[str, Learners], Sample | BestOf | None], **fields
) -> Claim:
    """A claim on 02's per-run return AUCs, on every domain that ran ``critics``."""
    return Claim(
        claim_id=f"planning.{claim_id}",
        notebook="02_planning",
        unit="run",
        units=RETURN_AUC,
        measure=_planning(critics, evidence),
        reads=("auc_runs",),
        **fields,
    )


PLANNING = (
    _planning_claim(
        claim_id="multi_beats_td0",
        paper=_PLANNING_SENTENCE,
        description="multi-step planning at its best n beats TD(0)",
        statistic="AUC(multi_step, best n) - AUC(TD(0))",
        direction=">",
        critics=("multi_step", "model_free"),
        evidence=_best_against("multi_step", "multi-step", "td0"),
        why=BEST_WHY,
    ),
    _planning_claim(
        claim_id="multi_beats_nstep",
        paper=_PLANNING_SENTENCE,
        description="multi-step planning beats the n-step return from real experience at the same n",
        statistic="mean over n of AUC(multi_step, n) - AUC(n-step, n)",
        direction=">",
        critics=("multi_step", "model_free_nstep"),
        evidence=mean_difference("multi_step", "model_free_nstep", every),
        why="the n-step return is the model-free counterpart of a horizon-n rollout: the same n, real states and "
        "rewards instead of predicted ones",
    ),
    _planning_claim(
        claim_id="multi_beats_best_model_free",
        paper=_PLANNING_SENTENCE,
        description="multi-step planning at its best n beats the best model-free learner",
        statistic="AUC(multi_step, best n) - AUC(best of TD(0) and n-step at every n)",
        direction=">",
        critics=("multi_step", "model_free", "model_free_nstep"),
        evidence=_best_against("multi_step", "multi-step", "model_free"),
        why=BEST_WHY + "; the best model-free learner is chosen on the same data too",
    ),
    _planning_claim(
        claim_id="multi_beats_one_step",
        paper=_PLANNING_SENTENCE,
        description="multi-step planning beats one-step planning (reading A: n >= 2; Acrobot n > 3)",
        statistic="mean over n in scope of AUC(multi_step, n) - AUC(one_step, n)",
        direction=">",
        critics=("multi_step", "one_step"),
        evidence=mean_difference("multi_step", "one_step", planning_scope),
        scope="reading A (primary)",
        why=planning_scope.__doc__,
    ),
    _planning_claim(
        claim_id="multi_beats_one_step.reading_b",
        paper=_PLANNING_SENTENCE,
        description="multi-step planning beats one-step planning (reading B: n > 3; Acrobot exempt)",
        statistic="mean over n in scope of AUC(multi_step, n) - AUC(one_step, n)",
        direction=">",
        critics=("multi_step", "one_step"),
        evidence=mean_difference("multi_step", "one_step", lambda env_id, hs: planning_scope(env_id, hs, "B")),
        scope="reading B",
        why=planning_scope.__doc__,
    ),
    _planning_claim(
        claim_id="one_step_below_td0",
        paper=_ONE_STEP_SENTENCE,
        description="one-step planning below TD(0) (mean over n >= 2)",
        statistic="mean over n >= 2 of AUC(one_step, n) - AUC(TD(0))",
        direction="<",
        critics=("one_step", "model_free"),
        evidence=mean_difference("one_step", "model_free", _two_or_more),
        why=_ABSENCE_WHY,
    ),
    _planning_claim(
        claim_id="one_step_below_nstep",
        paper=_ONE_STEP_SENTENCE,
        description="one-step planning below the n-step return at the same n (mean over n >= 2)",
        statistic="mean over n >= 2 of AUC(one_step, n) - AUC(n-step, n)",
        direction="<",
        critics=("one_step", "model_free_nstep"),
        evidence=mean_difference("one_step", "model_free_nstep", _two_or_more),
        why=_ABSENCE_WHY,
    ),
    _planning_claim(
        claim_id="one_step_best_beats_td0",
        paper="... unless when we carefully chose the prediction horizon.",
        description="one-step planning at its best n beats TD(0)",
        statistic="AUC(one_step, best n) - AUC(TD(0))",
        direction=">",
        critics=("one_step", "model_free"),
        evidence=_best_against("one_step", "one-step", "td0"),
        why=BEST_WHY,
    ),
    _planning_claim(
        claim_id="one_step_best_beats_best_model_free",
        paper="... unless when we carefully chose the prediction horizon.",
        description="one-step planning at its best n beats the best model-free learner",
        statistic="AUC(one_step, best n) - AUC(best of TD(0) and n-step at every n)",
        direction=">",
        critics=("one_step", "model_free", "model_free_nstep"),
        evidence=_best_against("one_step", "one-step", "model_free"),
        why=BEST_WHY + "; the best model-free learner is chosen on the same data too",
    ),
    _planning_claim(
        claim_id="inverted_u",
        paper="We also observed an inverted-U shape with respect to prediction horizon.",
        description="multi-step AUC is an inverted U in n",
        statistic="AUC(multi_step, n*) - max(AUC(n_min), AUC(n_max)), n* the best interior horizon",
        direction=">",
        critics=("multi_step",),
        evidence=_inverted_u,
        why="intersection-union: the best interior n* (Bonferroni over the interior horizons) must beat both ends; "
        "the estimate is the smaller of its two mean differences, not a mean of per-run minima",
    ),
    _planning_claim(
        claim_id="inverted_u_beyond_nstep",
        paper="[not the paper's claim] The paper explains its inverted U by model error: 'for very large prediction "
        "horizon look-aheads can be misleading due to large error'. The n-step return from real experience has "
        "no model and its own trade-off in n.",
        description="the multi-step critic's hump in n exceeds the n-step return's",
        statistic="per run: [mean AUC over interior n - mean AUC at the two ends] of multi_step minus that of the "
        "n-step return",
        direction=">",
        critics=("multi_step", "model_free_nstep"),
        evidence=_model_inverted_u,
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


def confound(table: pd.DataFrame, tables: Tables) -> pd.DataFrame:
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
