"""`paperlib sweep`: block-split results equal one process, resume after a kill, retries, names, bad input."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pandas as pd
import pytest

from paperlib.config import repo_root
from paperlib.runners import sweep
from paperlib.runners.cli import main
from paperlib.runners.sweep import Task, build_tasks, run_sweep, task_dir

# The tables each notebook writes from its runs, and those derived from them.
TABLES = {
    "01_accuracy": ["accuracy.csv", "returns.csv", "accuracy_absolute.csv", "auc_runs.csv", "auc.csv", "claims.csv"],
    "02_planning": ["planning.csv", "diagnostics.csv", "auc_runs.csv", "auc.csv", "claims.csv"],
    "05_beyond": [
        "accuracy.csv",
        "returns.csv",
        "planning.csv",
        "diagnostics.csv",
        "auc_runs.csv",
        "planning_auc_runs.csv",
        "long_horizon.csv",
        "claims.csv",
    ],
}


def test_every_task_of_the_paper_preset_has_its_own_name():
    tasks = build_tasks("paper")
    names = [t.name for t in tasks]
    assert len(set(names)) == len(names) > 150
    assert all(n.replace(".", "").replace("-", "").replace("_", "").isalnum() for n in names)
    block = next(t for t in tasks if t.kind == "block" and t.notebook == "02_planning")
    changed = [
        replace(block, parameters={**block.parameters, "first_run": block.parameters["first_run"] + 1}),
        replace(block, parameters={**block.parameters, "seed": 1}),
        replace(block, preset="quick"),
        replace(block, tables={"planning.csv": "other.csv"}),
    ]
    assert len({block.name, *(t.name for t in changed)}) == 5
    merge = next(t for t in tasks if t.kind == "merge")
    assert replace(merge, deps=merge.deps[1:]).name != merge.name  # another split of the runs: another merge
    # the report waits for 00, 03 and the merge of every domain of 01, 02 and 05
    assert build_tasks("paper")[-1].notebook == "04_report" and len(build_tasks("paper")[-1].deps) == 2 + 3 * 3


def test_blocks_cover_every_run_of_every_learner_once():
    tasks = build_tasks("paper", ["02_planning"], ["Acrobot-v1"], runs_per_task=15)
    blocks = [t.parameters for t in tasks if t.kind == "block"]
    covered = [
        (p["critics"][0], n, r)
        for p in blocks
        for n in (p["horizons"] if p["critics"][0] != "model_free" else [0])
        for r in range(p["first_run"], p["first_run"] + p["runs"])
    ]
    assert len(covered) == len(set(covered)) == 50 * (1 + 3 * 6)  # TD(0), and three critics at six horizons
    assert {p["runs"] for p in blocks} == {15, 5}
    # populations as the notebook forms them: the n-step and one-step critics over all horizons at once
    assert len(blocks) == 4 * (1 + 1 + 1 + 6)


def test_a_job_too_long_for_a_sitting_is_cut_into_smaller_blocks():
    tasks = build_tasks("paper", ["02_planning"], ["LunarLander-v3"])
    blocks = [t.parameters for t in tasks if t.kind == "block"]
    assert {p["runs"] for p in blocks} == {5}
    covered = [
        (p["critics"][0], tuple(p["horizons"]), r)
        for p in blocks
        for r in range(p["first_run"], p["first_run"] + p["runs"])
    ]
    assert len(covered) == len(set(covered)) == 50 * (1 + 1 + 1 + 6)
    merge = tasks[-1]
    assert merge.kind == "merge" and set(merge.deps) == {t.name for t in tasks if t.kind == "block"}
    assert sweep.runs_per_task_of("02_planning", "Acrobot-v1", "one_step-n1_2") == 25
    assert sweep.runs_per_task_of("01_accuracy", "LunarLander-v3", "delta") == 5
    assert sweep.runs_per_task_of("03_breakout", "", "") == sweep.DEFAULT_RUNS_PER_TASK


def test_a_population_of_its_own_size_keeps_the_others_split(monkeypatch):
    """A (notebook, job, learner) entry cuts only that learner's population; --runs-per-task sets all."""
    monkeypatch.setitem(sweep.RUNS_PER_TASK, ("02_planning", "Acrobot-v1", "one_step"), 10)
    tasks = build_tasks("paper", ["02_planning"], ["Acrobot-v1"])
    sizes = {(t.parameters["critics"][0], t.parameters["runs"]) for t in tasks if t.kind == "block"}
    assert sizes == {("one_step", 10), ("model_free", 25), ("model_free_nstep", 25), ("multi_step", 25)}
    covered = [
        (t.parameters["critics"][0], tuple(t.parameters["horizons"]), r)
        for t in tasks
        if t.kind == "block"
        for r in range(t.parameters["first_run"], t.parameters["first_run"] + t.parameters["runs"])
    ]
    assert len(covered) == len(set(covered)) == 50 * (1 + 1 + 1 + 6)
    everyone = build_tasks("paper", ["02_planning"], ["Acrobot-v1"], runs_per_task=25)
    assert {t.parameters["runs"] for t in everyone if t.kind == "block"} == {25}


@pytest.mark.parametrize("notebook", ["01_accuracy", "02_planning", "05_beyond"])
def test_block_split_merge_equals_one_process(notebook, smoke_sweep, accuracy_run, planning_run, beyond_run):
    base, tasks, result = smoke_sweep
    assert result.ok and len(result.done) == len(tasks)
    one_process = {"01_accuracy": accuracy_run, "02_planning": planning_run, "05_beyond": beyond_run}[notebook]
    merged = base / notebook / "CartPole-v1"
    for name in TABLES[notebook]:
        assert (merged / name).read_bytes() == (one_process / name).read_bytes(), name
    assert (merged / f"{notebook}.ipynb").exists()  # the notebook ran on the merged tables
    blocks = [t for t in tasks if t.notebook == notebook and t.kind == "block"]
    # 05: two settings, and TD(0), n-step, one-step, one-step-true-r-and-done, oracle, three critics at two horizons
    assert len(blocks) == {"01_accuracy": 4, "02_planning": 5, "05_beyond": 2 + 5 + 3 * 2}[notebook]
    for t in blocks:  # each block in its own folder, packed: its raw tables compressed, their parameters
        packed = {f"{w}{suffix}" for w in t.tables for suffix in (sweep.PACKED, ".meta.json")}
        assert {p.name for p in task_dir(base, t.name).iterdir()} == packed | {"task.json"}
    status = pd.read_csv(base / "sweep" / "tasks.csv").set_index("name")
    ours = status.loc[[t.name for t in tasks]]
    assert set(ours["status"]) == {"done"} and ours["seconds"].gt(0).all()
    # the rest of the preset, as found on disk: tasks.csv says what of the whole preset is left
    rest = status.drop(index=[t.name for t in tasks])
    assert set(rest["notebook"]) >= {"00_theory", "03_breakout"} and set(rest["status"]) == {"to do"}
    assert "sweep finished" in (base / "sweep" / "sweep.log").read_text()


def test_a_sweep_killed_and_started_again_equals_an_uninterrupted_one(smoke_sweep, tmp_path):
    """Stopped after its first task, run again: the finished task is kept, the rest run, and the merged tables
    equal the uninterrupted sweep's, whose blocks are of two runs and one (a block of all three runs is the
    population one process runs, which those blocks merge to: test_block_split_merge_equals_one_process)."""
    uninterrupted, _, _ = smoke_sweep
    args = ["sweep", "--preset", "smoke", "--only", "01_accuracy", "--env-ids", "CartPole-v1"]
    args += ["--runs-per-task", "3", "--workers", "1", "--output-dir", str(tmp_path), "--quiet"]
    command = [sys.executable, "-m", "paperlib.runners.cli", *args]
    base = tmp_path / "smoke"
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.time() + 240
    while not list((base / "sweep" / "tasks").glob("[!.]*")) and time.time() < deadline:
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)  # after the first task, while the next runs
    output, _ = proc.communicate(timeout=120)
    assert proc.returncode == 130, output
    finished = {p.name: json.loads((p / "task.json").read_text()) for p in (base / "sweep" / "tasks").glob("[!.]*")}
    assert 1 <= len(finished) < 3  # of two blocks (one per target) and their merge
    assert main(args) == 0
    log = (base / "sweep" / "sweep.log").read_text()
    assert "interrupted" in log and f"({len(finished)} done before" in log
    for name, record in finished.items():  # kept, not redone
        assert json.loads((base / "sweep" / "tasks" / name / "task.json").read_text()) == record
    for name in TABLES["01_accuracy"]:
        want = (uninterrupted / "01_accuracy" / "CartPole-v1" / name).read_bytes()
        assert (base / "01_accuracy" / "CartPole-v1" / name).read_bytes() == want, name
    assert not list((base / "sweep" / "tasks").glob(".*"))  # no interrupted attempt left behind


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # the dropped exception, on purpose
def test_a_signal_whose_exception_python_ignores_still_stops_the_sweep():
    """A SIGTERM that lands in a garbage-collector callback or a ``__del__`` (its exception is printed
    and dropped: it once let a stopped sweep run to its end) is raised again by the loop's check."""

    class Finalised:
        def __init__(self, interrupts):
            self.interrupts = interrupts

        def __del__(self):
            self.interrupts.handle(signal.SIGTERM, None)

    before = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    with sweep._interrupts_as_keyboard_interrupt() as interrupts:
        interrupts.check()  # nothing received: no exception
        finalised = Finalised(interrupts)
        del finalised  # the handler raises inside __del__, and Python prints and drops the exception
        with pytest.raises(sweep._Terminate):
            interrupts.check()
    with sweep._interrupts_as_keyboard_interrupt() as interrupts:
        with pytest.raises(KeyboardInterrupt) as raised:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(5)
        assert not isinstance(raised.value, sweep._Terminate)
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == before


def git_ignored(paths: list[str]) -> dict[str, bool]:
    """Whether the checkout's .gitignore leaves each path (relative to the repository) out of a commit."""
    out = subprocess.run(
        ["git", "check-ignore", "--no-index", "--stdin", "-v", "-n"],
        input="\n".join(paths) + "\n",
        cwd=repo_root(),
        capture_output=True,
        text=True,
    ).stdout
    verdicts = {}
    for line in out.splitlines():
        source, path = line.split("\t")
        pattern = source.split(":", 2)[2] if source.count(":") >= 2 else ""
        verdicts[path] = bool(pattern) and not pattern.startswith("!")
    return verdicts


def test_a_sweep_carried_by_its_committed_files_resumes_elsewhere_and_runs_only_the_merges(
    smoke_sweep, dask_client, tmp_path
):
    """The committed form of a sweep (``packed_files``, what .gitignore keeps under outputs/paper/) is
    enough for another machine to resume it: every block is found finished, only the merges run, and
    they write the same bytes. Resumed there: 01's job (one merge; every merge runs the same way)."""
    import shutil

    base, tasks, _ = smoke_sweep
    blocks = [t for t in tasks if t.kind == "block"]
    packed = sweep.packed_files(base, tasks)
    assert {p.parent.name for p in packed} == {t.name for t in blocks}
    everything = [p for p in (base / "sweep").rglob("*") if p.is_file()]
    verdicts = git_ignored([f"outputs/paper/{p.relative_to(base).as_posix()}" for p in everything])
    committed = {p for p in everything if not verdicts[f"outputs/paper/{p.relative_to(base).as_posix()}"]}
    assert committed == set(packed) | {base / "sweep" / "tasks.csv"}  # no notebook, no merge's folder, no log
    carried = tmp_path / "smoke"  # the other machine: a clone holds only the committed files
    for p in committed:
        (carried / p.relative_to(base)).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(p, carried / p.relative_to(base))
    job = [t for t in tasks if t.notebook == "01_accuracy"]
    blocks = [t for t in job if t.kind == "block"]
    result = run_sweep(job, carried, dask_client, progress=False, whole_preset=False)
    assert result.ok and f"({len(blocks)} done before" in (carried / "sweep" / "sweep.log").read_text()
    for name in TABLES["01_accuracy"]:
        want = (base / "01_accuracy" / "CartPole-v1" / name).read_bytes()
        assert (carried / "01_accuracy" / "CartPole-v1" / name).read_bytes() == want, name
    status = pd.read_csv(carried / "sweep" / "tasks.csv").set_index("name")
    before = pd.read_csv(base / "sweep" / "tasks.csv").set_index("name")
    assert status.loc[[t.name for t in blocks], "seconds"].equals(before.loc[[t.name for t in blocks], "seconds"])


def test_the_paper_check_merges_again_and_finds_a_changed_table(smoke_sweep, dask_client, tmp_path):
    import shutil

    from paperlib.runners.remerge import remerge

    original, tasks, _ = smoke_sweep
    base = tmp_path / "smoke"
    shutil.copytree(original, base)
    job = [t for t in tasks if t.notebook == "02_planning"]  # one merge: every merge is checked the same way
    tables = [base / "02_planning" / "CartPole-v1" / name for name in TABLES["02_planning"]]
    changed = base / "02_planning" / "CartPole-v1" / "auc_runs.csv"
    changed.write_text(changed.read_text().replace("CartPole-v1", "CartPole-v0", 1))
    same = remerge(job, base, tables, dask_client)
    assert [t for t, equal in same.items() if not equal] == [changed] and len(same) == len(tables)
    assert changed.read_text().count("CartPole-v0") == 1  # the check writes nothing under base
    from paperlib.runners.remerge import finished_jobs  # a job with a block not finished is left out

    block = next(t for t in tasks if t.kind == "block" and t.notebook == "02_planning")
    shutil.rmtree(task_dir(base, block.name))
    kept, waiting = finished_jobs(tasks, base)
    assert waiting == {"02_planning CartPole-v1": 1} and kept
    assert all(t.notebook != "02_planning" for t in kept)


@pytest.mark.parametrize("notebook", ["01_accuracy", "02_planning"])
def test_a_finished_block_run_again_by_todays_engine_writes_the_same_bytes(notebook, smoke_sweep, capsys):
    """`make paper-check REEXECUTE=...`: a committed block run again in a scratch folder, its raw tables
    compared byte for byte with the committed ones (02's timings.csv but for its measured seconds), the CPU
    kinds named."""
    from paperlib.runners.remerge import reexecute, reexecution_text

    base, tasks, _ = smoke_sweep
    block = next(t for t in tasks if t.kind == "block" and t.notebook == notebook)
    result = reexecute(block, base)
    assert set(result["tables"]) == set(block.tables) and all(result["tables"].values())
    assert result["engine"][0] == result["engine"][1] and result["cpu"][0] == result["cpu"][1]
    assert "on the CPU kind that computed it" in reexecution_text(result)


def test_a_block_is_estimated_from_the_finished_blocks_of_its_population(tmp_path):
    from dataclasses import asdict

    from paperlib.util.results import write_json

    tasks = build_tasks("paper", ["02_planning"], ["CartPole-v1"], runs_per_task=20)  # 20, 20 and 10 runs
    n3 = [t for t in tasks if t.kind == "block" and t.parameters["critics"] == ["multi_step"]]
    n3 = [t for t in n3 if t.parameters["horizons"] == [3]]
    first, second, last = sorted(n3, key=lambda t: t.parameters["first_run"])
    task_dir(tmp_path, first.name).mkdir(parents=True)
    write_json(task_dir(tmp_path, first.name) / "task.json", {"task": asdict(first), "seconds": 100.0})
    est = sweep.estimate_seconds(tasks, tmp_path)
    assert est[first.name] == est[second.name] == 100.0 and est[last.name] == 50.0  # half the runs
    other = next(t for t in tasks if t.kind == "block" and t.parameters["horizons"] == [5])
    assert est[other.name] != 100.0  # another population: not informed by it


def _plain(fail=(), seconds=0.0):
    """A task runner without a notebook, for the scheduler's own tests: it writes the finished folder
    ``execute_task`` would (its task.json) after ``seconds``, or raises TaskFailed for a task in ``fail``."""

    def execute(task, base):
        from dataclasses import asdict
        from pathlib import Path

        from paperlib.util.results import write_json

        if task.name in fail:
            raise sweep.TaskFailed(f"{task.name}: ValueError: planned")
        time.sleep(seconds)
        record = {"name": task.name, "seconds": seconds, "host": "test", "task": asdict(task)}
        folder = task_dir(Path(base), task.name)
        folder.mkdir(parents=True)
        write_json(folder / "task.json", record)
        return record

    return execute


def test_hours_start_only_the_tasks_that_fit_and_leave_the_others_for_later(dask_client, tmp_path):
    tasks = build_tasks("smoke", ["01_accuracy"], ["Acrobot-v1"], runs_per_task=1)
    none_fit = run_sweep(tasks, tmp_path / "a", dask_client, progress=False, hours=0, execute=_plain())
    assert none_fit.ok and none_fit.done == [] and set(none_fit.deferred) == {t.name for t in tasks}
    assert not list((tmp_path / "a" / "sweep" / "tasks").glob("[!.]*"))  # nothing ran
    assert "would end it after 0 h" in none_fit.deferred[tasks[0].name]
    assert "it reads" in none_fit.deferred[tasks[-1].name]  # the merge waits on its blocks
    one = [t for t in tasks if t.kind == "block"][:1]
    fits = run_sweep(one, tmp_path / "b", dask_client, progress=False, hours=1, execute=_plain())
    assert fits.ok and fits.done == [one[0].name] and not fits.deferred


def test_the_sweep_holds_tasks_until_a_worker_thread_is_free_and_starts_them_longest_first(dask_client, tmp_path):
    """Dask places a task on a worker when it is submitted and may leave it queued there while another
    worker is idle: the sweep submits no more tasks than the cluster has threads, longest first."""
    tasks = [Task("00_theory", "smoke", "", "whole", {"n_states": n}) for n in range(2, 8)]
    base = tmp_path / "smoke"
    est = pd.Series({t.name: float(i) for i, t in enumerate(tasks)})  # the estimates: the last task is the longest
    in_flight, order, submit = [], [], dask_client.submit

    def counting_submit(fn, task, *args, **kwargs):
        order.append(task.name)
        in_flight.append(sum(not f.done() for f in futures))
        future = submit(fn, task, *args, **kwargs)
        futures.append(future)
        return future

    futures: list = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(sweep, "estimate_seconds", lambda ts, b: est.reindex([t.name for t in ts]))
        mp.setattr(dask_client, "submit", counting_submit)
        result = run_sweep(tasks, base, dask_client, progress=False, execute=_plain(seconds=0.3))
    assert result.ok and len(result.done) == len(tasks)
    threads = sum(dask_client.nthreads().values())
    assert max(in_flight) < threads  # never a task queued behind another on a worker
    assert order == [t.name for t in tasks[::-1]]


def test_a_run_of_some_tasks_leaves_the_rest_of_the_status_table_as_it_was(dask_client, tmp_path):
    """`paperlib reproduce --only 04_report` in a swept preset rewrites its own row of tasks.csv, byte for
    byte nothing else (the committed paper table keeps every block's status and seconds)."""
    theory, report = Task("00_theory", "smoke", "", "whole", {}), Task("04_report", "smoke", "", "whole", {})
    base = tmp_path / "smoke"

    def run(ts, seconds):
        return run_sweep(ts, base, dask_client, progress=False, whole_preset=False, execute=_plain(seconds=seconds))

    assert run([theory, report], 0.1).ok
    table = sweep.sweep_dir(base) / "tasks.csv"
    lines = table.read_text().splitlines()
    lines[1:] = [lines[1].replace(",0.1,", ",12.5,", 1)] + lines[2:]  # a row another sweep wrote
    table.write_text("\n".join(lines) + "\n")
    shutil.rmtree(task_dir(base, report.name))
    assert run([report], 0.2).ok
    after = table.read_text().splitlines()
    assert after[:2] == lines[:2] and len(after) == len(lines)
    assert after[2].split(",")[0] == report.name and ",0.2," in after[2]


def test_a_failing_task_is_retried_reported_and_the_others_go_on(dask_client, tmp_path):
    bad = Task("00_theory", "smoke", "", "whole", {"n_states": 1})
    reader = Task("04_report", "smoke", "", "whole", {}, deps=(bad.name,))
    good = Task("00_theory", "smoke", "", "whole", {})
    execute = _plain(fail={bad.name})
    result = run_sweep([bad, reader, good], tmp_path, dask_client, retries=1, progress=False, execute=execute)
    assert result.done == [good.name] and list(result.skipped) == [reader.name]
    assert result.failed[bad.name] == f"{bad.name}: ValueError: planned"
    status = pd.read_csv(tmp_path / "sweep" / "tasks.csv").set_index("name")
    assert status.loc[bad.name, "attempts"] == 2 and status.loc[bad.name, "status"] == "failed"
    assert status.loc[reader.name, "status"] == "skipped" and status.loc[good.name, "status"] == "done"
    assert not task_dir(tmp_path, bad.name).exists()


def test_a_failed_task_keeps_its_error_notebook_and_leaves_no_folder(tmp_path, monkeypatch):
    for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):  # execute_task sets them for its kernels
        monkeypatch.setenv(name, "1")
    bad = Task("00_theory", "smoke", "", "whole", {"n_states": 1})  # fails when the notebook checks it
    with pytest.raises(sweep.TaskFailed) as failed:
        sweep.execute_task(bad, str(tmp_path))
    error = str(failed.value)
    assert "ParameterError" in error and "'n_states'" in error
    kept = error.split("kept: ")[1].rstrip(")")
    assert kept.endswith("00_theory.failed.ipynb") and os.path.exists(kept)
    assert not task_dir(tmp_path, bad.name).exists() and not list((tmp_path / "sweep" / "tasks").glob(".*"))


def test_a_failed_block_keeps_its_traceback_and_leaves_no_folder(tmp_path):
    """A block runs in the worker's process, without a notebook: what it leaves is its traceback."""
    block = next(t for t in build_tasks("smoke", ["01_accuracy"], ["CartPole-v1"]) if t.kind == "block")
    bad = Task(block.notebook, "smoke", block.job, "block", {**block.parameters, "runs": 0}, block.tables)
    with pytest.raises(sweep.TaskFailed) as failed:
        sweep.execute_task(bad, str(tmp_path))
    error = str(failed.value)
    assert "ParameterError" in error and "'runs'" in error
    kept = Path(error.split("kept: ")[1].rstrip(")"))
    assert kept.name == "traceback.txt" and "ParameterError" in kept.read_text()
    assert not task_dir(tmp_path, bad.name).exists() and not list((tmp_path / "sweep" / "tasks").glob(".*"))


def test_a_worker_refuses_a_block_whose_engine_changed_after_it_imported_it(tmp_path, monkeypatch):
    block = next(t for t in build_tasks("smoke", ["01_accuracy"], ["CartPole-v1"]) if t.kind == "block")
    imported = {**sweep.engine_version(block.notebook, block=True), "sources": "0123456789abcdef"}
    monkeypatch.setitem(sweep._LOADED, block.notebook, imported)  # what this process ran its first block with
    with pytest.raises(sweep.TaskFailed, match="changed on disk after this process imported it"):
        sweep.execute_task(block, str(tmp_path))
    assert not task_dir(tmp_path, block.name).exists()


def test_bad_input_fails_fast_with_the_parameter_named(tmp_path, capsys):
    common = ["sweep", "--preset", "smoke", "--only", "00_theory", "--output-dir", str(tmp_path)]
    start = time.perf_counter()
    assert main([*common, "--scheduler", "tcp://127.0.0.1:9"]) == 2  # nothing listens there
    assert time.perf_counter() - start < sweep.CONNECT_TIMEOUT_S + 10
    err = capsys.readouterr().err
    assert "'--scheduler'" in err and "no Dask scheduler answered" in err
    assert main([*common, "--scheduler", "tcp://127.0.0.1:9", "--workers", "2"]) == 2
    assert "'--workers'" in capsys.readouterr().err
    assert main(["sweep", "--preset", "smoke", "--env-ids", "Pong-v5", "--dry-run"]) == 2
    assert "'--env-ids'" in capsys.readouterr().err
    assert not (tmp_path / "smoke").exists()


def test_dry_run_prints_the_task_table_and_runs_nothing(tmp_path, capsys):
    assert main(["sweep", "--preset", "paper", "--dry-run", "--output-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "02_planning" in out and "est_s" in out and f"{len(build_tasks('paper'))} tasks" in out
    assert "core-hours" in out and not (tmp_path / "paper").exists()


def test_the_local_workers_keep_tensors_above_128_kib_on_the_heap(dask_client):
    # Without it, Dask's MALLOC_TRIM_THRESHOLD_ leaves every tensor above 128 KiB to mmap and page faults.
    seen = dask_client.run(lambda: {name: os.environ.get(name) for name in sweep.WORKER_ENV})
    assert len(seen) == 2 and all(env == {"MALLOC_MMAP_THRESHOLD_": str(32 * 2**20)} for env in seen.values())


def test_a_task_whose_worker_is_lost_runs_again(dask_client, tmp_path):
    import threading

    task = Task("00_theory", "smoke", "", "whole", {})
    killed = []

    def kill_its_worker():  # once the task runs, kill the worker process that runs it
        deadline = time.time() + 120
        while time.time() < deadline and not killed:
            for worker, keys in dask_client.processing().items():
                if any(str(k).startswith(task.name) for k in keys):
                    pid = dask_client.run(os.getpid, workers=[worker])[worker]
                    os.kill(pid, signal.SIGKILL)
                    killed.append(pid)
                    return
            time.sleep(0.1)

    killer = threading.Thread(target=kill_its_worker)
    killer.start()
    result = run_sweep([task], tmp_path, dask_client, progress=False, execute=_plain(seconds=3.0))
    killer.join()
    assert killed and result.ok and result.done == [task.name]
    assert (task_dir(tmp_path, task.name) / "task.json").exists()


def test_a_changed_engine_source_marks_finished_blocks_older_and_a_plot_or_a_claim_does_not(tmp_path, capsys):
    """Each task records its code version. A changed engine source makes the finished blocks *older*:
    they stay results, their merge runs, the provenance names their engine; only a job that would
    combine runs of two engines is refused, naming them."""
    import shutil
    from dataclasses import asdict

    from paperlib.runners.provenance import preset_provenance
    from paperlib.util.results import write_json

    code = tmp_path / "code"  # a copy of the package to change
    shutil.copytree(repo_root() / "paperlib", code / "paperlib", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(repo_root() / "notebooks", code / "notebooks")
    base = tmp_path / "outputs" / "smoke"
    tasks = build_tasks("smoke", ["01_accuracy"], ["CartPole-v1"], runs_per_task=1)
    blocks = [t for t in tasks if t.kind == "block"]
    merge = next(t for t in tasks if t.kind == "merge")

    def finish(version_of, which=tasks) -> None:  # the tasks as execute_task records them, by that code
        for t in which:
            task_dir(base, t.name).mkdir(parents=True, exist_ok=True)
            engine = sweep.engine_version(t.notebook, version_of, block=t.kind == "block")
            write_json(task_dir(base, t.name) / "task.json", {"task": asdict(t), "seconds": 1.0, "engine": engine})

    finish(code)
    assert sweep.older_blocks(tasks, base, code) == [] and sweep.outdated_derived(tasks, base, code) == []
    with open(code / "paperlib" / "plots" / "accuracy.py", "a") as f:
        f.write("\n# a change to a figure\n")
    assert sweep.older_blocks(tasks, base, code) == [] and sweep.outdated_derived(tasks, base, code) == []
    # what a merge computes, not a block
    with open(code / "paperlib" / "evidence" / "claims" / "planning.py", "a") as f:
        f.write("\n# a change to the claims\n")
    assert sweep.older_blocks(tasks, base, code) == []
    assert sweep.outdated_derived(tasks, base, code) == [merge.name]  # it runs again
    with open(code / "paperlib" / "control" / "nets.py", "a") as f:  # an engine source
        f.write("\n# a change\n")
    assert sweep.older_blocks(tasks, base, code) == [t.name for t in blocks]
    assert sweep.mixed_jobs(tasks, base, code) == {}  # every block of the job is of the one older engine
    row = preset_provenance(base, code).set_index("computed by").filter(like="sweep blocks", axis=0).iloc[0]
    assert row["today"] == "older" and row["commit"] == "not recorded" and row["changed since"] == "unknown"
    finish(None)
    assert sweep.older_blocks(tasks, base) == []  # they were computed by the checkout's code
    finish(code, blocks[:1])  # one block by the changed copy: the job would mix two engines
    assert sweep.older_blocks(tasks, base) == [blocks[0].name]
    assert sweep.mixed_jobs(tasks, base) == {"01_accuracy CartPole-v1": [blocks[0].name]}
    spec = sweep.specs_by_name(["01_accuracy"])[0]
    shutil.rmtree(task_dir(base, merge.name))
    with pytest.raises(sweep.MixedEngines, match=blocks[0].name):
        sweep.merge_tables(spec, merge, base)
    assert not (base / "01_accuracy" / "CartPole-v1" / "accuracy.csv").exists()
    args = ["sweep", "--preset", "smoke", "--only", "01_accuracy", "--env-ids", "CartPole-v1"]
    assert main([*args, "--runs-per-task", "1", "--output-dir", str(tmp_path / "outputs"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "computed by an older engine would be combined" in err and blocks[0].name in err
    assert set(sweep.task_table(tasks, base)["status"]) == {"done (older engine)", "done", "to do"}


def test_a_build_label_is_not_a_version_and_a_release_is():
    ours = {"sources": "abc", "packages": {"torch": "2.13.0+cpu", "numpy": "2.4.6"}}
    cuda_build = {"sources": "abc", "packages": {"torch": "2.13.0", "numpy": "2.4.6"}}
    other_release = {"sources": "abc", "packages": {"torch": "2.12.0+cpu", "numpy": "2.4.6"}}
    assert sweep.comparable(ours) == sweep.comparable(cuda_build)
    assert sweep.comparable(ours) != sweep.comparable(other_release)
    assert sweep.comparable(ours) != sweep.comparable({**ours, "sources": "abd"})
    assert sweep.comparable(None) is None  # a task recorded before versions were: of another version


PAPER = repo_root() / "outputs" / "paper"
# The committed paper tasks: its blocks (a merge's or whole task's folder is never committed, see .gitignore).
PAPER_TASKS = [
    p
    for p in sorted((PAPER / "sweep" / "tasks").glob("[!.]*/task.json"))
    if json.loads(p.read_text())["task"]["kind"] == "block"
]
PAPER_BUDGET_MB = 150  # the committed paper preset, stated before its sweep ran (docs/sweep.md)


@pytest.mark.skipif(not PAPER_TASKS, reason="no committed paper-preset tasks")
def test_the_committed_paper_tasks_are_of_one_engine_per_job_and_the_presets_own_split():
    """The committed paper blocks are the preset's tasks; each job's blocks were computed by one engine,
    which the provenance names with a commit. A change to an engine source marks them older
    (``preset_provenance``'s "today"), and fails nothing."""
    from paperlib.runners.provenance import preset_provenance

    tasks = build_tasks("paper", ["01_accuracy", "02_planning"])
    assert {p.parent.name for p in PAPER_TASKS} <= {t.name for t in tasks if t.kind == "block"}
    assert sweep.mixed_jobs(tasks, PAPER) == {}
    table = preset_provenance(PAPER)
    blocks = table[table["computed by"].str.contains("sweep blocks")]
    assert set(blocks["notebook"] + " " + blocks["job"]) == {
        f"{t.notebook} {t.job}" for t in tasks if t.kind == "block"
    }
    assert (table["commit"] != "not recorded").all() and set(table["today"]) <= {"current", "older"}


def test_the_committed_paper_preset_stays_under_its_stated_size():
    def listed(*flags: str) -> list[str]:
        out = subprocess.run(["git", "ls-files", *flags, "outputs/paper"], cwd=repo_root(), capture_output=True)
        return out.stdout.decode().splitlines()

    paths = {repo_root() / p for p in listed() + listed("--others", "--exclude-standard")}  # what a commit holds
    total = sum(p.stat().st_size for p in paths if p.is_file())
    assert total < PAPER_BUDGET_MB * 2**20, f"{total / 2**20:.1f} MB committed under outputs/paper"
