"""05_beyond's claims, not the paper's: questions its readers ask next, each stated (statistic, direction, rule)
before any of its data was computed. Accuracy reads "auc_runs" (01's columns plus observe); planning reads
"planning_auc_runs" (02's columns). Runs are paired by seed across models and learners."""

from __future__ import annotations

from typing import Callable

import numpy as np

from ..verdicts import BestOf, Claim, Sample, Tables, wide
from .accuracy import MARGIN, SCOPES, long_horizons
from .planning import BEST_WHY, RETURN_AUC, Learners, every, mean_difference, planning_learners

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
            out[env_id] = Sample(ratio, f"{observe} observations, horizons {hs[0]}..{hs[-1]} of H = {H}", MARGIN)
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
        out[env_id] = Sample(a - b, "runs paired by seed: positions minus full", MARGIN)
    return out


def _beyond_accuracy_claim(
    *, claim_id: str, measure: Callable[[Tables], dict[str, Sample]], units: str = "ln(error AUC ratio)", **fields
) -> Claim:
    """A claim on 05's per-run accuracy AUCs ("auc_runs": 01's columns plus observe)."""
    return Claim(
        claim_id=f"beyond.{claim_id}",
        notebook="05_beyond",
        unit="run",
        units=units,
        direction=">",
        measure=measure,
        reads=("auc_runs",),
        **fields,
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


def _beyond_planning_claim(
    *,
    claim_id: str,
    critics: tuple[str, ...],
    evidence: Callable[[str, Learners], Sample | BestOf | None],
    paper: str = _CEILING_SENTENCE,
    **fields,
) -> Claim:
    """A claim on 05's per-run return AUCs ("planning_auc_runs": 02's columns)."""
    return Claim(
        claim_id=f"beyond.{claim_id}",
        notebook="05_beyond",
        paper=paper,
        unit="run",
        units=RETURN_AUC,
        direction=">",
        measure=_beyond_planning(critics, evidence),
        reads=("planning_auc_runs",),
        **fields,
    )


BEYOND = (
    _beyond_accuracy_claim(
        claim_id="unrolled_beats_one_step",
        paper=_LOSS_SENTENCE,
        description="unrolled (multi-step loss) more accurate than one-step at long horizons (h > H/2), "
        "full observations",
        statistic="mean over h > H/2 of log(AUC one-step / AUC unrolled)",
        measure=_model_log_ratio("one_step", "unrolled", "full"),
        why="with the next row: the unrolled model's long-horizon error lies between the one-step and the "
        "multi-step model's when both hold",
    ),
    _beyond_accuracy_claim(
        claim_id="multi_beats_unrolled",
        paper=_LOSS_SENTENCE,
        description="multi-step more accurate than unrolled at long horizons (h > H/2), full observations",
        statistic="mean over h > H/2 of log(AUC unrolled / AUC multi-step)",
        measure=_model_log_ratio("unrolled", "multi_step", "full"),
        why="the same loss, another model class: what the multi-step model's n functions add beyond its objective",
    ),
    _beyond_accuracy_claim(
        claim_id="positions_widen_gap",
        paper=_OBSERVE_SENTENCE,
        description="the multi-step model's long-horizon advantage over one-step is larger under positions than full",
        statistic="log(AUC one-step / AUC multi-step) over h > H/2, positions minus full",
        measure=_positions_widen,
        units="difference of ln(error AUC ratio)",
        why="01's long-horizon statistic, per run under each setting; the theory predicts partial observability "
        "favours the direct multi-step predictor",
    ),
    _beyond_accuracy_claim(
        claim_id="linear_beats_multi_full",
        paper=_OBSERVE_SENTENCE,
        description="a linear one-step model (closed form) more accurate than the multi-step network at long "
        "horizons, full",
        statistic="mean over h > H/2 of log(AUC multi-step / AUC linear)",
        measure=_model_log_ratio("multi_step", "linear", "full"),
        why="the fully observed one-step model of the theory; a check made while this package was reviewed found "
        "it far more accurate than every network on Cart Pole (that check's seeds are not these)",
    ),
    _beyond_accuracy_claim(
        claim_id="multi_beats_linear_positions",
        paper=_OBSERVE_SENTENCE,
        description="the multi-step network more accurate than the linear one-step model at long horizons, positions",
        statistic="mean over h > H/2 of log(AUC linear / AUC multi-step)",
        measure=_model_log_ratio("linear", "multi_step", "positions"),
        why="the theory's prediction when the one-step model is misspecified by hidden velocities",
    ),
    _beyond_planning_claim(
        claim_id="multi_beats_unrolled_planning",
        description="multi-step planning at its best n beats unrolled planning at its best n",
        statistic="AUC(multi_step, best n) - AUC(unrolled, best n)",
        critics=("multi_step", "unrolled"),
        evidence=_best_of("multi_step", "multi-step", "unrolled", "unrolled"),
        paper=_LOSS_SENTENCE,
        why=BEST_WHY,
    ),
    _beyond_planning_claim(
        claim_id="oracle_beats_td0",
        description="Algorithm 1 with the simulator at its best n beats TD(0)",
        statistic="AUC(oracle, best n) - AUC(TD(0))",
        critics=("oracle", "model_free"),
        evidence=_best_of("oracle", "oracle", "model_free", ""),
        why=BEST_WHY + "; if it does not, no learned model can make Algorithm 1 beat TD(0) at this budget",
    ),
    _beyond_planning_claim(
        claim_id="oracle_beats_nstep",
        description="Algorithm 1 with the simulator beats the n-step return from real experience at the same n",
        statistic="mean over n of AUC(oracle, n) - AUC(n-step, n)",
        critics=("oracle", "model_free_nstep"),
        evidence=mean_difference("oracle", "model_free_nstep", every),
        why="both targets use true transitions; the oracle's actions follow the current policy, the n-step "
        "return's the behaviour policies stored in the buffer",
    ),
    _beyond_planning_claim(
        claim_id="oracle_beats_multi",
        description="Algorithm 1 with the simulator beats it with the learned multi-step model at the same n",
        statistic="mean over n of AUC(oracle, n) - AUC(multi_step, n)",
        critics=("oracle", "multi_step"),
        evidence=mean_difference("oracle", "multi_step", every),
        why="what a perfect model would gain over the multi-step model",
    ),
    _beyond_planning_claim(
        claim_id="true_rt_helps_multi",
        description="the multi-step critic plans better given the true reward and termination",
        statistic="mean over n of AUC(multi_step_true_rt, n) - AUC(multi_step, n)",
        critics=("multi_step_true_rt", "multi_step"),
        evidence=mean_difference("multi_step_true_rt", "multi_step", every),
        why="the learned reward and termination models' share of the gap to the oracle",
    ),
    _beyond_planning_claim(
        claim_id="true_rt_helps_one_step",
        description="the one-step critic plans better given the true reward and termination",
        statistic="mean over n of AUC(one_step_true_rt, n) - AUC(one_step, n)",
        critics=("one_step_true_rt", "one_step"),
        evidence=mean_difference("one_step_true_rt", "one_step", every),
        why="the learned reward and termination models' share of the gap to the oracle",
    ),
)
