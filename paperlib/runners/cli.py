"""Command line: `paperlib list`, `paperlib reproduce` (a preset's notebooks, whole) and `paperlib sweep` (a preset
cut into tasks) on one scheduler, `paperlib headlines` (the README's), tuning sweeps."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Sequence

from .. import __version__
from ..config import (
    DEVICES,
    PRESETS,
    ParameterError,
    default_preset,
    output_root,
    repo_root,
    results_dir,
)
from ..control.planning import CRITICS
from ..control.tuning import PROTOCOLS, REWARD_CHECK_RUNS
from ..domains import CONTROL_ENV_IDS
from . import sweep
from .execution import NotebookFailed, notebook_specs, one_thread, spec_module
from .publish import build_site, collect, preset_claims, write_forest


def cmd_list(_: argparse.Namespace) -> int:
    for spec in notebook_specs():
        print(f"{spec.name}  {spec.title}")
        for p in spec.all_params:
            print(f"    {p.name:<16} {p.allowed():<40} {p.help}")
        for preset in PRESETS:
            if preset in spec.presets:
                print(_preset_lines(spec, preset))
        print()
    return 0


def module_lines(root: Path | None = None) -> list[str]:
    """Every module of the engine with the first line of its docstring: what it holds, layer by layer."""
    import ast

    package = (root or repo_root()) / "paperlib"
    lines = []
    for path in sorted(package.rglob("*.py"), key=lambda p: (len(p.relative_to(package).parts), p.as_posix())):
        doc = ast.get_docstring(ast.parse(path.read_text())) or ""
        lines.append(f"{path.relative_to(package.parent).as_posix():<40} {doc.splitlines()[0] if doc else ''}")
    return lines


def cmd_modules(_: argparse.Namespace) -> int:
    print("\n".join(module_lines()))
    return 0


def _preset_lines(spec, preset: str) -> str:
    """A preset's values, and for a notebook run per domain a table of what each domain's run gets where
    the domains differ: the parameters every runner resolves (`NotebookSpec.preset_values`)."""
    jobs = spec.jobs(preset)
    per_domain = [spec.preset_values(preset, d) for d in spec.domain_values()]
    names = list(spec.presets[preset]) + [k for v in per_domain for k in v if k not in spec.presets[preset]]
    varying = [k for k in dict.fromkeys(names) if len({repr(v.get(k)) for v in per_domain}) > 1]
    shared = {k: v for k, v in spec.presets[preset].items() if k not in varying and k != spec.domain_param}
    lines = [
        f"    [{preset}] "
        + ", ".join(f"{k}={v}" for k, v in shared.items())
        + f"  ({len(jobs)} job{'s' * (len(jobs) != 1)})"
    ]
    if per_domain:
        header = [spec.domain_param] + varying
        rows = [[str(d)] + [str(v.get(k)) for k in varying] for d, v in zip(spec.domain_values(), per_domain)]
        widths = [max(len(r[i]) for r in [header] + rows) for i in range(len(header))]
        for row in [header] + rows:
            lines.append("        " + "  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip())
    return "\n".join(lines)


def cmd_reproduce(args: argparse.Namespace) -> int:
    root = Path(args.output_dir) if args.output_dir else output_root()
    base = root / args.preset
    tasks = sweep.build_tasks(args.preset, args.only, args.env_ids, device=args.device, whole=True)
    print(f"paperlib: {len(tasks)} notebook runs at preset {args.preset!r}, {args.workers} at a time", flush=True)
    try:
        result = sweep.reproduce(tasks, base, args.workers, progress=not args.quiet)
    except KeyboardInterrupt:
        print("paperlib: interrupted; the finished runs' results and times are kept", file=sys.stderr)
        return 130
    _report_failures(result)
    print(f"\npaperlib: {len(result.done)} of {len(tasks)} notebook runs in {result.seconds:.0f} s under {base}")
    copies = collect(base)
    print(f"paperlib: {len(copies)} executed notebooks for readers in {base / 'notebooks'}")
    return 0 if result.ok else 1


def _report_failures(result: sweep.SweepResult) -> None:
    for error in result.failed.values():
        print(f"paperlib: FAILED {error}", file=sys.stderr)
    for name, why in result.skipped.items():
        print(f"paperlib: skipped {name}: {why}", file=sys.stderr)


def cmd_site(args: argparse.Namespace) -> int:
    root = Path(args.output_dir) if args.output_dir else output_root()
    for preset in args.presets:
        if not any((root / preset / "notebooks").glob("*.ipynb")):
            raise ParameterError(
                f"parameter '--presets' = {preset!r} is not allowed here: {root / preset / 'notebooks'} holds no "
                "executed notebook; `paperlib reproduce` (or `sweep`) writes them"
            )
    index = build_site(root, Path(args.site), args.presets)
    print(f"paperlib: the site of {', '.join(args.presets)} is at {index}")
    return 0


FOREST = "forest.png"  # under outputs/: the README's forest plot of both presets


def cmd_headlines(args: argparse.Namespace) -> int:
    """The README's headline lines of the quick and the paper preset, written from their outputs, the
    account of what computed them in each preset's REPORT.md, the forest plot of every claim and the page of
    the paper beside the reproduction (``beside``)."""
    from ..evidence import progress
    from ..util.results import atomic_write
    from . import beside, provenance

    readme, outputs = Path(args.readme), Path(args.outputs)
    tables = {preset: provenance.preset_provenance(outputs / preset) for preset in ("quick", "paper")}
    text = progress.with_readme_lines(readme.read_text(), outputs, readme_notes(tables))
    atomic_write(readme, lambda tmp: tmp.write_text(text))
    for preset, table in tables.items():
        if args.reports and (outputs / preset / "REPORT.md").exists():
            provenance.write_section(outputs / preset / "REPORT.md", table)
    if args.reports:
        write_forest(preset_claims(outputs), outputs / FOREST)
        beside.write(outputs)
    reports = (
        f", what computed each preset's results in its REPORT.md, {outputs / FOREST} and {outputs / beside.PAGE}"
        if args.reports
        else ""
    )
    print(f"written: the headlines of {readme}{reports}")
    return 0


def readme_notes(tables) -> dict[str, dict[str, str]]:
    """preset -> notebook -> the README line's note (``provenance.notes``)."""
    from . import provenance

    return {preset: provenance.notes(table) for preset, table in tables.items()}


def cmd_sweep(args: argparse.Namespace) -> int:
    root = Path(args.output_dir) if args.output_dir else output_root()
    base = root / args.preset
    tasks = sweep.build_tasks(args.preset, args.only, args.env_ids, args.runs_per_task, args.device)
    if args.scheduler is not None and args.workers is not None:
        raise ParameterError(
            f"parameter '--workers' = {args.workers} is not allowed with '--scheduler': "
            "the workers of that cluster run the tasks"
        )
    workers = args.workers or os.cpu_count() or 1
    if args.dry_run:
        print(sweep.dry_run_text(tasks, base, workers))
        return 0
    mixed = sweep.mixed_jobs(tasks, base)
    if mixed:  # before a cluster starts
        print(f"paperlib: {sweep.MixedEngines(mixed, base)}", file=sys.stderr)
        return 2
    client, cluster = sweep.connect(args.scheduler, workers)
    where = f"the scheduler at {args.scheduler}" if args.scheduler else f"a local cluster of {workers} workers"
    print(f"paperlib: {len(tasks)} tasks on {where}; log: {sweep.sweep_dir(base) / 'sweep.log'}", flush=True)
    try:
        result = sweep.run_sweep(tasks, base, client, retries=args.retries, progress=not args.quiet, hours=args.hours)
    except KeyboardInterrupt:
        print("paperlib: sweep interrupted; the same command resumes it", file=sys.stderr)
        return 130
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    _report_failures(result)
    for name, why in result.deferred.items():
        print(f"paperlib: left for a later sweep {name}: {why}", file=sys.stderr)
    print(f"paperlib: {len(result.done)} of {len(tasks)} tasks done in {result.seconds:.0f} s under {base}")
    copies = collect(base)  # the merges' and whole tasks' executed notebooks, for readers
    print(f"paperlib: {len(copies)} executed notebooks for readers in {base / 'notebooks'}")
    return 0 if result.ok else 1


def cmd_tune_critic(args: argparse.Namespace) -> int:
    from ..control.tuning import check_protocol, tune_critic_lr, tuned_horizons, tuning_path
    from ..util.results import save_csv

    protocol = check_protocol(args.protocol, args.critic)  # before any work; main() reports a bad one
    table = tune_critic_lr(args.env_id, args.critic, args.protocol, args.episodes, args.runs_per_lr, args.horizons)
    print(f"{args.env_id}, critic {args.critic}, protocol {args.protocol}: critic step sizes on tuning seeds")
    print(table.to_string(index=False))
    episodes, runs = int(table["episodes"].iloc[0]), int(table["runs"].iloc[0])
    horizons = tuple(sorted(set(table["horizon"])))
    default = (
        episodes == protocol.episodes(args.env_id)
        and runs == protocol.runs_per_lr
        and horizons == tuned_horizons(protocol, args.critic)
    )
    tag = "_".join(map(str, horizons))
    name = f"{args.protocol}_lr_{args.env_id}_{args.critic}_{episodes}ep_{runs}x_n{tag}.csv"
    path = _tuning_output(args, tuning_path(args.env_id, args.protocol, args.critic) if default else None, name)
    save_csv(table, path, vars(args) | {"func": None})
    print(f"written: {path}")
    return 0


def cmd_check_reward_lr(args: argparse.Namespace) -> int:
    from ..control.tuning import reward_lr_check, reward_lr_path
    from ..domains import domain
    from ..util.results import save_csv

    table = reward_lr_check(args.env_id, args.lrs, args.episodes, args.runs)
    print(table.to_string(index=False))
    episodes = int(table["episodes"].iloc[0])
    default = (
        args.lrs is None and args.runs == REWARD_CHECK_RUNS and episodes == domain(args.env_id).episodes["quick"] // 2
    )
    name = f"reward_lr_{args.env_id}_{episodes}ep_{args.runs}x.csv"
    path = _tuning_output(args, reward_lr_path(args.env_id) if default else None, name)
    save_csv(table, path, vars(args) | {"func": None}, **_computed_by("paperlib.control.tuning"))
    print(f"written: {path}")
    return 0


def cmd_check_termination(args: argparse.Namespace) -> int:
    from ..control.tuning import termination_check, termination_path
    from ..util.results import save_csv

    table = termination_check(args.env_id, runs=args.runs)
    print(table.to_string(index=False))
    path = _tuning_output(args, termination_path(args.env_id) if args.runs == REWARD_CHECK_RUNS else None, "")
    if args.runs != REWARD_CHECK_RUNS:
        path = path.with_name(f"termination_{args.env_id}_{args.runs}x.csv")
    save_csv(table, path, vars(args) | {"func": None}, **_computed_by("paperlib.control.tuning"))
    print(f"written: {path}")
    return 0


def cmd_scan_acrobot(args: argparse.Namespace) -> int:
    """The n-step return at every n of the scan on Acrobot, and the first action's effect on the height."""
    from ..control import swing
    from ..util.results import save_csv

    out = Path(args.output_dir) if args.output_dir else repo_root() / swing.SCAN_DIR
    one_thread()
    computed_by = _computed_by("paperlib.control.swing")  # the code as it starts
    returns = swing.horizon_scan(runs=args.runs, episodes=args.episodes)
    escapes = swing.escape_episodes(returns)
    sensitivity = swing.height_sensitivity()
    params = vars(args) | {"func": None, "seed": swing.SCAN_SEED, "horizons": list(swing.SCAN_HORIZONS)}
    save_csv(escapes, out / "escapes.csv", params, **computed_by)
    save_csv(sensitivity, out / "sensitivity.csv", params, **computed_by)
    print(swing.escape_summary(escapes).to_string(index=False))
    print(swing.scan_correlation(escapes, sensitivity))
    print(f"written: {out}")
    return 0


def cmd_control(args: argparse.Namespace) -> int:
    """02_planning's n = 1 control alone, at a preset's episodes, into that preset's job folder (where a
    notebook run with ``control_runs`` = 0, a merge of the sweep among them, reads it)."""
    from ..control.planning_experiment import SPEC, run_control
    from ..evidence.analysis import control_auc, control_ladder
    from ..util.results import save_csv

    out = results_dir(Path(args.output_dir) if args.output_dir else output_root(), SPEC, args.preset, args.env_id)
    p = SPEC.resolve({"preset": args.preset, "env_id": args.env_id, "output_dir": str(out)})
    one_thread()
    # The parameters of the notebook run that reads these tables (the preset's), and the code as it starts.
    extra = {"written_by": "paperlib control", "control_runs": args.runs, **_computed_by(spec_module(SPEC.name))}
    result = run_control(args.env_id, args.runs, p.episodes, p.seed)
    for name, table in (("control.csv", result.returns), ("control_diagnostics.csv", result.diagnostics)):
        save_csv(table, out / name, p.as_dict(), **extra)
    runs = control_auc(result.returns)
    save_csv(runs, out / "control_runs.csv", p.as_dict(), seconds=float(result.seconds["seconds"].sum()), **extra)
    print(control_ladder(runs).round(3).to_string(index=False))
    print(f"written: {out}")
    return 0


def _computed_by(module: str) -> dict:
    """What a command's tables record of the code that computed them: the hash of the engine modules
    ``module`` runs (figures aside), the commit, the CPU kind, Python and the packages."""
    from ..util import provenance
    from .publish import experiment_modules, modules_stamp

    engine = modules_stamp(experiment_modules(module), figures=False)
    return {"engine": engine, **provenance.record(repo_root())}


def _tuning_output(args: argparse.Namespace, committed: Path | None, name: str) -> Path:
    """Where a sweep is written: under --output-dir if given; else on the committed evidence only for
    the default settings (``committed``), and beside it under $PAPERLIB_OUTPUT_ROOT/tuning/ otherwise,
    so a sweep with other settings never replaces what the notebooks read."""
    if args.output_dir:
        return Path(args.output_dir) / "tuning" / (committed.name if committed else name)
    return committed or Path(output_root()) / "tuning" / name


def _at_least(lowest: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not allowed: expected an integer >= {lowest}") from None
        if value < lowest:
            raise argparse.ArgumentTypeError(f"{value} is not allowed: expected an integer >= {lowest}")
        return value

    return parse


_positive, _nonnegative = _at_least(1), _at_least(0)


def _hours(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed: expected a number of hours >= 0") from None
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"{value} is not allowed: expected a number of hours >= 0")
    return value


DEVICE_HELP = (
    "where the notebooks that take a device (01, 02, 03) put their tensors; default: each preset's "
    "(cpu for 01 and 02, auto for 03)"
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="paperlib", description=__doc__)
    parser.add_argument("--version", action="version", version=f"paperlib {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    p_list = sub.add_parser("list", help="notebooks, their parameters and presets")
    p_list.set_defaults(func=cmd_list)
    p_mod = sub.add_parser("modules", help="every module of the engine with the first line of its docstring")
    p_mod.set_defaults(func=cmd_modules)
    p_rep = sub.add_parser(
        "reproduce", help="run every notebook of a preset whole under papermill (the sweep's scheduler, locally)"
    )
    p_rep.add_argument(
        "--preset",
        default=default_preset(),
        choices=PRESETS,
        help="smoke: seconds per notebook; quick: every notebook in about an hour on 2 cores; "
        "paper: appendix settings and 50 runs",
    )
    p_rep.add_argument("--only", nargs="+", metavar="NOTEBOOK", help="run only these notebooks (by name)")
    p_rep.add_argument(
        "--env-ids",
        nargs="+",
        metavar="ENV_ID",
        choices=CONTROL_ENV_IDS,
        help=f"run 01 and 02 only on these control domains, of {list(CONTROL_ENV_IDS)}",
    )
    p_rep.add_argument("--output-dir", help="root of the results (default: outputs/)")
    p_rep.add_argument("--quiet", action="store_true", help="no progress bar")
    p_rep.add_argument(
        "--workers",
        type=_positive,
        default=2,
        help="notebook runs at a time, each on one thread (default 2, as `make reproduce`), longest first",
    )
    p_rep.add_argument("--device", choices=DEVICES, help=DEVICE_HELP)
    p_rep.set_defaults(func=cmd_reproduce)
    p_site = sub.add_parser("site", help="a static HTML site: the verdicts and the executed notebooks (make docs)")
    p_site.add_argument("--presets", nargs="+", default=["quick", "paper"], choices=PRESETS)
    p_site.add_argument("--output-dir", help="root of the results (default: outputs/)")
    p_site.add_argument("--site", default="site", help="where the site goes (default: %(default)s)")
    p_site.set_defaults(func=cmd_site)
    p_head = sub.add_parser(
        "headlines", help="rewrite the README's headlines of the quick and paper presets from their outputs"
    )
    p_head.add_argument("--readme", default=str(repo_root() / "README.md"), help="default: the checkout's README.md")
    p_head.add_argument(
        "--outputs", default=str(repo_root() / "outputs"), help="the committed outputs (default: the checkout's)"
    )
    p_head.add_argument(
        "--reports",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="also rewrite each preset's REPORT.md section on what computed its results, and the forest plot "
        "of both presets (outputs/forest.png; default: yes)",
    )
    p_head.set_defaults(func=cmd_headlines)
    p_sw = sub.add_parser(
        "sweep",
        help="a preset cut into tasks (blocks of runs of one population each) on Dask; resumable",
        description="Run a preset as tasks on Dask: each block of runs of each population is a papermill run "
        "in its own folder under <output-dir>/<preset>/sweep/tasks/, merged into the notebooks' own tables "
        "(the same numbers as one process). Run the same command again to resume.",
    )
    p_sw.add_argument("--preset", default=default_preset(), choices=PRESETS)
    p_sw.add_argument("--only", nargs="+", metavar="NOTEBOOK", help="sweep only these notebooks (by name)")
    p_sw.add_argument(
        "--env-ids", nargs="+", metavar="ENV_ID", help=f"only these control domains, of {list(CONTROL_ENV_IDS)}"
    )
    p_sw.add_argument(
        "--runs-per-task",
        type=_positive,
        default=None,
        help="runs in one block task, for every population (default: each population's own, "
        "sweep.RUNS_PER_TASK, docs/sweep.md; a sweep resumes with the split it began with)",
    )
    p_sw.add_argument("--output-dir", help="root of the results (default: outputs/)")
    p_sw.add_argument(
        "--workers", type=_positive, help="workers of the local cluster, one thread each (default: the CPU count)"
    )
    p_sw.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="an existing Dask scheduler, e.g. tcp://10.0.0.5:8786, instead of a local cluster",
    )
    p_sw.add_argument(
        "--retries",
        type=_nonnegative,
        default=sweep.DEFAULT_RETRIES,
        help="attempts after the first of a failing task (default %(default)s)",
    )
    p_sw.add_argument(
        "--hours",
        type=_hours,
        help="start no task whose estimate would end it more than this many hours from now (a sitting, a "
        "batch job's walltime); the tasks not started are listed, and the same command resumes them",
    )
    p_sw.add_argument(
        "--dry-run", action="store_true", help="print the task table (parameters, status, estimated cost) and stop"
    )
    p_sw.add_argument("--quiet", action="store_true", help="no progress bar")
    p_sw.add_argument(
        "--device",
        choices=DEVICES,
        help=DEVICE_HELP + "; 'cuda' is checked where the tasks are built, 'auto' on each worker",
    )
    p_sw.set_defaults(func=cmd_sweep)
    p_tune = sub.add_parser("tune-critic", help="sweep the appendix's critic step sizes on tuning seeds")
    p_tune.add_argument("--env-id", required=True, choices=CONTROL_ENV_IDS)
    p_tune.add_argument(
        "--protocol",
        default="domain",
        choices=list(PROTOCOLS),
        help="domain: one step size per domain from TD(0) (the primary protocol); learner: one per (critic, n)",
    )
    p_tune.add_argument(
        "--critic",
        default="model_free",
        choices=CRITICS,
        help="the critic target whose step size is tuned (default: model_free; the domain protocol tunes only it)",
    )
    p_tune.add_argument(
        "--horizons",
        type=_positive,
        nargs="+",
        help="horizons n of the n-step and model-based targets (default: the protocol's)",
    )
    p_tune.add_argument("--episodes", type=_positive, help="episodes per run (default: the protocol's budget)")
    p_tune.add_argument("--runs-per-lr", type=_positive, help="runs per step size (default: the protocol's)")
    p_tune.add_argument(
        "--output-dir",
        help="root of the results (default: the committed outputs/tuning/planning/ "
        "for the default sweep, $PAPERLIB_OUTPUT_ROOT/tuning/ otherwise)",
    )
    p_tune.set_defaults(func=cmd_tune_critic)
    p_rew = sub.add_parser("check-reward-lr", help="the reward model's step size under Adam, on tuning seeds")
    p_rew.add_argument("--env-id", required=True, choices=CONTROL_ENV_IDS)
    p_rew.add_argument("--lrs", type=float, nargs="+", help="step sizes (default: the appendix's and 1e-2, 1e-3, 1e-4)")
    p_rew.add_argument("--episodes", type=_positive, help="episodes per run (default: half the tuning budget)")
    p_rew.add_argument("--runs", type=_positive, default=REWARD_CHECK_RUNS)
    p_rew.add_argument(
        "--output-dir",
        help="root of the results (default: the committed outputs/tuning/ for the "
        "default check, $PAPERLIB_OUTPUT_ROOT/tuning/ otherwise)",
    )
    p_rew.set_defaults(func=cmd_check_reward_lr)
    p_term = sub.add_parser("check-termination", help="the termination model's step size and updates, tuning seeds")
    p_term.add_argument("--env-id", required=True, choices=CONTROL_ENV_IDS)
    p_term.add_argument("--runs", type=_positive, default=REWARD_CHECK_RUNS)
    p_term.add_argument(
        "--output-dir",
        help="root of the results (default: the committed outputs/tuning/ for the default check)",
    )
    p_term.set_defaults(func=cmd_check_termination)
    p_scan = sub.add_parser("scan-acrobot", help="Acrobot: the n-step return at n = 1..14 against the swing")
    p_scan.add_argument("--runs", type=_positive, default=8)
    p_scan.add_argument("--episodes", type=_positive, default=160)
    p_scan.add_argument("--output-dir", help="where to write (default: the committed outputs/investigations/)")
    p_scan.set_defaults(func=cmd_scan_acrobot)
    p_ctl = sub.add_parser("control", help="02_planning's n = 1 control alone, at a preset's episodes")
    p_ctl.add_argument("--preset", choices=PRESETS, default="paper")
    p_ctl.add_argument("--env-id", required=True, choices=CONTROL_ENV_IDS)
    p_ctl.add_argument("--runs", type=_positive, default=3)
    p_ctl.add_argument("--output-dir", help="root of the results (default: outputs/, the committed ones)")
    p_ctl.set_defaults(func=cmd_control)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ParameterError as err:
        print(f"paperlib: {err}", file=sys.stderr)
        return 2
    except NotebookFailed as err:
        print(f"paperlib: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
