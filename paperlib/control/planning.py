"""Critic targets G(s, a) for value-function optimisation (Section 4.2): TD(0), n-step returns, Algorithm 1.

Every target has the signature of ``agent.TargetFn``: the critic's minibatch (s₀, a₀) in, G out.
Only G changes between critics; the agent performs the same minibatch updates for all of them.
"""

from __future__ import annotations

from typing import Callable, Sequence

import torch

from ..critics import CRITIC_RECORDS
from .agent import MeanActorCritic, TargetFn
from .buffers import Windows
from .models import RewardModel, TerminationModel, Transition
from .rollout import REAL_PARTS, RealStep, RewardFn, Rollout, TerminalFn, policy_rollout

# Views of ``critics.CRITIC_RECORDS``, in its order.
ALL_CRITICS: tuple[str, ...] = tuple(CRITIC_RECORDS)
CRITICS: tuple[str, ...] = tuple(c.name for c in CRITIC_RECORDS.values() if c.paper)  # the paper's four
# Beyond the paper: Algorithm 1 with the one-step model trained through its rollouts; with each learned
# transition model given the simulator's reward and termination; and with the simulator itself.
BEYOND_CRITICS: tuple[str, ...] = tuple(c.name for c in CRITIC_RECORDS.values() if not c.paper)
MODEL_CRITICS: tuple[str, ...] = tuple(c for c in CRITICS if CRITIC_RECORDS[c].transition)  # plan with a model
LEARNED_TRANSITION: dict[str, str] = {c.name: c.transition for c in CRITIC_RECORDS.values() if c.transition}
TRUE_RT_CRITICS: tuple[str, ...] = tuple(c.name for c in CRITIC_RECORDS.values() if c.simulator)
BOOTSTRAPS: tuple[str, ...] = ("gamma_n", "paper")  # paperlib's default first
PLAN_STREAM = "plan"  # every model-based target draws its rollout actions from this stream

# (s₀ (R, N, d), a₀ (R, N), n, key[, real]) -> n steps of rollouts with rewards and survival weights
Sampler = Callable[..., Rollout]


def bootstrap_exponent(n: int, bootstrap: str) -> int:
    """The power of γ on Q̂(sₙ, aₙ) in Algorithm 1's target: n (default) or the paper's printed n − 1.

    The rewards r₀…r_{n−1} are followed by the value n steps on, which the n-step Bellman equation
    discounts by γⁿ; ``00_theory`` shows γⁿ has Q^π as its fixed point and γⁿ⁻¹ does not.
    """
    if bootstrap == "gamma_n":
        return n
    if bootstrap == "paper":
        return n - 1
    raise ValueError(f"parameter 'bootstrap' = {bootstrap!r} is not allowed: expected one of {list(BOOTSTRAPS)}")


def horizon_tensor(n: int | Sequence[int] | torch.Tensor, runs: int) -> torch.Tensor:
    """A target's horizon, one per run: an int for all runs, or a sequence of ``runs`` values >= 1, on the host."""
    t = torch.as_tensor(n, dtype=torch.int64, device="cpu").flatten()
    if t.numel() == 1:
        t = t.expand(runs)
    if t.numel() != runs or bool((t < 1).any()):
        raise ValueError(
            f"parameter 'n' = {t.tolist()} is not allowed: expected horizons >= 1, one or one per run ({runs})"
        )
    return t.contiguous()


def rollout_return(
    rollout: Rollout, bootstrap_value: torch.Tensor, gamma: float, n: torch.Tensor, exponent: torch.Tensor
) -> torch.Tensor:
    """Algorithm 1's G_k = Σ_{i<n} γⁱ r̂ᵢ + γ^exponent Q̂(ŝₙ, aₙ) per run's n (R,), each term weighted by
    the probability ∏_{j≤i}(1 − p̂ⱼ) that the rollout has not terminated before it: (R, N).

    ``bootstrap_value`` is the value at each run's own ŝₙ (see ``state_at``); a rollout longer
    than a run's n (a population of several horizons) contributes nothing past it.
    """
    steps = rollout.rewards.shape[1]
    i = torch.arange(steps, device=n.device)
    weight = (gamma ** i.float())[None, :, None] * (i[None, :] < n[:, None])[..., None] * rollout.alive[:, :steps]
    alive_n = rollout.alive.gather(1, n[:, None, None].expand(-1, 1, rollout.alive.shape[2]))[:, 0]
    return (weight * rollout.rewards).sum(1) + torch.pow(gamma, exponent.float())[:, None] * alive_n * bootstrap_value


def state_at(rollout: Rollout, n: torch.Tensor) -> torch.Tensor:
    """ŝₙ of each run's own n: (R, N, d)."""
    R, _, N, d = rollout.states.shape
    return rollout.states.gather(1, n[:, None, None, None].expand(R, 1, N, d))[:, 0]


def n_step_target(agent: MeanActorCritic, n: int | Sequence[int] | torch.Tensor) -> TargetFn:
    """G = Σ_{j<m} γʲ r_{t+j} + γᵐ Σ_{a'} π(a'|s_{t+m}) Q_target(s_{t+m}, a') from real experience, with
    m = min(n, steps to the episode's end): no bootstrap past a terminal state, a bootstrap past a truncation.

    ``n`` is one horizon or one per run. The replayed rewards come from older policies and are
    not corrected for it (as in the usual n-step DQN-style returns). With n = 1 this is the
    TD(0) target ``agent.td_target``.
    """
    gamma = agent.gamma
    n = horizon_tensor(n, agent.streams.runs)
    longest = int(n.max())
    discount = gamma ** torch.arange(longest, dtype=torch.float32, device=agent.streams.device)
    n = n.to(agent.streams.device)

    @torch.no_grad()
    def target(w: Windows, episode: int, batch: int) -> torch.Tensor:
        look = w.lookahead(n, longest)
        boot = agent.expected_q(look.end[:, 0])[:, None]
        return (look.rewards * discount).sum(-1) + torch.pow(gamma, look.steps.float()) * (~look.terminal) * boot

    return target


def algorithm1_target(
    agent: MeanActorCritic,
    sampler: Sampler,
    n: int | Sequence[int] | torch.Tensor,
    rollouts: int = 1,
    bootstrap: str = "gamma_n",
    real: torch.Tensor | None = None,
) -> TargetFn:
    """Algorithm 1: K = ``rollouts`` model rollouts of n steps from the minibatch's (s₀, a₀), averaged.

    ``n`` is one horizon or one per run. The bootstrap is Σ_a π(a|ŝₙ) Q_target(ŝₙ, a), the
    expectation over aₙ ~ π of the algorithm's Q̂(ŝₙ, aₙ): the all-actions form of MAC's own TD(0)
    target. All K rollouts of the whole batch of every run are one batched computation (rollout
    k of element b is column k·B + b).

    ``real`` (R, 3) bool, the n = 1 control: per run slot, which of the first step's ŝ₁, r̂₀ and
    P̂(ŝ₁ terminal) are replaced by the sampled transition's own (``rollout.RealStep``). With all
    three the target is TD(0)'s, bit for bit.
    """
    n = horizon_tensor(n, agent.streams.runs)
    exponent = torch.tensor([bootstrap_exponent(int(k), bootstrap) for k in n], device=agent.streams.device)
    steps, gamma = int(n.max()), agent.gamma
    n = n.to(agent.streams.device)
    if real is not None and (tuple(real.shape) != (agent.streams.runs, len(REAL_PARTS)) or steps != 1):
        raise ValueError(
            f"parameter 'real' of shape {tuple(real.shape)} with n up to {steps} is not allowed: expected "
            f"({agent.streams.runs}, {len(REAL_PARTS)}), and n = 1 (the buffer holds one real step)"
        )

    @torch.no_grad()
    def target(w: Windows, episode: int, batch: int) -> torch.Tensor:
        s0, a0 = w.start[:, 0], w.actions[:, 0, :, 0]  # (R, B, d), (R, B)
        R, B = a0.shape
        key = (PLAN_STREAM, episode, batch)
        if real is None:
            ro = sampler(s0.repeat(1, rollouts, 1), a0.repeat(1, rollouts), steps, key)
        else:
            step = RealStep(
                w.end[:, 0].repeat(1, rollouts, 1),
                w.reward[:, 0].repeat(1, rollouts),
                w.terminal[:, 0].repeat(1, rollouts),
                real,
            )
            ro = sampler(s0.repeat(1, rollouts, 1), a0.repeat(1, rollouts), steps, key, real=step)
        g = rollout_return(ro, agent.expected_q(state_at(ro, n)), gamma, n, exponent)
        return g.view(R, rollouts, B).mean(1)[:, None]

    return target


def model_sampler(transition: Transition, agent: MeanActorCritic, reward: RewardFn, terminal: TerminalFn) -> Sampler:
    """Policy-conditional rollouts of a transition model under the agent's policy, with R̂ and P̂(terminal)
    (a learned model's ``predict``, or the simulator's own; ``dynamics`` is a transition model too)."""

    def sampler(s0: torch.Tensor, a0: torch.Tensor, n: int, key: tuple, real: RealStep | None = None) -> Rollout:
        return policy_rollout(transition, agent.probs, s0, a0, n, agent.streams, key, reward, terminal, real)

    return sampler


def critic_target(
    critic: str,
    agent: MeanActorCritic,
    n: int | Sequence[int] | torch.Tensor,
    rollouts: int = 1,
    bootstrap: str = "gamma_n",
    transition: Transition | None = None,
    reward: RewardModel | None = None,
    termination: TerminationModel | None = None,
    true=None,
    real: torch.Tensor | None = None,
) -> TargetFn:
    """The critic's target G by name (one of ``ALL_CRITICS``): the model-based ones need their three
    models, or for the simulator's reward and termination (``TRUE_RT_CRITICS``) ``true``. ``real``: the
    n = 1 control of the one-step critic (``algorithm1_target``)."""
    if real is not None and critic != "one_step":
        raise ValueError(f"parameter 'real' is for critic 'one_step' only, not {critic!r}")
    if critic == "model_free":
        return agent.td_target
    if critic == "model_free_nstep":
        return n_step_target(agent, n)
    if critic in TRUE_RT_CRITICS and true is None:
        raise ValueError(f"critic {critic!r} needs the simulator's dynamics ('true')")
    if critic == "oracle":
        return algorithm1_target(agent, model_sampler(true, agent, true.reward, true.terminal), n, rollouts, bootstrap)
    if critic in LEARNED_TRANSITION:
        if critic in TRUE_RT_CRITICS:
            reward_fn, terminal_fn = true.reward, true.terminal
        elif reward is None or termination is None:
            raise ValueError(f"critic {critic!r} needs a transition, a reward and a termination model")
        else:
            reward_fn, terminal_fn = reward.predict, termination.predict
        if transition is None:
            raise ValueError(f"critic {critic!r} needs a transition model")
        return algorithm1_target(
            agent, model_sampler(transition, agent, reward_fn, terminal_fn), n, rollouts, bootstrap, real
        )
    raise ValueError(f"parameter 'critic' = {critic!r} is not allowed: expected one of {list(ALL_CRITICS)}")
