"""Unit tests of paperlib.control.theory (Sections 2-3 checked exactly) and a papermill run of 00_theory at smoke."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from paperlib.config import ParameterError
from paperlib.control import theory
from paperlib.evidence import claims

SMOKE = {"preset": "smoke"}


def smoke(**overrides):
    return theory.SPEC.resolve({**SMOKE, **overrides})


# ---- Section 3: composition vs. decomposition over action sequences ------------------------------
@pytest.mark.parametrize("approximation", theory.APPROXIMATIONS)
def test_deterministic_mdp_decomposition_equals_composition(approximation):
    mdps = theory.random_mdps(3, 4, 3, 0.0, seed=7)
    assert set(np.unique(mdps.T)) == {0.0, 1.0}  # really deterministic
    composed = theory.compose(mdps, 5)
    pred, sums = theory.multi_step_decomposition(mdps, 5, approximation)
    assert np.abs(composed - pred).max() < 1e-12
    assert np.abs(sums - 1).max() < 1e-12
    assert np.abs(composed.sum(-1) - 1).max() < 1e-12


def test_stochastic_mdp_has_a_gap_only_for_the_deterministic_approximations():
    mdps = theory.random_mdps(3, 4, 2, 0.2, seed=3)
    composed = theory.compose(mdps, 5)
    gaps = {
        a: theory.total_variation(composed, theory.multi_step_decomposition(mdps, 5, a)[0])
        for a in theory.APPROXIMATIONS
    }
    assert gaps["exact"].max() < 1e-12
    assert gaps["mean"].max() > 1e-3 and gaps["mode"].max() > 1e-3
    assert gaps["mean"][0].max() < 1e-12  # one step: pi(a|s) T(s, a, .) summed over a is exact
    for a in ("mean", "mode"):  # the sequence probabilities still sum to one
        assert np.abs(theory.multi_step_decomposition(mdps, 5, a)[1] - 1).max() < 1e-12


@pytest.mark.parametrize("approximation", theory.APPROXIMATIONS)
def test_prefix_recursion_matches_literal_enumeration(approximation):
    mdps = theory.random_mdps(1, 3, 3, 0.3, seed=11)
    pred, sums = theory.multi_step_decomposition(mdps, 4, approximation)
    for n in range(1, 5):
        for s in range(3):
            lit, total = theory.multi_step_literal(mdps.T[0], mdps.pi[0], s, n, approximation)
            np.testing.assert_allclose(lit, pred[n - 1, 0, s], rtol=0, atol=1e-13)
            assert abs(total - sums[n - 1, 0, s]) < 1e-13


def test_mean_model_is_exact_for_a_state_independent_policy():
    assert theory.state_independent_policy_gap(smoke(stochasticity=[0.5])) < 1e-12
    # ...and is not exact for the state-dependent policies the notebook uses
    gap = theory.composition_gap(smoke(stochasticity=[0.5]))
    assert gap[gap.approximation == "mean"].tv_gap.max() > 1e-3


def test_composition_gap_table_and_claims():
    gap = theory.composition_gap(smoke())
    assert {"mdp", "horizon", "stochasticity", "tv_gap"} <= set(gap.columns)
    assert len(gap) == 4 * 6 * 3 * len(theory.APPROXIMATIONS)
    assert gap[gap.stochasticity == 0].tv_gap_max.max() < 1e-12
    table = claims.evaluate("00_theory", {"composition_summary": theory.composition_summary(gap)}, available_only=True)
    assert len(table) == 4 and table.holds.all()


# ---- Compounding error -------------------------------------------------------------------------
def test_lipschitz_constants_are_the_sup_of_the_local_stretch():
    rng = np.random.default_rng(0)
    for name in theory.SYSTEMS:
        system = theory.make_system(name, seed=0)
        x = system.sample_states(rng, 20000) * 3
        y = x + 1e-6 * rng.normal(size=x.shape)
        a = rng.integers(3, size=len(x))
        ratio = np.linalg.norm(system.step(x, a) - system.step(y, a), axis=1) / np.linalg.norm(x - y, axis=1)
        assert ratio.max() <= system.lipschitz * (1 + 1e-6)
        assert ratio.max() >= 0.98 * system.lipschitz  # and the constant is not loose
    assert theory.make_system("linear", 0).lipschitz == pytest.approx(0.95, abs=1e-12)


def test_one_step_error_within_bound_and_direct_models_at_epsilon():
    p = smoke(n_starts=200, epsilon=0.02)
    comp = theory.compounding_error(p)
    assert (comp.error_max <= comp.bound * (1 + 1e-12)).all()
    direct = comp[comp.model == "multi_step"]
    np.testing.assert_allclose(direct.error_max, 0.02, atol=1e-12)
    one = comp[comp.model == "one_step"]
    np.testing.assert_allclose(one[one.horizon == 1].error, 0.02, atol=1e-12)
    assert (one[one.horizon == p.rollout_horizon].error > 0.02 * 3).all()  # it compounds
    assert claims.evaluate("00_theory", {"compounding_error": comp}, available_only=True).holds.all()


def test_bound_is_violated_by_a_model_that_breaks_its_assumption():
    # The check can fail: a bound computed with a smaller K than the system's does not hold.
    comp = theory.compounding_error(smoke(systems=["pendulum"], n_starts=200))
    too_small = [theory.lipschitz_bound(0.01, 1.0, n) for n in comp.horizon]
    assert (comp.error_max.to_numpy() > np.array(too_small)).any()


# ---- Algorithm 1's bootstrap exponent ------------------------------------------------------------
def test_gamma_n_fixed_point_is_q_pi_and_paper_form_is_not():
    P, r = theory.state_action_chain(theory.reference_mdp(5, 2, seed=4))
    q = theory.q_pi(P, r, 0.9)
    assert np.abs(r + 0.9 * P @ q - q).max() < 1e-12
    for n in (2, 3, 7):
        good = theory.n_step_fixed_point(P, r, 0.9, n, theory.bootstrap_exponent(n, "gamma_n"))
        bad = theory.n_step_fixed_point(P, r, 0.9, n, theory.bootstrap_exponent(n, "paper"))
        assert np.abs(good - q).max() < 1e-12
        assert np.abs(bad - q).max() > 1e-3
    assert theory.n_step_fixed_point(P, r, 0.9, 1, theory.bootstrap_exponent(1, "paper")) is None
    with pytest.raises(ValueError, match="bootstrap"):
        theory.bootstrap_exponent(3, "gamma_n_minus_1")
    fixed = theory.bootstrap_fixed_points(smoke())
    assert claims.evaluate("00_theory", {"bootstrap_fixed_points": fixed}, available_only=True).holds.all()


# ---- Termination --------------------------------------------------------------------------------
def test_termination_weighted_bootstrap_recovers_q_pi():
    p = smoke()
    table = theory.termination_fixed_points(p)
    none = table[table.termination_model == "none"]
    np.testing.assert_allclose(none.q_mean, 1 / (1 - theory.TERMINATION_GAMMA), rtol=1e-9)
    # Independent Q^pi: the MDP with the terminal state written out as an absorbing, zero-reward state.
    mdp, p_term = theory.terminating_mdp(p.n_states, p.n_actions, p.seed)
    S, A = p.n_states, p.n_actions
    T = np.zeros((S + 1, A, S + 1))
    T[:S, :, :S] = (1 - p_term)[..., None] * mdp.T[0]
    T[:S, :, S] = p_term
    T[S, :, S] = 1
    R = np.zeros((S + 1, A, S + 1))
    R[:S] = 1
    pi = np.vstack([mdp.pi[0], np.full(A, 1 / A)])
    P, r = theory.state_action_chain(theory.FiniteMDPs(T[None], pi[None], R[None]))
    q = theory.q_pi(P, r, theory.TERMINATION_GAMMA)[: S * A]
    exact = table[table.termination_model == "exact"]
    np.testing.assert_allclose(exact.q_pi_mean, q.mean(), rtol=1e-10)
    assert (exact.max_rel_error < 1e-9).all()
    half = table[table.termination_model == "half"]
    assert (half.q_mean > 1.5 * half.q_pi_mean).all()  # under-predicted termination inflates targets
    assert claims.evaluate("00_theory", {"termination": table}, available_only=True).holds.all()


# ---- Determinism and parameters -------------------------------------------------------------------
def test_same_seed_same_numbers_other_seed_other_numbers():
    p, q = smoke(), smoke(seed=1)
    pd.testing.assert_frame_equal(theory.composition_gap(p), theory.composition_gap(p))
    pd.testing.assert_frame_equal(theory.compounding_error(p), theory.compounding_error(p))
    assert not theory.composition_gap(p).tv_gap.equals(theory.composition_gap(q).tv_gap)
    assert not theory.compounding_error(p).error.equals(theory.compounding_error(q).error)


def test_explicit_parameters_override_the_preset():
    p = smoke(n_mdps=7, systems=["pendulum"])
    assert p.n_mdps == 7 and p.systems == ["pendulum"] and p.max_horizon == 6
    assert theory.SPEC.resolve({"preset": "quick"}).n_mdps != p.n_mdps


@pytest.mark.parametrize(
    "given, names",
    [
        ({"max_horizon": 0}, ["'max_horizon'", "0", ">= 1"]),
        ({"preset": "fast"}, ["'preset'", "'fast'", "smoke", "quick", "paper"]),
        ({"stochasticity": "0.1"}, ["'stochasticity'", "string"]),
        ({"stochasticity": [0.0, 1.5]}, ["'stochasticity'", "1.5", "[0, 1]"]),
        ({"systems": ["cartpole"]}, ["'systems'", "cartpole", "linear", "pendulum"]),
        ({"gamma": 1.0}, ["'gamma'", "< 1"]),
        ({"max_horizon": 40}, ["'max_horizon'", "40", "at most"]),
        ({"n_states": 1}, ["'n_states'", ">= 2"]),
    ],
)
def test_bad_parameters_fail_with_a_message_naming_them(given, names):
    with pytest.raises(ParameterError) as err:
        theory.SPEC.resolve({**SMOKE, **given})
    for name in names:
        assert name in str(err.value)


# ---- The notebook under papermill -------------------------------------------------------------------
def test_notebook_under_papermill_writes_its_tables(smoke_reproduce):
    out = smoke_reproduce / "smoke" / "00_theory"  # `paperlib reproduce` ran it with papermill
    n_mdps = theory.SPEC.presets["smoke"]["n_mdps"]
    gap = pd.read_csv(out / "composition_gap.csv")
    assert {"mdp", "horizon", "stochasticity", "tv_gap"} <= set(gap.columns)
    assert sorted(gap.mdp.unique()) == list(range(n_mdps))
    assert gap[gap.stochasticity == 0].tv_gap_max.max() < 1e-12
    assert gap[(gap.stochasticity > 0) & (gap.approximation == "mode")].tv_gap.max() > 1e-3
    comp = pd.read_csv(out / "compounding_error.csv")
    assert (comp.error_max <= comp.bound * (1 + 1e-12)).all()
    assert pd.read_csv(out / "claims.csv").holds.all()
    meta = json.loads((out / "composition_gap.csv.meta.json").read_text())
    assert meta["params"]["n_mdps"] == n_mdps and meta["params"]["preset"] == "smoke"
    for name in ("composition_gap", "compounding_error"):
        assert (out / f"{name}.png").stat().st_size > 0 and (out / f"{name}.pdf").exists()


def test_committed_notebook_is_clean_and_has_checked_outputs():
    import nbformat

    from paperlib.runners import nbclean

    assert nbclean.main(["--check", str(theory.SPEC.path)]) == 0
    nb = nbformat.read(theory.SPEC.path, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code[0].metadata.get("tags") == ["parameters"] and "SPEC.resolve(globals())" in code[1].source
    checked = [c for c in code if nbclean.CHECK_MARK in c.source]
    # nbval skips cells with a null execution count or no output: every checked cell must have both
    assert len(checked) >= 5 and all(c.execution_count and c.outputs for c in checked)
    assert nb.metadata.kernelspec.name == "python3"
