"""A preset names one experiment: every runner resolves the same parameters for a (notebook, preset, domain),
and the committed results carry the parameters a preset gives them today (the tables the runners write:
papermill's command against a sweep, tests/test_sweep.py)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from paperlib.config import repo_root
from paperlib.control import experiments, planning_experiment
from paperlib.domains import domain
from paperlib.runners.cli import main
from paperlib.runners.execution import notebook_specs
from paperlib.runners.publish import parameter_drift

QUICK = repo_root() / "outputs" / "quick"


@pytest.mark.parametrize("spec", [experiments.SPEC, planning_experiment.SPEC], ids=lambda s: s.name)
def test_papermill_with_a_domain_gets_what_reproduce_gives_it(spec):
    """`-p preset quick -p env_id Acrobot-v1` resolves the same parameters as the job `reproduce` makes."""
    for subdir, job in [(j.pop("subdir"), j) for j in spec.jobs("quick")]:
        by_hand = spec.resolve({"preset": "quick", "env_id": subdir, "output_dir": "x"})
        assert by_hand == spec.resolve({**job, "preset": "quick", "output_dir": "x"})
    acrobot = spec.resolve({"preset": "quick", "env_id": "Acrobot-v1", "output_dir": "x"})
    assert acrobot.episodes == domain("Acrobot-v1").episodes["quick"] == 50


def test_the_jupyter_defaults_are_the_default_domains_run():
    """No env_id: the preset's domain (Cart Pole), with everything the preset gives Cart Pole."""
    p = experiments.SPEC.resolve({"preset": "quick"})
    assert (p.env_id, p.episodes, p.compare_targets) == ("CartPole-v1", 100, True)
    assert experiments.SPEC.resolve({"preset": "quick", "compare_targets": False}).compare_targets is False


def test_a_job_gives_its_domain_and_nothing_else():
    for spec in notebook_specs():
        for preset in spec.presets:
            for job in spec.jobs(preset):
                assert set(job) <= {"subdir", spec.domain_param}, (spec.name, preset, job)


def test_list_prints_each_domains_parameters(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    block = out[out.index("01_accuracy") : out.index("02_planning")]
    quick = block[block.index("[quick]") : block.index("[paper]")].splitlines()
    assert quick[1].split() == ["env_id", "compare_targets", "episodes"]
    assert quick[3].split() == ["Acrobot-v1", "False", "50"]


def test_committed_results_record_the_parameters_their_preset_gives():
    metas = sorted(QUICK.glob("0[0-3]_*/**/*.meta.json"))
    assert len(metas) >= 10, "the committed quick results carry their parameters"
    assert parameter_drift(QUICK, notebook_specs()) == []


def test_a_changed_preset_is_reported_against_the_committed_results():
    changed = {"quick": {**experiments.ACCURACY_DOMAINS["quick"], "Acrobot-v1": {"episodes": 60}}}
    specs = [replace(experiments.SPEC, domains={**experiments.ACCURACY_DOMAINS, **changed})]
    drift = parameter_drift(QUICK, specs)  # every table of the folder (here: the committed ones, at least)
    assert "01_accuracy/Acrobot-v1/auc_runs.csv: episodes recorded 50, preset gives 60" in drift
    assert all(
        line.startswith("01_accuracy/Acrobot-v1/") and line.endswith("episodes recorded 50, preset gives 60")
        for line in drift
    ), drift


def test_readme_reproduces_a_committed_table():
    """The README's one-notebook command names a committed table and the parameters that made it."""
    text = (repo_root() / "README.md").read_text()
    assert "-p env_id Acrobot-v1" in text and "cmp" in text
    assert (QUICK / "01_accuracy" / "Acrobot-v1" / "auc_runs.csv").exists()
    assert Path("outputs/quick/01_accuracy/Acrobot-v1/auc_runs.csv").as_posix() in text
