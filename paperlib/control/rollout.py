"""Model rollouts: open-loop along executed actions, and policy-conditional (Section 3), for both models.

Also the paper's accuracy measurement: squared error between each model's h-step prediction and
the state observed h steps later, averaged over an episode's states.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch

from ..util.rng import RunStreams
from .envs import Episodes, action_windows, time_sum
from .models import Transition

PolicyFn = Callable[[torch.Tensor], torch.Tensor]  # states (R, B, d) -> π(·|s) (R, B, A)


@dataclass
class HorizonErrors:
    """Per-run prediction error by horizon on one episode of each run."""

    mse: torch.Tensor  # (R, H) mean over the episode's valid start states, NaN where none
    count: torch.Tensor  # (R, H) number of start states t with t + h <= T


@torch.no_grad()
def prediction_errors(model: Transition, ep: Episodes, horizon: int) -> HorizonErrors:
    """Error of ``model``'s h-step predictions along the executed actions, h = 1…horizon (Fig. 3).

    For each start state s_t the prediction for the executed a_t…a_{t+h−1} is compared with the
    observed s_{t+h}; squared error is averaged over state dimensions, then over t ≤ T − h.
    """
    R, T = ep.actions.shape
    dev = ep.obs.device
    start = ep.obs[:, :T]  # (R, T, d)
    acts = action_windows(ep.actions, ep.lengths[:, None] - torch.arange(T, device=dev), horizon)  # (R, T, H)
    pred = model.predict(start, acts)  # (R, H, T, d)
    h = torch.arange(1, horizon + 1, device=dev)
    t = torch.arange(T, device=dev)
    future = torch.clamp(t[None, :] + h[:, None], max=ep.obs.shape[1] - 1)  # (H, T)
    truth = ep.obs[:, future]  # (R, H, T, d)
    valid = (t[None, None, :] + h[None, :, None]) <= ep.lengths[:, None, None]  # (R, H, T)
    sq = ((pred.double() - truth.double()) ** 2).mean(-1)
    count = valid.sum(-1)
    total = time_sum(sq, valid)
    mse = torch.where(count > 0, total / count.clamp(min=1), torch.full_like(total, float("nan")))
    return HorizonErrors(mse=mse, count=count)


# R̂(s, a, s', P(s' terminal)): (R, N) each; p is None in a rollout without a termination model
RewardFn = Callable[[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor | None], torch.Tensor]
TerminalFn = Callable[[torch.Tensor], torch.Tensor]  # P̂(s' terminal): (R, N, d) -> (R, N)


@dataclass
class Rollout:
    """n steps of policy-conditional model rollouts from real (s₀, a₀), N = rollouts × batch of them per run."""

    states: torch.Tensor  # (R, n+1, N, d): ŝ₀ = s₀, then ŝ₁…ŝₙ
    actions: torch.Tensor  # (R, n+1, N): a₀ given, then aᵢ ~ π(·|ŝᵢ)
    rewards: torch.Tensor  # (R, n, N): r̂ᵢ = R̂(ŝᵢ, aᵢ, ŝᵢ₊₁); zeros without a reward model
    alive: torch.Tensor  # (R, n+1, N): ∏_{j=1..i}(1 − P̂(ŝⱼ terminal)), alive₀ = 1; ones without a termination model


@dataclass
class RealStep:
    """The real first step of each rollout, where a run's slot asks for it: the sampled transition's s′,
    r and terminal flag from the buffer (the n = 1 control of ``02_planning``)."""

    next_state: torch.Tensor  # (R, N, d) the buffer's s′
    reward: torch.Tensor  # (R, N) its r
    terminal: torch.Tensor  # (R, N) bool: s′ is terminal
    use: torch.Tensor  # (R, 3) bool per run slot: real s′, real r, real terminal flag (REAL_PARTS' order)


REAL_PARTS = ("s", "r", "done")  # the learned parts of a one-step model-based target a RealStep can replace


@torch.no_grad()
def policy_rollout(
    model: Transition,
    policy: PolicyFn,
    state: torch.Tensor,
    action: torch.Tensor,
    n: int,
    streams: RunStreams,
    key: tuple,
    reward: RewardFn | None = None,
    terminal: TerminalFn | None = None,
    real: RealStep | None = None,
) -> Rollout:
    """ŝᵢ₊₁ = ``model.next_state(i, …)``, pᵢ₊₁ = P̂(ŝᵢ₊₁ terminal), r̂ᵢ = R̂(ŝᵢ, aᵢ, ŝᵢ₊₁, pᵢ₊₁), aᵢ₊₁ ~ π(·|ŝᵢ₊₁),
    for i = 0…n−1.

    Action aᵢ is drawn with the counters (*key, i), so every sampler given the same key draws
    the same uniform numbers for the same (run, rollout, batch element, step): variants are
    compared with common random numbers. With ``real``, step 0's ŝ₁, r̂₀ and P̂(ŝ₁ terminal) are
    the buffer's where a run's slot asks for them (the learned ones are computed and discarded:
    a selection, so the real values pass through bit for bit).
    """
    if model.horizon is not None and n > model.horizon:
        raise ValueError(f"parameter 'n' = {n} is not allowed: expected at most the model's horizon {model.horizon}")
    states, actions = [state], [action]
    dev = action.device
    rewards, alive = [], [torch.ones(action.shape, device=dev)]
    for i in range(n):
        nxt = model.next_state(i, states, actions)
        use = real.use[:, None] if real is not None and i == 0 else None
        if use is not None:
            nxt = torch.where(use[..., 0, None], real.next_state, nxt)
        p = None
        if terminal is not None:
            p = terminal(nxt)
            p = p if use is None else torch.where(use[..., 2], real.terminal.float(), p)
            alive.append(alive[-1] * (1 - p))
        if reward is not None:
            r = reward(states[i], actions[i], nxt, p)
            rewards.append(r if use is None else torch.where(use[..., 1], real.reward, r))
        states.append(nxt)
        actions.append(streams.categorical(policy(nxt), key[0], *key[1:], i + 1))
    R, N = action.shape
    return Rollout(
        torch.stack(states, 1),
        torch.stack(actions, 1),
        torch.stack(rewards, 1) if rewards else torch.zeros(R, n, N, device=dev),
        torch.stack(alive, 1) if terminal is not None else torch.ones(R, n + 1, N, device=dev),
    )
