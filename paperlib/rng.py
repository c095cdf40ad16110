"""Counter-based random numbers, one independent stream per run of a population.

A draw is a pure function of (run seed, key, element index), computed for all runs in one
tensor operation. So run r of a population draws exactly what a solo run with the same seed
draws, however many other runs there are and however long their episodes last, and changing
one run's seed changes nothing in the others.
"""
from __future__ import annotations

import zlib
from typing import Sequence

import torch

_MASK32 = 0xFFFFFFFF


def _mix32(x: torch.Tensor) -> torch.Tensor:
    """A 32-bit integer hash (Wellons' "lowbias32") on int64 tensors holding values < 2**32."""
    # Products can pass 2**63 and wrap; their low 32 bits, all we keep, are still exact.
    x = x & _MASK32
    x = x ^ (x >> 16)
    x = (x * 0x7FEB352D) & _MASK32
    x = x ^ (x >> 15)
    x = (x * 0x846CA68B) & _MASK32
    return x ^ (x >> 16)


def stream_key(name: str) -> int:
    """A stable integer for a named stream (e.g. "actor-init", "act")."""
    return zlib.crc32(name.encode())


class RunStreams:
    """Per-run random streams addressed by keys, e.g. ``uniform("act", episode, step)``."""

    def __init__(self, seeds: Sequence[int]):
        seeds = [int(s) for s in seeds]
        if not seeds or any(s < 0 or s >= 2**32 for s in seeds):
            raise ValueError(f"parameter 'seeds' = {seeds!r} is not allowed: expected a non-empty "
                             "list of integers in [0, 2**32)")
        self.seeds = torch.tensor(seeds, dtype=torch.int64)

    @property
    def runs(self) -> int:
        return len(self.seeds)

    def _base(self, name: str, counters: Sequence[int]) -> torch.Tensor:
        h = _mix32(self.seeds ^ 0x5BD1E995)
        for k in (stream_key(name), *counters):
            h = _mix32(h ^ (int(k) & _MASK32))
            h = _mix32(h + 0x9E3779B9)
        return h

    def bits(self, name: str, *counters: int, shape: Sequence[int] = ()) -> torch.Tensor:
        """Uniform 32-bit integers, shape (runs, *shape)."""
        shape = tuple(shape)
        n = 1
        for d in shape:
            n *= d
        base = self._base(name, counters)[:, None]
        idx = torch.arange(n, dtype=torch.int64)[None, :]
        x = _mix32(_mix32(base ^ _mix32(idx * 0x27D4EB2F + 0x165667B1)) + idx)
        return x.reshape(self.runs, *shape)

    def uniform(self, name: str, *counters: int, shape: Sequence[int] = (),
                dtype: torch.dtype = torch.float32) -> torch.Tensor:
        """Uniform floats in [0, 1), shape (runs, *shape)."""
        return (self.bits(name, *counters, shape=shape) >> 8).to(dtype) * (1.0 / (1 << 24))

    def categorical(self, probs: torch.Tensor, name: str, *counters: int) -> torch.Tensor:
        """Sample one index per row of ``probs`` (runs, ..., K) by inverting the CDF."""
        u = self.uniform(name, *counters, shape=probs.shape[1:-1], dtype=probs.dtype)
        cdf = probs.cumsum(-1)
        idx = (u.unsqueeze(-1) >= cdf).sum(-1)
        return idx.clamp_(max=probs.shape[-1] - 1)

    def subset(self, runs: Sequence[int]) -> "RunStreams":
        return RunStreams(self.seeds[list(runs)].tolist())
