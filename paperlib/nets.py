"""Networks with a leading run axis: stacked-weight MLPs (batched matmul) and a per-run Adam."""

from __future__ import annotations

import math
from typing import Sequence

import torch

from .rng import RunStreams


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
            h = torch.baddbmm(b, h, w)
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
            grad_w[i] = torch.bmm(inputs[i].transpose(1, 2), g)
            grad_b[i] = g.sum(1, keepdim=True)
            if i > 0 or ctx.needs_input_grad[0]:
                g = torch.bmm(g, weights[i].transpose(1, 2))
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
        lr_t = torch.as_tensor(lr, dtype=torch.float64).flatten()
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
        self.lr = lr_t.clone()
        self.runs, self.betas, self.eps, self.t = runs, betas, eps, 0
        self.m = [torch.zeros_like(p) for p in self.params]
        self.v = [torch.zeros_like(p) for p in self.params]
        self._update = [torch.zeros_like(p) for p in self.params]
        self._row_lr = self.lr.repeat_interleave(self.rows // runs)
        self.first_step = torch.zeros(self.rows, dtype=torch.int64)  # 0: the row has had no gradient yet

    def zero_grad(self) -> None:
        for p in self.params:
            p.grad = None

    def share_step_count(self) -> None:
        """Before the first step: count steps from the first call for every row, one count for all
        (the behaviour before per-row counts, kept to measure what they change)."""
        if self.t:
            raise RuntimeError("share_step_count() must be called before the first step")
        self.first_step.fill_(1)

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
        grads = [p.grad.contiguous() for p in self.params]  # as laid out as the parameters
        waiting = self.first_step == 0
        if waiting.any():
            touched = torch.zeros(self.rows, dtype=torch.bool)
            for g in grads:
                touched |= g.reshape(self.rows, -1).ne(0).any(1)
            self.first_step[waiting & touched] = self.t
        b1, b2 = self.betas
        t = self.row_steps().double()
        alpha = torch.where(t > 0, self._row_lr * (1 - b2**t).sqrt() / (1 - b1**t), 0.0).float()
        updates = [u.zero_() for u in self._update]
        # The kernel writes −m/(√v + ε) into the zeroed buffers: step size 1, and a step count so large
        # that its bias corrections are exactly 1.
        torch._fused_adam_(
            updates,
            grads,
            self.m,
            self.v,
            [],
            [torch.tensor(_NO_BIAS_CORRECTION) for _ in updates],
            lr=1.0,
            beta1=b1,
            beta2=b2,
            weight_decay=0.0,
            eps=self.eps,
            amsgrad=False,
            maximize=False,
        )
        for p, u in zip(self.params, updates):
            p.detach().addcmul_(u, alpha.view(-1, *([1] * (p.dim() - 1))))

    def minimise(self, loss: torch.Tensor) -> None:
        self.zero_grad()
        loss.backward()
        self.step()


_NO_BIAS_CORRECTION = 1e12  # β^step underflows to 0 for β < 1
