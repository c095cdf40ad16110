"""Stacked networks: the hand-written backward against autograd, the fused per-run Adam against torch's."""

import pytest
import torch

from paperlib.control.nets import StackedAdam, StackedMLP
from paperlib.util.rng import RunStreams


def reference_mlp(x: torch.Tensor, weights, biases) -> torch.Tensor:
    """The same network through autograd: baddbmm and relu, nothing by hand."""
    h = x.reshape(-1, *x.shape[2:])
    for i, (w, b) in enumerate(zip(weights, biases)):
        h = torch.baddbmm(b, h, w)
        if i < len(weights) - 1:
            h = torch.relu(h)
    return h.reshape(*x.shape[:2], *h.shape[1:])


@pytest.mark.parametrize("sizes", [(5, 16, 3), (5, 16, 8, 3), (5, 3)])
def test_stacked_mlp_gradients_equal_autograd(sizes):
    net = StackedMLP(RunStreams([0, 1, 2]), "net", sizes, heads=2)
    x = torch.randn(3, 2, 7, sizes[0], requires_grad=True)
    y = torch.randn(3, 2, 7, sizes[-1])
    out = net(x)
    ((out - y) ** 2).sum().backward()
    ours = [p.grad.clone() for p in net.parameters()] + [x.grad.clone()]
    for p in [*net.parameters(), x]:
        p.grad = None
    ref = reference_mlp(x, net.weights, net.biases)
    torch.testing.assert_close(out, ref)
    ((ref - y) ** 2).sum().backward()
    for a, b in zip(ours, [p.grad for p in net.parameters()] + [x.grad]):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


def test_stacked_mlp_backward_with_a_fixed_input_and_a_broadcast_upstream_gradient():
    """A mean loss sends an expanded (stride-0) gradient; it must come out unchanged, as autograd's does."""
    net = StackedMLP(RunStreams([3, 4]), "net", (4, 8, 2), heads=3)
    x = torch.randn(2, 3, 5, 4)  # no gradient wanted for the input
    upstream = []
    out = net(x)
    out.register_hook(lambda g: upstream.append(g) or None)  # the tensor itself, read after backward
    out.mean().backward()
    ours = [p.grad.clone() for p in net.parameters()]
    for p in net.parameters():
        p.grad = None
    reference_mlp(x, net.weights, net.biases).mean().backward()
    for a, b in zip(ours, [p.grad for p in net.parameters()]):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-7)
    assert torch.equal(upstream[0], torch.full_like(out, 1 / out.numel()))


def test_stacked_adam_is_one_torch_adam_per_run_with_its_own_step_size():
    runs, heads = 4, 2
    lrs = [1e-2, 1e-2, 1e-3, 3e-2]  # three blocks of runs, one with two runs
    w = torch.randn(runs * heads, 3, 5, requires_grad=True)
    b = torch.randn(runs * heads, 1, 5, requires_grad=True)
    opt = StackedAdam([w, b], lrs, runs)
    solo = [
        (
            w[r * heads : (r + 1) * heads].detach().clone().requires_grad_(),
            b[r * heads : (r + 1) * heads].detach().clone().requires_grad_(),
        )
        for r in range(runs)
    ]
    solo_opts = [torch.optim.Adam(ps, lr=lr) for ps, lr in zip(solo, lrs)]
    g = torch.Generator().manual_seed(0)
    for _ in range(6):
        gw, gb = torch.randn(w.shape, generator=g), torch.randn(b.shape, generator=g)
        opt.zero_grad()
        ((w * gw).sum() + (b * gb).sum()).backward()
        opt.step()
        for r, ((sw, sb), so) in enumerate(zip(solo, solo_opts)):
            rows = slice(r * heads, (r + 1) * heads)
            so.zero_grad()
            ((sw * gw[rows]).sum() + (sb * gb[rows]).sum()).backward()
            so.step()
    for r, (sw, sb) in enumerate(solo):  # float32 rounding: α_t is applied after the kernel, not in it
        rows = slice(r * heads, (r + 1) * heads)
        torch.testing.assert_close(w[rows], sw, rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(b[rows], sb, rtol=1e-5, atol=1e-6)


def test_a_row_without_gradient_waits_and_then_starts_as_a_fresh_adam():
    """Head 1 of each run has no loss for the first 5 steps (no valid windows yet, say): it must not
    move, and then follow a torch Adam created at its first gradient, with Adam's first step of size lr
    (a shared step count would make that first step about 3 lr)."""
    runs, heads, lr = 2, 2, 1e-2
    w = torch.randn(runs * heads, 3, 4, requires_grad=True)
    start = w.detach().clone()
    opt = StackedAdam([w], lr, runs)
    late = [r * heads + 1 for r in range(runs)]
    fresh = w.detach()[late].clone().requires_grad_()
    fresh_opt = torch.optim.Adam([fresh], lr=lr)
    g = torch.Generator().manual_seed(1)
    for step in range(12):
        grad = torch.randn(w.shape, generator=g)
        if step < 5:
            grad[late] = 0.0
        opt.zero_grad()
        (w * grad).sum().backward()
        opt.step()
        if step < 5:
            torch.testing.assert_close(w.detach()[late], start[late], rtol=0, atol=0)
        else:
            fresh_opt.zero_grad()
            (fresh * grad[late]).sum().backward()
            fresh_opt.step()
            if step == 5:
                moved = (w.detach()[late] - start[late]).abs()
                torch.testing.assert_close(moved, torch.full_like(moved, lr), rtol=1e-4, atol=0)
    torch.testing.assert_close(w.detach()[late], fresh.detach(), rtol=1e-6, atol=1e-7)
    assert opt.row_steps().tolist() == [12, 7, 12, 7]


def test_stacked_adam_rejects_a_step_size_per_run_of_the_wrong_length():
    w = torch.zeros(4, 2, 2, requires_grad=True)
    with pytest.raises(ValueError, match="'lr'"):
        StackedAdam([w], [1e-3, 1e-3, 1e-3], runs=2)


def test_stacked_adam_step_without_gradients_changes_nothing():
    w = torch.ones(2, 1, 3, requires_grad=True)
    opt = StackedAdam([w], 1e-3, 2)
    opt.step()
    assert torch.equal(w, torch.ones(2, 1, 3)) and opt.t == 0
