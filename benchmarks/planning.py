"""Benchmark of the planning experiment: critic-target cost, thread count, population layout, paper-preset cost.

Not a test: it prints figures measured in this one run. Usage: python benchmarks/planning.py
(make benchmark). Sections:
  1. one critic-target batch (32 (s₀, a₀) per run) of each critic, relative to model_free (TD(0));
  2. one planning population's episode with 1 and with 2 intra-op threads;
  3. the horizons of one critic as one population (horizon on the run axis) against one
     population per horizon: the measurement behind ``planning_experiment.populations``;
  4. the paper preset at R = 50 on Cart Pole: every population's cost per episode on early
     episodes, extrapolated to the preset's episodes. The last line reads
     "paper preset, Cart Pole, R=50: <h> h".
"""

from __future__ import annotations

import argparse
import time

import torch

from paperlib.control.experiments import torch_threads
from paperlib.control.planning import CRITICS
from paperlib.control.planning_experiment import SPEC, PlanningConfig, PlanningExperiment, populations
from paperlib.domains import domain


def warm(cfg: PlanningConfig, episodes: int = 2) -> PlanningExperiment:
    exp = PlanningExperiment(cfg)
    for _ in range(episodes):
        exp.step()
    return exp


def target_cost(exp: PlanningExperiment, repeats: int) -> float:
    """Seconds per critic-target batch, on one fixed minibatch."""
    w = exp.buffer.sample_windows(exp.streams, ("critic", exp.episode, 0), [1], exp.hp.critic_batch_size)
    _ = w.start, w.actions
    exp.target_fn(w, exp.episode, 0)
    start = time.perf_counter()
    for b in range(repeats):
        exp.target_fn(w, exp.episode, b)
    return (time.perf_counter() - start) / repeats


def episode_cost(exp: PlanningExperiment, episodes: int) -> float:
    start = time.perf_counter()
    for _ in range(episodes):
        exp.step()
    return (time.perf_counter() - start) / episodes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--env-id", default="CartPole-v1")
    parser.add_argument("--runs", type=int, default=5, help="runs of sections 1-3")
    parser.add_argument("--repeats", type=int, default=50)
    parser.add_argument("--episodes", type=int, default=3, help="timed episodes per population")
    parser.add_argument("--paper-runs", type=int, default=50)
    args = parser.parse_args()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads available; sections 1, 3, 4 on 1 thread")

    print(f"\n1. One critic-target batch, {args.env_id}, R={args.runs}, relative to model_free (TD(0))")
    with torch_threads(1):
        for n in (3, 10):
            costs = {}
            for critic in CRITICS:
                horizons = (0,) if critic == "model_free" else (n,)
                cfg = PlanningConfig(env_id=args.env_id, critic=critic, horizons=horizons, runs=args.runs)
                costs[critic] = target_cost(warm(cfg), args.repeats)
            line = "  ".join(f"{c} {costs[c] * 1e3:.2f} ms ({costs[c] / costs['model_free']:.1f}x)" for c in CRITICS)
            print(f"  n={n:<2} {line}", flush=True)

    print(f"\n2. One multi_step population (n=3, R={args.runs}) per episode, by intra-op threads")
    cfg = PlanningConfig(env_id=args.env_id, critic="multi_step", horizons=(3,), runs=args.runs)
    for threads in (1, 2, 1):
        with torch_threads(threads):
            print(f"  {threads} thread(s): {episode_cost(warm(cfg), args.episodes):.3f} s/episode", flush=True)

    print(f"\n3. Horizons (1, 3, 10) of one critic: one population against one per horizon, R={args.runs}")
    with torch_threads(1):
        for critic in ("model_free_nstep", "one_step", "multi_step"):
            base = PlanningConfig(env_id=args.env_id, critic=critic, horizons=(1, 3, 10), runs=args.runs)
            together = episode_cost(warm(base), args.episodes)
            apart = sum(
                episode_cost(
                    warm(PlanningConfig(env_id=args.env_id, critic=critic, horizons=(n,), runs=args.runs)),
                    args.episodes,
                )
                for n in (1, 3, 10)
            )
            print(
                f"  {critic:<17} one population {together:.3f} s/episode, one per horizon {apart:.3f} s/episode "
                f"(together is {apart / together:.2f}x faster)",
                flush=True,
            )

    preset = SPEC.presets["paper"]
    episodes = domain(args.env_id).episodes["paper"]
    print(
        f"\n4. Paper preset, {args.env_id}, R={args.paper_runs}, horizons {preset['horizons']}: "
        f"seconds per episode on episodes 3..{2 + args.episodes}, x {episodes} episodes"
    )
    total = 0.0
    with torch_threads(1):
        for critic, horizons in populations(preset["critics"], preset["horizons"]):
            cfg = PlanningConfig(env_id=args.env_id, critic=critic, horizons=horizons, runs=args.paper_runs)
            cost = episode_cost(warm(cfg), args.episodes)
            total += cost * episodes
            print(
                f"  {critic:<17} n={list(horizons)}: {cost:.2f} s/episode -> {cost * episodes / 3600:.2f} h", flush=True
            )
    print(
        f"paper preset, {args.env_id}, R={args.paper_runs}: {total / 3600:.1f} h "
        "(early episodes are short: later, longer episodes add environment time)"
    )


if __name__ == "__main__":
    main()
