"""Model rollouts: open-loop along executed actions, and policy-conditional (Section 3), for both models.

Also the paper's accuracy measurement: squared error between each model's h-step prediction and
the state observed h steps later, averaged over an episode's states.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch

from .envs import Episodes
from .models import MultiStepModel, OneStepModel
from .rng import RunStreams

PolicyFn = Callable[[torch.Tensor], torch.Tensor]  # states (R, B, d) -> π(·|s) (R, B, A)


def action_windows(ep: Episodes, horizon: int) -> torch.Tensor:
    """a_t…a_{t+horizon−1} for every start t of every run: (R, T_max, horizon), -1 past the episode."""
    R, T = ep.actions.shape
    idx = torch.arange(T)[:, None] + torch.arange(horizon)[None, :]  # (T, H)
    padded = torch.cat([ep.actions, torch.full((R, horizon), -1, dtype=torch.int64)], 1)
    acts = padded[:, idx]
    inside = idx[None] < ep.lengths[:, None, None]
    return torch.where(inside, acts, torch.full_like(acts, -1))


@dataclass
class HorizonErrors:
    """Per-run prediction error by horizon on one episode of each run."""

    mse: torch.Tensor  # (R, H) mean over the episode's valid start states, NaN where none
    count: torch.Tensor  # (R, H) number of start states t with t + h <= T


@torch.no_grad()
def prediction_errors(model: OneStepModel | MultiStepModel, ep: Episodes, horizon: int) -> HorizonErrors:
    """Error of ``model``'s h-step predictions along the executed actions, h = 1…horizon (Fig. 3).

    For each start state s_t the prediction for the executed a_t…a_{t+h−1} is compared with the
    observed s_{t+h}; squared error is averaged over state dimensions, then over t ≤ T − h.
    """
    R, T = ep.actions.shape
    start = ep.obs[:, :T]  # (R, T, d)
    acts = action_windows(ep, horizon)
    if isinstance(model, OneStepModel):
        pred = model.rollout(start, acts)  # (R, H, T, d), its own output fed back
    else:
        pred = model.predict(start, acts)  # (R, H, T, d), each T̂ʰ from s_t
    h = torch.arange(1, horizon + 1)
    t = torch.arange(T)
    future = torch.clamp(t[None, :] + h[:, None], max=ep.obs.shape[1] - 1)  # (H, T)
    truth = ep.obs[:, future]  # (R, H, T, d)
    valid = (t[None, None, :] + h[None, :, None]) <= ep.lengths[:, None, None]  # (R, H, T)
    sq = ((pred.double() - truth.double()) ** 2).mean(-1)
    count = valid.sum(-1)
    total = torch.where(valid, sq, torch.zeros_like(sq)).sum(-1)
    mse = torch.where(count > 0, total / count.clamp(min=1), torch.full_like(total, float("nan")))
    return HorizonErrors(mse=mse, count=count)


@torch.no_grad()
def sample_one_step(model: OneStepModel, policy: PolicyFn, state: torch.Tensor, action: torch.Tensor,
                    n: int, streams: RunStreams, key: tuple) -> tuple[torch.Tensor, torch.Tensor]:
    """ŝ_{i+1} = T̂¹(ŝ_i, a_i), a_{i+1} ~ π(·|ŝ_{i+1}) (Section 3.1): states (R, n+1, B, d), actions (R, n+1, B)."""
    states, actions = [state], [action]
    for i in range(n):
        state = model.predict(state, action)
        action = streams.categorical(policy(state), key[0], *key[1:], i)
        states.append(state)
        actions.append(action)
    return torch.stack(states, 1), torch.stack(actions, 1)


@torch.no_grad()
def sample_multi_step(model: MultiStepModel, policy: PolicyFn, state: torch.Tensor, action: torch.Tensor,
                      n: int, streams: RunStreams, key: tuple) -> tuple[torch.Tensor, torch.Tensor]:
    """ŝ_i = T̂ⁱ(s₀, a₀…a_{i−1}), a_i ~ π(·|ŝ_i) (Section 3.2): never feeds a prediction back as input.

    Returns states (R, n+1, B, d) with ŝ₀ = s₀, and actions (R, n+1, B).
    """
    if n > model.horizon:
        raise ValueError(f"parameter 'n' = {n} is not allowed: expected at most the model's horizon {model.horizon}")
    states, actions = [state], [action]
    for i in range(1, n + 1):
        prefix = torch.stack(actions, -1)  # (R, B, i)
        state = model.predict(states[0], prefix)[:, i - 1]
        action = streams.categorical(policy(state), key[0], *key[1:], i)
        states.append(state)
        actions.append(action)
    return torch.stack(states, 1), torch.stack(actions, 1)
