"""The accuracy experiment: the paper's protocol, determinism, and the notebook's accuracy.csv."""

import copy
from dataclasses import replace

import pandas as pd
import pytest
import torch

from paperlib.config import APPENDIX, ParameterError
from paperlib.control.experiments import SPEC, AccuracyConfig, AccuracyExperiment, run_accuracy
from paperlib.control.rollout import prediction_errors

FAST = replace(APPENDIX["CartPole-v1"], transition_batches_per_episode=5, critic_batches_per_episode=5)
CFG = AccuracyConfig(env_id="CartPole-v1", runs=2, episodes=3, max_horizon=4, hyperparams=FAST)


def test_models_are_measured_on_an_episode_before_they_train_on_it():
    exp = AccuracyExperiment(CFG)
    exp.step()
    before = copy.deepcopy(exp.models)  # the models as they stand when episode 1 is played
    buffer_size = exp.buffer.size.clone()
    rec = exp.step()
    for name, model in before.items():
        expected = prediction_errors(model, rec.episodes, CFG.max_horizon)
        torch.testing.assert_close(rec.measured[name].mse, expected.mse)
        after = prediction_errors(exp.models[name], rec.episodes, CFG.max_horizon)
        assert not torch.allclose(after.mse, expected.mse)  # training on it did change the models
    assert torch.equal(exp.buffer.size, buffer_size + rec.episodes.lengths)


def test_same_seed_same_numbers():
    a, b = run_accuracy(CFG, progress=False), run_accuracy(CFG, progress=False)
    pd.testing.assert_frame_equal(a.errors, b.errors)
    pd.testing.assert_frame_equal(a.returns, b.returns)
    c = run_accuracy(replace(CFG, seed=1), progress=False)
    assert not a.returns["return"].equals(c.returns["return"])


@pytest.mark.parametrize(
    "bad,fragment",
    [
        ({"env_id": "Pong-v5"}, "'env_id'"),
        ({"max_horizon": 0}, "'max_horizon'"),
        ({"runs": 0}, "'runs'"),
        ({"preset": "fast"}, "'preset'"),
        ({"target": "diff"}, "'target'"),
    ],
)
def test_bad_parameters_fail_before_any_work(bad, fragment):
    with pytest.raises(ParameterError, match=fragment):
        SPEC.resolve({"preset": "smoke", **bad})


def test_explicit_parameters_override_the_preset():
    p = SPEC.resolve({"preset": "smoke", "runs": 7})
    assert p.runs == 7 and p.episodes == SPEC.presets["smoke"]["episodes"]


def test_a_run_without_output_dir_leaves_the_presets_folder_alone(accuracy_run):
    """Jupyter's run (no output_dir) writes under outputs/local/, never the preset's own folder."""
    outputs = accuracy_run.parents[3]
    assert (accuracy_run / "auc_runs.csv").exists() and accuracy_run.parents[2] == outputs / "local"
    assert [p.name for p in outputs.iterdir()] == ["local"]


def test_notebook_writes_accuracy_csv(accuracy_run):
    out = accuracy_run
    df = pd.read_csv(out / "accuracy.csv")
    smoke = SPEC.presets["smoke"]
    assert list(df.columns[:6]) == ["env_id", "run", "episode", "horizon", "model", "mse"]
    assert set(df["model"]) == {"one_step", "multi_step"}
    assert set(df["run"]) == set(range(smoke["runs"]))
    assert set(df["episode"]) == set(range(1, smoke["episodes"]))  # episode 0: models have no data yet
    assert df["horizon"].min() == 1 and df["horizon"].max() <= smoke["max_horizon"]
    assert (df["mse"] >= 0).all() and df["mse"].notna().all()
    assert (out / "accuracy.csv.meta.json").exists() and (out / "accuracy.png").exists()
    claims = pd.read_csv(out / "claims.csv")
    # 3 runs: every claim of the domain computes a verdict from the notebook's own tables
    assert set(claims["env_id"]) == {smoke["env_id"]} and len(claims) == 2  # the long-horizon claim, two scopes
    assert set(claims["verdict"]) <= {"holds", "undecided", "contradicted"}, claims[["claim_id", "verdict", "detail"]]
    assert (claims["runs"] == smoke["runs"]).all() and claims["low"].notna().all()
    auc_runs = pd.read_csv(out / "auc_runs.csv")
    assert set(auc_runs["scope"]) == {"all episodes", "second half"}
    assert len(auc_runs) == 2 * df[["model", "horizon", "run"]].drop_duplicates().shape[0]
    other = pd.read_csv(out / "accuracy_absolute.csv")  # compare_targets: the other target, same runs
    assert set(other["run"]) == set(df["run"]) and (out / "targets.png").exists()
