"""Benchmark: an episode's time over its matmul floor, at the paper sizes of 01 and 02 on Lunar Lander.

Not a test: it prints figures measured in this one run, on one thread. Usage: python benchmarks/floor.py
[--env-id ...] [--episodes N] (the last step of make benchmark). For each experiment it warms a
population (the paper preset's sizes: the runs of one of its sweep blocks, 01's H, 02's
horizons of the multi-step critic on the run axis), times whole episodes, then records the same
episodes' matrix products in an identical population with ``torch.profiler`` (the forward and the backward ones: ``mm``,
``addmm``, ``bmm``, ``baddbmm``, with their shapes) and times those same products alone, on
contiguous random tensors of the recorded shapes, as many times as the episode made each. The floor
is what the episode cannot go below without changing its work on a CPU; the ratio is the rest of the
engine (autograd, optimizers, sampling, the environments) on top of it. Beside it, from the recording:
the same products' time in place (operands fresh from the rest of the step, not hot in cache as
alone), and the time the other ops take of their own; what is left of an episode is Python and the
autograd engine between the ops. The last line reads
"engine / matmul floor: 01 <x>, 02 <y>".
"""

from __future__ import annotations

import argparse
import time
from collections import Counter

import torch
from torch.profiler import ProfilerActivity, profile

from paperlib.control.experiments import SPEC as ACCURACY_SPEC
from paperlib.control.experiments import AccuracyConfig, AccuracyExperiment, torch_threads
from paperlib.control.planning_experiment import SPEC as PLANNING_SPEC
from paperlib.control.planning_experiment import PlanningConfig, PlanningExperiment
from paperlib.domains import domain
from paperlib.runners.sweep import runs_per_task_of

MATMULS = ("aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm")


def matmul_calls(step) -> tuple[Counter, float, Counter]:
    """One call of ``step`` recorded: (op, input shapes) -> how many times it makes each product (outermost
    matmul events only); the seconds those products took in place; and the self seconds of every other op."""
    with profile(activities=[ProfilerActivity.CPU], record_shapes=True) as prof:
        step()
    calls: Counter = Counter()
    in_place, others = 0.0, Counter()
    for ev in prof.events():
        parent, nested = ev.cpu_parent, False
        while parent is not None:
            nested |= parent.name in MATMULS
            parent = parent.cpu_parent
        if ev.name in MATMULS and not nested:
            calls[(ev.name, tuple(tuple(s) for s in ev.input_shapes if s))] += 1
            in_place += ev.cpu_time_total / 1e6
        elif not nested and ev.name.startswith("aten::"):
            others[ev.name] += ev.self_cpu_time_total / 1e6
    return calls, in_place, others


def _operands(op: str, shapes: tuple[tuple[int, ...], ...]) -> list[torch.Tensor]:
    gen = torch.Generator().manual_seed(0)
    return [torch.randn(s, generator=gen) for s in shapes[: 3 if op in ("aten::addmm", "aten::baddbmm") else 2]]


def floor_seconds(calls: Counter, repeats: int) -> float:
    """The recorded products alone: the median over ``repeats`` of their total time."""
    fns = {"aten::mm": torch.mm, "aten::addmm": torch.addmm, "aten::bmm": torch.bmm, "aten::baddbmm": torch.baddbmm}
    work = [(fns[op], _operands(op, shapes), n) for (op, shapes), n in calls.items()]
    totals = []
    for _ in range(repeats):
        total = 0.0
        for fn, args, n in work:
            fn(*args)
            start = time.perf_counter()
            for _ in range(n):
                fn(*args)
            total += time.perf_counter() - start
        totals.append(total)
    return sorted(totals)[len(totals) // 2]


def measure(name: str, make, warm: int, episodes: int, repeats: int) -> float:
    """Episodes ``warm``… of one population timed, and the same episodes of a second, identical one
    (the same seeds compute the same bits) recorded: the floor is of exactly the timed work."""
    timed, recorded = make(), make()
    for exp in (timed, recorded):
        for _ in range(warm):
            exp.step()
    start = time.perf_counter()
    for _ in range(episodes):
        timed.step()
    engine = (time.perf_counter() - start) / episodes
    calls, in_place, others = matmul_calls(lambda: [recorded.step() for _ in range(episodes)])
    floor = floor_seconds(calls, repeats) / episodes
    print(
        f"{name}: {engine:.3f} s/episode (episodes {warm}..{warm + episodes - 1}), matmul floor {floor:.3f} s/episode "
        f"({sum(calls.values()) // episodes} products per episode, {len(calls)} shapes): {engine / floor:.2f}x",
        flush=True,
    )
    top = ", ".join(f"{op[6:]} {sec / episodes:.3f}" for op, sec in others.most_common(5))
    print(
        f"  under the profiler, s/episode: the same products in place {in_place / episodes:.3f} "
        f"({in_place / episodes / floor:.2f}x the floor); every other op's own time "
        f"{sum(others.values()) / episodes:.3f}, the largest: {top}",
        flush=True,
    )
    return engine / floor


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env-id", default="LunarLander-v3")
    parser.add_argument("--warm", type=int, default=2, help="untimed episodes first")
    parser.add_argument("--episodes", type=int, default=3, help="timed episodes")
    parser.add_argument("--repeats", type=int, default=5, help="repeats of the floor's products")
    args = parser.parse_args(argv)
    d = domain(args.env_id)
    acc, plan = ACCURACY_SPEC.presets["paper"], PLANNING_SPEC.presets["paper"]
    acc_runs = runs_per_task_of("01_accuracy", args.env_id, acc["target"])
    plan_runs = runs_per_task_of("02_planning", args.env_id, "multi_step")
    accuracy = AccuracyConfig(env_id=args.env_id, runs=acc_runs, max_horizon=acc["max_horizon"])
    with torch_threads(1):
        r1 = measure(
            f"01_accuracy {d.label} R={acc_runs} H={acc['max_horizon']}",
            lambda: AccuracyExperiment(accuracy),
            args.warm,
            args.episodes,
            args.repeats,
        )
        cfg = PlanningConfig(env_id=args.env_id, critic="multi_step", horizons=tuple(plan["horizons"]), runs=plan_runs)
        r2 = measure(
            f"02_planning {d.label} multi_step R={plan_runs} n={list(plan['horizons'])}",
            lambda: PlanningExperiment(cfg),
            args.warm,
            args.episodes,
            args.repeats,
        )
    print(f"engine / matmul floor: 01 {r1:.2f}, 02 {r2:.2f}")


if __name__ == "__main__":
    main()
