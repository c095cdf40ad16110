"""Running notebooks: the notebook specs in the paper's order, and one papermill run written atomically."""

from __future__ import annotations

import importlib
import os
import shutil
import sys
from pathlib import Path
from typing import Any, Mapping, Sequence

from ..config import NotebookSpec, ParameterError, resolve_device

# Notebook order is the paper's order; each module holds its notebook's spec as SPEC.
NOTEBOOK_MODULES: tuple[str, ...] = (
    "paperlib.control.theory",
    "paperlib.control.experiments",
    "paperlib.control.planning_experiment",
    "paperlib.breakout.experiment",
    "paperlib.evidence.report",
    "paperlib.control.beyond",
)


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


def spec_module(name: str) -> str:
    """The module of ``NOTEBOOK_MODULES`` that holds the named notebook's SPEC (its experiment)."""
    for module in NOTEBOOK_MODULES:
        if importlib.import_module(module).SPEC.name == name:
            return module
    raise LookupError(f"no module of {NOTEBOOK_MODULES} holds the SPEC of notebook {name!r}")


def specs_by_name(names: Sequence[str] | None, option: str = "--only") -> list[NotebookSpec]:
    """The specs of the named notebooks (all if ``names`` is empty); an unknown name raises ParameterError."""
    specs = notebook_specs()
    if not names:
        return specs
    known = {s.name: s for s in specs}
    for n in names:
        if n.removesuffix(".ipynb") not in known:
            raise ParameterError(f"parameter {option!r} = {n!r} is not allowed: expected one of {sorted(known)}")
    return [known[n.removesuffix(".ipynb")] for n in names]


def preset_jobs(spec: NotebookSpec, preset: str, device: str | None = None) -> list[tuple[str, dict[str, Any]]]:
    """The jobs `paperlib reproduce` and `paperlib sweep` run of ``spec`` at ``preset``, as (subfolder,
    parameters), with ``device`` (None: the preset's) for a notebook that declares that parameter;
    'cuda' without a GPU is refused here, before any job is built."""
    if device is not None:
        resolve_device(device)
    takes_device = any(p.name == "device" for p in spec.all_params)
    jobs = []
    for job in spec.jobs(preset):
        job = dict(job)
        subdir = job.pop("subdir", "")
        if device is not None and takes_device:
            job["device"] = device
        jobs.append((subdir, job))
    return jobs


def run_notebook(
    spec: NotebookSpec,
    preset: str,
    parameters: Mapping[str, Any],
    output_dir: Path,
    log_output: bool = True,
    progress_bar: bool = True,
) -> Path:
    """Execute one notebook with papermill; the executed copy lands atomically in output_dir.

    On failure the executed part is kept as ``<name>.failed.ipynb`` there (papermill marks the cell
    that raised) and the error is raised again.
    """
    import papermill

    output_dir.mkdir(parents=True, exist_ok=True)
    final = output_dir / f"{spec.name}.ipynb"
    partial = output_dir / f".{spec.name}.running.ipynb"
    params = dict(parameters, preset=preset, output_dir=str(output_dir))
    try:
        papermill.execute_notebook(
            str(spec.path),
            str(partial),
            parameters=params,
            kernel_name="python3",
            progress_bar=progress_bar,
            log_output=log_output,
            cwd=str(spec.path.parent),
        )
    except papermill.PapermillExecutionError as e:
        failed = output_dir / f"{spec.name}.failed.ipynb"
        if partial.exists():
            shutil.move(partial, failed)
        raise NotebookFailed(spec.name, str(failed), e.exec_count, e.ename, e.evalue) from None
    except BaseException:
        failed = output_dir / f"{spec.name}.failed.ipynb"
        if partial.exists():
            shutil.move(partial, failed)
            print(f"paperlib: {spec.name} failed; partial notebook kept at {failed}", file=sys.stderr)
        raise
    from .publish import stamp  # here: the runners import the publisher, never the other way

    stamp(partial, spec.path, preset, str(parameters.get(spec.domain_param, "")) if spec.domain_param else "")
    partial.replace(final)
    return final


class NotebookFailed(RuntimeError):
    """A notebook run raised in one of its cells: which cell, the error, and where the executed copy is."""

    def __init__(self, notebook: str, path: str, cell: int | None, ename: str, evalue: str):
        super().__init__(notebook, path, cell, ename, evalue)  # the args pickle, so a worker can send it
        self.notebook, self.path, self.cell, self.ename, self.evalue = notebook, path, cell, ename, evalue

    def __str__(self) -> str:
        return (
            f"{self.notebook} failed in cell [{self.cell}]: {self.ename}: {self.evalue}\n"
            f"  the executed notebook, with the cell that raised marked, is kept at {self.path}"
        )


def one_thread() -> None:
    """Make the notebook kernels this process starts single-threaded (they read these at start)."""
    os.environ["OMP_NUM_THREADS"] = "1"
    os.environ["MKL_NUM_THREADS"] = "1"
