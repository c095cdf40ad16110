"""What computed a result: commits, CPU kinds, the engine modules changed since, and the engines table."""

import subprocess
import tarfile

import pandas as pd
import pytest

from paperlib.config import repo_root
from paperlib.runners import provenance
from paperlib.runners.publish import source_stamp
from paperlib.runners.sweep import engine_version
from paperlib.util.provenance import changed_files, cpu_kind, git_commit, record
from paperlib.util.results import save_csv


def _git(cwd, *args):
    return subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True, text=True).stdout.strip()


def test_changed_files_names_the_files_that_differ_since_a_commit(tmp_path):
    _git(tmp_path, "init", "-q")
    for name in ("a.py", "b.py"):
        (tmp_path / name).write_text("x = 1\n")
    _git(tmp_path, "add", ".")
    _git(tmp_path, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "one")
    first = git_commit(tmp_path)
    (tmp_path / "b.py").write_text("x = 2\n")  # changed in the working tree, not committed
    paths = [tmp_path / "a.py", tmp_path / "b.py"]
    assert changed_files(first, paths, tmp_path) == ["b.py"]
    assert changed_files(None, paths, tmp_path) is None and changed_files("0" * 40, paths, tmp_path) is None
    assert record(tmp_path)["commit"] == first and "(" in cpu_kind()


def test_the_engines_table_names_a_commit_whose_engine_has_each_hash(tmp_path):
    """outputs/engines.csv: each hash is the engine of its commit (a block's experiment, a notebook's)."""
    table = pd.read_csv(repo_root() / provenance.ENGINES, dtype=str)
    for commit, rows in table.groupby("commit"):
        try:
            _git(repo_root(), "cat-file", "-e", f"{commit}^{{commit}}")
        except subprocess.CalledProcessError:
            pytest.skip(f"this clone does not hold commit {commit}")
        archive = tmp_path / f"{commit}.tar"
        _git(repo_root(), "archive", "-o", str(archive), commit, "paperlib", "notebooks")
        root = tmp_path / commit
        with tarfile.open(archive) as tar:
            tar.extractall(root, filter="data")
        hashes = {engine_version(nb, root, block=True)["sources"] for nb in ("01_accuracy", "02_planning")}
        hashes |= {source_stamp(path, root) for path in (root / "notebooks").glob("*.ipynb")}
        assert set(rows["engine"]) <= hashes, commit


def test_a_notebook_run_says_it_computed_its_own_tables(tmp_path):
    from paperlib.util.results import save_csv

    save_csv(pd.DataFrame({"a": [1]}), tmp_path / "t.csv", {"preset": "smoke"})
    row = provenance.of_table(tmp_path / "t.csv").iloc[0]
    assert row["computed by"] == "this notebook run" and row["today"] == "current" and row["cpu"] == cpu_kind()


def test_a_report_gets_its_provenance_section_once():
    report = "# R\n\n## Headlines\n\nx\n\n## Claims\n\n| a |\n"
    table = pd.DataFrame(columns=provenance.COLUMNS)
    once = provenance.with_section(report, provenance.markdown(table))
    assert once.index(provenance.BEGIN) < once.index("## Claims") and "Every result was computed by today's" in once
    assert provenance.with_section(once, provenance.markdown(table)).count(provenance.BEGIN) == 1


def test_the_provenance_block_says_when_where_and_how_long(tmp_path):
    """Date, commit, CPU, Python and torch of the report; the results' commits and CPUs, their dates and the
    core-hours of their finished sweep tasks and of the notebook runs no task counts (a failed task's seconds and
    a run a sweep task counts already are not counted)."""
    import datetime
    import platform

    base = tmp_path / "quick"
    save_csv(pd.DataFrame({"a": [1]}), base / "01_accuracy" / "t.csv", {"preset": "quick"})
    times = {"notebook": ["01_accuracy", "02_planning", "03_breakout"], "job": ["", "", ""]}
    pd.DataFrame({**times, "seconds": [3600.0, 1800.0, 999.0]}).to_csv(base / "timings.csv", index=False)
    (base / "sweep").mkdir()
    tasks = {"notebook": ["03_breakout", "04_report"], "job": ["", ""], "status": ["done", "failed: x"]}
    pd.DataFrame({**tasks, "seconds": [3600.0, 100.0]}).to_csv(base / "sweep" / "tasks.csv", index=False)
    table = pd.DataFrame([{"commit": "abc1234567", "cpu": "Some CPU (AVX2)"}, {"commit": "not recorded", "cpu": "X"}])
    text = provenance.summary(table, base)
    today = datetime.datetime.now(datetime.timezone.utc).date().isoformat()
    assert f"written {today}" in text and f"between {today} and {today}" in text
    assert f"Python {platform.python_version()}" in text and "torch" in text and cpu_kind() in text
    assert "abc1234567 (some rows record none)" in text and "Some CPU (AVX2), X" in text
    assert "2.5 core-hours" in text
