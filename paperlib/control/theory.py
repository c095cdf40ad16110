"""Sections 2-3 checked exactly: n-step predictions on finite MDPs, compounding error, bootstrapping, termination."""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
import pandas as pd
import tqdm

from ..config import APPENDIX, NotebookParams, NotebookSpec, Param, ParameterError
from ..evidence.claims.theory import EXACT_TOL
from .planning import BOOTSTRAPS, bootstrap_exponent  # Algorithm 1's exponent, as 02_planning uses it

APPROXIMATIONS: tuple[str, ...] = ("exact", "mean", "mode")
SYSTEMS: tuple[str, ...] = ("linear", "pendulum")
TERMINATION_MODELS: tuple[str, ...] = ("none", "exact", "half", "base_rate")
FIXED_POINT_HORIZONS: tuple[int, ...] = (1, 2, 3, 5, 10)
TERMINATION_HORIZONS: tuple[int, ...] = (1, 5)
TERMINATION_GAMMA = APPENDIX["CartPole-v1"].gamma  # 0.9999, the paper's discount in every control domain
# Largest prefix table (floats) the enumeration may build: n_mdps * n_states**2 * n_actions**max_horizon.
MAX_ENUMERATION_FLOATS = 2 * 10**7


# --------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class TheoryParams(NotebookParams):
    """The parameters of a run of 00_theory (``SPEC``), resolved and validated."""

    n_states: int
    n_actions: int
    n_mdps: int
    max_horizon: int
    stochasticity: list[float]
    epsilon: float
    systems: list[str]
    rollout_horizon: int
    n_starts: int
    gamma: float


class TheorySpec(NotebookSpec):
    """NotebookSpec plus the cross-parameter checks this notebook needs (all before any work)."""

    def resolve(self, given: Mapping[str, Any]) -> TheoryParams:
        p = super().resolve(given)
        params = {q.name: q for q in self.all_params}
        if not p.gamma < 1:
            raise params["gamma"].fail(p.gamma, "the discount must be < 1 for Q^pi to exist")
        size = p.n_mdps * p.n_states**2 * p.n_actions**p.max_horizon
        if size > MAX_ENUMERATION_FLOATS:
            largest = max(
                n for n in range(1, 64) if p.n_mdps * p.n_states**2 * p.n_actions**n <= MAX_ENUMERATION_FLOATS
            )
            raise params["max_horizon"].fail(
                p.max_horizon,
                f"with n_actions={p.n_actions}, n_states={p.n_states}, n_mdps={p.n_mdps} "
                f"the enumeration of n_actions**max_horizon action sequences allows at most {largest}",
            )
        return p


_COMMON = {"seed": 0, "n_states": 5, "n_actions": 2, "epsilon": 0.01, "gamma": 0.9, "systems": ["linear", "pendulum"]}
SPEC = TheorySpec(
    name="00_theory",
    title="Sections 2-3 checked numerically: composition vs. multi-step decomposition, compounding error",
    params=(
        Param("n_states", "int", "states of each random finite MDP", minimum=2),
        Param("n_actions", "int", "actions of each random finite MDP", minimum=2),
        Param("n_mdps", "int", "random finite MDPs checked at once", minimum=1),
        Param("max_horizon", "int", "largest n of the action-sequence enumeration (n_actions**n sequences)", minimum=1),
        Param(
            "stochasticity",
            "list[float]",
            "mixing weights kappa in [0, 1] of noise in T^1 (0: deterministic)",
            minimum=0,
            maximum=1,
        ),
        Param("epsilon", "float", "error of the one-step model and of each direct n-step model", minimum=0),
        Param("systems", "list[str]", "dynamical systems of the compounding-error study", choices=SYSTEMS),
        Param("rollout_horizon", "int", "largest n of the compounding-error rollouts", minimum=1),
        Param("n_starts", "int", "start states (each with its own random action sequence) per system", minimum=1),
        Param("gamma", "float", "discount of the bootstrap-exponent check (< 1)", minimum=0),
    ),
    presets={
        "smoke": {
            **_COMMON,
            "n_mdps": 4,
            "max_horizon": 6,
            "stochasticity": [0.0, 0.1, 0.3],
            "rollout_horizon": 30,
            "n_starts": 64,
        },
        "quick": {
            **_COMMON,
            "n_mdps": 50,
            "max_horizon": 12,
            "stochasticity": [0.0, 0.05, 0.1, 0.2, 0.4],
            "rollout_horizon": 30,
            "n_starts": 1000,
        },
        "paper": {
            **_COMMON,
            "n_mdps": 100,
            "max_horizon": 12,
            "stochasticity": [0.0, 0.05, 0.1, 0.2, 0.4, 0.8],
            "rollout_horizon": 50,
            "n_starts": 10000,
        },
    },
    config=TheoryParams,
)


# --------------------------------------------------------------------------------------------
# Finite MDPs (Section 2 notation): T[b, s, a, s'] = T^1(s, s', a), pi[b, s, a] = pi(a|s).
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FiniteMDPs:
    """A batch of finite MDPs with a stochastic policy each; rewards only where a check needs them."""

    T: np.ndarray  # (B, S, A, S)
    pi: np.ndarray  # (B, S, A)
    R: np.ndarray | None = None  # (B, S, A, S): R(s, a, s')

    @property
    def shape(self) -> tuple[int, int, int]:
        B, S, A, _ = self.T.shape
        return B, S, A


def random_mdps(n_mdps: int, n_states: int, n_actions: int, stochasticity: float, seed: int) -> FiniteMDPs:
    """Random MDPs T = (1-kappa)*deterministic + kappa*Dirichlet(1) noise, with Dirichlet(1) policies.

    MDP b draws from its own stream (seed, b), so the deterministic skeleton, the noise and the
    policy are the same at every kappa and for every batch size.
    """
    T, pi = [], []
    for b in range(n_mdps):
        rng = np.random.default_rng([seed, 1, b])
        nxt = rng.integers(n_states, size=(n_states, n_actions))
        noise = rng.dirichlet(np.ones(n_states), size=(n_states, n_actions))
        pi.append(rng.dirichlet(np.ones(n_actions), size=n_states))
        T.append((1 - stochasticity) * np.eye(n_states)[nxt] + stochasticity * noise)
    return FiniteMDPs(np.stack(T), np.stack(pi))


def policy_transition(mdps: FiniteMDPs) -> np.ndarray:
    """T^1(s, s', pi) = sum_a pi(a|s) T^1(s, s', a) (Section 3.1), shape (B, S, S)."""
    return np.einsum("bsa,bsat->bst", mdps.pi, mdps.T)


def compose(mdps: FiniteMDPs, max_horizon: int) -> np.ndarray:
    """T^n(s, ., pi) for n = 1..max_horizon by composing T^1 n times (Section 3.1); (N, B, S, S)."""
    P = policy_transition(mdps)
    out = [P]
    for _ in range(max_horizon - 1):
        # T^n(s, s', pi) = sum_{s1} T^{n-1}(s, s1, pi) T^1(s1, s', pi)
        out.append(out[-1] @ P)
    return np.stack(out)


def _model_state(dist: np.ndarray, approximation: str) -> np.ndarray:
    """The deterministic model's prediction T^i(s, a_0..a_{i-1}) from the open-loop distribution.

    States are one-hot vectors, so the MSE-optimal ("mean") prediction E[e_{s_i}] is the
    distribution itself; "mode" predicts the single most likely state (ties: lowest index).
    """
    if approximation == "mean":
        return dist
    if approximation == "mode":
        return np.eye(dist.shape[-1])[dist.argmax(-1)]
    raise ValueError(f"approximation {approximation!r} has no model state; expected 'mean' or 'mode'")


def multi_step_decomposition(mdps: FiniteMDPs, max_horizon: int, approximation: str) -> tuple[np.ndarray, np.ndarray]:
    """T^n(s, ., pi) for n = 1..max_horizon as a sum over action sequences (Section 3.2).

    A recursion over action-sequence prefixes: depth i holds, for every prefix a_0..a_{i-1}, its
    probability and the model's state; depth n is the enumeration of all n_actions**n sequences.
      "mean"/"mode": Pr(a_0..a_{n-1}|s,pi) = pi(a_0|s) prod_i pi(a_i | T^i(s, a_0..a_{i-1})) and
                     T^n(s, s', pi) ~ sum_seq Pr(seq|s,pi) 1(s' = T^n(s, seq)), with T^i the
                     deterministic model of `_model_state` (exact when the MDP is deterministic).
      "exact":       carries the joint Pr(a_0..a_{i-1}, s_i | s, pi) instead of a point state; the sum
                     over sequences is then exact for any MDP (a control for the approximation).
    Returns (T^n of shape (N, B, S, S), sum over sequences of Pr(seq|s,pi) of shape (N, B, S)).
    """
    if approximation not in APPROXIMATIONS:
        raise ValueError(f"approximation {approximation!r} is not one of {list(APPROXIMATIONS)}")
    B, S, A = mdps.shape
    T, pi = mdps.T, mdps.pi
    start = np.broadcast_to(np.eye(S), (B, S, S))[:, :, None, :]  # (B, s0, prefix, s): T^0(s) = s
    dist, weight = start.copy(), np.ones((B, S, 1))
    preds, sums = [], []
    for _ in range(max_horizon):
        P = dist.shape[2]
        if approximation == "exact":
            # alpha_{i+1}(seq + a, s') = sum_s alpha_i(seq, s) pi(a|s) T(s, a, s')
            dist = np.einsum("bkps,bsa,bsat->bkpat", dist, pi, T).reshape(B, S, P * A, S)
            preds.append(dist.sum(2))
            sums.append(dist.sum((2, 3)))
            continue
        state = _model_state(dist, approximation)
        # Pr(seq + a) = Pr(seq) * pi(a | T^i(s, seq)); a mean state gets the policy linearly
        weight = (weight[..., None] * np.einsum("bkps,bsa->bkpa", state, pi)).reshape(B, S, P * A)
        # open-loop T^{i+1}(s, ., seq + a) = sum_s T^i(s, ., seq) T(s, a, .)
        dist = np.einsum("bkps,bsat->bkpat", dist, T).reshape(B, S, P * A, S)
        preds.append(np.einsum("bkp,bkpt->bkt", weight, _model_state(dist, approximation)))
        sums.append(weight.sum(2))
    return np.stack(preds), np.stack(sums)


def multi_step_literal(T: np.ndarray, pi: np.ndarray, s: int, n: int, approximation: str) -> tuple[np.ndarray, float]:
    """Section 3.2's sum for one MDP, start state and horizon, one action sequence at a time.

    The slow transcription of the equation that `multi_step_decomposition` vectorises; returns the
    distribution over s' and the sum over sequences of Pr(a_0..a_{n-1} | s, pi).
    """
    S, A, _ = T.shape
    out, total = np.zeros(S), 0.0
    for seq in itertools.product(range(A), repeat=n):
        dist = np.eye(S)[s]
        if approximation == "exact":
            for a in seq:
                dist = (dist * pi[:, a]) @ T[:, a, :]
            out += dist
            total += dist.sum()
            continue
        prob = 1.0
        for a in seq:
            prob *= _model_state(dist, approximation) @ pi[:, a]  # pi(a_i | T^i(s, a_0..a_{i-1}))
            dist = dist @ T[:, a, :]
        out += prob * _model_state(dist, approximation)  # 1(s' = T^n(s, a_0..a_{n-1}))
        total += prob
    return out, total


def total_variation(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """TV(p, q) = 1/2 sum_s' |p(s') - q(s')| over the last axis."""
    return 0.5 * np.abs(p - q).sum(-1)


def composition_gap(p: TheoryParams) -> pd.DataFrame:
    """Tidy table: TV between composed T^n and each decomposition, per MDP, horizon, kappa."""
    rows = []
    for kappa in tqdm.tqdm(p.stochasticity, desc="stochasticity levels"):
        mdps = random_mdps(p.n_mdps, p.n_states, p.n_actions, kappa, p.seed)
        composed = compose(mdps, p.max_horizon)
        for approximation in APPROXIMATIONS:
            pred, sums = multi_step_decomposition(mdps, p.max_horizon, approximation)
            tv = total_variation(composed, pred)  # (N, B, S)
            for n in range(p.max_horizon):
                for b in range(p.n_mdps):
                    rows.append(
                        {
                            "mdp": b,
                            "horizon": n + 1,
                            "stochasticity": kappa,
                            "approximation": approximation,
                            "tv_gap": tv[n, b].mean(),
                            "tv_gap_max": tv[n, b].max(),
                            "max_abs_diff": np.abs(composed[n, b] - pred[n, b]).max(),
                            "prob_sum_error": np.abs(sums[n, b] - 1).max(),
                        }
                    )
    return pd.DataFrame(rows)


def literal_agreement(p: TheoryParams, max_n: int = 5) -> float:
    """Largest |vectorised recursion - literal enumeration| on MDP 0 at the largest kappa, n <= max_n."""
    n_max = min(max_n, p.max_horizon)
    mdps = random_mdps(1, p.n_states, p.n_actions, max(p.stochasticity), p.seed)
    worst = 0.0
    for approximation in APPROXIMATIONS:
        pred, sums = multi_step_decomposition(mdps, n_max, approximation)
        for n in range(1, n_max + 1):
            for s in range(p.n_states):
                lit, total = multi_step_literal(mdps.T[0], mdps.pi[0], s, n, approximation)
                worst = max(worst, np.abs(lit - pred[n - 1, 0, s]).max(), abs(total - sums[n - 1, 0, s]))
    return float(worst)


def state_independent_policy_gap(p: TheoryParams) -> float:
    """Largest TV of the "mean" decomposition when pi(a|s) does not depend on s (at the largest kappa).

    With an open-loop policy the actions carry no information about the states, so the open-loop
    distributions are the true conditionals and the mean approximation must be exact.
    """
    mdps = random_mdps(p.n_mdps, p.n_states, p.n_actions, max(p.stochasticity), p.seed)
    pi = np.broadcast_to(mdps.pi[:, :1, :], mdps.pi.shape).copy()
    mdps = FiniteMDPs(mdps.T, pi)
    pred, _ = multi_step_decomposition(mdps, p.max_horizon, "mean")
    return float(total_variation(compose(mdps, p.max_horizon), pred).max())


def composition_summary(gap: pd.DataFrame) -> pd.DataFrame:
    """Per kappa, approximation and horizon over the MDPs: the mean TV gap, the worst start state's TV,
    and the largest |decomposition − composition| and prob-sum error (what the claims read)."""
    return gap.groupby(["stochasticity", "approximation", "horizon"], as_index=False).agg(
        tv_gap=("tv_gap", "mean"),
        tv_gap_max=("tv_gap_max", "max"),
        max_abs_diff=("max_abs_diff", "max"),
        prob_sum_error=("prob_sum_error", "max"),
    )


# --------------------------------------------------------------------------------------------
# Compounding error on known dynamical systems (cf. Asadi, Misra & Littman 2018, Lipschitz models).
# --------------------------------------------------------------------------------------------
PENDULUM_DT, PENDULUM_G, PENDULUM_TORQUES = 0.05, 10.0, np.array([-2.0, 0.0, 2.0])


@dataclass(frozen=True)
class System:
    """A known deterministic system s' = T(s, a) with its exact Lipschitz constant K in s."""

    name: str
    F: np.ndarray | None  # linear part (linear system only)
    G: np.ndarray | None
    lipschitz: float

    n_actions: int = 3

    @property
    def state_dim(self) -> int:
        return 2 if self.name == "pendulum" else self.F.shape[0]

    def step(self, s: np.ndarray, a: np.ndarray) -> np.ndarray:
        if self.name == "linear":
            return s @ self.F.T + self.G[a]
        # gymnasium Pendulum-v1 (m = l = 1) without its speed clip and angle wrap, so the map is smooth
        th, thdot = s[:, 0], s[:, 1]
        thdot = thdot + (3 * PENDULUM_G / 2 * np.sin(th) + 3 * PENDULUM_TORQUES[a]) * PENDULUM_DT
        return np.stack([th + thdot * PENDULUM_DT, thdot], axis=1)

    def sample_states(self, rng: np.random.Generator, n: int) -> np.ndarray:
        if self.name == "linear":
            return rng.normal(size=(n, self.state_dim))
        return np.stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(-1, 1, n)], axis=1)


def make_system(name: str, seed: int) -> System:
    """The linear system (a stable symmetric F with K = ||F||_2 = 0.95) or the pendulum (K > 1)."""
    if name == "linear":
        rng = np.random.default_rng([seed, 2, 0])
        Q, _ = np.linalg.qr(rng.normal(size=(4, 4)))
        F = Q @ np.diag([0.95, 0.9, 0.7, 0.5]) @ Q.T
        G = np.outer([-0.1, 0.0, 0.1], rng.normal(size=4))
        return System(name, F, G, float(np.linalg.norm(F, 2)))
    if name == "pendulum":
        # The Jacobian is affine in c = cos(theta), its spectral norm convex in c, so sup_s ||J|| sits at c = +-1.
        def jac(c: float) -> np.ndarray:
            k = 3 * PENDULUM_G / 2 * PENDULUM_DT * c
            return np.array([[1 + k * PENDULUM_DT, PENDULUM_DT], [k, 1.0]])

        return System(name, None, None, float(max(np.linalg.norm(jac(c), 2) for c in (-1.0, 1.0))))
    raise ParameterError(f"parameter 'systems' = {name!r} is not allowed: expected one of {list(SYSTEMS)}")


@dataclass(frozen=True)
class UnitField:
    """A smooth random field delta(s, a_0..a_{l-1}) with ||delta|| = 1 everywhere: a model's error direction."""

    u0: np.ndarray
    W: np.ndarray
    U: np.ndarray  # (l, n_actions, d)
    b: np.ndarray

    @classmethod
    def random(cls, rng: np.random.Generator, d: int, length: int, n_actions: int) -> "UnitField":
        u0 = rng.normal(size=d)
        return cls(
            u0 / np.linalg.norm(u0),
            rng.normal(size=(d, d)),
            rng.normal(size=(length, n_actions, d)),
            rng.normal(size=d),
        )

    def __call__(self, s: np.ndarray, actions: np.ndarray) -> np.ndarray:
        d = s.shape[1]
        h = s @ self.W.T + self.b + self.U[np.arange(actions.shape[1]), actions].sum(1)
        v = self.u0 + 0.5 / np.sqrt(d) * np.tanh(h)  # ||v|| >= 1/2, so the normalisation is safe
        return v / np.linalg.norm(v, axis=1, keepdims=True)


def lipschitz_bound(epsilon: float, K: float, n: int) -> float:
    """||T_hat composed n times - T^n|| <= epsilon * sum_{i<n} K^i when ||T_hat - T|| <= epsilon and T is K-Lipschitz.

    Induction: e_n = ||T_hat(s_hat) - T(s)|| <= ||T_hat(s_hat) - T(s_hat)|| + ||T(s_hat) - T(s)||
    <= epsilon + K e_{n-1}.
    """
    return epsilon * sum(K**i for i in range(n))


def compounding_error(p: TheoryParams) -> pd.DataFrame:
    """Tidy table: mean and max n-step error of the composed one-step model and of the direct models.

    One-step model: T_hat(s, a) = T(s, a) + epsilon*delta_1(s, a), fed its own output n times.
    Direct models: T_hat^n(s, a_0..a_{n-1}) = T^n(s, a_0..a_{n-1}) + epsilon*delta_n(s, a_0..a_{n-1}),
    each with its own field; i.e. each is assumed to learn its n-step target as well as the one-step
    model learns its one-step target. Whether a learned multi-step model does is measured in 01_accuracy.
    """
    rows = []
    for idx, name in enumerate(tqdm.tqdm(p.systems, desc="systems")):
        system = make_system(name, p.seed)
        rng = np.random.default_rng([p.seed, 3, idx])
        s0 = system.sample_states(rng, p.n_starts)
        actions = rng.integers(system.n_actions, size=(p.n_starts, p.rollout_horizon))
        fields = [
            UnitField.random(np.random.default_rng([p.seed, 4, idx, n]), system.state_dim, n, system.n_actions)
            for n in range(1, p.rollout_horizon + 1)
        ]
        true, rollout = s0, s0
        for n in range(1, p.rollout_horizon + 1):
            a = actions[:, n - 1]
            true = system.step(true, a)
            rollout = system.step(rollout, a) + p.epsilon * fields[0](rollout, actions[:, n - 1 : n])
            direct = true + p.epsilon * fields[n - 1](s0, actions[:, :n])
            bound = lipschitz_bound(p.epsilon, system.lipschitz, n)
            for model, pred in (("one_step", rollout), ("multi_step", direct)):
                err = np.linalg.norm(pred - true, axis=1)
                rows.append(
                    {
                        "system": name,
                        "horizon": n,
                        "model": model,
                        "error": err.mean(),
                        "error_max": err.max(),
                        "bound": bound,
                        "lipschitz": system.lipschitz,
                    }
                )
    return pd.DataFrame(rows)


def compounding_summary(compounding: pd.DataFrame, horizons: list[int]) -> pd.DataFrame:
    """Wide view at selected horizons: mean and worst error of both models beside the bound."""
    sub = compounding[compounding.horizon.isin(horizons)]
    wide = sub.pivot_table(index=["system", "horizon"], columns="model", values=["error", "error_max"])
    wide.columns = [f"{model}_{stat}" for stat, model in wide.columns]
    bound = sub[sub.model == "one_step"].set_index(["system", "horizon"]).bound
    return wide[["one_step_error", "one_step_error_max", "multi_step_error", "multi_step_error_max"]].join(bound)


# --------------------------------------------------------------------------------------------
# Algorithm 1's bootstrap exponent: the n-step Bellman equation has gamma^n, the paper prints gamma^(n-1).
# --------------------------------------------------------------------------------------------
def reference_mdp(n_states: int, n_actions: int, seed: int) -> FiniteMDPs:
    """One fully stochastic MDP (Dirichlet(1) transitions and policy, U(0, 1) rewards) for the value checks."""
    rng = np.random.default_rng([seed, 5])
    T = rng.dirichlet(np.ones(n_states), size=(n_states, n_actions))
    pi = rng.dirichlet(np.ones(n_actions), size=n_states)
    R = rng.uniform(size=(n_states, n_actions, n_states))
    return FiniteMDPs(T[None], pi[None], R[None])


def state_action_chain(mdp: FiniteMDPs) -> tuple[np.ndarray, np.ndarray]:
    """P[(s,a),(s',a')] = T(s,a,s') pi(a'|s') and r(s,a) = E[R(s,a,s')], for MDP 0 of the batch."""
    T, pi, R = mdp.T[0], mdp.pi[0], mdp.R[0]
    S, A = pi.shape
    P = np.einsum("sat,tb->satb", T, pi).reshape(S * A, S * A)
    return P, (T * R).sum(-1).reshape(S * A)


def q_pi(P: np.ndarray, r: np.ndarray, gamma: float) -> np.ndarray:
    """Q^pi = (I - gamma P)^{-1} r: the one-step Bellman equation solved exactly."""
    return np.linalg.solve(np.eye(len(r)) - gamma * P, r)


def n_step_fixed_point(P: np.ndarray, r: np.ndarray, gamma: float, n: int, exponent: int) -> np.ndarray | None:
    """Fixed point of Q <- sum_{i<n} gamma^i P^i r + gamma^exponent P^n Q (Algorithm 1's target in expectation).

    None when gamma^exponent >= 1: P^n is stochastic, so the operator is no contraction and
    (I - P^n) is singular.
    """
    if gamma**exponent >= 1:
        return None
    Pi = np.eye(len(r))
    ret = np.zeros_like(r)
    for i in range(n):
        ret += gamma**i * Pi @ r
        Pi = Pi @ P
    return np.linalg.solve(np.eye(len(r)) - gamma**exponent * Pi, ret)


def bootstrap_fixed_points(p: TheoryParams) -> pd.DataFrame:
    """Tidy table: max |fixed point - Q^pi| of each bootstrap form at each horizon."""
    P, r = state_action_chain(reference_mdp(p.n_states, p.n_actions, p.seed))
    q = q_pi(P, r, p.gamma)
    rows = [
        {
            "horizon": 0,
            "bootstrap": "bellman_residual",
            "exponent": 1,
            "max_abs_gap": np.abs(r + p.gamma * P @ q - q).max(),
            "q_pi_mean": q.mean(),
        }
    ]
    for n in FIXED_POINT_HORIZONS:
        for bootstrap in BOOTSTRAPS:
            k = bootstrap_exponent(n, bootstrap)
            fixed = n_step_fixed_point(P, r, p.gamma, n, k)
            rows.append(
                {
                    "horizon": n,
                    "bootstrap": bootstrap,
                    "exponent": k,
                    "max_abs_gap": np.inf if fixed is None else np.abs(fixed - q).max(),
                    "q_pi_mean": q.mean(),
                }
            )
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------------------------
# Termination in model rollouts (the paper is silent on it).
# --------------------------------------------------------------------------------------------
def terminating_mdp(n_states: int, n_actions: int, seed: int) -> tuple[FiniteMDPs, np.ndarray]:
    """A reference MDP with reward 1 per step and an absorbing terminal state entered w.p. p(s, a) in [0.005, 0.05].

    Returned as the continuing dynamics T(s, a, .) over live states plus p(s, a), as a next-state model
    that never predicts "terminal" sees them.
    """
    mdp = reference_mdp(n_states, n_actions, seed)
    p_term = np.random.default_rng([seed, 6]).uniform(0.005, 0.05, size=(n_states, n_actions))
    return FiniteMDPs(mdp.T, mdp.pi, np.ones_like(mdp.R)), p_term


def termination_fixed_points(p: TheoryParams, gamma: float = TERMINATION_GAMMA) -> pd.DataFrame:
    """Tidy table: fixed points of the n-step target with and without a termination model, against Q^pi.

    With termination model p_hat the target is
      G = sum_{i<n} gamma^i prod_{j<i}(1 - p_hat_j) r_i + gamma^n prod_{j<n}(1 - p_hat_j) Q(s_n, a_n),
    i.e. every term after step j is multiplied by the probability of surviving step j (for n = 1: the
    bootstrap times (1 - p_hat)). In expectation: P_hat = diag(1 - p_hat) P.
    """
    mdp, p_term = terminating_mdp(p.n_states, p.n_actions, p.seed)
    P, r = state_action_chain(mdp)
    p_term = p_term.reshape(-1)
    q_true = q_pi((1 - p_term)[:, None] * P, r, gamma)  # Q = 1 + gamma (1-p) P Q on live states
    models = {
        "none": np.zeros_like(p_term),
        "exact": p_term,
        "half": p_term / 2,
        "base_rate": np.full_like(p_term, p_term.mean()),
    }
    rows = []
    for n in TERMINATION_HORIZONS:
        for model in TERMINATION_MODELS:
            q = n_step_fixed_point((1 - models[model])[:, None] * P, r, gamma, n, n)
            rows.append(
                {
                    "horizon": n,
                    "termination_model": model,
                    "gamma": gamma,
                    "q_mean": q.mean(),
                    "q_pi_mean": q_true.mean(),
                    "max_rel_error": (np.abs(q - q_true) / q_true).max(),
                }
            )
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------------------------
# Deterministic text for the nbval-checked cells (the claims themselves: paperlib.evidence.claims).
# --------------------------------------------------------------------------------------------
def fmt(x: float) -> str:
    """Six significant digits: stable text for nbval."""
    return f"{x:.6g}"


def format_lipschitz(compounding: pd.DataFrame) -> str:
    ks = compounding.groupby("system").lipschitz.first()
    return "\n".join(f"{s:<9} K = sup ||dT/ds|| = {fmt(k)}" for s, k in ks.items())


def format_fixed_points(fixed: pd.DataFrame) -> str:
    """One line per horizon: the exponent and max |fixed point - Q^pi| of both forms."""
    lines = []
    for n, group in fixed[fixed.horizon > 0].groupby("horizon"):
        parts = []
        for row in group.itertuples():
            gap = (
                "no fixed point (gamma^0 = 1: not a contraction)"
                if np.isinf(row.max_abs_gap)
                else f"< 1e-12: {row.max_abs_gap < EXACT_TOL}"
                if row.max_abs_gap < 1e-9
                else fmt(row.max_abs_gap)
            )
            parts.append(f"{row.bootstrap} (gamma^{row.exponent}): {gap}")
        lines.append(f"n = {n:>2}  " + "  |  ".join(parts))
    return "\n".join(lines)


def format_termination(termination: pd.DataFrame) -> str:
    """One line per horizon and termination model: mean Q of the fixed point against mean Q^pi."""
    lines = [
        f"gamma = {termination.gamma.iloc[0]:g}, 1/(1-gamma) = {fmt(1 / (1 - termination.gamma.iloc[0]))}, "
        f"mean Q^pi = {fmt(termination.q_pi_mean.iloc[0])}"
    ]
    for row in termination.itertuples():
        err = f"< 1e-9: {row.max_rel_error < 1e-9}" if row.max_rel_error < 1e-9 else fmt(row.max_rel_error)
        lines.append(
            f"n = {row.horizon}  p_hat = {row.termination_model:<9}  mean Q = {fmt(row.q_mean):<9}  "
            f"max rel. error vs Q^pi = {err}"
        )
    return "\n".join(lines)
