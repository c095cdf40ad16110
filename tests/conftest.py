"""Shared fixtures: results of every test go to a temporary output root; notebook runs and sweeps that several
tests read are made once per session (under pytest-xdist, once per worker: the tests that read one go to one
worker, ``pytest_collection_modifyitems``)."""

import pytest

# The notebooks `smoke_reproduce` runs: the CLI test checks the run, the Breakout test its results.
REPRODUCED = ("00_theory", "03_breakout", "04_report")
# The session fixtures each worker would make again: the tests that read one of a group run on one worker.
GROUPS = {
    "sweep": ("smoke_sweep", "dask_client", "accuracy_run", "planning_run", "beyond_run"),
    "reproduce": ("smoke_reproduce",),
}


@pytest.hookimpl(tryfirst=True)  # before pytest-xdist reads the groups (--dist loadgroup)
def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.path.suffix == ".ipynb":  # nbval: a notebook's cells run in order in one kernel
            item.add_marker(pytest.mark.xdist_group(item.path.stem))
            continue
        for group, fixtures in GROUPS.items():
            if set(fixtures) & set(getattr(item, "fixturenames", ())):
                item.add_marker(pytest.mark.xdist_group(group))
                break


@pytest.fixture(autouse=True)
def _output_root(tmp_path, monkeypatch):
    monkeypatch.setenv("PAPERLIB_OUTPUT_ROOT", str(tmp_path / "outputs"))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    yield


def run_notebook(name: str, tmp_path, **parameters):
    """Execute notebooks/<name>.ipynb with papermill at the smoke preset into tmp_path."""
    import papermill

    from paperlib.config import notebooks_dir

    params = {"preset": "smoke", "output_dir": str(tmp_path / name), **parameters}
    papermill.execute_notebook(
        str(notebooks_dir() / f"{name}.ipynb"),
        str(tmp_path / f"{name}.ipynb"),
        parameters=params,
        kernel_name="python3",
        progress_bar=False,
        cwd=str(tmp_path),
    )
    return tmp_path / name


@pytest.fixture(scope="session")
def smoke_reproduce(tmp_path_factory):
    """``paperlib reproduce --preset smoke --only REPRODUCED --workers 2`` run once per session: the
    results root (``<root>/smoke/<notebook>/``), so each of these notebooks runs once for the tests
    that read it."""
    from paperlib.runners.cli import main

    root = tmp_path_factory.mktemp("reproduce")
    with pytest.MonkeyPatch.context() as mp:  # the session's own output root (caches included)
        mp.setenv("PAPERLIB_OUTPUT_ROOT", str(root / "outputs"))
        mp.setenv("MPLBACKEND", "Agg")
        args = ["reproduce", "--preset", "smoke", "--only", *REPRODUCED, "--output-dir", str(root), "--quiet"]
        assert main([*args, "--workers", "2"]) == 0
    return root


@pytest.fixture(scope="session")
def accuracy_run(tmp_path_factory):
    """01_accuracy at the smoke preset in one process, started with papermill's own command as the README
    gives it (``-p env_id CartPole-v1``: Cart Pole, whose smoke preset compares both targets) and without
    an output_dir, as a run in Jupyter makes it: its results go under the output root's ``local/``
    (``<root>/outputs/local/smoke/01_accuracy/CartPole-v1``, returned)."""
    import os
    import subprocess
    import sys

    from paperlib.config import notebooks_dir

    root = tmp_path_factory.mktemp("accuracy")
    command = [sys.executable, "-m", "papermill", str(notebooks_dir() / "01_accuracy.ipynb"), "01_accuracy.ipynb"]
    command += ["-k", "python3", "-p", "preset", "smoke", "-p", "env_id", "CartPole-v1", "--no-progress-bar"]
    env = {**os.environ, "MPLBACKEND": "Agg", "PAPERLIB_OUTPUT_ROOT": str(root / "outputs")}
    subprocess.run(command, check=True, capture_output=True, cwd=root, env=env)
    return root / "outputs" / "local" / "smoke" / "01_accuracy" / "CartPole-v1"


@pytest.fixture(scope="session")
def planning_run(tmp_path_factory):
    """02_planning at the smoke preset in one process."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MPLBACKEND", "Agg")
        return run_notebook("02_planning", tmp_path_factory.mktemp("planning"))


@pytest.fixture(scope="session")
def beyond_run(tmp_path_factory):
    """05_beyond at the smoke preset in one process (Cart Pole: both parts, every model and critic)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MPLBACKEND", "Agg")
        return run_notebook("05_beyond", tmp_path_factory.mktemp("beyond"))


@pytest.fixture(scope="session")
def dask_client():
    """A LocalCluster of 2 single-threaded workers, as `paperlib sweep` starts by default on 2 cores."""
    from paperlib.runners.sweep import connect

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MPLBACKEND", "Agg")  # the workers' notebook kernels inherit it
        client, cluster = connect(None, workers=2)
    yield client
    client.close()
    cluster.close()


@pytest.fixture(scope="session")
def smoke_sweep(tmp_path_factory, dask_client):
    """A sweep of the smoke Cart Pole jobs of 01 (blocks of 2 runs and of 1, both targets), 02 (each learner
    alone, 2 runs) and 05 (each setting and learner alone, 2 runs): ``(base, tasks, result)``, results
    under ``base`` = ``<root>/smoke``."""
    from paperlib.runners.sweep import build_tasks, run_sweep

    base = tmp_path_factory.mktemp("sweep") / "smoke"
    tasks = build_tasks("smoke", ["01_accuracy"], ["CartPole-v1"], runs_per_task=2)
    tasks += build_tasks("smoke", ["02_planning"], ["CartPole-v1"], runs_per_task=2)
    tasks += build_tasks("smoke", ["05_beyond"], ["CartPole-v1"], runs_per_task=2)
    return base, tasks, run_sweep(tasks, base, dask_client, progress=False)
