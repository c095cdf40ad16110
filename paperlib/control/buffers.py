"""Replay buffers for a population: one circular buffer per run, stored as stacked tensors."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Sequence

import torch

from ..util.rng import RunStreams
from .envs import Episodes, action_windows


def encode_actions(actions: torch.Tensor, n_actions: int) -> torch.Tensor:
    """Concatenated one-hot actions, one slot per step, zeros where the action is -1 (no action).

    actions (..., L) int -> (..., L * n_actions) float. This is the natural encoding the paper
    leaves open: T̂ˡ sees slots 1..l filled and slots l+1..n zero.
    """
    return (actions.unsqueeze(-1) == torch.arange(n_actions, device=actions.device)).to(torch.float32).flatten(-2)


@dataclass
class Lookahead:
    """Up to n real steps on from each window's start, stopping at its episode's end.

    ``rewards[..., j]`` is r_{t+j} for j < ``steps`` and 0 after; ``end`` is s_{t+steps} and
    ``terminal`` says whether it is a terminal state (False after a time-limit truncation, and
    whenever ``steps`` = n falls inside the episode).
    """

    rewards: torch.Tensor  # (R, H, B, max n)
    steps: torch.Tensor  # (R, H, B) int64, in 1..n of the run
    end: torch.Tensor  # (R, H, B, d)
    terminal: torch.Tensor  # (R, H, B) bool


class Windows:
    """Sampled training windows (runs, heads, batch): start state, l actions, the state l steps on.

    Fields are gathered from the buffer on first access, so a model pays only for what it reads.
    ``actions`` holds ``max_len`` slots; slots ≥ l are -1 (no action). ``valid`` (R, H) is False
    where a run's buffer holds no window of that length yet (its loss weight is then zero).
    """

    def __init__(
        self, buffer: "PopulationBuffer", start: torch.Tensor, length: torch.Tensor, max_len: int, valid: torch.Tensor
    ):
        self._buffer, self._slot, self.length, self.max_len, self.valid = buffer, start, length, max_len, valid
        runs = buffer.run_offsets[:, None, None]
        self._first = runs + start  # flat index of s_t
        self._last = runs + (start + length[None, :, None] - 1) % buffer.capacity  # of a_{t+l-1}

    def _take(self, table: torch.Tensor, flat: torch.Tensor) -> torch.Tensor:
        rows = table.reshape(-1, *table.shape[2:]).index_select(0, flat.reshape(-1))
        return rows.reshape(*flat.shape, *table.shape[2:])

    @cached_property
    def start(self) -> torch.Tensor:  # (R, H, B, d) s_t
        return self._take(self._buffer.obs, self._first)

    @cached_property
    def end(self) -> torch.Tensor:  # (R, H, B, d) s_{t+l}
        return self._take(self._buffer.next_obs, self._last)

    @cached_property
    def prev(self) -> torch.Tensor:  # (R, H, B, d) s_{t+l-1}
        return self._take(self._buffer.obs, self._last)

    @cached_property
    def reward(self) -> torch.Tensor:  # (R, H, B) r_{t+l-1}
        return self._take(self._buffer.rewards, self._last)

    @cached_property
    def terminal(self) -> torch.Tensor:  # (R, H, B) whether s_{t+l} is terminal
        return self._take(self._buffer.terminal, self._last)

    @cached_property
    def actions(self) -> torch.Tensor:  # (R, H, B, max_len) a_t..a_{t+l-1}, then -1
        acts = self._take(self._buffer.action_windows(self.max_len), self._first)
        offs = torch.arange(self.max_len, device=acts.device)
        return torch.where(offs < self.length[None, :, None, None], acts, torch.full_like(acts, -1))

    def lookahead(self, n: int | torch.Tensor, longest: int | None = None) -> Lookahead:
        """The real experience of the next n steps from each start (for n-step returns); ``n`` is an
        int or one per run, (R,), and the fields have ``longest`` = max(n) reward slots (give it
        with an ``n`` on a GPU: reading n's maximum there would wait for the device)."""
        buf = self._buffer
        n = torch.as_tensor(n, dtype=torch.int64, device=buf.device).expand(buf.runs)
        longest = int(n.max()) if longest is None else longest
        runs = buf.run_offsets[:, None, None]
        slot = self._first - runs  # (R, H, B) slot of s_t within its run
        steps = torch.minimum(self._take(buf.steps_left, self._first), n[:, None, None])
        offs = torch.arange(longest, device=buf.device)
        ahead = runs[..., None] + (slot[..., None] + offs) % buf.capacity  # (R, H, B, n)
        rewards = torch.where(offs < steps[..., None], self._take(buf.rewards, ahead), 0.0)
        last = runs + (slot + steps - 1) % buf.capacity
        return Lookahead(rewards, steps, self._take(buf.next_obs, last), self._take(buf.terminal, last))

    def path(self, n: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The real n steps on from each start: actions a_t…a_{t+n−1} (R, H, B, n), −1 past the episode's
        end; states s_{t+1}…s_{t+n} (R, H, B, n, d), arbitrary past it; and how many of the n steps the
        episode has (R, H, B). The targets of every horizon l <= n along one window (``UnrolledModel``)."""
        buf = self._buffer
        runs = buf.run_offsets[:, None, None]
        slot = self._first - runs
        offs = torch.arange(n, device=buf.device)
        ahead = runs[..., None] + (slot[..., None] + offs) % buf.capacity  # (R, H, B, n)
        steps = torch.clamp(self._take(buf.steps_left, self._first), max=n)
        return self._take(buf.action_windows(n), self._first), self._take(buf.next_obs, ahead), steps

    def action_onehots(self, n_actions: int) -> torch.Tensor:
        """(R, H, B, max_len * n_actions) one-hot a_t…a_{t+max_len−1}, zeros past the episode's end.

        Unlike ``actions`` these are not cut at each window's length l: a model whose head l may
        see only l actions masks the rest itself (this is one lookup in a table cached until ``add``).
        """
        return self._take(self._buffer.action_onehots(self.max_len, n_actions), self._first)


class PopulationBuffer:
    """R circular replay buffers of transitions, each remembering how far its episode runs on.

    ``steps_left[r, i]`` counts the transitions from slot i to the end of its episode, so a window
    of l steps may start at i only if ``steps_left >= l``: windows never cross an episode boundary.
    An overwritten episode start leaves the rest of that episode usable, since later slots of an
    episode are always overwritten after earlier ones.

    Every tensor lives on ``device``; window lengths arrive as host values (they key caches).
    """

    def __init__(self, runs: int, capacity: int, obs_dim: int, device: str | torch.device = "cpu"):
        self.runs, self.capacity, self.obs_dim = runs, capacity, obs_dim
        self.device = dev = torch.device(device)
        self.obs = torch.zeros(runs, capacity, obs_dim, device=dev)
        self.next_obs = torch.zeros(runs, capacity, obs_dim, device=dev)
        self.actions = torch.zeros(runs, capacity, dtype=torch.int64, device=dev)
        self.rewards = torch.zeros(runs, capacity, device=dev)
        self.terminal = torch.zeros(runs, capacity, dtype=torch.bool, device=dev)
        self.steps_left = torch.zeros(runs, capacity, dtype=torch.int64, device=dev)
        self.ptr = torch.zeros(runs, dtype=torch.int64, device=dev)
        self.size = torch.zeros(runs, dtype=torch.int64, device=dev)
        self._runs = torch.arange(runs, device=dev)
        self.run_offsets = self._runs * capacity  # flat index of each run's slot 0
        self._slots = torch.arange(capacity, device=dev)
        self._starts: dict[tuple[int, ...] | str, tuple[torch.Tensor, torch.Tensor]] = {}
        self._lengths: dict[tuple[int, ...], torch.Tensor] = {}
        self._action_windows: dict[int, torch.Tensor] = {}
        self._action_onehots: dict[tuple[int, int], torch.Tensor] = {}

    def add(self, ep: Episodes) -> None:
        """Append each run's episode (all runs at once)."""
        T = ep.actions.shape[1]
        if ep.obs.shape[-1] != self.obs_dim:  # what the agent and the models see is what the buffer holds
            raise ValueError(f"episodes of {ep.obs.shape[-1]} observed components for a buffer of {self.obs_dim}")
        if T > self.capacity:
            raise ValueError(f"an episode of {T} steps does not fit a buffer of capacity {self.capacity}")
        t = self._slots[None, :T]
        mask = ep.step_mask()
        run = self._runs[:, None].expand(-1, T)
        slot = (self.ptr[:, None] + t) % self.capacity  # distinct within a run, as T <= capacity
        # The whole padded grid is written, each step past a run's episode with what its slot held:
        # selecting only the episodes' steps would read their count on the host.
        for table, new in (
            (self.obs, ep.obs[:, :-1]),
            (self.next_obs, ep.obs[:, 1:]),
            (self.actions, ep.actions),
            (self.rewards, ep.rewards),
            (self.terminal, ep.terminal_step()),
            (self.steps_left, ep.lengths[:, None] - t),
        ):
            keep = mask.view(*mask.shape, *[1] * (new.dim() - 2))
            table[run, slot] = torch.where(keep, new, table[run, slot])
        self.ptr = (self.ptr + ep.lengths) % self.capacity
        self.size = torch.clamp(self.size + ep.lengths, max=self.capacity)
        self._starts.clear()
        self._action_windows.clear()
        self._action_onehots.clear()

    @staticmethod
    def _pack(valid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """valid (R, G, C) -> the valid slots of each group packed first (R, G, C), and their count (R, G)."""
        # A stable sort on "invalid" puts the valid slots first, in slot order.
        packed = torch.sort((~valid).to(torch.int8), dim=-1, stable=True).indices.to(torch.int32)
        return packed, valid.sum(-1)

    def _valid_starts(self, key: tuple[int, ...]) -> tuple[torch.Tensor, torch.Tensor]:
        """The valid window starts of each run and length in ``key``, packed first (R, H, C), and their
        count (R, H); cached until ``add``, so sampling a batch is a lookup."""
        if key not in self._starts:
            lengths = self._device_lengths(key)
            valid = self.occupied()[:, None, :] & (self.steps_left[:, None, :] >= lengths[None, :, None])
            self._starts[key] = self._pack(valid)
        return self._starts[key]

    def _device_lengths(self, key: tuple[int, ...]) -> torch.Tensor:
        if key not in self._lengths:  # sent once, not once per minibatch, and without waiting
            host = torch.tensor(key, dtype=torch.int64, device="cpu")
            self._lengths[key] = host.to(self.device, non_blocking=True)
        return self._lengths[key]

    def _draw(
        self, packed: torch.Tensor, count: torch.Tensor, streams: RunStreams, key: tuple, batch: int
    ) -> torch.Tensor:
        """``batch`` slots per run and group, uniformly among each group's packed slots: (R, G, B)."""
        u = streams.uniform(key[0], *key[1:], shape=(packed.shape[1], batch), dtype=torch.float64)
        k = (u * count[..., None]).long().clamp_(max=self.capacity - 1)  # the k-th valid slot
        return packed.gather(-1, k).long()  # arbitrary (weighted 0) where count is 0

    def action_windows(self, max_len: int) -> torch.Tensor:
        """(R, C, max_len): a_i, a_{i+1}, ... from each slot to its episode's end, then -1; cached until ``add``."""
        if max_len not in self._action_windows:
            self._action_windows[max_len] = action_windows(self.actions, self.steps_left, max_len, circular=True)
        return self._action_windows[max_len]

    def action_onehots(self, max_len: int, n_actions: int) -> torch.Tensor:
        """``action_windows(max_len)`` one-hot encoded, (R, C, max_len * n_actions); cached until ``add``."""
        key = (max_len, n_actions)
        if key not in self._action_onehots:
            self._action_onehots[key] = encode_actions(self.action_windows(max_len), n_actions)
        return self._action_onehots[key]

    def occupied(self) -> torch.Tensor:
        """(R, C) True for slots holding a transition."""
        return self._slots[None, :] < self.size[:, None]

    def sample_windows(
        self, streams: RunStreams, key: tuple, lengths: Sequence[int], batch: int, max_len: int | None = None
    ) -> Windows:
        """Sample ``batch`` windows per run and per window length, uniformly among valid starts.

        ``key`` = (stream name, counters...) addresses the draw, e.g. ("critic", episode, batch);
        ``lengths`` are host values (ints, or a CPU tensor).
        """
        lengths_key = tuple(int(n) for n in lengths)
        max_len = max(lengths_key) if max_len is None else max_len
        packed, count = self._valid_starts(lengths_key)
        drawn = self._draw(packed, count, streams, key, batch)
        return Windows(self, drawn, self._device_lengths(lengths_key), max_len, count > 0)

    def sample_by_outcome(self, streams: RunStreams, key: tuple, batch: int) -> Windows:
        """``batch`` transitions into a terminal state and ``batch`` others per run, as one-step
        windows of two groups (group 0: terminal, group 1: not); a group a run's buffer lacks is
        invalid (weight zero). Class-stratified batches for the rare terminal class."""
        if "outcome" not in self._starts:
            occ = self.occupied()
            self._starts["outcome"] = self._pack(torch.stack([occ & self.terminal, occ & ~self.terminal], 1))
        packed, count = self._starts["outcome"]
        return Windows(self, self._draw(packed, count, streams, key, batch), self._device_lengths((1, 1)), 1, count > 0)

    def terminal_counts(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Per run, the stored transitions into a terminal state and the others, (R,) each."""
        occ = self.occupied()
        pos = (occ & self.terminal).sum(1)
        return pos, occ.sum(1) - pos

    def state_stats(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-run mean and std of the stored states, (R, obs_dim) each (std floored at 1e-3)."""
        w = self.occupied().float()[..., None]
        n = w.sum(1).clamp(min=1)
        mean = (self.obs * w).sum(1) / n
        var = (((self.obs - mean[:, None]) ** 2) * w).sum(1) / n
        return mean, var.sqrt().clamp(min=1e-3)
