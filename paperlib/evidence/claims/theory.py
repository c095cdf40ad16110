"""00_theory's claims: exact checks on the theory tables."""

from __future__ import annotations

from ..verdicts import Claim, Sample, Tables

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


def _theory(*, claim_id: str, reads: str, **fields) -> Claim:
    """A claim checked in exact arithmetic on one of 00's tables."""
    return Claim(
        claim_id=f"theory.{claim_id}",
        notebook="00_theory",
        reads=(reads,),
        scope="exact arithmetic",
        rule="exact",
        **fields,
    )


THEORY = (
    _theory(
        claim_id="deterministic_decomposition",
        paper="(Section 3.2) the multi-step decomposition equals the composition T^n(s, s', pi) in a deterministic MDP",
        description="deterministic MDPs: multi-step decomposition = composition",
        statistic="max |decomposition - composition|",
        unit="approximation x horizon",
        direction="<",
        threshold=EXACT_TOL,
        measure=_composition_deterministic,
        reads="composition_summary",
    ),
    _theory(
        claim_id="sequence_probabilities",
        paper="(Section 3.2) Pr(a_0..a_{n-1} | s, pi) is a distribution over action sequences",
        description="Pr(a_0..a_n-1 | s, pi) sums to 1 over action sequences",
        statistic="max |sum - 1|",
        unit="kappa x approximation x horizon",
        direction="<",
        threshold=EXACT_TOL,
        measure=_probabilities,
        reads="composition_summary",
    ),
    _theory(
        claim_id="stochastic_gap",
        paper="(Section 3.2) the decomposition is an approximation ('≈') when T is stochastic",
        description="stochastic MDPs: a deterministic-model decomposition has a gap at every kappa > 0",
        statistic="smallest over kappa > 0 of the largest TV gap (mean over MDPs)",
        unit="kappa",
        direction=">",
        threshold=1e-6,
        measure=_stochastic_gap,
        reads="composition_summary",
    ),
    _theory(
        claim_id="exact_joint",
        paper="(Section 3.2) keeping the joint Pr(sequence, s_i | s) makes the sum exact",
        description="the sum over action sequences is exact with the joint kept",
        statistic="max |diff|",
        unit="kappa x horizon",
        direction="<",
        threshold=EXACT_TOL,
        measure=_exact_joint,
        reads="composition_summary",
    ),
    _theory(
        claim_id="compounding_bound",
        paper="(Section 1) errors of a composed one-step model compound: e_n <= eps sum K^i",
        description="composed one-step error <= eps * sum_{i<n} K^i",
        statistic="max (error - bound)",
        unit="system x horizon",
        direction="<",
        threshold=1e-15,
        measure=_within_bound,
        reads="compounding_error",
    ),
    _theory(
        claim_id="composed_exceeds_direct",
        paper="(Section 1) a composed one-step model is worse than direct n-step models of the same one-step error",
        description="composed one-step error > direct models' error at the largest horizon",
        statistic="one-step error - multi-step error",
        unit="system",
        direction=">",
        threshold=0.0,
        measure=_composed_exceeds,
        reads="compounding_error",
    ),
    _theory(
        claim_id="gamma_n_fixed_point",
        paper="(Algorithm 1, our derivation) a gamma^n bootstrap has Q^pi as fixed point",
        description="gamma^n bootstrap: the fixed point is Q^pi",
        statistic="max |fixed point - Q^pi|",
        unit="horizon",
        direction="<",
        threshold=EXACT_TOL,
        measure=_gamma_n,
        reads="bootstrap_fixed_points",
    ),
    _theory(
        claim_id="paper_exponent_biased",
        paper="(Algorithm 1 as printed) G = sum gamma^i r_i + gamma^(n-1) Q(s_n, a_n)",
        description="the printed gamma^(n-1) bootstrap does not have Q^pi as fixed point for n >= 2",
        statistic="min |fixed point - Q^pi|",
        unit="horizon",
        direction=">",
        threshold=1e-6,
        measure=_paper_exponent,
        reads="bootstrap_fixed_points",
    ),
    _theory(
        claim_id="no_termination_runaway",
        paper="(not in the paper) rollouts without a termination model",
        description="without termination the fixed point is 1/(1-gamma) for every (s, a)",
        statistic="max |Q (1-gamma) - 1|",
        unit="horizon",
        direction="<",
        threshold=1e-8,
        measure=_no_termination,
        reads="termination",
    ),
    _theory(
        claim_id="survival_weighted",
        paper="(not in the paper) rollouts weighted by survival (1 - p_terminate)",
        description="survival-weighted bootstrap: the fixed point is Q^pi",
        statistic="max relative error",
        unit="horizon",
        direction="<",
        threshold=1e-9,
        measure=_survival_weighted,
        reads="termination",
    ),
)
