"""Every notebook: clean sources, a `parameters` cell first, validation second; the CLI around them."""

from pathlib import Path

import nbformat
import pytest

from paperlib.config import notebooks_dir
from paperlib.runners import nbclean
from paperlib.runners.cli import main
from paperlib.runners.execution import notebook_specs

NOTEBOOKS = sorted(notebooks_dir().glob("*.ipynb"))


def test_every_notebook_has_a_spec():
    assert {p.stem for p in NOTEBOOKS} == {s.name for s in notebook_specs()}


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_is_clean_and_parameterised(path):
    text = path.read_text()
    nb = nbformat.reads(text, as_version=4)
    assert nb.metadata["kernelspec"]["name"] == "python3"
    assert nbclean._serialise(nbclean.clean(nbformat.reads(text, as_version=4))) == text, (
        f"run: python -m paperlib.runners.nbclean {path}"
    )
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code[0].metadata.get("tags") == ["parameters"]
    assert ".resolve(globals())" in code[1].source
    spec = next(s for s in notebook_specs() if s.name == path.stem)
    assigned = {line.split("=")[0].strip() for line in code[0].source.splitlines() if "=" in line}
    assert assigned == {p.name for p in spec.all_params}


def test_cli_list_and_bad_only(capsys):
    assert main(["list"]) == 0
    listed = capsys.readouterr().out
    assert all(s.name in listed for s in notebook_specs())
    assert main(["reproduce", "--preset", "smoke", "--only", "99_nothing"]) == 2
    assert "'--only'" in capsys.readouterr().err


def test_cli_version_counts_and_domains_are_checked(capsys):
    from paperlib import __version__

    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0 and __version__ in capsys.readouterr().out
    for argv, fragment in (
        (["sweep", "--retries", "-1", "--dry-run"], "-1 is not allowed: expected an integer >= 0"),
        (["reproduce", "--workers", "0"], "0 is not allowed: expected an integer >= 1"),
        (["reproduce", "--env-ids", "Pong-v5"], "invalid choice: 'Pong-v5'"),
    ):
        with pytest.raises(SystemExit):
            main(argv)
        assert fragment in capsys.readouterr().err, argv
    from paperlib.runners.cli import build_parser

    assert build_parser().parse_args(["reproduce"]).workers == 2  # as `make reproduce`


def test_cli_reproduce_keeps_to_the_domains_asked_for(monkeypatch):
    from paperlib.runners import sweep

    ran = []

    def reproduce(tasks, *args, **kwargs):
        ran.extend((t.notebook, t.job, t.kind) for t in tasks)
        return sweep.SweepResult([t.name for t in tasks], {}, {}, 0.0)

    monkeypatch.setattr(sweep, "reproduce", reproduce)
    assert (
        main(["reproduce", "--preset", "smoke", "--only", "00_theory", "02_planning", "--env-ids", "Acrobot-v1"]) == 0
    )
    assert ran == [("00_theory", "", "whole"), ("02_planning", "Acrobot-v1", "whole")]


def test_a_failed_notebook_is_reported_as_its_cell_and_error(tmp_path, capsys):
    """A bad parameter fails in the kernel before any work (each notebook's second code cell resolves its
    parameters: test_notebook_is_clean_and_parameterised; each spec's errors: the notebooks' own tests),
    reported as its cell and error."""
    from paperlib.runners.execution import NotebookFailed, run_notebook, specs_by_name

    spec = specs_by_name(["02_planning"])[0]
    with pytest.raises(NotebookFailed) as failed:
        run_notebook(spec, "smoke", {"bootstrap": "gamma"}, tmp_path, log_output=False, progress_bar=False)
    err = failed.value
    assert err.ename == "ParameterError" and "'bootstrap'" in err.evalue and err.cell is not None
    assert Path(err.path).exists() and str(tmp_path) in str(err) and "Traceback" not in str(err)
    assert not list(tmp_path.glob("*.csv")), "a table was written before the parameters were checked"


def test_cli_reproduce_runs_notebooks_in_parallel_then_the_report(smoke_reproduce, tmp_path):
    import shutil

    import pandas as pd

    base = smoke_reproduce / "smoke"
    out = base / "00_theory"
    assert (out / "00_theory.ipynb").exists()
    assert not list(out.glob(".*running*")) and list(out.glob("*.png")) and list(out.glob("*.csv"))
    times = pd.read_csv(base / "timings.csv")
    assert times.set_index("notebook")["workers"].to_dict() == {"00_theory": 2, "03_breakout": 2, "04_report": 2}
    claims = pd.read_csv(base / "claims.csv")
    assert claims.loc[claims.notebook == "00_theory", "holds"].all()
    assert set(claims.loc[claims.notebook.isin(["01_accuracy", "02_planning"]), "verdict"]) == {"missing"}
    assert "theory.gamma_n_fixed_point" in (base / "REPORT.md").read_text()
    # A rerun of one notebook (on a copy of the results) replaces its own timing and keeps the others'.
    shutil.copytree(base, tmp_path / "smoke")
    report_dir = tmp_path / "smoke" / "04_report"
    (report_dir / "04_report.ipynb").unlink()
    assert (
        main(["reproduce", "--preset", "smoke", "--only", "04_report", "--output-dir", str(tmp_path), "--quiet"]) == 0
    )
    again = pd.read_csv(tmp_path / "smoke" / "timings.csv").set_index("notebook")
    assert len(again) == 3 and (report_dir / "04_report.ipynb").exists()  # 04 ran again, its row replaced
    assert again.loc["03_breakout", "seconds"] == times.set_index("notebook").loc["03_breakout", "seconds"]


def test_cli_tuning_with_other_settings_never_overwrites_the_committed_sweep(tmp_path, monkeypatch, capsys):
    from paperlib.control.tuning import reward_lr_path, tuning_path

    committed = [tuning_path("CartPole-v1"), reward_lr_path("CartPole-v1")]
    before = [p.read_bytes() for p in committed]
    monkeypatch.setenv("PAPERLIB_OUTPUT_ROOT", str(tmp_path))
    assert main(["tune-critic", "--env-id", "CartPole-v1", "--episodes", "2", "--runs-per-lr", "1"]) == 0
    assert main(["check-reward-lr", "--env-id", "CartPole-v1", "--episodes", "2", "--runs", "1", "--lrs", "0.1"]) == 0
    assert [p.read_bytes() for p in committed] == before
    assert (tmp_path / "tuning" / "domain_lr_CartPole-v1_model_free_2ep_1x_n0.csv").exists()
    assert (tmp_path / "tuning" / "reward_lr_CartPole-v1_2ep_1x.csv").exists()
    with pytest.raises(SystemExit):
        main(["tune-critic", "--env-id", "CartPole-v1", "--episodes", "0"])
    assert "expected an integer >= 1" in capsys.readouterr().err
    assert main(["tune-critic", "--env-id", "CartPole-v1", "--critic", "one_step"]) == 2  # domain: TD(0) only
    assert "'critic' = 'one_step'" in capsys.readouterr().err


@pytest.mark.parametrize("spec", notebook_specs(), ids=lambda s: s.name)
def test_parameters_reach_the_engine_typed(spec):
    import dataclasses

    p = spec.resolve({"preset": "smoke"})
    assert type(p) is spec.config and dataclasses.is_dataclass(p)
    kinds = {"str": str, "path": str, "int": int, "float": float, "bool": bool}
    for param in spec.all_params:
        value = getattr(p, param.name)
        if param.kind.startswith("list"):
            assert isinstance(value, list) and all(isinstance(v, kinds[param.kind[5:-1]]) for v in value)
        elif value is not None or not param.nullable:
            assert isinstance(value, kinds[param.kind]), (param.name, value)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.seed = 1
    assert set(p.as_dict()) == {q.name for q in spec.all_params}


def test_readme_is_short_and_its_links_resolve():
    """The README is the package's face: about 150 lines at most, and every relative link and image in
    it, and in docs/, points at a file of the checkout."""
    import re

    from paperlib.config import repo_root

    root = repo_root()
    readme = root / "README.md"
    assert len(readme.read_text().splitlines()) <= 150
    for page in [readme, *sorted((root / "docs").glob("*.md"))]:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text()):
            if "://" in target:
                continue
            assert (page.parent / target).exists(), f"{page.relative_to(root)} links to a missing {target}"
    assert (root / "LICENSE").exists() and (root / "CITATION.cff").exists()


MACHINE_PATH = r"(?<![\w.~+/=-])/(?:tmp|work|home|root|Users|mnt|var|opt|scratch)/"  # not inside base64


def test_no_committed_notebook_or_report_names_a_machine_path():
    """What readers open names repository paths only: the executed notebooks for readers and each
    preset's REPORT.md."""
    import re

    from paperlib.config import repo_root

    root = repo_root()
    pages = [*sorted(root.glob("outputs/*/notebooks/*.ipynb")), *sorted(root.glob("outputs/*/REPORT.md"))]
    assert len(pages) >= 10
    named = {p.relative_to(root).as_posix(): re.findall(MACHINE_PATH + r"\S{0,40}", p.read_text()) for p in pages}
    assert not {page: found[:3] for page, found in named.items() if found}


def test_a_notebook_for_readers_names_paths_from_the_repository():
    from paperlib.runners.publish import relative_paths

    nb = nbformat.v4.new_notebook()
    nb.metadata["papermill"] = {"input_path": "/srv/x/repo/notebooks/01_accuracy.ipynb", "parameters": {}}
    nb.metadata["papermill"]["parameters"]["output_dir"] = "/srv/x/repo/outputs/quick/01_accuracy"
    cell = nbformat.v4.new_code_cell('output_dir = "/srv/x/repo/outputs/quick/01_accuracy"')
    cell.outputs = [nbformat.v4.new_output("stream", name="stdout", text="written: /srv/x/repo/outputs/quick/a.csv\n")]
    nb.cells = [cell]
    out = relative_paths(nb)
    assert out.cells[0].source == 'output_dir = "outputs/quick/01_accuracy"'
    assert out.cells[0].outputs[0].text == "written: outputs/quick/a.csv\n"
    assert out.metadata.papermill.parameters.output_dir == "outputs/quick/01_accuracy"
    assert "/srv/x" not in nbformat.writes(out)


@pytest.mark.parametrize("spec", notebook_specs(), ids=lambda s: s.name)
def test_every_runner_puts_a_domain_in_one_folder(spec, tmp_path, monkeypatch):
    """One layout: <root>/<preset>/<notebook>/[<env_id>/] for `paperlib reproduce`, `paperlib sweep` and
    a run with no output_dir, whose root is outputs/local/: never a preset's (committed) folder."""
    from paperlib.config import LOCAL, results_dir
    from paperlib.runners import sweep
    from paperlib.runners.execution import preset_jobs

    monkeypatch.setenv("PAPERLIB_OUTPUT_ROOT", str(tmp_path))
    for subdir, job in preset_jobs(spec, "quick"):
        local = Path(spec.resolve({**job, "preset": "quick"}).output_dir)
        assert local == tmp_path / LOCAL / "quick" / spec.name / subdir
        assert results_dir(tmp_path, spec, "quick", subdir or None) == tmp_path / "quick" / spec.name / subdir
        if spec.domain_param:
            assert subdir == job[spec.domain_param]
    for task in sweep.build_tasks("quick", [spec.name], None, 10):
        if task.kind != "block":
            assert task.output_dir(tmp_path / "quick").parent in (tmp_path / "quick", tmp_path / "quick" / spec.name)


def test_the_report_refuses_a_domain_written_twice(tmp_path):
    """A stray table of the old layout beside a domain's own: the report names both files, never averages."""
    import pandas as pd

    from paperlib.evidence import report

    rows = pd.DataFrame({"env_id": "CartPole-v1", "critic": "model_free", "horizon": 0, "run": [0, 1, 2], "auc": 1.0})
    for folder in ("02_planning/CartPole-v1", "02_planning"):
        (tmp_path / folder).mkdir(parents=True, exist_ok=True)
        rows.to_csv(tmp_path / folder / "auc_runs.csv", index=False)
    with pytest.raises(ValueError, match=r"02_planning/CartPole-v1/auc_runs.csv and 02_planning/auc_runs.csv"):
        report.load_summaries(tmp_path)
    (tmp_path / "02_planning" / "auc_runs.csv").unlink()
    assert len(report.load_summaries(tmp_path)["02_planning"]["auc_runs"]) == 3
