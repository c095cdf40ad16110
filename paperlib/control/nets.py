"""Networks with a leading run axis: stacked-weight MLPs (batched matmul) and a per-run Adam."""

from __future__ import annotations

import math
from typing import Callable, Sequence

import torch

from ..util.rng import RunStreams


def _as_batch(op: Callable[..., torch.Tensor], *stacks: torch.Tensor) -> torch.Tensor:
    """``op`` on (G, ·, ·) stacks, a stack of one network computed as a batch of two (the second all
    zeros): torch hands a batch of one to another BLAS routine (a matrix-vector product where a side
    is 1), which rounds differently. So a network computes the same bits alone as among many, and a
    solo run the same as run r of a population."""
    if stacks[0].shape[0] != 1:
        return op(*stacks)
    return op(*(torch.cat([t, torch.zeros_like(t)]) for t in stacks))[:1]


class _StackedForward(torch.autograd.Function):
    """h_{i+1} = ReLU(b_i + h_i W_i) (no ReLU on the last layer) on (G, batch, ·) stacks, backward by hand.

    The same maths as autograd through ``baddbmm`` and ``relu``, with fewer passes over the hidden
    activations, which is what a large population is bound by on a CPU: ReLU and its gradient run
    in place, and the bias gradients are plain sums over the batch rather than autograd's
    reduction of a broadcast (a multi-step model step at 50 runs: 11.6 ms instead of 14.7 ms).
    First derivatives only: a double backward (``create_graph=True``) fails on the in-place kernel.
    """

    @staticmethod
    def forward(ctx, x: torch.Tensor, *params: torch.Tensor) -> torch.Tensor:
        n = len(params) // 2
        weights, biases = params[:n], params[n:]
        inputs, h = [], x
        for i, (w, b) in enumerate(zip(weights, biases)):
            inputs.append(h)
            h = _as_batch(torch.baddbmm, b, h, w)
            if i < n - 1:
                h.relu_()
        ctx.save_for_backward(*inputs, *weights)
        return h

    @staticmethod
    def backward(ctx, g: torch.Tensor):
        saved = ctx.saved_tensors
        n = len(saved) // 2
        inputs, weights = saved[:n], saved[n:]
        grad_w, grad_b = [None] * n, [None] * n
        for i in reversed(range(n)):
            grad_w[i] = _as_batch(lambda x, g: torch.bmm(x.transpose(1, 2), g), inputs[i], g)
            grad_b[i] = g.sum(1, keepdim=True)
            if i > 0 or ctx.needs_input_grad[0]:
                g = _as_batch(lambda g, w: torch.bmm(g, w.transpose(1, 2)), g, weights[i])
                if i > 0:  # through the ReLU: zero where its output was zero (autograd's own kernel)
                    torch.ops.aten.threshold_backward.grad_input(g, inputs[i], 0, grad_input=g)
        return (g if ctx.needs_input_grad[0] else None, *grad_w, *grad_b)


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

    def part(self, first: int, stop: int, width: int) -> "StackedMLP":
        """Heads ``first`` … ``stop − 1`` of every run as a network of their own, their first layer cut
        to its first ``width`` inputs (copies of these weights, so trained alone they equal them here)."""
        part = StackedMLP.__new__(StackedMLP)
        part.runs, part.heads, part.sizes = self.runs, stop - first, (width, *self.sizes[1:])
        cut = [p.detach().view(self.runs, self.heads, *p.shape[1:])[:, first:stop] for p in self.parameters()]
        cut[0] = cut[0][:, :, :width]
        tensors = [c.reshape(-1, *c.shape[2:]).clone().requires_grad_() for c in cut]
        n = len(self.weights)
        part.weights, part.biases = tensors[:n], tensors[n:]
        return part

    def __call__(self, x: torch.Tensor, head: int | None = None) -> torch.Tensor:
        """x (runs, heads, batch, in) -> (runs, heads, batch, out); with ``head`` = l, x is
        (runs, 1, batch, in) and only network l of each run is evaluated (a view of its weights)."""
        runs, heads = x.shape[0], x.shape[1]
        weights, biases = self.weights, self.biases
        if head is not None:
            if not 0 <= head < self.heads or heads != 1:
                raise ValueError(
                    f"parameter 'head' = {head} with input of {heads} heads is not allowed: "
                    f"expected 0 <= head < {self.heads} and one input head"
                )
            weights = [w.view(runs, self.heads, *w.shape[1:])[:, head] for w in weights]
            biases = [b.view(runs, self.heads, *b.shape[1:])[:, head] for b in biases]
        h = _StackedForward.apply(x.reshape(runs * heads, x.shape[2], x.shape[3]), *weights, *biases)
        return h.reshape(runs, heads, h.shape[1], h.shape[2])

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {f"p{i}": p.detach().clone() for i, p in enumerate(self.parameters())}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        with torch.no_grad():
            for i, p in enumerate(self.parameters()):
                p.copy_(state[f"p{i}"])

    def copy_from(self, other: "StackedMLP") -> None:
        self.load_state_dict(other.state_dict())


class HeadGroups:
    """The heads of a StackedMLP in groups of consecutive heads, each group a network whose first layer
    reads only the input columns its heads can use: head l of the multi-step model sees l action
    slots, and the dense layout multiplies every head by all of them, zeros included.

    ``widths[h]`` is the number of leading input columns head h uses (non-decreasing in h). Called
    with one input per group (``(runs, heads of the group, batch, its width)``), or with one head's
    full-width input and ``head``; the outputs are the dense network's, to rounding.
    """

    def __init__(self, dense: StackedMLP, widths: Sequence[int], groups: int):
        if not 1 <= groups <= dense.heads or list(widths) != sorted(widths) or len(widths) != dense.heads:
            raise ValueError(
                f"parameter 'groups' = {groups} is not allowed: expected 1 … {dense.heads} groups of heads "
                f"with non-decreasing widths, one per head"
            )
        edges = [round(g * dense.heads / groups) for g in range(groups + 1)]
        self.bounds = [(a, b, int(widths[b - 1])) for a, b in zip(edges[:-1], edges[1:])]
        self.nets = [dense.part(a, b, w) for a, b, w in self.bounds]
        self.runs, self.heads = dense.runs, dense.heads

    def parameters(self) -> list[torch.Tensor]:
        return [p for net in self.nets for p in net.parameters()]

    def __call__(self, xs: Sequence[torch.Tensor] | torch.Tensor, head: int | None = None) -> torch.Tensor:
        if head is not None:
            g = next(g for g, (a, b, _) in enumerate(self.bounds) if a <= head < b)
            a, _, w = self.bounds[g]
            return self.nets[g](xs[..., :w], head=head - a)
        return torch.cat([net(x) for net, x in zip(self.nets, xs)], 1)


class AdamGroups:
    """One StackedAdam per group of a HeadGroups (each group has its own rows), stepped together."""

    def __init__(self, nets: HeadGroups, lr: float | Sequence[float], runs: int):
        self.opts = [StackedAdam(net.parameters(), lr, runs) for net in nets.nets]

    def minimise(self, loss: torch.Tensor) -> None:
        for opt in self.opts:
            opt.zero_grad()
        loss.backward()
        for opt in self.opts:
            opt.step()


class StackedAdam:
    """Adam (Kingma & Ba 2015) over stacked parameters: one independent Adam per network (row).

    A row is one slice of the leading axis, one network of one run (run r's heads are rows
    r·k … r·k + k − 1). Every row has its own step size (its run's) and its own step count, which
    starts at the row's first non-zero gradient: a head that has no valid windows yet (its loss is
    multiplied by zero) keeps zero moments and does not move, and its first real update is Adam's
    first step, not one with a bias correction for steps it never took. From then on it is stepped
    every call, as a ``torch.optim.Adam`` created at that moment would be. The update is Kingma &
    Ba's Algorithm 1 in the ordering of their Section 2,

        θ ← θ − α_t · m / (√v + ε),   α_t = α · √(1 − β₂ᵗ) / (1 − β₁ᵗ),

    which differs from ``torch.optim.Adam`` (ε added to √v̂) only where √v is within a few ε of
    zero. Adam is elementwise, so on stacked weights this is exactly one Adam per network,
    provided each run's loss is summed (not averaged) into the population loss. The moments are
    updated by torch's fused Adam kernel (the one behind ``torch.optim.Adam(fused=True)``) in one
    call for all rows, with the bias corrections switched off; α_t is then applied per row.
    """

    def __init__(
        self,
        params: Sequence[torch.Tensor],
        lr: float | Sequence[float],
        runs: int,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
    ):
        self.params = list(params)
        lr_t = torch.as_tensor(lr, dtype=torch.float64, device="cpu").flatten()
        if lr_t.numel() == 1:
            lr_t = lr_t.expand(runs)
        if lr_t.numel() != runs:
            raise ValueError(f"parameter 'lr' has {lr_t.numel()} values: expected 1 or one per run ({runs})")
        rows = {p.shape[0] for p in self.params}
        bad = [tuple(p.shape) for p in self.params if p.shape[0] % runs or not p.is_contiguous()]
        if bad or len(rows) > 1:  # the fused kernel works on flat memory; a row is one network
            raise ValueError(
                f"parameter 'params': tensors of shapes {[tuple(p.shape) for p in self.params]} must be "
                f"contiguous and share one leading axis of rows, a multiple of {runs} runs"
            )
        self.rows = rows.pop() if rows else runs
        self.device = dev = self.params[0].device if self.params else torch.device("cpu")
        # Whether ``step`` may read device values on the host: free on a CPU, a wait for the device elsewhere.
        self.host_reads = dev.type == "cpu"
        self.lr = lr_t.clone()
        self.runs, self.betas, self.eps, self.t = runs, betas, eps, 0
        # State in flat buffers padded to a multiple of _LANES elements. The fused kernel computes a
        # vector's worth of elements at a time and the remainder one by one, with different rounding
        # (it fuses multiply-adds in the vector path only); each tensor is handed to it as its whole
        # vectors plus its last partial vector padded, so every element takes the vector path and a
        # row's update does not depend on how many rows there are: run r of a population computes
        # exactly what a solo run computes, bit for bit.
        self._m, self._v, self._update = ([_padded(p) for p in self.params] for _ in range(3))
        self._tail_grad = [_padded(p)[: _LANES if p.numel() % _LANES else 0] for p in self.params]
        self.m = [buf[: p.numel()].view_as(p) for buf, p in zip(self._m, self.params)]
        self.v = [buf[: p.numel()].view_as(p) for buf, p in zip(self._v, self.params)]
        self._row_lr = self.lr.repeat_interleave(self.rows // runs).to(dev)
        self.first_step = torch.zeros(self.rows, dtype=torch.int64, device=dev)  # 0: no gradient yet
        # The kernel's step counts: float32 on the parameters' device (the CUDA kernel reads them as such).
        self._steps = [
            torch.tensor(_NO_BIAS_CORRECTION, dtype=torch.float32, device=dev)
            for _ in range(sum(map(_pieces, self.params)))
        ]

    def zero_grad(self) -> None:
        for p in self.params:
            p.grad = None

    def row_steps(self) -> torch.Tensor:
        """Each row's own step count: the steps since (and including) its first non-zero gradient."""
        return torch.where(self.first_step > 0, self.t - self.first_step + 1, 0)

    @torch.no_grad()
    def step(self) -> None:
        with_grad = sum(p.grad is not None for p in self.params)
        if not with_grad:
            return
        if with_grad < len(self.params):  # a row's one step count must describe every tensor of it
            raise ValueError("parameter 'params': some have a gradient and some have none; a step needs all or none")
        self.t += 1
        grads = [p.grad for p in self.params]
        waiting = self.first_step == 0
        # With host reads, skip the marking once every row has started; without, the rows are marked
        # at every step (the same result): reading ``waiting.any()`` would wait for the device.
        if not self.host_reads or waiting.any():
            touched = torch.zeros(self.rows, dtype=torch.bool, device=self.device)
            for g in grads:
                touched |= g.reshape(self.rows, -1).ne(0).any(1)
            self.first_step.masked_fill_(waiting & touched, self.t)
        b1, b2 = self.betas
        t = self.row_steps().double()
        alpha = torch.where(t > 0, self._row_lr * (1 - b2**t).sqrt() / (1 - b1**t), 0.0).float()
        for u in self._update:
            u.zero_()
        # The kernel writes −m/(√v + ε) into the zeroed buffers: step size 1, and a step count so large
        # that its bias corrections are exactly 1.
        parts = [self._parts(i, g) for i, g in enumerate(grads)]
        lists = [[piece[k] for pieces in parts for piece in pieces] for k in range(4)]
        torch._fused_adam_(
            lists[0],
            lists[1],
            lists[2],
            lists[3],
            [],
            self._steps,
            lr=1.0,
            beta1=b1,
            beta2=b2,
            weight_decay=0.0,
            eps=self.eps,
            amsgrad=False,
            maximize=False,
        )
        for p, u in zip(self.params, self._update):
            p.detach().addcmul_(u[: p.numel()].view_as(p), alpha.view(-1, *([1] * (p.dim() - 1))))

    def _parts(self, i: int, grad: torch.Tensor) -> list[tuple[torch.Tensor, ...]]:
        """(update, grad, m, v) of parameter i as its whole _LANES-vectors and its padded last one."""
        flat = grad.reshape(-1)  # as laid out as the parameter
        n = flat.numel()
        whole = n - n % _LANES
        parts = []
        if whole:
            parts.append((self._update[i][:whole], flat[:whole], self._m[i][:whole], self._v[i][:whole]))
        if whole < n:
            tail = self._tail_grad[i]
            tail[: n - whole].copy_(flat[whole:])
            parts.append((self._update[i][whole:], tail, self._m[i][whole:], self._v[i][whole:]))
        return parts

    def minimise(self, loss: torch.Tensor) -> None:
        self.zero_grad()
        loss.backward()
        self.step()


_NO_BIAS_CORRECTION = 1e12  # β^step underflows to 0 for β < 1
_LANES = 64  # a multiple of the fused kernel's vector width (8 or 16 floats)


def _padded(p: torch.Tensor) -> torch.Tensor:
    return torch.zeros(-(-p.numel() // _LANES) * _LANES, dtype=p.dtype, device=p.device)


def _pieces(p: torch.Tensor) -> int:
    """How many tensors ``StackedAdam._parts`` hands the kernel for ``p``: its whole vectors, its padded tail."""
    return int(p.numel() >= _LANES) + int(p.numel() % _LANES > 0)


def lanewise(fn: Callable[[torch.Tensor], torch.Tensor], x: torch.Tensor) -> torch.Tensor:
    """An elementwise ``fn`` (e.g. ``torch.sigmoid``) on x, each element computed as it would be in a
    tensor of any other size: torch's kernels compute most elements a vector at a time and the last
    few one by one, which rounds differently for some functions (sigmoid, log1p); on a copy padded to
    a multiple of _LANES every element takes the vector path."""
    flat = _padded(x)
    flat[: x.numel()] = x.reshape(-1)
    return fn(flat)[: x.numel()].view_as(x)
