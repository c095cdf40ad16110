"""The one scheduler: a preset as notebook-run tasks on Dask, longest first; blocks merged into the notebooks' tables.

`paperlib sweep` cuts a preset into blocks and merges; `paperlib reproduce` runs each job whole
(``reproduce``), through the same loop (``run_sweep``).

A *block* task computes part of a job (a block of runs of one population) in the worker's process, with the
function its notebook's cells call for their raw tables (``run_block``), into its own folder
``<base>/sweep/tasks/<name>/``, named from a hash of everything that defines it; the folder appears,
by one rename, only when the run has finished, holding only what a merge reads (``pack_block``): the
form committed under ``outputs/paper/``, so a sweep resumes on any machine that has it. A *merge*
task concatenates its blocks' raw tables into the job's folder (``<base>/<notebook>/<job>/``, where
`paperlib reproduce` writes) and runs the notebook there with ``from_sweep=True``, which reads them
instead of running; a *whole* task runs a job that is not split, into the job's folder. A merge or
whole task's record (and a copy of its executed notebook) is its task folder. Run r of a population
computes what a solo run with its seed computes (``rng.run_seeds``), so a merged table equals the
one of a single process, value for value, where the populations pad their episodes to the step limit
(02, 05's planning); 01's pad to a population's longest episode, and its blocks equal one process
only while their longest episodes are one process's (docs/engine.md).
"""

from __future__ import annotations

import hashlib
import json
import logging
import lzma
import re
import shutil
import signal
import socket
import time
import traceback
import uuid
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence

import pandas as pd

from ..config import Block, NotebookSpec, Param, repo_root, torch_threads
from ..domains import CONTROL_ENV_IDS, DOMAINS
from ..util import provenance
from ..util.results import meta_path, read_meta, save_csv, write_json
from .execution import one_thread, preset_jobs, run_notebook, specs_by_name

KINDS = ("block", "merge", "whole")
DEFAULT_RUNS_PER_TASK = 10
# Runs per block where a notebook's cost per run chose another (`benchmarks/sweep.py --paper-costs`): a
# planning population's cost per run falls with its size and an accuracy population's does not, and
# larger blocks make longer tasks (a task stopped before its end is run again whole). Keys are
# (notebook,) or (notebook, job, learner); a domain's own sizes are ``Domain.runs_per_task``.
RUNS_PER_TASK: dict[tuple[str, ...], int] = {("02_planning",): 25}
DEFAULT_RETRIES = 2
CONNECT_TIMEOUT_S = 5
# What connect() adds to the environment of the workers it starts (see there): glibc's mmap threshold.
WORKER_ENV = {"MALLOC_MMAP_THRESHOLD_": str(32 * 2**20)}
MERGE_SECONDS = 20.0  # a merge's notebook reads tables instead of running
POLL_S = 2.0  # how often the sweep looks for finished tasks: a task takes seconds to hours
# A finished block keeps each raw table xz-compressed (``<table>.xz``): 2.5-11 bytes a row for accuracy,
# planning and returns, 35-44 for a model-based learner's diagnostics, 3-20x less than the CSV.
PACKED = ".xz"
XZ_PRESET = 6


@dataclass(frozen=True)
class Task:
    """One notebook run of a sweep (see the module docstring for the kinds)."""

    notebook: str
    preset: str
    job: str  # the job's subfolder ("" for a notebook of one job)
    kind: str
    parameters: Mapping[str, Any]  # papermill parameters besides preset and output_dir
    tables: Mapping[str, str] = field(default_factory=dict)  # block: raw table -> the job's merged table
    deps: tuple[str, ...] = ()  # names of the tasks whose results it reads
    label: str = ""  # a block's short description (``config.Block.label``)
    work: float = 1.0  # its share of the job's computation, for the cost estimate

    def __post_init__(self) -> None:
        Param("kind", "str", "", KINDS).check(self.kind)

    @property
    def name(self) -> str:
        """``<notebook>.<job>.<label or kind>.<hash>``: the hash covers every field but ``work``, so
        different tasks never share a name."""
        payload = json.dumps({k: v for k, v in asdict(self).items() if k != "work"}, sort_keys=True).encode()
        digest = hashlib.sha256(payload).hexdigest()[:12]
        return ".".join(part for part in (self.notebook, self.job, self.label or self.kind, digest) if part)

    def output_dir(self, base: Path) -> Path:
        """Where the notebook of a merge or whole task writes: the job's folder, as `paperlib reproduce`."""
        return base / self.notebook / self.job if self.job else base / self.notebook


def build_tasks(
    preset: str,
    only: Sequence[str] | None = None,
    env_ids: Sequence[str] | None = None,
    runs_per_task: int | None = None,
    device: str | None = None,
    whole: bool = False,
) -> list[Task]:
    """The task graph of a preset: for each job of each notebook (``NotebookSpec.jobs``), its blocks
    and their merge, or the job whole (every job with ``whole``: what `paperlib reproduce` runs); the
    report (04) last, after everything else of the sweep.
    ``runs_per_task`` (None: each population's own, ``runs_per_task_of``) is part of every block's
    name: a sweep resumes with the split it began with.
    ``device`` (None: the presets') goes to every notebook that takes one; 'cuda' is checked where
    the tasks are built (``preset_jobs``), 'auto' is resolved by each task, on its worker."""
    if runs_per_task is not None:
        Param("runs_per_task", "int", "", minimum=1).check(runs_per_task)
    if env_ids:
        param = Param("--env-ids", "list[str]", "", CONTROL_ENV_IDS)
        param.check(list(env_ids))
    tasks: list[Task] = []
    finals: list[str] = []
    report = None
    for spec in specs_by_name(only):
        for subdir, job in preset_jobs(spec, preset, device):
            if env_ids and "env_id" in job and job["env_id"] not in env_ids:
                continue
            if spec.name == "04_report":
                report = Task(spec.name, preset, subdir, "whole", job)
                continue
            final = (
                [Task(spec.name, preset, subdir, "whole", job)]
                if whole
                else _job_tasks(spec, preset, subdir, job, runs_per_task)
            )
            tasks += final
            finals.append(final[-1].name)
    if report is not None:
        tasks.append(Task(report.notebook, preset, report.job, "whole", report.parameters, deps=tuple(finals)))
    return tasks


def runs_per_task_of(notebook: str, job: str, population: str) -> int:
    """Runs in one block of ``population`` (a block's label without its runs): the most specific of
    ``RUNS_PER_TASK`` for its learner, its domain's ``Domain.runs_per_task``, ``RUNS_PER_TASK`` for its
    notebook, else ``DEFAULT_RUNS_PER_TASK``."""
    learner = population.split("-")[0]  # 02's critic, 01's target
    if (notebook, job, learner) in RUNS_PER_TASK:
        return RUNS_PER_TASK[(notebook, job, learner)]
    if job in DOMAINS and notebook in DOMAINS[job].runs_per_task:
        return DOMAINS[job].runs_per_task[notebook]
    return RUNS_PER_TASK.get((notebook,), DEFAULT_RUNS_PER_TASK)


def _job_tasks(spec: NotebookSpec, preset: str, subdir: str, job: dict, runs_per_task: int | None) -> list[Task]:
    if spec.blocks is None:
        return [Task(spec.name, preset, subdir, "whole", job)]
    resolved = spec.resolve({**job, "preset": preset, "output_dir": "unused"})
    split: dict[int, Sequence[Block]] = {}  # runs per block -> the job's blocks cut so
    blocks = []
    for population in dict.fromkeys(_unruns(b.label) for b in spec.blocks(resolved, DEFAULT_RUNS_PER_TASK)):
        size = runs_per_task or runs_per_task_of(spec.name, subdir, population)
        cut = split.setdefault(size, spec.blocks(resolved, size))
        blocks += [
            Task(
                spec.name, preset, subdir, "block", {**job, **b.parameters}, dict(b.tables), label=b.label, work=b.work
            )
            for b in cut
            if _unruns(b.label) == population
        ]
    merge = Task(spec.name, preset, subdir, "merge", {**job, "from_sweep": True}, deps=tuple(t.name for t in blocks))
    return [*blocks, merge]


# --------------------------------------------------------------------------------------------
# Where a sweep keeps its state: <base>/sweep/
# --------------------------------------------------------------------------------------------
def sweep_dir(base: Path) -> Path:
    return Path(base) / "sweep"


def task_dir(base: Path, name: str) -> Path:
    """A finished task's folder; it exists only once the task has finished (it is renamed into place)."""
    return sweep_dir(base) / "tasks" / name


def is_done(base: Path, task: Task) -> bool:
    return (task_dir(base, task.name) / "task.json").exists()


def engine_version(notebook: str, root: Path | None = None, block: bool = False) -> dict[str, Any]:
    """The code version of a task's numbers, with the versions of ``provenance.ENGINE_PACKAGES``. A block's
    numbers are the raw tables of its runs, computed by its notebook's experiment module (the one holding
    its ``SPEC``) and what that imports (``publish.experiment_modules``): a change to the claims, the
    report or the figures leaves a block current, and its merge, which computes those, runs again. A
    merge or whole task: every engine module its notebook runs, figures (``plots/``) excluded
    (``publish.source_stamp``), and the notebook's own cells."""
    from .execution import spec_module
    from .publish import experiment_modules, modules_stamp, notebook_stamp, source_stamp

    if block:
        sources = modules_stamp(experiment_modules(spec_module(notebook), root), root, figures=False)
        return {"sources": sources, "packages": provenance.package_versions()}
    path = specs_by_name([notebook])[0].path
    sources = source_stamp(path, root, figures=False)
    # A merge or whole task's outputs are its notebook's too: a change to its cells runs it again.
    return {"sources": sources, "notebook": notebook_stamp(path), "packages": provenance.package_versions()}


def task_record(base: Path, name: str) -> dict[str, Any]:
    return json.loads((task_dir(base, name) / "task.json").read_text())


def _of_another_version(tasks: Sequence[Task], base: Path, root: Path | None) -> list[str]:
    """The finished tasks whose recorded code version (``engine_version``) is not today's: a task
    recorded before versions were recorded is of another one too."""
    current: dict[tuple[str, bool], dict[str, Any]] = {}
    out = []
    for t in tasks:
        if not is_done(base, t):
            continue
        key = (t.notebook, t.kind == "block")
        if key not in current:
            current[key] = engine_version(t.notebook, root, block=t.kind == "block")
        if comparable(task_record(base, t.name).get("engine")) != comparable(current[key]):
            out.append(t.name)
    return out


def comparable(engine: dict[str, Any] | None) -> dict[str, Any] | None:
    """A recorded code version as versions are compared: a package's local build label (torch's
    ``+cpu``) is recorded but not compared, so a machine with another build of the same releases (a
    CUDA build of torch) resumes and merges the same tasks. Builds and hosts can differ in the last
    bits of a float, as two CPUs can; the code cannot."""
    if not engine:
        return engine
    return {**engine, "packages": {k: str(v).split("+")[0] for k, v in engine.get("packages", {}).items()}}


def older_blocks(tasks: Sequence[Task], base: Path, root: Path | None = None) -> list[str]:
    """The finished blocks computed by another engine than today's (or its packages), by name. They
    stay results: their merge combines them, and the report names the engine that computed them."""
    return _of_another_version([t for t in tasks if t.kind == "block"], base, root)


def mixed_jobs(tasks: Sequence[Task], base: Path, root: Path | None = None) -> dict[str, list[str]]:
    """The jobs whose tables would combine runs of two engines: finished blocks of an older engine
    beside blocks of another (finished, or still to do, which today's engine would compute), by
    "<notebook> <job>", with the older blocks' names. Their runs are not comparable with the rest."""
    older = set(older_blocks(tasks, base, root))
    jobs: dict[tuple[str, str], list[Task]] = {}
    for t in tasks:
        if t.kind == "block":
            jobs.setdefault((t.notebook, t.job), []).append(t)
    out = {}
    for (notebook, job), blocks in jobs.items():
        old = [t for t in blocks if t.name in older]
        engines = {json.dumps(comparable(task_record(base, t.name).get("engine")), sort_keys=True) for t in old}
        if old and (len(old) < len(blocks) or len(engines) > 1):
            out[f"{notebook} {job}".strip()] = [t.name for t in old]
    return out


def outdated_derived(tasks: Sequence[Task], base: Path, root: Path | None = None) -> list[str]:
    """The finished merges and whole tasks of another code version: they run again (a merge's inputs,
    its blocks, are checked apart, by ``mixed_jobs``)."""
    return _of_another_version([t for t in tasks if t.kind != "block"], base, root)


class MixedEngines(RuntimeError):
    """A job whose tables would combine runs computed by two engines."""

    def __init__(self, jobs: Mapping[str, Sequence[str]], base: Path):
        self.jobs = {k: list(v) for k, v in jobs.items()}
        shown = "; ".join(
            f"{job}: {len(names)} blocks ({', '.join(names[:3])}{' …' if len(names) > 3 else ''})"
            for job, names in self.jobs.items()
        )
        super().__init__(
            f"finished blocks computed by an older engine would be combined with runs of another ({shown}): "
            f"restore the engine they ran, or remove their folders under {sweep_dir(base) / 'tasks'} to compute "
            "the job again with today's"
        )


def clear_partials(base: Path) -> int:
    """Remove what interrupted tasks left (``tasks/.<name>.<id>.partial``); returns how many."""
    partials = list((sweep_dir(base) / "tasks").glob(".*.partial"))
    for p in partials:
        shutil.rmtree(p, ignore_errors=True)
    return len(partials)


# --------------------------------------------------------------------------------------------
# One task, on a worker
# --------------------------------------------------------------------------------------------
class TaskFailed(RuntimeError):
    """A task's notebook raised; the message names the task, the error and its error notebook."""


def execute_task(task: Task, base: str) -> dict[str, Any]:
    """Run one task (on a Dask worker, or anywhere); returns its record. A block computes its tables in
    this process (``run_block``); a merge or whole task runs its notebook, in a single-threaded kernel."""
    one_thread()
    base_path = Path(base)
    spec = specs_by_name([task.notebook])[0]
    partial = sweep_dir(base_path) / "tasks" / f".{task.name}.{uuid.uuid4().hex[:8]}.partial"
    partial.mkdir(parents=True)
    start = time.perf_counter()
    out = partial if task.kind == "block" else task.output_dir(base_path)
    engine = engine_version(task.notebook, block=task.kind == "block")
    try:
        if task.kind == "block":
            run_block(spec, task, out, engine)
        else:
            if task.kind == "merge":
                merge_tables(spec, task, base_path)
            run_notebook(spec, task.preset, task.parameters, out, log_output=False, progress_bar=False)
    except BaseException as err:
        raise TaskFailed(_failure(task, base_path, out, partial, err)) from None
    record = {
        "name": task.name,
        "engine": engine,
        **{k: v for k, v in provenance.record(repo_root()).items() if k != "packages"},
        "seconds": round(time.perf_counter() - start, 2),
        "host": socket.gethostname(),
        "finished_utc": pd.Timestamp.now("UTC").isoformat(timespec="seconds"),
        "task": asdict(task),
    }
    if task.kind == "block":
        pack_block(task, partial)
    else:
        shutil.copy2(out / f"{task.notebook}.ipynb", partial / f"{task.notebook}.ipynb")
    write_json(partial / "task.json", record)
    final = task_dir(base_path, task.name)
    try:
        partial.rename(final)  # atomic: the task is done exactly when its folder exists
    except OSError:
        if not is_done(base_path, task):  # else another attempt of the same task finished first
            raise
        shutil.rmtree(partial, ignore_errors=True)
    return record


_LOADED: dict[str, dict[str, Any]] = {}  # notebook -> the block engine version this process first ran


def run_block(spec: NotebookSpec, task: Task, out: Path, engine: dict[str, Any]) -> None:
    """A block's raw tables, written in ``out`` by the function its notebook's cells call
    (``NotebookSpec.block_tables``), here, with one thread as a notebook kernel of the sweep has: the
    notebook's bytes without a kernel's start. A worker keeps the modules it imported, so a block refuses
    to run on an engine changed on disk since this process first ran one of its notebook's blocks."""
    first = _LOADED.setdefault(task.notebook, engine)
    if comparable(first) != comparable(engine):
        raise RuntimeError(
            f"the engine of {task.notebook} changed on disk after this process imported it ({first['sources']} "
            f"then, {engine['sources']} now): start the sweep again to run its blocks with today's code"
        )
    p = spec.resolve({**task.parameters, "preset": task.preset, "output_dir": str(out)})
    with torch_threads(1):
        spec.block_tables(p, out, False)


def pack_block(task: Task, folder: Path) -> list[Path]:
    """Reduce a block's folder to what a merge reads: each raw table of ``task.tables`` compressed
    (``<table>.xz``, the same bytes for the same table on any machine: xz records no time or name) and
    its parameters (``<table>.meta.json``). Its executed notebook, figures and summaries of a part of
    the runs go: the merge computes them over all runs."""
    keep = []
    for written in task.tables:
        raw = folder / written
        packed = raw.with_name(raw.name + PACKED)
        packed.write_bytes(lzma.compress(raw.read_bytes(), preset=XZ_PRESET))
        keep += [packed, meta_path(raw)]
    for path in folder.iterdir():
        if path not in keep:
            shutil.rmtree(path) if path.is_dir() else path.unlink()
    return keep


def packed_files(base: Path, tasks: Sequence[Task]) -> list[Path]:
    """The files of the finished blocks among ``tasks``: what carries a sweep to another machine (the
    rules of .gitignore commit exactly these under outputs/paper/). Merges and whole tasks are not
    carried: they are cheap, and a merge run again writes the same tables."""
    out = []
    for t in tasks:
        if t.kind == "block" and is_done(base, t):
            out += sorted(task_dir(base, t.name).iterdir())
    return out


def _failure(task: Task, base: Path, out: Path, partial: Path, err: BaseException) -> str:
    """Keep what a failed attempt left under sweep/failed/ (a notebook's error notebook, a block's
    traceback) and say what went wrong."""
    failed = sweep_dir(base) / "failed" / f"{task.name}.{time.strftime('%Y%m%d-%H%M%S')}.{uuid.uuid4().hex[:4]}"
    failed.mkdir(parents=True)
    notebook = out / f"{task.notebook}.failed.ipynb"
    if notebook.exists():
        kept = Path(shutil.move(notebook, failed / notebook.name))
    else:
        kept = failed / "traceback.txt"
        kept.write_text("".join(traceback.format_exception(err)))
    shutil.rmtree(partial, ignore_errors=True)
    what = getattr(err, "ename", type(err).__name__), getattr(err, "evalue", str(err))
    return f"{task.name}: {what[0]}: {str(what[1]).strip()[:300]} (kept: {kept})"


def merge_tables(spec: NotebookSpec, task: Task, base: Path) -> list[Path]:
    """Concatenate the raw tables of a merge task's blocks into the job's folder, each table's rows in
    the notebook's own order (``NotebookSpec.table_order``), atomically."""
    records = {dep: task_record(base, dep) for dep in task.deps}
    if len({json.dumps(comparable(r.get("engine")), sort_keys=True) for r in records.values()}) > 1:
        raise MixedEngines({f"{task.notebook} {task.job}".strip(): list(task.deps)}, base)
    parts: dict[str, list[tuple[str, Path]]] = {}
    for dep in task.deps:
        block = records[dep]["task"]
        for written, merged in block["tables"].items():
            parts.setdefault(merged, []).append((written, task_dir(base, dep) / written))
    out, paths = task.output_dir(base), []
    for merged, files in parts.items():
        # pandas >= 3 reads back exactly the floats to_csv wrote, so the merge changes no value
        table = pd.concat([pd.read_csv(f"{path}{PACKED}") for _, path in files], ignore_index=True)
        order = spec.table_order.get(files[0][0])
        seconds = sum(float(read_meta(path).get("seconds", 0.0)) for _, path in files)
        extra = {"seconds": seconds} if any("seconds" in read_meta(path) for _, path in files) else {}
        params = dict(task.parameters, preset=task.preset)
        paths.append(save_csv(order(table) if order else table, out / merged, params, blocks=list(task.deps), **extra))
    return paths


# --------------------------------------------------------------------------------------------
# The cost estimate (for --dry-run and the progress bar's order)
# --------------------------------------------------------------------------------------------
def estimate_seconds(tasks: Sequence[Task], base: Path) -> pd.Series:
    """Seconds each task should take on one core: its own time if an earlier sweep finished it; a block
    whose population has finished blocks among ``tasks``: their time scaled by its work (runs ×
    episodes × horizons) against theirs; else its job's time recorded by `paperlib reproduce` in
    ``base``/timings.csv, or at the quick preset (the committed outputs/quick/timings.csv), scaled by
    the work of the task against that job's; a merge task: MERGE_SECONDS. NaN where nothing is known."""
    from ..evidence.report import timings

    recorded = {}
    for source in (repo_root() / "outputs" / "quick", Path(base)):  # this preset's own times win
        preset = source.name
        for row in timings(source).itertuples():
            recorded[(row.notebook, "" if pd.isna(row.job) else str(row.job))] = (preset, float(row.seconds))
    work_of: dict[tuple[str, str, str], float] = {}
    finished = measured_seconds(tasks, base)
    siblings: dict[tuple[str, ...], list[float]] = {}  # a population's finished blocks: seconds, work
    for t in tasks:
        if t.kind == "block" and not pd.isna(finished[t.name]):
            seconds_work = siblings.setdefault(_population(t), [0.0, 0.0])
            seconds_work[0] += finished[t.name]
            seconds_work[1] += t.work

    def from_recorded(task: Task) -> float:
        if (task.notebook, task.job) not in recorded:
            return float("nan")
        preset, seconds = recorded[(task.notebook, task.job)]
        if task.kind == "whole":
            return seconds if preset == task.preset else float("nan")
        key = (task.notebook, task.job, preset)
        if key not in work_of:
            work_of[key] = sum(t.work for t in _job_blocks(task, preset))
        return seconds * task.work / work_of[key]

    out = []
    for task in tasks:
        if not pd.isna(finished[task.name]):
            out.append(float(finished[task.name]))
        elif task.kind == "block" and _population(task) in siblings:
            seconds, work = siblings[_population(task)]
            out.append(seconds * task.work / work)
        elif task.kind == "merge":
            out.append(MERGE_SECONDS)
        else:
            out.append(from_recorded(task))
    return pd.Series(out, index=[t.name for t in tasks], dtype=float)


def _population(task: Task) -> tuple[str, ...]:
    """What a block's runs belong to: its notebook, preset, job and label without its runs."""
    return (task.notebook, task.preset, task.job, _unruns(task.label))


def _unruns(label: str) -> str:
    """A block's label without its runs: its population's ("" for a notebook of one population)."""
    return re.sub(r"-?runs\d+-\d+$", "", label)


def _job_blocks(task: Task, preset: str) -> list[Task]:
    jobs = build_tasks(preset, [task.notebook])
    return [t for t in jobs if t.job == task.job and t.kind == "block"]


def task_table(tasks: Sequence[Task], base: Path) -> pd.DataFrame:
    """The tasks as a table: name, notebook, job, kind, the block's runs, status, estimated seconds."""
    est = estimate_seconds(tasks, base)
    older, outdated = set(older_blocks(tasks, base)), set(outdated_derived(tasks, base))
    rows = []
    for t in tasks:
        p = t.parameters
        rows.append(
            {
                "name": t.name,
                "notebook": t.notebook,
                "job": t.job,
                "kind": t.kind,
                "first_run": p.get("first_run", ""),
                "runs": p.get("runs", ""),
                "parameters": " ".join(f"{k}={_short(v)}" for k, v in sorted(p.items())),
                "deps": len(t.deps),
                "status": _status(t, base, older, outdated),
                "est_s": round(est[t.name], 1),
            }
        )
    return pd.DataFrame(rows)


def _status(task: Task, base: Path, older: set[str], outdated: set[str]) -> str:
    if not is_done(base, task):
        return "to do"
    return "done (older engine)" if task.name in older else "runs again" if task.name in outdated else "done"


def _short(value: Any) -> str:
    return ",".join(map(str, value)) if isinstance(value, (list, tuple)) else str(value)


def measured_seconds(tasks: Sequence[Task], base: Path) -> pd.Series:
    """Each finished task's own time on its worker, as its task.json records it (NaN: not finished)."""
    return pd.Series(
        [
            json.loads((task_dir(base, t.name) / "task.json").read_text())["seconds"] if is_done(base, t) else None
            for t in tasks
        ],
        index=[t.name for t in tasks],
        dtype=float,
    )


def dry_run_text(tasks: Sequence[Task], base: Path, workers: int) -> str:
    table = task_table(tasks, base)
    todo = table[~table["status"].str.startswith("done")]
    known = todo["est_s"].dropna()
    measured = measured_seconds(tasks, base).dropna()
    lines = [
        table.drop(columns=["name"]).to_string(index=False),
        "",
        f"{len(table)} tasks ({len(todo)} to do) under {sweep_dir(base)}",
        f"finished: {len(measured)} tasks, {measured.sum() / 3600:.2f} core-hours measured (each task's task.json)",
        f"estimated: {known.sum() / 3600:.2f} core-hours for the {len(known)} tasks with an estimate"
        + (f", about {known.sum() / 3600 / workers:.2f} h on {workers} workers" if len(known) else "")
        + (f"; no estimate for {len(todo) - len(known)}" if len(known) < len(todo) else ""),
    ]
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# The sweep: tasks onto a Dask cluster, in dependency order, with retries, a progress bar and a log
# --------------------------------------------------------------------------------------------
@dataclass
class SweepResult:
    done: list[str]  # finished now or before
    failed: dict[str, str]  # name -> the last attempt's error (with its error notebook)
    skipped: dict[str, str]  # name -> why (a task it reads failed)
    seconds: float
    deferred: dict[str, str] = field(default_factory=dict)  # name -> why it was not started (``hours``)

    @property
    def ok(self) -> bool:
        return not self.failed and not self.skipped


def connect(scheduler: str | None, workers: int) -> tuple[Any, Any]:
    """A Dask client: of the cluster at ``scheduler``, else of a new LocalCluster of ``workers``
    single-threaded worker processes. A scheduler that does not answer raises ParameterError fast."""
    from distributed import Client, LocalCluster

    if scheduler is None:
        import dask

        # A worker's statistical profiler costs a share of a core beside its notebook's kernel and serves
        # nothing a sweep reads. Dask starts its workers with MALLOC_TRIM_THRESHOLD_=65536, and setting
        # it freezes glibc's mmap threshold at 128 KiB: every larger tensor is mapped and unmapped, and
        # the page faults slow a block severalfold (docs/sweep.md). Pinned at glibc's 32 MiB ceiling,
        # such tensors reuse the heap; no number changes.
        env = {f"distributed.nanny.pre-spawn-environ.{name}": value for name, value in WORKER_ENV.items()}
        dask.config.set({"distributed.worker.profile.enabled": False, **env})
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",  # any free port: two sweeps on one machine do not collide
            silence_logs=logging.ERROR,
        )
        return Client(cluster), cluster
    from distributed.comm import parse_address

    param = Param("--scheduler", "str", "")
    try:
        parse_address(scheduler)
    except ValueError as err:
        raise param.fail(scheduler, f"not a Dask address ({err}); e.g. tcp://10.0.0.5:8786") from None
    try:
        return Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S}s"), None
    except (OSError, TimeoutError) as err:
        raise param.fail(
            scheduler,
            f"no Dask scheduler answered there within {CONNECT_TIMEOUT_S} s ({type(err).__name__}); "
            "expected the address of a running scheduler (start one with `dask scheduler`)",
        ) from None


def run_sweep(
    tasks: Sequence[Task],
    base: Path,
    client: Any,
    retries: int = DEFAULT_RETRIES,
    progress: bool = True,
    hours: float | None = None,
    whole_preset: bool = True,
    execute: Callable[[Task, str], dict[str, Any]] | None = None,
) -> SweepResult:
    """Run every task not already done, each once its dependencies are, longest (by estimate) first.

    A failed task (its notebook raised, or its worker was lost) is tried again up to ``retries``
    times, then reported with its error notebook; the tasks that read it are skipped, the others go
    on. Progress goes to a bar and to ``<base>/sweep/sweep.log``; the task table with each task's
    status and seconds to ``<base>/sweep/tasks.csv``, rewritten as tasks finish, with (``whole_preset``)
    the rest of the preset's tasks as found on disk (``preset_status``). With ``hours``, a
    task starts only when a worker is free and its estimate (``estimate_seconds``) ends it within
    ``hours`` of the sweep's start; the others are left ``deferred``, for a later sweep, so a sweep
    cut into sittings (or batch jobs of a fixed walltime) loses no task half run. ``execute`` (default
    ``execute_task``) runs one task on a worker and returns its record, having written its folder.
    """
    from distributed import as_completed, wait
    from tqdm import tqdm

    Param("retries", "int", "", minimum=0).check(retries)
    if hours is not None:
        Param("hours", "float", "", minimum=0).check(hours)
    deadline = None if hours is None else time.time() + 3600 * hours
    base = Path(base)
    start = time.perf_counter()
    log = _logger(base)
    by_name = {t.name: t for t in tasks}
    est = estimate_seconds(tasks, base).fillna(0.0)
    cleared = clear_partials(base)
    mixed = mixed_jobs(tasks, base)
    if mixed:  # before any work: a job's runs are all of one engine
        raise MixedEngines(mixed, base)
    rerun = outdated_derived(tasks, base)
    for name in rerun:
        shutil.rmtree(task_dir(base, name))
    done = {t.name for t in tasks if is_done(base, t)}
    failed: dict[str, str] = {}
    skipped: dict[str, str] = {}
    attempts: dict[str, int] = {}
    seconds: dict[str, float] = {}
    log.info(
        "sweep of %d tasks (%d done before, %d interrupted attempts cleared, %d merges or whole tasks of "
        "another code version to run again) on %s",
        len(tasks),
        len(done),
        cleared,
        len(rerun),
        client.scheduler.address if client.scheduler else "?",
    )
    futures = as_completed()
    running: dict[Any, str] = {}

    def ready() -> list[Task]:
        waiting = set(by_name) - done - set(failed) - set(skipped) - set(running.values())
        return [by_name[n] for n in waiting if all(d in done for d in by_name[n].deps)]

    def submit(task: Task) -> None:
        attempts[task.name] = attempts.get(task.name, 0) + 1
        future = client.submit(
            execute or execute_task,
            task,
            str(base),
            key=f"{task.name}-{attempts[task.name]}",
            pure=False,
            priority=int(est[task.name]),
        )
        running[future] = task.name
        futures.add(future)

    def fill() -> None:
        """Submit the ready tasks, longest first, only into free worker threads: Dask places a task on a
        worker when it is submitted and does not always move it to one that falls idle, so tasks held
        here keep every worker busy. With a deadline, only those whose estimate ends them in time (a
        shorter one may fit where a longer one does not)."""
        free = max(1, sum(client.nthreads().values())) - len(running)
        for task in sorted(ready(), key=lambda t: -est[t.name]):
            if free <= 0:
                break
            if deadline is not None and time.time() + est[task.name] > deadline:
                continue
            free -= 1
            submit(task)

    def skip_readers(name: str) -> None:
        for t in tasks:
            if name in t.deps and t.name not in skipped:
                skipped[t.name] = f"{name} failed"
                log.info("skipped %s: %s failed", t.name, name)
                skip_readers(t.name)

    bar = tqdm(total=len(tasks), initial=len(done), desc="sweep", unit="task", disable=not progress, mininterval=2.0)
    others = preset_status(tasks, base) if whole_preset else pd.DataFrame()
    before = pd.DataFrame() if whole_preset else listed_before(base)
    _write_status(base, tasks, done, failed, skipped, seconds, attempts, others, before)
    with _interrupts_as_keyboard_interrupt() as interrupts:
        try:
            fill()
            while running:
                interrupts.check()
                batch = futures.next_batch(block=False)
                if not batch:
                    fill()  # a worker that joined (a scaled cluster) gets work without waiting for a task to end
                    if progress:  # asking the scheduler what runs costs it work: only for a bar that shows it
                        bar.set_postfix(_counts(tasks, done, failed, skipped, client, running), refresh=False)
                    bar.update(0)  # redraws at most every mininterval
                    try:  # back as soon as a task ends, so that a free worker waits for no poll
                        wait(list(running), timeout=POLL_S, return_when="FIRST_COMPLETED")
                    except TimeoutError:
                        pass
                    continue
                for future in batch:
                    name = running.pop(future)
                    if future.status == "finished":
                        record = future.result()
                        done.add(name)
                        seconds[name] = record["seconds"]
                        log.info("done %s in %.1f s on %s", name, record["seconds"], record["host"])
                    else:
                        error = _describe(future.exception())
                        log.info("attempt %d of %s failed: %s", attempts[name], name, error)
                        if attempts[name] <= retries:
                            continue  # ready again: fill() submits it
                        failed[name] = error
                        skip_readers(name)
                fill()
                _write_status(base, tasks, done, failed, skipped, seconds, attempts, others, before)
                bar.n = len(done) + len(failed) + len(skipped)
                if progress:
                    bar.set_postfix(_counts(tasks, done, failed, skipped, client, running), refresh=True)
            interrupts.check()
        except KeyboardInterrupt:
            log.info("interrupted with %d tasks running; finished tasks are kept, a rerun resumes", len(running))
            for future in running:
                future.cancel()
            raise
        finally:
            bar.close()
            _write_status(base, tasks, done, failed, skipped, seconds, attempts, others, before)
    deferred: dict[str, str] = {}
    for t in tasks:
        if t.name in done or t.name in failed or t.name in skipped:
            continue
        waits = [d for d in t.deps if d not in done]
        if deadline is None:  # waiting on a task that is not part of this sweep and not done
            skipped[t.name] = f"it reads {waits}, not done and not in this sweep"
        elif waits:
            deferred[t.name] = f"it reads {len(waits)} tasks not done"
        else:
            deferred[t.name] = f"not started: its estimate, {est[t.name] / 60:.0f} min, would end it after {hours} h"
    result = SweepResult(sorted(done), failed, skipped, time.perf_counter() - start, deferred)
    log.info(
        "sweep finished in %.0f s: %d done, %d failed, %d skipped, %d left for a later sweep",
        result.seconds,
        len(done),
        len(failed),
        len(skipped),
        len(deferred),
    )
    for error in failed.values():
        log.info("FAILED %s", error)
    return result


def reproduce(tasks: Sequence[Task], base: Path, workers: int, progress: bool = True) -> SweepResult:
    """`paperlib reproduce`: ``tasks`` (whole jobs, ``build_tasks(..., whole=True)``) all run again on a
    local cluster of ``workers``, through the sweep's own loop (``run_sweep``: longest first by the times
    recorded before, each once what it reads is done, no retry), each one's seconds recorded in
    ``base``/timings.csv as it is known, even if the run is interrupted."""
    base = Path(base)
    for t in tasks:
        if is_done(base, t):
            shutil.rmtree(task_dir(base, t.name))
    client, cluster = connect(None, workers)
    try:
        return run_sweep(tasks, base, client, retries=0, progress=progress, whole_preset=False)
    finally:
        client.close()
        cluster.close()
        finished = [t for t in tasks if is_done(base, t)]
        record_timings(base, [(t.notebook, t.job, task_record(base, t.name)["seconds"]) for t in finished], workers)


def record_timings(base: Path, times: Sequence[tuple[str, str, float]], workers: int) -> None:
    """Merge these runs' wall times into ``base``/timings.csv (a rerun replaces its own rows)."""
    from ..evidence.report import timings

    if not times:
        return
    new = pd.DataFrame(times, columns=["notebook", "job", "seconds"]).assign(workers=workers)
    new["seconds"] = new["seconds"].round(1)
    old = timings(base)
    keep = ~old.set_index(["notebook", "job"]).index.isin(new.set_index(["notebook", "job"]).index)
    save_csv(pd.concat([old[keep], new], ignore_index=True).sort_values(["notebook", "job"]), base / "timings.csv")


def _counts(tasks, done, failed, skipped, client, running) -> dict[str, int]:
    try:  # a worker's processing list holds the task it runs and those queued behind it
        processing, threads = client.processing(), client.nthreads()
    except Exception:  # the scheduler is busy or gone: show what is known without it
        processing, threads = {}, {}
    ours = {f.key for f in running}
    now = sum(min(len([k for k in keys if k in ours]), threads.get(w, 1)) for w, keys in processing.items())
    return {
        "done": len(done),
        "running": now,
        "failed": len(failed),
        "left": len(tasks) - len(done) - len(failed) - len(skipped),
    }


def _describe(err: BaseException | None) -> str:
    if isinstance(err, TaskFailed):
        return str(err)
    return f"{type(err).__name__}: {err}"  # e.g. KilledWorker: the worker running it was lost


def _write_status(base, tasks, done, failed, skipped, seconds, attempts, others, before) -> None:
    """tasks.csv: these tasks' status, then ``others`` (the rest of the preset, for a whole-preset sweep), or
    within ``before`` (the table as it was, for a run of some tasks, ``_with_rows``)."""
    table = task_table(tasks, base).drop(columns=["status"])
    table["status"] = [
        "done" if t.name in done else "failed" if t.name in failed else "skipped" if t.name in skipped else "to do"
        for t in tasks
    ]
    table["seconds"] = measured_seconds(tasks, base).fillna(pd.Series(seconds, dtype=float)).to_numpy()
    table["attempts"] = [attempts.get(t.name, 0) for t in tasks]
    save_csv(_with_rows(before, pd.concat([table, others], ignore_index=True)), sweep_dir(base) / "tasks.csv")


def listed_before(base: Path) -> pd.DataFrame:
    """``base``'s tasks.csv as it is, every cell as written: a run of some tasks (a `paperlib reproduce` of
    one notebook in a swept preset) rewrites its own rows and leaves the rest of the table alone."""
    path = sweep_dir(base) / "tasks.csv"
    return pd.read_csv(path, dtype=str, keep_default_na=False) if path.exists() else pd.DataFrame()


def _with_rows(before: pd.DataFrame, table: pd.DataFrame) -> pd.DataFrame:
    """``before`` (``listed_before``) with its rows of ``table``'s tasks replaced in place, cell text as
    ``save_csv`` writes it, and ``table``'s new tasks after them."""
    if before.empty:
        return table
    import io

    rows = pd.read_csv(io.StringIO(table.to_csv(index=False)), dtype=str, keep_default_na=False).set_index("name")
    kept = before.set_index("name")
    kept.update(rows.reindex(kept.index.intersection(rows.index)))
    return pd.concat([kept, rows.loc[~rows.index.isin(kept.index)]]).reset_index()[before.columns]


def preset_status(tasks: Sequence[Task], base: Path) -> pd.DataFrame:
    """The tasks of ``tasks``' preset that belong to none of their jobs, as tasks.csv lists them (status
    and seconds as found under ``base``): a sweep of some notebooks or domains writes the whole
    preset's table, so that tasks.csv always says what of the preset is done and what is not."""
    if not tasks:
        return pd.DataFrame()
    jobs = {(t.notebook, t.job) for t in tasks}
    others = [t for t in build_tasks(tasks[0].preset) if (t.notebook, t.job) not in jobs]
    if not others:
        return pd.DataFrame()
    table = task_table(others, base)
    table["seconds"] = measured_seconds(others, base).to_numpy()
    table["attempts"] = 0
    return table


def _logger(base: Path) -> logging.Logger:
    path = sweep_dir(base) / "sweep.log"
    path.parent.mkdir(parents=True, exist_ok=True)
    log = logging.getLogger(f"paperlib.runners.sweep.{path}")
    log.setLevel(logging.INFO)
    log.propagate = False
    if not log.handlers:
        handler = logging.FileHandler(path)
        handler.setFormatter(logging.Formatter("%(asctime)s %(message)s", "%Y-%m-%d %H:%M:%S"))
        log.addHandler(handler)
    return log


class _Terminate(KeyboardInterrupt):
    """SIGTERM, handled as Ctrl-C: the sweep stops its tasks and closes its cluster."""


class _Interrupts:
    """Ctrl-C and SIGTERM as ``KeyboardInterrupt``, remembered as well as raised.

    Python ignores an exception raised in a garbage-collector callback or a ``__del__`` (Dask's
    ``GCDiagnosis`` is one), so a signal that lands there would be lost; ``check()`` in the sweep's
    loop raises it again.
    """

    def __init__(self) -> None:
        self.received: int | None = None

    def handle(self, signum, frame) -> None:
        self.received = signum
        self.check()

    def check(self) -> None:
        if self.received == signal.SIGTERM:
            raise _Terminate()
        if self.received is not None:
            raise KeyboardInterrupt()


@contextmanager
def _interrupts_as_keyboard_interrupt() -> Iterator[_Interrupts]:
    interrupts = _Interrupts()
    try:
        previous = {s: signal.signal(s, interrupts.handle) for s in (signal.SIGINT, signal.SIGTERM)}
    except ValueError:  # not the main thread: leave signals alone
        yield interrupts
        return
    try:
        yield interrupts
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
