"""Benchmark: a population of R runs in lockstep against R solo runs, and model-training throughput.

Not a test: it prints ratios measured in this one run. Usage: python benchmarks/population.py
(make benchmark). The line "population speed-up at R=50: <x>x" ends the population part (the one
before it repeats the largest R on one thread, to show how the ratio depends on the cores); the
last line reads "sliced first layer speed-up at H=30: <x>x": a multi-step training step with the
heads' first layers cut to the action slots they use (models.default_head_groups) against the dense
layout.
"""

from __future__ import annotations

import argparse
import time

import torch

from paperlib.config import APPENDIX
from paperlib.control.buffers import PopulationBuffer
from paperlib.control.experiments import AccuracyConfig, AccuracyExperiment, run_seeds
from paperlib.control.models import MultiStepModel, default_head_groups
from paperlib.util.rng import RunStreams


def time_experiment(cfg: AccuracyConfig, seeds: list[int]) -> float:
    start = time.perf_counter()
    exp = AccuracyExperiment(cfg, seeds=seeds)
    for _ in range(cfg.episodes):
        exp.step()
    return time.perf_counter() - start


def population_vs_solo(runs: int, cfg: AccuracyConfig) -> tuple[float, float]:
    seeds = run_seeds(cfg.seed, runs)
    together = time_experiment(cfg, seeds)
    apart = sum(time_experiment(cfg, [s]) for s in seeds)
    return together, apart


def _filled_buffer(runs: int, env_id: str) -> PopulationBuffer:
    """A buffer of real episodes from a random-policy population (one episode per run, five times)."""
    cfg = AccuracyConfig(env_id=env_id, runs=runs, max_horizon=1)
    exp = AccuracyExperiment(cfg, with_models=False)
    for e in range(5):
        exp.buffer.add(exp.envs.play(lambda obs, t: exp.agent.act(obs, e, t)))  # noqa: B023 (called within the iteration)
    return exp.buffer


def training_throughput(runs: int, horizon: int, steps: int, env_id: str = "CartPole-v1") -> dict[str, float]:
    """Member-updates per second (one member = one network T̂ˡ of one run) for three implementations."""
    hp = APPENDIX[env_id]
    buffer = _filled_buffer(runs, env_id)
    d, A, B, hidden = buffer.obs_dim, 2, hp.transition_batch_size, hp.transition_hidden
    model = MultiStepModel(RunStreams(run_seeds(0, runs)), d, A, horizon, hidden, hp.transition_lr, 1, B)
    model.refresh_statistics(buffer, 0)
    members = runs * horizon
    w = buffer.sample_windows(model.streams, ("bench", 0), model.horizons, B, horizon)
    _ = w.start, w.end  # gather the states once; the model's step still looks up its action slots
    out = {}

    def timed(step, n) -> float:
        step()
        start = time.perf_counter()
        for _ in range(n):
            step()
        return members * n / (time.perf_counter() - start)

    out["paperlib MultiStepModel"] = timed(lambda: model.opt.minimise(model.loss(w)), steps)

    # The same shapes as a plain stacked-weight (bmm/einsum) ensemble with torch.optim.Adam.
    in_dim = d + horizon * A
    x = torch.randn(members, B, in_dim)
    y = torch.randn(members, B, d)
    w1 = torch.nn.Parameter(torch.randn(members, in_dim, hidden) * in_dim**-0.5)
    b1 = torch.nn.Parameter(torch.zeros(members, 1, hidden))
    w2 = torch.nn.Parameter(torch.randn(members, hidden, d) * hidden**-0.5)
    b2 = torch.nn.Parameter(torch.zeros(members, 1, d))
    opt = torch.optim.Adam([w1, b1, w2, b2], lr=1e-3)

    def einsum_step():
        h = torch.relu(torch.einsum("gbi,gio->gbo", x, w1) + b1)
        loss = ((torch.einsum("gbi,gio->gbo", h, w2) + b2 - y) ** 2).mean((1, 2)).sum()
        opt.zero_grad()
        loss.backward()
        opt.step()

    out["einsum ensemble + torch Adam"] = timed(einsum_step, steps)

    # A plain loop over separately built nn.Modules, each with its own Adam.
    nets = [
        torch.nn.Sequential(torch.nn.Linear(in_dim, hidden), torch.nn.ReLU(), torch.nn.Linear(hidden, d))
        for _ in range(members)
    ]
    opts = [torch.optim.Adam(n.parameters(), lr=1e-3) for n in nets]

    def loop_step():
        for g, (net, o) in enumerate(zip(nets, opts)):
            loss = ((net(x[g]) - y[g]) ** 2).mean()
            o.zero_grad()
            loss.backward()
            o.step()

    out["loop over nn.Modules"] = timed(loop_step, max(1, steps // 10))
    return out


def sliced_vs_dense(runs: int, horizon: int, steps: int, env_id: str = "CartPole-v1") -> tuple[float, float]:
    """Seconds per multi-step training step (appendix sizes, ``runs`` runs, H = ``horizon``) with every
    head's first layer reading all H action slots (``head_groups=1``, the dense layout) and with the
    heads in ``models.default_head_groups(horizon)`` groups that read only the slots they use."""
    hp = APPENDIX[env_id]
    buffer = _filled_buffer(runs, env_id)
    out = []
    for groups in (1, None):
        streams = RunStreams(run_seeds(0, runs))
        model = MultiStepModel(
            streams, buffer.obs_dim, 2, horizon, hp.transition_hidden, hp.transition_lr, 1, hp.transition_batch_size,
            head_groups=groups,
        )  # fmt: skip
        model.refresh_statistics(buffer, 0)
        w = buffer.sample_windows(streams, ("bench", 0), model.horizons, hp.transition_batch_size, horizon)
        model.opt.minimise(model.loss(w))
        start = time.perf_counter()
        for _ in range(steps):
            model.opt.minimise(model.loss(w))
        out.append((time.perf_counter() - start) / steps)
    return out[0], out[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--max-horizon", type=int, default=10)
    parser.add_argument("--runs", type=int, nargs="+", default=[1, 10, 50])
    parser.add_argument("--throughput-steps", type=int, default=30)
    args = parser.parse_args()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")

    print("\nModel training: member-updates per second (50 runs x 10 horizons, batch 128, Cart Pole sizes)")
    tp = training_throughput(50, 10, args.throughput_steps)
    for name, rate in tp.items():
        print(f"  {name:<32} {rate:12.0f} /s")
    ours = tp["paperlib MultiStepModel"]
    print(
        f"  paperlib / einsum ensemble: {ours / tp['einsum ensemble + torch Adam']:.2f}x;"
        f" paperlib / loop: {ours / tp['loop over nn.Modules']:.1f}x"
    )

    cfg = AccuracyConfig(env_id="CartPole-v1", runs=1, episodes=args.episodes, max_horizon=args.max_horizon)
    print(f"\nWhole accuracy experiment, Cart Pole, {cfg.episodes} episodes, H = {cfg.max_horizon}, appendix settings")
    speedup = {}
    for runs in args.runs:
        together, apart = population_vs_solo(runs, cfg)
        speedup[runs] = apart / together
        print(
            f"  R={runs:<3} population {together:7.1f} s   {runs} solo runs {apart:7.1f} s   "
            f"speed-up {speedup[runs]:5.1f}x",
            flush=True,
        )
    last = max(speedup)
    threads = torch.get_num_threads()
    if threads > 1:
        # Where the time goes: a population this large is compute-bound and uses every core,
        # a solo run is bound by per-operation overhead and does not, so the ratio grows with cores.
        torch.set_num_threads(1)
        together, apart = population_vs_solo(last, cfg)
        torch.set_num_threads(threads)
        print(
            f"  R={last:<3} with 1 thread: population {together:7.1f} s   {last} solo runs {apart:7.1f} s   "
            f"speed-up {apart / together:5.1f}x (with {threads} threads: {speedup[last]:.1f}x)"
        )
    print(f"population speed-up at R={last}: {speedup[last]:.1f}x")

    print("\nMulti-step training step, 50 runs, Cart Pole sizes, dense first layer vs groups of heads")
    ratio = {}
    for horizon in (10, 30):
        dense, sliced = sliced_vs_dense(50, horizon, args.throughput_steps)
        ratio[horizon] = dense / sliced
        cut = f"{default_head_groups(horizon)} group(s) {sliced * 1e3:7.1f} ms"
        print(f"  H={horizon:<3} dense {dense * 1e3:7.1f} ms   {cut}   {ratio[horizon]:.2f}x")
    print(f"sliced first layer speed-up at H=30: {ratio[30]:.2f}x")


if __name__ == "__main__":
    main()
