"""Shared fixtures: results of every test go to a temporary output root; one smoke `reproduce` for several tests."""

import pytest

# The notebooks `smoke_reproduce` runs: the CLI test checks the run, the Breakout test its results.
REPRODUCED = ("00_theory", "03_breakout", "04_report")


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
    from paperlib.cli import main

    root = tmp_path_factory.mktemp("reproduce")
    with pytest.MonkeyPatch.context() as mp:  # the session's own output root (caches included)
        mp.setenv("PAPERLIB_OUTPUT_ROOT", str(root / "outputs"))
        mp.setenv("MPLBACKEND", "Agg")
        args = ["reproduce", "--preset", "smoke", "--only", *REPRODUCED, "--output-dir", str(root), "--quiet"]
        assert main([*args, "--workers", "2"]) == 0
    return root
