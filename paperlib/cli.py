"""Command line: `paperlib list` and `paperlib reproduce` (runs the notebooks in order under papermill)."""
from __future__ import annotations

import argparse
import importlib
import shutil
import sys
import time
from pathlib import Path
from typing import Sequence

from .config import CONTROL_ENV_IDS, PRESETS, NotebookSpec, ParameterError, default_preset, output_root

# Notebook order is the paper's order; each module holds its notebook's spec as SPEC.
NOTEBOOK_MODULES: tuple[str, ...] = ("paperlib.theory", "paperlib.experiments", "paperlib.breakout")


def notebook_specs() -> list[NotebookSpec]:
    specs = []
    for name in NOTEBOOK_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as err:
            if err.name == name:  # a notebook that has not landed yet
                continue
            raise
        specs.append(module.SPEC)
    return sorted(specs, key=lambda s: s.name)


def _spec_by_name(names: Sequence[str] | None) -> list[NotebookSpec]:
    specs = notebook_specs()
    if not names:
        return specs
    known = {s.name: s for s in specs}
    for n in names:
        if n.removesuffix(".ipynb") not in known:
            raise ParameterError(f"parameter '--only' = {n!r} is not allowed: expected one of {sorted(known)}")
    return [known[n.removesuffix(".ipynb")] for n in names]


def cmd_list(_: argparse.Namespace) -> int:
    for spec in notebook_specs():
        print(f"{spec.name}  {spec.title}")
        for p in spec.all_params:
            print(f"    {p.name:<16} {p.allowed():<40} {p.help}")
        for preset in PRESETS:
            if preset in spec.presets:
                values = ", ".join(f"{k}={v}" for k, v in spec.presets[preset].items())
                jobs = spec.jobs(preset)
                print(f"    [{preset}] {values}  ({len(jobs)} job{'s' * (len(jobs) != 1)})")
        print()
    return 0


def run_notebook(spec: NotebookSpec, preset: str, parameters: dict, output_dir: Path,
                 log_output: bool = True) -> Path:
    """Execute one notebook with papermill; the executed copy lands atomically in output_dir."""
    import papermill

    output_dir.mkdir(parents=True, exist_ok=True)
    final = output_dir / f"{spec.name}.ipynb"
    partial = output_dir / f".{spec.name}.running.ipynb"
    params = dict(parameters, preset=preset, output_dir=str(output_dir))
    try:
        papermill.execute_notebook(str(spec.path), str(partial), parameters=params, kernel_name="python3",
                                   progress_bar=True, log_output=log_output, cwd=str(spec.path.parent))
    except BaseException:
        failed = output_dir / f"{spec.name}.failed.ipynb"
        if partial.exists():
            shutil.move(partial, failed)
            print(f"paperlib: {spec.name} failed; partial notebook kept at {failed}", file=sys.stderr)
        raise
    partial.replace(final)
    return final


def cmd_reproduce(args: argparse.Namespace) -> int:
    specs = _spec_by_name(args.only)
    root = Path(args.output_dir) if args.output_dir else output_root()
    jobs = [(spec, job) for spec in specs for job in spec.jobs(args.preset)]
    start = time.perf_counter()
    for i, (spec, job) in enumerate(jobs, 1):
        job = dict(job)
        subdir = job.pop("subdir", "")
        out = root / args.preset / spec.name / subdir
        label = f"{spec.name}" + (f" [{subdir}]" if subdir else "")
        print(f"\n=== [{i}/{len(jobs)}] {label} at preset {args.preset!r} -> {out}", flush=True)
        t0 = time.perf_counter()
        run_notebook(spec, args.preset, job, out, log_output=not args.quiet)
        print(f"=== [{i}/{len(jobs)}] {label} done in {time.perf_counter() - t0:.0f} s", flush=True)
    print(f"\npaperlib: {len(jobs)} notebook runs in {time.perf_counter() - start:.0f} s under {root / args.preset}")
    return 0


def cmd_tune_critic(args: argparse.Namespace) -> int:
    from .experiments import TUNING_SEED, tune_critic_lr
    from .results import save_csv

    table = tune_critic_lr(args.env_id, args.episodes, args.runs_per_lr)
    print(f"{args.env_id}: critic step sizes on tuning seeds (base {TUNING_SEED}), {args.episodes} episodes, "
          f"{args.runs_per_lr} runs each\n{table.to_string(index=False)}")
    path = Path(args.output_dir or output_root()) / "tuning" / f"critic_lr_{args.env_id}.csv"
    save_csv(table, path, vars(args) | {"func": None})
    print(f"written: {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="paperlib", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p_list = sub.add_parser("list", help="notebooks, their parameters and presets")
    p_list.set_defaults(func=cmd_list)
    p_rep = sub.add_parser("reproduce", help="run the notebooks in order under papermill")
    p_rep.add_argument("--preset", default=default_preset(), choices=PRESETS,
                       help="smoke: seconds per notebook; quick: the paper in ~30 min on 2 cores; "
                            "paper: appendix settings and 50 runs")
    p_rep.add_argument("--only", nargs="+", metavar="NOTEBOOK", help="run only these notebooks (by name)")
    p_rep.add_argument("--output-dir", help="root of the results (default: outputs/)")
    p_rep.add_argument("--quiet", action="store_true", help="do not stream the notebooks' own output")
    p_rep.set_defaults(func=cmd_reproduce)
    p_tune = sub.add_parser("tune-critic", help="sweep the appendix's critic step sizes on tuning seeds")
    p_tune.add_argument("--env-id", required=True, choices=CONTROL_ENV_IDS)
    p_tune.add_argument("--episodes", type=int, default=200)
    p_tune.add_argument("--runs-per-lr", type=int, default=5)
    p_tune.add_argument("--output-dir", help="root of the results (default: outputs/)")
    p_tune.set_defaults(func=cmd_tune_critic)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ParameterError as err:
        print(f"paperlib: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
