"""Shared fixtures: results of every test go to a temporary output root."""

import pytest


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
