"""All-actions actor-critic (Mean Actor-Critic, Allen, Asadi et al. 2017) for a population of runs.

Updates happen at the end of each episode, as in the paper: the critic takes
``critic_batches_per_episode`` minibatches from the replay buffer, the actor one batch (the whole
last episode), and the target critic is synced every ``target_update_episodes`` episodes.
"""

from __future__ import annotations

from typing import Callable, Sequence

import torch

from ..config import ControlHyperparams
from ..util.rng import RunStreams
from .buffers import PopulationBuffer, Windows
from .envs import Episodes
from .nets import StackedAdam, StackedMLP

# A critic target: windows of one step -> G (R, 1, B). The default is TD(0), Section 4.2's
# G = r + γ Σ_{a'} π(a'|s') Q_target(s', a'); planning swaps in model-based targets.
TargetFn = Callable[[Windows, int, int], torch.Tensor]


class MeanActorCritic:
    """Softmax actor π(a|s) and critic Q(s, ·) for all actions, R runs stacked on a leading axis."""

    def __init__(
        self,
        streams: RunStreams,
        obs_dim: int,
        n_actions: int,
        hp: ControlHyperparams,
        critic_lr: float | Sequence[float],
    ):
        self.streams, self.hp, self.n_actions = streams, hp, n_actions
        self.gamma = hp.gamma
        self.actor = StackedMLP(streams, "actor", [obs_dim, *[hp.actor_hidden] * hp.actor_hidden_layers, n_actions])
        self.critic = StackedMLP(streams, "critic", [obs_dim, *[hp.critic_hidden] * hp.critic_hidden_layers, n_actions])
        self.target = StackedMLP(streams, "critic", self.critic.sizes)
        self.target.copy_from(self.critic)
        self.actor_opt = StackedAdam(self.actor.parameters(), hp.actor_lr, streams.runs)
        self.critic_opt = StackedAdam(self.critic.parameters(), critic_lr, streams.runs)
        self.episodes_trained = 0

    # -- acting ----------------------------------------------------------------------------------
    def probs(self, obs: torch.Tensor) -> torch.Tensor:
        """π(·|s): obs (R, B, d) -> (R, B, A)."""
        return torch.softmax(self.actor(obs[:, None])[:, 0], -1)

    def q(self, obs: torch.Tensor, target: bool = False) -> torch.Tensor:
        """Q(s, ·): obs (R, B, d) -> (R, B, A)."""
        return (self.target if target else self.critic)(obs[:, None])[:, 0]

    @torch.no_grad()
    def act(self, obs: torch.Tensor, episode: int, t: int) -> torch.Tensor:
        """Sample a_t ~ π(·|s_t) for every run: obs (R, d) -> actions (R,)."""
        return self.streams.categorical(self.probs(obs[:, None])[:, 0], "act", episode, t)

    @torch.no_grad()
    def expected_q(self, obs: torch.Tensor, target: bool = True) -> torch.Tensor:
        """Σ_a π(a|s) Q(s, a): obs (R, B, d) -> (R, B)."""
        return (self.probs(obs) * self.q(obs, target)).sum(-1)

    # -- learning --------------------------------------------------------------------------------
    @torch.no_grad()
    def td_target(self, w: Windows, episode: int, batch: int) -> torch.Tensor:
        """r + γ Σ_{a'} π(a'|s') Q_target(s', a'), no bootstrap from terminal (but from truncated) s'."""
        boot = self.expected_q(w.end[:, 0])
        return (w.reward[:, 0] + self.gamma * (~w.terminal[:, 0]) * boot)[:, None]

    def critic_loss(self, w: Windows, target: torch.Tensor) -> torch.Tensor:
        """Only the taken action's output is regressed; summed over runs, mean over the batch."""
        q = self.q(w.start[:, 0]).gather(-1, w.actions[:, 0, :, :1]).squeeze(-1)
        return (((q - target[:, 0]) ** 2).mean(1) * w.valid[:, 0]).sum()

    def actor_loss(self, ep: Episodes) -> torch.Tensor:
        """−mean over the episode's states of Σ_a π(a|s) Q(s, a), Q held fixed (the MAC gradient)."""
        states = ep.obs[:, :-1]
        mask = ep.step_mask().float()
        with torch.no_grad():
            q = self.q(states)
        objective = (self.probs(states) * q).sum(-1)
        return -((objective * mask).sum(1) / mask.sum(1).clamp(min=1)).sum()

    def update(
        self, ep: Episodes, buffer: PopulationBuffer, episode: int, target_fn: TargetFn | None = None
    ) -> dict[str, torch.Tensor]:
        """End-of-episode update of all runs together: critic minibatches, one actor step, target sync.

        Returns the mean critic loss and the actor loss as scalars on the population's device (the
        loop never waits for the device to read them)."""
        target_fn = target_fn or self.td_target
        critic_loss = torch.zeros((), dtype=torch.float64, device=self.streams.device)
        for b in range(self.hp.critic_batches_per_episode):
            w = buffer.sample_windows(self.streams, ("critic", episode, b), (1,), self.hp.critic_batch_size)
            loss = self.critic_loss(w, target_fn(w, episode, b))
            self.critic_opt.minimise(loss)
            critic_loss += loss.detach()
        actor_loss = self.actor_loss(ep)
        self.actor_opt.minimise(actor_loss)
        self.episodes_trained += 1
        if self.episodes_trained % self.hp.target_update_episodes == 0:
            self.target.copy_from(self.critic)
        return {
            "critic_loss": critic_loss / max(self.hp.critic_batches_per_episode, 1),
            "actor_loss": actor_loss.detach(),
        }
