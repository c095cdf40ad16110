"""Benchmark: the accuracy population (01) on the CPU and on a GPU, and the same seed on both.

Not a test: it prints what it measured in this one run. Usage: python benchmarks/device.py
[--runs R] [--episodes E] [--max-horizon H] [--env-id E]. Each device runs the same population
(appendix settings, the notebook's seeds) for E episodes; episodes per second are counted after the
first episode (a warm-up: CUDA's start, the first allocations), with the host waiting for the device
at the end of each episode. The CPU runs as the notebooks do (one thread, ``CONTROL_THREADS``) and
with all threads. Without CUDA the GPU lines say it was not available and nothing is measured there.
The environments alone (random actions, no acting or learning) give the rate a population bound by
its environments would approach; the count of aten operators in one episode (a ``TorchDispatchMode``,
on the CPU) is a lower bound on its kernel launches on a GPU.
The last lines read "episodes per second at R=<R>: ..." and "same seed, cuda vs cpu: ...".
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, replace

import numpy as np
import torch
from torch.utils._python_dispatch import TorchDispatchMode

from paperlib.config import torch_threads
from paperlib.control.envs import EnvPopulation
from paperlib.control.experiments import CONTROL_THREADS, AccuracyConfig, AccuracyExperiment
from paperlib.domains import CONTROL_ENV_IDS
from paperlib.util.rng import run_seeds


@dataclass
class Timed:
    rate: float  # episodes per second after the first
    length: float  # mean episode length (steps) of those episodes
    returns: torch.Tensor  # (episodes, R)
    errors: torch.Tensor  # (episodes − 1, models, R, H), NaN where an episode is too short


def timed_population(cfg: AccuracyConfig, threads: int | None) -> Timed:
    exp = AccuracyExperiment(cfg)
    returns, errors, lengths = [], [], []
    with torch_threads(threads):
        for e in range(cfg.episodes):
            if e == 1:
                start = time.perf_counter()
            rec = exp.step()
            returns.append(rec.episodes.returns().double().cpu())  # the host waits for the episode's end
            lengths.append(float(rec.episodes.lengths.double().mean()))
            if rec.measured:
                errors.append(torch.stack([m.mse.cpu() for m in rec.measured.values()]))
    rate = (cfg.episodes - 1) / (time.perf_counter() - start)
    return Timed(rate, sum(lengths[1:]) / len(lengths[1:]), torch.stack(returns), torch.stack(errors))


def environments_alone(cfg: AccuracyConfig, episodes: int = 10) -> float:
    """Seconds per step of the R environments alone, stepped with uniformly random actions (no
    acting, no learning): what a population whose device work took no time would still spend."""
    envs = EnvPopulation(cfg.env_id, run_seeds(cfg.seed, cfg.runs))
    rng = np.random.default_rng(0)
    steps, start = 0, time.perf_counter()
    for _ in range(episodes):
        ep = envs.play(lambda obs, t: torch.from_numpy(rng.integers(envs.n_actions, size=cfg.runs)))
        steps += ep.actions.shape[1]
    return (time.perf_counter() - start) / steps


class OpCount(TorchDispatchMode):
    """Counts the aten operators an episode runs: each is at least one kernel launch on a GPU."""

    def __init__(self):
        super().__init__()
        self.ops = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        self.ops += 1
        return func(*args, **(kwargs or {}))


def operators_per_episode(cfg: AccuracyConfig, episodes: int = 2) -> tuple[int, int]:
    """(aten operators, environment steps) of the last of ``episodes`` episodes of the population, on the CPU."""
    exp = AccuracyExperiment(cfg)
    for _ in range(episodes - 1):
        exp.step()
    with OpCount() as count:
        rec = exp.step()
    return count.ops, rec.episodes.actions.shape[1]


def compare(a: Timed, b: Timed) -> str:
    """How far b's numbers are from a's: returns, and the models' errors by relative difference."""
    same = int((a.returns == b.returns).sum())
    both = a.errors.isfinite() & b.errors.isfinite()
    rel = ((a.errors - b.errors).abs() / a.errors.abs().clamp(min=1e-12))[both]
    return (
        f"returns equal in {same} of {a.returns.numel()} (episode, run) pairs, max |difference| "
        f"{float((a.returns - b.returns).abs().max()):.3g}; model errors: max relative difference "
        f"{float(rel.max()):.3g}, median {float(rel.median()):.3g}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=50)
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--max-horizon", type=int, default=30)
    parser.add_argument("--env-id", default="CartPole-v1", choices=CONTROL_ENV_IDS)
    args = parser.parse_args()
    if args.episodes < 2:
        parser.error(f"argument --episodes: {args.episodes} is not allowed: expected >= 2 (the first is a warm-up)")
    cfg = AccuracyConfig(env_id=args.env_id, runs=args.runs, episodes=args.episodes, max_horizon=args.max_horizon)
    print(
        f"torch {torch.__version__}; {args.env_id}, R = {args.runs}, H = {args.max_horizon}, {args.episodes} episodes"
    )
    results = {}
    for name, device, threads in (
        (f"cpu, {CONTROL_THREADS} thread", "cpu", CONTROL_THREADS),
        (f"cpu, {torch.get_num_threads()} threads", "cpu", None),
        ("cuda", "cuda", CONTROL_THREADS),
    ):
        if device == "cuda" and not torch.cuda.is_available():
            print(f"  {name:<16} not available on this machine: not measured")
            continue
        label = torch.cuda.get_device_name() if device == "cuda" else ""
        results[name] = r = timed_population(replace(cfg, device=device), threads)
        print(f"  {name:<16} {r.rate:7.3f} episodes/s ({r.length:.0f} steps per episode on average) {label}")
    per_step = environments_alone(cfg)
    length = results[f"cpu, {CONTROL_THREADS} thread"].length
    print(
        f"  environments alone (random actions): {per_step * 1e3:.2f} ms per step for all {args.runs} runs; "
        f"at {length:.0f} steps per episode at most {1 / (per_step * length):.1f} episodes/s"
    )
    ops, steps = operators_per_episode(replace(cfg, episodes=2))
    print(f"  one episode ({steps} steps) runs {ops} aten operators, each at least one kernel on a GPU")
    rates = ", ".join(f"{name} {r.rate:.3f}" for name, r in results.items())
    print(f"episodes per second at R={args.runs}: {rates}")
    cpu = results[f"cpu, {CONTROL_THREADS} thread"]
    for name, r in results.items():
        if name != f"cpu, {CONTROL_THREADS} thread":
            print(f"same seed, {name} vs cpu, {CONTROL_THREADS} thread: {compare(cpu, r)}")


if __name__ == "__main__":
    main()
