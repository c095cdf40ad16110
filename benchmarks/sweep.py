"""Benchmark: one small sweep on a local cluster of 2 workers against 1; the paper preset's cost per task.

Not a test: it prints what it measured in this one run. Usage: python benchmarks/sweep.py
(make benchmark). The grid is the smoke preset's Cart Pole jobs of 01 and 02 in blocks of one run
(20 tasks); before it, one block of each is timed in this process (as a sweep's worker runs it) against
its notebook run by papermill (as blocks ran before), interleaved, best of three; the last line reads
"sweep speed-up, 2 workers vs 1: <x>x".

``--paper-costs E [--runs R ...] [--env-ids ...]`` instead runs one block task (of R runs, default
10) of each kind of the paper preset for its first E episodes, one at a time on one core, and prints
the episode loop's seconds per episode and per run-episode (as the notebook records it), the rest of
the task (building the population, writing its tables) and the task's cost extrapolated to the preset's
episodes.
Early episodes are the short ones, so the extrapolation is a lower bound: the models' minibatches per
episode are fixed, but measuring and acting grow with an episode's length.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import pandas as pd

from paperlib.domains import CONTROL_ENV_IDS, domain
from paperlib.runners.execution import one_thread, run_notebook, specs_by_name
from paperlib.runners.sweep import Task, build_tasks, connect, execute_task, run_sweep


def small_grid() -> list[Task]:
    return build_tasks("smoke", ["01_accuracy", "02_planning"], ["CartPole-v1"], runs_per_task=1)


def timed_sweep(tasks: list[Task], workers: int) -> float:
    client, cluster = connect(None, workers)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            result = run_sweep(tasks, Path(tmp) / "smoke", client, progress=False)
            seconds = time.perf_counter() - start
        if not result.ok:
            raise SystemExit(f"the benchmark sweep failed: {result.failed} {result.skipped}")
        return seconds
    finally:
        client.close()
        cluster.close()


def paper_task(tasks: list[Task], env_id: str, critic: str | None, n: int | None) -> Task:
    """The paper preset's first block task of a domain (and of a learner, for 02)."""
    for t in tasks:
        p = t.parameters
        if t.kind != "block" or p.get("env_id") != env_id or p["first_run"] != 0:
            continue
        if critic is None and "critics" not in p and p.get("target") == "delta":
            return t
        if critic is not None and p.get("critics") == [critic] and (n is None or p["horizons"] == [n]):
            return t
    raise LookupError((env_id, critic, n))


def block_in_place(repeats: int = 3) -> None:
    """One smoke block of 01 and of 02: in this process (``execute_task``) against its notebook."""
    one_thread()
    tasks = small_grid()
    for notebook in ("01_accuracy", "02_planning"):
        task = next(t for t in tasks if t.kind == "block" and t.notebook == notebook)
        spec = specs_by_name([notebook])[0]
        here, kernel = [], []
        for _ in range(repeats):
            with tempfile.TemporaryDirectory() as tmp:
                start = time.perf_counter()
                execute_task(task, tmp)
                here.append(time.perf_counter() - start)
            with tempfile.TemporaryDirectory() as tmp:
                start = time.perf_counter()
                run_notebook(spec, task.preset, task.parameters, Path(tmp), log_output=False, progress_bar=False)
                kernel.append(time.perf_counter() - start)
        print(
            f"  {notebook} block {task.label}: {min(here):.1f} s in this process, {min(kernel):.1f} s as a notebook: "
            f"{min(kernel) / min(here):.1f}x"
        )


def paper_costs(episodes: int, runs: list[int], env_ids: list[str]) -> None:
    tasks = build_tasks("paper", ["01_accuracy", "02_planning"])
    # 01; then 02's populations: TD(0), the n-step and one-step critics over all horizons at once, the
    # multi-step model at a middle and at the largest n
    kinds = [(None, None), ("model_free", None), ("model_free_nstep", None), ("one_step", None)]
    kinds += [("multi_step", 3), ("multi_step", 10)]
    print(f"paper preset, one block task of each kind and size, its first {episodes} episodes, one core:")
    print(
        f"  {'domain':<15} {'task':<26} {'runs':>4} {'s/episode':>9} {'s/run-ep':>8} {'start':>6} {'episodes':>8}"
        f" {'task, extrapolated':>18}"
    )
    for env_id in env_ids:
        for critic, n in kinds:
            task = paper_task(tasks, env_id, critic, n)
            for r in runs:
                short = replace(task, parameters={**task.parameters, "episodes": episodes, "runs": r})
                with tempfile.TemporaryDirectory() as tmp:
                    wall = execute_task(short, tmp)["seconds"]
                    loop = experiment_seconds(Path(tmp), short)
                per, start = loop / episodes, wall - loop  # start: the population built, its tables written
                full = task.parameters.get("episodes", domain(env_id).episodes["paper"])
                name = "01 accuracy, H = 30" if critic is None else f"02 {critic}"
                name += f" n={n}" if n else " n=all" if critic in ("model_free_nstep", "one_step") else ""
                hours = (start + per * full) / 3600
                print(
                    f"  {env_id:<15} {name:<26} {r:>4} {per:>9.2f} {per / r:>8.3f} {start:>5.0f}s {full:>8}"
                    f" {hours:>16.2f} h",
                    flush=True,
                )


def experiment_seconds(base: Path, task: Task) -> float:
    """The episode loop's own time, as the notebook recorded it beside its raw table."""
    folder = base / "sweep" / "tasks" / task.name
    if task.notebook == "01_accuracy":
        return float(json.loads((folder / "accuracy.csv.meta.json").read_text())["seconds"])
    return float(pd.read_csv(folder / "timings.csv.xz")["seconds"].sum())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--paper-costs", type=int, metavar="EPISODES", help="measure the paper preset's tasks")
    parser.add_argument("--runs", type=int, nargs="+", default=[10], help="with --paper-costs: block sizes to measure")
    parser.add_argument("--env-ids", nargs="+", default=list(CONTROL_ENV_IDS), help="with --paper-costs")
    args = parser.parse_args()
    if args.paper_costs:
        paper_costs(args.paper_costs, args.runs, args.env_ids)
        return
    print("a block in the worker's process against its notebook (smoke, Cart Pole, best of 3):")
    block_in_place()
    tasks = small_grid()
    print(f"sweep of {len(tasks)} tasks (smoke preset, Cart Pole, 01 and 02, blocks of one run)")
    one = timed_sweep(tasks, 1)
    two = timed_sweep(tasks, 2)
    print(f"  1 worker:  {one:6.1f} s ({one / len(tasks):.1f} s per task)")
    print(f"  2 workers: {two:6.1f} s")
    print(f"sweep speed-up, 2 workers vs 1: {one / two:.2f}x")


if __name__ == "__main__":
    main()
