"""Learned models of a population's environments: one-step and multi-step transitions, reward, termination.

Every model holds R independent sets of weights (one per run) and shares the interface
``predict`` / ``loss(windows)`` / ``update(buffer, episode)``.
"""
from __future__ import annotations

from typing import Sequence

import torch
import torch.nn.functional as F

from .buffers import PopulationBuffer, Windows, encode_actions
from .config import TARGETS, Param
from .nets import StackedAdam, StackedMLP
from .rng import RunStreams


def fit(model, buffer: PopulationBuffer, episode: int, lengths: Sequence[int] | torch.Tensor,
        max_len: int | None = None) -> float:
    """The appendix's "batches of update per episode": ``model.batches`` Adam steps on fresh windows.

    Returns the mean training loss (summed over runs) over the batches.
    """
    total = 0.0
    for b in range(model.batches):
        w = buffer.sample_windows(model.streams, (model.name, episode, b), lengths, model.batch_size, max_len)
        loss = model.loss(w)
        model.opt.minimise(loss)
        total += float(loss.detach())
    return total / max(model.batches, 1)


class TransitionModel:
    """Shared machinery of T̂ˡ(s, a₀…a_{l−1}) for a set of horizons, one network per horizon.

    Inputs are the start state standardised with the buffer's state statistics, and the one-hot
    action slots; the network regresses the standardised target, either the change from the start
    state (``target="delta"``, s_{t+l} − s_t) or the state itself (``"absolute"``), by mean squared
    error (the paper's T̂ ≈ E[s_{t+l} | s_t, a_t…a_{t+l−1}]). Statistics are refreshed from the
    buffer before every update, for both kinds of model alike.

    Predictions are projected onto the observation space ``[low, high]`` (the environment's Box;
    infinite bounds leave a dimension free): no state outside it can occur, and without the
    projection a diverging one-step rollout overflows float32 within 20 steps on Lunar Lander.
    """

    def __init__(self, streams: RunStreams, name: str, obs_dim: int, n_actions: int,
                 horizons: Sequence[int], hidden: int, lr: float, batches: int, batch_size: int,
                 target: str = "delta", hidden_layers: int = 1,
                 low: torch.Tensor | None = None, high: torch.Tensor | None = None):
        Param("target", "str", "what the models regress", TARGETS).check(target)
        self.streams, self.name, self.target = streams, name, target
        self.obs_dim, self.n_actions = obs_dim, n_actions
        self.horizons = torch.as_tensor(list(horizons), dtype=torch.int64)
        self.slots = int(self.horizons.max())
        self.batches, self.batch_size = batches, batch_size
        sizes = [obs_dim + self.slots * n_actions, *([hidden] * hidden_layers), obs_dim]
        self.net = StackedMLP(streams, name, sizes, heads=len(self.horizons))
        self.opt = StackedAdam(self.net.parameters(), lr, streams.runs)
        R, H = streams.runs, len(self.horizons)
        self.state_mean, self.state_std = torch.zeros(R, obs_dim), torch.ones(R, obs_dim)
        self.target_mean, self.target_std = torch.zeros(R, H, obs_dim), torch.ones(R, H, obs_dim)
        # Head l sees action slots 0..l−1 only (slots past l are zeroed, whatever they hold).
        slot_of = torch.arange(self.slots).repeat_interleave(n_actions)
        self.slot_mask = (slot_of[None, :] < self.horizons[:, None]).float()[:, None]  # (H, 1, slots·A)
        self.low = torch.full((obs_dim,), -float("inf")) if low is None else torch.as_tensor(low).float()
        self.high = torch.full((obs_dim,), float("inf")) if high is None else torch.as_tensor(high).float()
        self.updates = 0

    # -- the function itself ------------------------------------------------------------------
    def _inputs(self, start: torch.Tensor, onehots: torch.Tensor) -> torch.Tensor:
        """start (R, H, B, d) raw, one-hot action slots (R, H, B, slots·A) -> network input."""
        x = (start - self.state_mean[:, None, None]) / self.state_std[:, None, None]
        return torch.cat([x, onehots * self.slot_mask], -1)

    def _heads(self, start: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """start (R, H, B, d) raw, actions (R, H, B, slots) -> predicted s_{t+l} (R, H, B, d) raw."""
        out = self.net(self._inputs(start, encode_actions(actions, self.n_actions)))
        out = out * self.target_std[:, :, None] + self.target_mean[:, :, None]
        return torch.clamp(start + out if self.target == "delta" else out, self.low, self.high)

    def _raw_target(self, w: Windows) -> torch.Tensor:
        return w.end - w.start if self.target == "delta" else w.end

    # -- training -------------------------------------------------------------------------------
    def loss(self, w: Windows) -> torch.Tensor:
        """Sum over runs and horizons of the mean squared error in standardised target units."""
        pred = self.net(self._inputs(w.start, w.action_onehots(self.n_actions)))
        goal = (self._raw_target(w) - self.target_mean[:, :, None]) / self.target_std[:, :, None]
        per_head = ((pred - goal) ** 2).mean((2, 3))  # (R, H)
        return (per_head * w.valid).sum()

    @torch.no_grad()
    def refresh_statistics(self, buffer: PopulationBuffer, episode: int, samples: int = 512) -> None:
        self.state_mean, self.state_std = buffer.state_stats()
        w = buffer.sample_windows(self.streams, (f"{self.name}/stats", episode), self.horizons, samples,
                                  self.slots)
        target = self._raw_target(w)
        mean, std = target.mean(2), target.std(2).clamp(min=1e-3)
        keep = w.valid[..., None]
        self.target_mean = torch.where(keep, mean, self.target_mean)
        self.target_std = torch.where(keep, std, self.target_std)

    def update(self, buffer: PopulationBuffer, episode: int) -> float:
        """The appendix's "batches of update per episode", each of ``batch_size`` windows per horizon."""
        self.refresh_statistics(buffer, episode)
        self.updates += self.batches
        return fit(self, buffer, episode, self.horizons, self.slots)


class OneStepModel(TransitionModel):
    """T̂¹(s, a) ≈ E[s_{t+1} | s_t, a_t]; n-step predictions feed its own output back (Section 3.1)."""

    def __init__(self, streams: RunStreams, obs_dim: int, n_actions: int, hidden: int, lr: float,
                 batches: int, batch_size: int, target: str = "delta", name: str = "one_step", **bounds):
        super().__init__(streams, name, obs_dim, n_actions, [1], hidden, lr, batches, batch_size, target,
                         **bounds)

    def predict(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """state (R, B, d), action (R, B) -> T̂¹(s, a) (R, B, d)."""
        return self._heads(state[:, None], action[:, None, :, None])[:, 0]

    def rollout(self, state: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """ŝ_h = T̂¹(…T̂¹(T̂¹(s₀, a₀), a₁)…, a_{h−1}) for h = 1…L; actions (R, B, L) -> (R, L, B, d)."""
        preds, s = [], state
        for h in range(actions.shape[-1]):
            s = self.predict(s, actions[..., h])
            preds.append(s)
        return torch.stack(preds, 1)


class MultiStepModel(TransitionModel):
    """n distinct functions T̂ˡ(s, a₀…a_{l−1}), l = 1…n, each from the start state (Section 3.2).

    No prediction is ever fed back as an input: T̂ˡ sees only s₀ and the first l actions.
    """

    def __init__(self, streams: RunStreams, obs_dim: int, n_actions: int, horizon: int, hidden: int,
                 lr: float, batches: int, batch_size: int, target: str = "delta", name: str = "multi_step",
                 **bounds):
        Param("horizon", "int", "number of multi-step functions", minimum=1).check(horizon)
        super().__init__(streams, name, obs_dim, n_actions, range(1, horizon + 1), hidden, lr,
                         batches, batch_size, target, **bounds)

    @property
    def horizon(self) -> int:
        return self.slots

    def predict(self, state: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """T̂ˡ(s, a₀…a_{l−1}) for every l = 1…L: state (R, B, d), actions (R, B, L) -> (R, L, B, d)."""
        L = actions.shape[-1]
        if L > self.horizon:
            raise ValueError(f"an action sequence of {L} steps exceeds the model's horizon {self.horizon}")
        R, B = actions.shape[:2]
        padded = torch.full((R, B, self.slots), -1, dtype=torch.int64)
        padded[..., :L] = actions
        start = state[:, None].expand(-1, self.slots, -1, -1)
        return self._heads(start, padded[:, None].expand(-1, self.slots, -1, -1))[:, :L]


class RewardModel:
    """R̂(s, a, s') by mean squared error (appendix: one hidden layer of 128)."""

    def __init__(self, streams: RunStreams, obs_dim: int, n_actions: int, hidden: int, lr: float,
                 batches: int, batch_size: int, name: str = "reward"):
        self.streams, self.name, self.n_actions = streams, name, n_actions
        self.batches, self.batch_size = batches, batch_size
        self.net = StackedMLP(streams, name, [2 * obs_dim + n_actions, hidden, 1])
        self.opt = StackedAdam(self.net.parameters(), lr, streams.runs)
        self.state_mean, self.state_std = torch.zeros(streams.runs, obs_dim), torch.ones(streams.runs, obs_dim)

    def predict(self, s: torch.Tensor, a: torch.Tensor, s_next: torch.Tensor) -> torch.Tensor:
        """s, s_next (R, B, d), a (R, B) -> r̂ (R, B)."""
        m, sd = self.state_mean[:, None], self.state_std[:, None]
        x = torch.cat([(s - m) / sd, F.one_hot(a, self.n_actions).float(), (s_next - m) / sd], -1)
        return self.net(x[:, None])[:, 0, :, 0]

    def loss(self, w: Windows) -> torch.Tensor:
        pred = self.predict(w.prev[:, 0], w.actions[:, 0, :, 0], w.end[:, 0])
        return (((pred - w.reward[:, 0]) ** 2).mean(1) * w.valid[:, 0]).sum()

    def update(self, buffer: PopulationBuffer, episode: int) -> float:
        self.state_mean, self.state_std = buffer.state_stats()
        return fit(self, buffer, episode, [1])


class TerminationModel:
    """P̂(s' is terminal), a classifier of the rare terminal states, class-balanced per run.

    Terminal transitions are about one in a few hundred, so the positive class is weighted by
    (non-terminal / terminal) counts of each run's buffer: a classifier left near the base rate
    would let every model rollout run on forever and inflate the critic's targets.
    """

    def __init__(self, streams: RunStreams, obs_dim: int, hidden: int, lr: float, batches: int,
                 batch_size: int, name: str = "termination"):
        self.streams, self.name = streams, name
        self.batches, self.batch_size = batches, batch_size
        self.net = StackedMLP(streams, name, [obs_dim, hidden, 1])
        self.opt = StackedAdam(self.net.parameters(), lr, streams.runs)
        self.state_mean, self.state_std = torch.zeros(streams.runs, obs_dim), torch.ones(streams.runs, obs_dim)
        self.pos_weight = torch.ones(streams.runs)

    def logits(self, s_next: torch.Tensor) -> torch.Tensor:
        x = (s_next - self.state_mean[:, None]) / self.state_std[:, None]
        return self.net(x[:, None])[:, 0, :, 0]

    def predict(self, s_next: torch.Tensor) -> torch.Tensor:
        """s_next (R, B, d) -> probability that s_next is terminal (R, B)."""
        return torch.sigmoid(self.logits(s_next))

    def loss(self, w: Windows) -> torch.Tensor:
        y = w.terminal[:, 0].float()
        weight = 1 + (self.pos_weight[:, None] - 1) * y
        bce = F.binary_cross_entropy_with_logits(self.logits(w.end[:, 0]), y, weight=weight, reduction="none")
        return (bce.mean(1) * w.valid[:, 0]).sum()

    def update(self, buffer: PopulationBuffer, episode: int) -> float:
        self.state_mean, self.state_std = buffer.state_stats()
        occ = buffer.occupied()
        pos = (buffer.terminal & occ).sum(1).float()
        self.pos_weight = ((occ.sum(1) - pos) / pos.clamp(min=1)).clamp(min=1.0)
        return fit(self, buffer, episode, [1])
