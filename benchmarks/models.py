"""Benchmark: what one training update of each transition model costs, the unrolled model against the
multi-step model it is compared with (beyond the paper).

Not a test: it prints times measured in this one run, the models alternated, one thread. Usage:
python benchmarks/models.py [--runs R] [--horizons 10 20] (make benchmark). Each line gives the
median milliseconds per minibatch update (the appendix's batch size, a buffer of real Cart Pole
episodes) of the one-step, multi-step and unrolled models, and the linear model's refit per episode;
the last line reads "unrolled / multi-step at H=<H>: <x>x".
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from paperlib.config import APPENDIX
from paperlib.control.experiments import AccuracyConfig, AccuracyExperiment, transition_kwargs
from paperlib.control.models import LinearModel, MultiStepModel, OneStepModel, UnrolledModel, fit


def _experiment(runs: int, env_id: str) -> AccuracyExperiment:
    """A population whose buffer holds 20 episodes of its (untrained) policy."""
    exp = AccuracyExperiment(AccuracyConfig(env_id=env_id, runs=runs, max_horizon=1), with_models=False)
    for e in range(20):
        exp.buffer.add(exp.envs.play(lambda obs, t: exp.agent.act(obs, e, t)))  # noqa: B023 (called within the iteration)
    return exp


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--horizons", type=int, nargs="+", default=[10, 20])
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--env-id", default="CartPole-v1")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    exp = _experiment(args.runs, args.env_id)
    hp, d, A = APPENDIX[args.env_id], exp.envs.obs_dim, exp.envs.n_actions
    common = transition_kwargs(hp, exp.envs) | {"batches": 1}
    for H in args.horizons:
        models = {
            "one_step": OneStepModel(exp.streams, d, A, **common),
            "multi_step": MultiStepModel(exp.streams, d, A, H, **common),
            "unrolled": UnrolledModel(exp.streams, d, A, H, **common),
        }
        linear = LinearModel(exp.streams, d, A, low=exp.envs.low, high=exp.envs.high)
        for m in models.values():
            m.refresh_statistics(exp.buffer, 0)
        times: dict[str, list[float]] = {name: [] for name in [*models, "linear refit"]}
        for i in range(args.repeats):
            for name, m in models.items():
                lengths = [1] if name != "multi_step" else m.horizons
                w = exp.buffer.sample_windows(m.streams, ("bench", i), lengths, m.batch_size, H)
                start = time.perf_counter()
                fit(m, lambda b, w=w: w)
                times[name].append(time.perf_counter() - start)
            start = time.perf_counter()
            linear.update(exp.buffer, i)
            times["linear refit"].append(time.perf_counter() - start)
        ms = {name: 1e3 * statistics.median(t) for name, t in times.items()}
        print(f"R={args.runs}, H={H}: " + ", ".join(f"{k} {v:.2f} ms" for k, v in ms.items()), flush=True)
        print(f"unrolled / multi-step at H={H}: {ms['unrolled'] / ms['multi_step']:.1f}x", flush=True)


if __name__ == "__main__":
    main()
