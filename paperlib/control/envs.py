"""Control environments (gymnasium) for a population of runs, and the padded episodes they produce."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import gymnasium as gym
import numpy as np
import torch

from ..config import Param
from ..domains import domain


def action_windows(
    actions: torch.Tensor, steps_left: torch.Tensor, length: int, circular: bool = False
) -> torch.Tensor:
    """a_i … a_{i+length−1} from every index i of every run, −1 from where i's episode ends: (R, N, length).

    ``actions`` and ``steps_left`` are (R, N): the action at each index and the steps from it to its
    episode's end. ``circular``: the indices wrap around (a ring buffer), else the axis ends there.
    """
    dev = actions.device
    offs = torch.arange(length, device=dev)
    idx = torch.arange(actions.shape[1], device=dev)[:, None] + offs
    if circular:
        table = actions[:, idx % actions.shape[1]]
    else:
        pad = torch.full((actions.shape[0], length), -1, dtype=actions.dtype, device=dev)
        table = torch.cat([actions, pad], 1)[:, idx]
    inside = offs < steps_left[..., None]
    return torch.where(inside, table, torch.full_like(table, -1))


def time_sum(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Σ_t of x where ``mask``, over the last (time) axis, added in time order.

    Trailing zeros, the padding beyond a run's episode, leave such a sum unchanged, so a run's sum
    does not depend on how long the longest episode of its population is: run r of a population
    measures exactly what a solo run measures. ``Tensor.sum`` groups its terms by the axis' length
    and can differ in the last bit.
    """
    masked = torch.where(mask, x, torch.zeros_like(x))
    return masked.cumsum(-1)[..., -1] if masked.shape[-1] else masked.sum(-1)


@dataclass
class Episodes:
    """One episode per run, padded to the longest: run r's steps are ``[:lengths[r]]``.

    ``obs[r, t]`` is s_t for t = 0..T_r (s_{T_r} is the final observation), ``actions[r, t]`` and
    ``rewards[r, t]`` are a_t and r_t for t < T_r, ``terminated[r]`` says whether the episode ended
    in a terminal state (True) or was truncated by the time limit (False).
    """

    obs: torch.Tensor  # (R, T_max + 1, obs_dim) float32
    actions: torch.Tensor  # (R, T_max) int64
    rewards: torch.Tensor  # (R, T_max) float32
    lengths: torch.Tensor  # (R,) int64
    terminated: torch.Tensor  # (R,) bool

    @property
    def runs(self) -> int:
        return self.obs.shape[0]

    def to(self, device: torch.device) -> "Episodes":
        """The episodes on ``device`` (this object itself if they are there)."""
        if self.obs.device == torch.device(device):
            return self
        fields = (self.obs, self.actions, self.rewards, self.lengths, self.terminated)
        return Episodes(*(t.to(device, non_blocking=True) for t in fields))

    def step_mask(self) -> torch.Tensor:
        """(R, T_max) True where step t exists in run r's episode."""
        return torch.arange(self.actions.shape[1], device=self.lengths.device)[None, :] < self.lengths[:, None]

    def terminal_step(self) -> torch.Tensor:
        """(R, T_max) True at the last transition of an episode that terminated (not truncated)."""
        steps = torch.arange(self.actions.shape[1], device=self.lengths.device)
        last = steps[None, :] == (self.lengths[:, None] - 1)
        return last & self.terminated[:, None]

    def returns(self) -> torch.Tensor:
        """Undiscounted return of each run's episode, (R,)."""
        return time_sum(self.rewards, self.step_mask())


def check_env_id(env_id: str) -> str:
    return domain(env_id).env_id


OBSERVE = ("full", "positions")


def observed_columns(env_id: str, observe: str, obs_dim: int) -> tuple[int, ...]:
    """The components of ``env_id``'s observation an agent and its models see under ``observe``."""
    Param("observe", "str", "what of the state the agent and the models see", OBSERVE).check(observe)
    return tuple(range(obs_dim)) if observe == "full" else domain(env_id).positions


class EnvPopulation:
    """R independent copies of one environment, seeded per run, played one episode at a time.

    Each env is reset with its run's seed once, on the first episode, and thereafter continues
    its own random stream, as gymnasium intends. No vector-env autoreset is involved, so no
    transition across an episode boundary is ever produced.

    The environments run on the host; a population on another device costs one transfer of all
    runs' observations there and one of their actions back per step, and one of the episode.
    """

    def __init__(self, env_id: str, seeds: Sequence[int], observe: str = "full"):
        self.env_id = check_env_id(env_id)
        self.envs = [gym.make(env_id) for _ in seeds]
        self.seeds = [int(s) for s in seeds]
        self.episodes_played = 0
        space = self.envs[0].observation_space
        # Under partial observability the hidden components never leave ``play``: the episodes, and so
        # the agent, the buffer and every model, hold only the observed columns.
        self.observe = observe
        self.columns = observed_columns(env_id, observe, int(np.prod(space.shape)))
        self._keep = None if observe == "full" else list(self.columns)
        self.obs_dim = len(self.columns)
        self.n_actions = int(self.envs[0].action_space.n)
        self.max_steps = int(self.envs[0].spec.max_episode_steps)
        self.low = torch.as_tensor(space.low, dtype=torch.float32, device="cpu").flatten()[list(self.columns)]
        self.high = torch.as_tensor(space.high, dtype=torch.float32, device="cpu").flatten()[list(self.columns)]

    def play(
        self, act: Callable[[torch.Tensor, int], torch.Tensor], device: str | torch.device = "cpu", pad: bool = False
    ) -> Episodes:
        """Play one episode in every run; ``act(obs (R, obs_dim), t) -> actions (R,)`` takes and returns
        tensors on ``device``, where the episodes are returned.

        The episodes are padded to the population's longest, or with ``pad`` to the step limit: then no
        shape downstream depends on how long the other runs' episodes were. A matrix product over time
        (the actor's gradient sums over an episode's steps) rounds differently for another padded
        length, so only with ``pad`` does run r compute the same bits in any population."""
        device = torch.device(device)
        R, T = len(self.envs), self.max_steps
        obs = np.zeros((R, T + 1, self.envs[0].observation_space.shape[0]), dtype=np.float32)
        actions = np.zeros((R, T), dtype=np.int64)
        rewards = np.zeros((R, T), dtype=np.float32)
        lengths = np.zeros(R, dtype=np.int64)
        terminated = np.zeros(R, dtype=bool)
        first = self.episodes_played == 0
        for r, env in enumerate(self.envs):
            o, _ = env.reset(seed=self.seeds[r] if first else None)
            obs[r, 0] = o
        active = np.ones(R, dtype=bool)
        t = 0
        while active.any():
            # Reading the actions is the one wait for the device per step: the environments need them.
            now = obs[:, t] if self._keep is None else np.ascontiguousarray(obs[:, t][:, self._keep])
            a = act(torch.from_numpy(now).to(device, non_blocking=True), t).cpu().numpy()
            for r in np.flatnonzero(active):
                o, rew, term, trunc, _ = self.envs[r].step(int(a[r]))
                obs[r, t + 1], actions[r, t], rewards[r, t] = o, a[r], rew
                if term or trunc:
                    active[r], lengths[r], terminated[r] = False, t + 1, term
            t += 1
        self.episodes_played += 1
        t = T if pad else t
        seen = obs[:, : t + 1] if self._keep is None else np.ascontiguousarray(obs[:, : t + 1][..., self._keep])
        return Episodes(
            torch.from_numpy(seen),
            torch.from_numpy(actions[:, :t]),
            torch.from_numpy(rewards[:, :t]),
            torch.from_numpy(lengths),
            torch.from_numpy(terminated),
        ).to(device)

    def close(self) -> None:
        for env in self.envs:
            env.close()
