"""Counter-based random numbers, one independent stream per run of a population.

A draw is a pure function of (run seed, key, element index), computed for all runs in one
tensor operation. So run r of a population draws exactly what a solo run with the same seed
draws, however many other runs there are and however long their episodes last, and changing
one run's seed changes nothing in the others. A CPU population hashes in numpy; a population on
another device hashes there, in torch (the same bits), so no array of draws crosses to the device.
"""

from __future__ import annotations

import zlib
from typing import Sequence

import numpy as np
import torch

_MASK32 = 0xFFFFFFFF
_U8, _U15, _U16 = np.uint32(8), np.uint32(15), np.uint32(16)
_C1, _C2 = np.uint32(0x7FEB352D), np.uint32(0x846CA68B)
_SEED_SALT, _GOLDEN = np.uint32(0x5BD1E995), np.uint32(0x9E3779B9)
_IDX_MUL, _IDX_ADD = np.uint32(0x27D4EB2F), np.uint32(0x165667B1)


def _mix32(x: np.ndarray) -> np.ndarray:
    """A 32-bit integer hash (Wellons' "lowbias32") on uint32 arrays, whose arithmetic wraps mod 2**32.

    Numpy, not torch: a draw is a few dozen elementwise operations on small arrays, where
    numpy's per-call cost is a fraction of torch's; the bits are the same either way.
    """
    x = x ^ (x >> _U16)  # a new array: the in-place steps below never touch the caller's
    x *= _C1
    x ^= x >> _U15
    x *= _C2
    x ^= x >> _U16
    return x


def _mix32_torch(x: torch.Tensor) -> torch.Tensor:
    """``_mix32`` on int64 tensors holding uint32 values: the same bits, computed on the tensors' device.
    Products may wrap past 2**63; their low 32 bits, all that is kept, are exact."""
    x = x ^ (x >> 16)
    x = (x * int(_C1)) & _MASK32
    x = x ^ (x >> 15)
    x = (x * int(_C2)) & _MASK32
    return x ^ (x >> 16)


def stream_key(name: str) -> int:
    """A stable integer for a named stream (e.g. "actor-init", "act")."""
    return zlib.crc32(name.encode())


class RunStreams:
    """Per-run random streams addressed by keys, e.g. ``uniform("act", episode, step)``.

    ``device`` is where the population's tensors live: draws arrive there, and every component
    built on these streams (networks, buffers, models) allocates there.
    """

    def __init__(self, seeds: Sequence[int], device: str | torch.device = "cpu"):
        seeds = [int(s) for s in seeds]
        if not seeds or any(s < 0 or s >= 2**32 for s in seeds):
            raise ValueError(
                f"parameter 'seeds' = {seeds!r} is not allowed: expected a non-empty list of integers in [0, 2**32)"
            )
        self.seeds = torch.tensor(seeds, dtype=torch.int64, device="cpu")
        self.device = torch.device(device)
        # Where the per-element hash runs: numpy on the host for a CPU population (cheaper per call
        # than torch on small arrays), torch on the population's device otherwise.
        self.hash_on_host = self.device.type == "cpu"
        self._device_index_hash: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}
        self._seed_hash = _mix32(np.array(seeds, dtype=np.uint32) ^ _SEED_SALT)
        self._index_hash: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._prefix_hash: dict[tuple, np.ndarray] = {}

    @property
    def runs(self) -> int:
        return len(self.seeds)

    @staticmethod
    def _chain(h: np.ndarray, k: int) -> np.ndarray:
        h = _mix32(h ^ np.uint32(int(k) & _MASK32))
        h += _GOLDEN  # wraps mod 2**32, as intended
        return _mix32(h)

    def _base(self, name: str, counters: Sequence[int]) -> np.ndarray:
        """The per-run hash of (seed, name, counters...), chained one key at a time.

        The chain up to the last counter is cached: consecutive draws such as ("act", episode, t)
        for t = 0, 1, … or ("plan", episode, batch, i) for i = 1…n share it.
        """
        keys = (stream_key(name), *counters)
        prefix = (name, *counters[:-1])
        h = self._prefix_hash.get(prefix)
        if h is None:
            h = self._seed_hash
            for k in keys[:-1]:
                h = self._chain(h, k)
            if len(self._prefix_hash) > 1024:
                self._prefix_hash.clear()
            self._prefix_hash[prefix] = h
        return self._chain(h, keys[-1])

    def _indices(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """The element indices 0..n−1 and their seed-independent hash (cached: draws reuse few sizes)."""
        if n not in self._index_hash:
            if len(self._index_hash) > 64:
                self._index_hash.clear()
            idx = np.arange(n, dtype=np.uint32)[None, :]
            self._index_hash[n] = (idx, _mix32(idx * _IDX_MUL + _IDX_ADD))
        return self._index_hash[n]

    def _bits(self, name: str, counters: Sequence[int], shape: Sequence[int]) -> np.ndarray:
        n = int(np.prod(shape, dtype=np.int64))
        idx, idx_hash = self._indices(n)
        base = self._base(name, counters)[:, None]
        x = _mix32(base ^ idx_hash)
        x += idx
        return _mix32(x).reshape(self.runs, *shape)

    def _device_bits(self, name: str, counters: Sequence[int], shape: Sequence[int]) -> torch.Tensor:
        """``_bits`` computed on the population's device from the runs' (R,) base hashes, as int64."""
        n = int(np.prod(shape, dtype=np.int64))
        if n not in self._device_index_hash:
            if len(self._device_index_hash) > 64:
                self._device_index_hash.clear()
            idx = torch.arange(n, dtype=torch.int64, device=self.device)[None, :]
            self._device_index_hash[n] = (idx, _mix32_torch((idx * int(_IDX_MUL) + int(_IDX_ADD)) & _MASK32))
        idx, idx_hash = self._device_index_hash[n]
        # R values, sent asynchronously (pageable memory is staged before the call returns).
        base = torch.from_numpy(self._base(name, counters).astype(np.int64)).to(self.device, non_blocking=True)
        x = _mix32_torch(base[:, None] ^ idx_hash)
        return _mix32_torch((x + idx) & _MASK32).reshape(self.runs, *shape)

    def bits(self, name: str, *counters: int, shape: Sequence[int] = ()) -> torch.Tensor:
        """Uniform 32-bit integers, shape (runs, *shape), as int64."""
        if not self.hash_on_host:
            return self._device_bits(name, counters, tuple(shape))
        return torch.from_numpy(self._bits(name, counters, tuple(shape)).astype(np.int64))

    def uniform(
        self, name: str, *counters: int, shape: Sequence[int] = (), dtype: torch.dtype = torch.float32
    ) -> torch.Tensor:
        """Uniform floats in [0, 1), shape (runs, *shape): the top 24 bits of a draw, times 2**-24."""
        if not self.hash_on_host:
            return (self._device_bits(name, counters, tuple(shape)) >> 8).to(dtype) * (1.0 / (1 << 24))
        np_dtype = np.float64 if dtype == torch.float64 else np.float32
        u = (self._bits(name, counters, tuple(shape)) >> _U8).astype(np_dtype) * np_dtype(1.0 / (1 << 24))
        return torch.from_numpy(u).to(dtype)

    def categorical(self, probs: torch.Tensor, name: str, *counters: int) -> torch.Tensor:
        """Sample one index per row of ``probs`` (runs, ..., K) by inverting the CDF."""
        u = self.uniform(name, *counters, shape=probs.shape[1:-1], dtype=probs.dtype)
        cdf = probs.cumsum(-1)
        idx = (u.unsqueeze(-1) >= cdf).sum(-1)
        return idx.clamp_(max=probs.shape[-1] - 1)

    def subset(self, runs: Sequence[int]) -> "RunStreams":
        return RunStreams(self.seeds[list(runs)].tolist(), self.device)


def run_seeds(seed: int, runs: int, first: int = 0) -> list[int]:
    """Seeds of runs ``first`` … ``first + runs − 1`` of an experiment with base ``seed`` (disjoint across
    base seeds): run r has the same seed whichever block of runs it is computed in."""
    if first + runs > 10_000:
        raise ValueError(f"parameter 'runs' = {runs} from run {first} is not allowed: expected first + runs <= 10000")
    return [seed * 10_000 + r for r in range(first, first + runs)]
