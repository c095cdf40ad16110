"""Networks with a leading run axis: stacked-weight MLPs (batched matmul) and a per-run Adam."""
from __future__ import annotations

import math
from typing import Sequence

import torch

from .rng import RunStreams


class StackedMLP:
    """``runs × heads`` independent MLPs with ReLU hidden layers, weights stacked as (G, in, out).

    ``forward(x)`` takes x of shape (runs, heads, batch, in) and returns (runs, heads, batch, out):
    one ``baddbmm`` per layer serves every network of every run. Initialisation follows
    ``torch.nn.Linear`` (uniform in ±1/sqrt(fan_in)), drawn from each run's own stream.
    """

    def __init__(self, streams: RunStreams, name: str, sizes: Sequence[int], heads: int = 1):
        self.runs, self.heads, self.sizes = streams.runs, heads, tuple(sizes)
        self.weights: list[torch.Tensor] = []
        self.biases: list[torch.Tensor] = []
        for i, (fan_in, fan_out) in enumerate(zip(sizes[:-1], sizes[1:])):
            bound = 1.0 / math.sqrt(fan_in)
            w = streams.uniform(f"{name}/w{i}", shape=(heads, fan_in, fan_out))
            b = streams.uniform(f"{name}/b{i}", shape=(heads, 1, fan_out))
            self.weights.append(((2 * w - 1) * bound).reshape(-1, fan_in, fan_out).requires_grad_())
            self.biases.append(((2 * b - 1) * bound).reshape(-1, 1, fan_out).requires_grad_())

    def parameters(self) -> list[torch.Tensor]:
        return [*self.weights, *self.biases]

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        runs, heads = x.shape[0], x.shape[1]
        h = x.reshape(runs * heads, x.shape[2], x.shape[3])
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = torch.baddbmm(b, h, w)
            if i < last:
                h = torch.relu(h)
        return h.reshape(runs, heads, h.shape[1], h.shape[2])

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {f"p{i}": p.detach().clone() for i, p in enumerate(self.parameters())}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        with torch.no_grad():
            for i, p in enumerate(self.parameters()):
                p.copy_(state[f"p{i}"])

    def copy_from(self, other: "StackedMLP") -> None:
        self.load_state_dict(other.state_dict())


class StackedAdam:
    """Adam (Kingma & Ba) over stacked parameters, with a step size per run.

    Adam is elementwise, so on stacked weights it is exactly one independent Adam per run,
    provided each run's loss is summed (not averaged) into the population loss.
    """

    def __init__(self, params: Sequence[torch.Tensor], lr: float | Sequence[float], runs: int,
                 betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8):
        self.params = list(params)
        lr_t = torch.as_tensor(lr, dtype=torch.float32).flatten()
        if lr_t.numel() == 1:
            lr_t = lr_t.expand(runs)
        if lr_t.numel() != runs:
            raise ValueError(f"parameter 'lr' has {lr_t.numel()} values: expected 1 or one per run ({runs})")
        self.lr = lr_t.clone()
        self.runs, self.betas, self.eps, self.t = runs, betas, eps, 0
        self.m = [torch.zeros_like(p) for p in self.params]
        self.v = [torch.zeros_like(p) for p in self.params]

    def zero_grad(self) -> None:
        for p in self.params:
            p.grad = None

    @torch.no_grad()
    def step(self) -> None:
        self.t += 1
        b1, b2 = self.betas
        c1, c2 = 1 - b1 ** self.t, 1 - b2 ** self.t
        for p, m, v in zip(self.params, self.m, self.v):
            if p.grad is None:
                continue
            g = p.grad
            m.mul_(b1).add_(g, alpha=1 - b1)
            v.mul_(b2).addcmul_(g, g, value=1 - b2)
            lr = self.lr.repeat_interleave(p.shape[0] // self.runs).view(-1, *([1] * (p.dim() - 1)))
            p.addcdiv_(m * (lr / c1), (v / c2).sqrt_().add_(self.eps), value=-1.0)

    def minimise(self, loss: torch.Tensor) -> None:
        self.zero_grad()
        loss.backward()
        self.step()
