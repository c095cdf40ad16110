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
                raise ValueError(f"parameter 'head' = {head} with input of {heads} heads is not allowed: "
                                 f"expected 0 <= head < {self.heads} and one input head")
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
    """Adam (Kingma & Ba) over stacked parameters, with a step size per run.

    Adam is elementwise, so on stacked weights it is exactly one independent Adam per run,
    provided each run's loss is summed (not averaged) into the population loss. The step runs
    torch's fused Adam kernel (the one behind ``torch.optim.Adam(fused=True)``) once per block of
    consecutive runs that share a step size: one call for a whole population at one step size.
    Step sizes are fixed at construction; one step count serves all parameters.
    """

    def __init__(self, params: Sequence[torch.Tensor], lr: float | Sequence[float], runs: int,
                 betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8):
        self.params = list(params)
        lr_t = torch.as_tensor(lr, dtype=torch.float32).flatten()
        if lr_t.numel() == 1:
            lr_t = lr_t.expand(runs)
        if lr_t.numel() != runs:
            raise ValueError(f"parameter 'lr' has {lr_t.numel()} values: expected 1 or one per run ({runs})")
        bad = [tuple(p.shape) for p in self.params if p.shape[0] % runs or not p.is_contiguous()]
        if bad:  # the fused kernel works on flat memory, run by run
            raise ValueError(f"parameter 'params': tensors of shapes {bad} are not contiguous or have no "
                             f"leading axis of {runs} runs")
        self.lr = lr_t.clone()
        self.runs, self.betas, self.eps, self.t = runs, betas, eps, 0
        self.m = [torch.zeros_like(p) for p in self.params]
        self.v = [torch.zeros_like(p) for p in self.params]
        # Blocks [a, b) of consecutive runs with one step size.
        values = self.lr.tolist()
        edges = [0] + [r for r in range(1, runs) if values[r] != values[r - 1]] + [runs]
        self.blocks = [(a, b, values[a]) for a, b in zip(edges[:-1], edges[1:])]

    def zero_grad(self) -> None:
        for p in self.params:
            p.grad = None

    def _rows(self, t: torch.Tensor, a: int, b: int) -> torch.Tensor:
        """Runs a..b−1 of a stacked tensor, as a view."""
        k = t.shape[0] // self.runs
        return t[a * k:b * k]

    @torch.no_grad()
    def step(self) -> None:
        live = [i for i, p in enumerate(self.params) if p.grad is not None]
        if not live:
            return
        self.t += 1
        grads = [self.params[i].grad.contiguous() for i in live]  # as laid out as the parameters
        b1, b2 = self.betas
        for a, b, lr in self.blocks:
            # The op behind torch.optim.Adam(fused=True); it reads the step count from state_steps.
            torch._fused_adam_([self._rows(self.params[i].detach(), a, b) for i in live],
                               [self._rows(g, a, b) for g in grads],
                               [self._rows(self.m[i], a, b) for i in live],
                               [self._rows(self.v[i], a, b) for i in live], [],
                               [torch.tensor(float(self.t)) for _ in live], lr=lr, beta1=b1, beta2=b2,
                               weight_decay=0.0, eps=self.eps, amsgrad=False, maximize=False)

    def minimise(self, loss: torch.Tensor) -> None:
        self.zero_grad()
        loss.backward()
        self.step()
