"""The appendix tables in paperlib.config, checked against the paper's LaTeX source; parameter validation."""

import re

import pytest

from paperlib.config import APPENDIX, ATARI_APPENDIX, Param, ParameterError, repo_root
from paperlib.domains import CONTROL_ENV_IDS

PAPER = repo_root().parent / "shared" / "paper" / "asadi2018_multistep_model.tex"

# Row label in the paper's Table 1 -> field of ControlHyperparams.
ROWS = {
    "γ (discount rate)": "gamma",
    "critic network: hidden layers": "critic_hidden_layers",
    "critic network: neurons per hidden layer": "critic_hidden",
    "critic network: step size (tuned from the list)": "critic_lrs",
    "critic network: batches of update per episode": "critic_batches_per_episode",
    "critic network: batch size": "critic_batch_size",
    "actor network: hidden layers": "actor_hidden_layers",
    "actor network: neurons per hidden layer": "actor_hidden",
    "actor network: step size": "actor_lr",
    "actor network: batches of update per episode": "actor_batches_per_episode",
    "actor network: batch size": "actor_batch_size",
    "transition functions: hidden layers": "transition_hidden_layers",
    "transition functions: neurons per hidden layer": "transition_hidden",
    "transition functions: step size (optimized for one-step model)": "transition_lr",
    "transition functions: batches of update per episode": "transition_batches_per_episode",
    "transition functions: batch size": "transition_batch_size",
    "reward model: hidden layers": "reward_hidden_layers",
    "reward model: neurons per hidden layer": "reward_hidden",
    "reward model: step size": "reward_lr",
    "reward model: batches of update per episode": "reward_batches_per_episode",
    "reward model: batch size": "reward_batch_size",
    "maximum buffer size": "buffer_size",
    "target network update frequency": "target_update_episodes",
}
ATARI_ROWS = {
    "batch size": "batch_size",
    "down sampling residual blocks": "down_sampling_residual_blocks",
    "up sample residual blocks": "up_sampling_residual_blocks",
    "residual unit size": "residual_unit_size",
    "latent size": "latent_size",
    "final conv size": "final_conv_size",
    "adam learning rate": "adam_lr",
}


def _clean(cell: str) -> str:
    cell = re.sub(r"\\begin\{tabular\}\[c\]\{@\{\}c@\{\}\}|\\end\{tabular\}", "", cell)
    cell = cell.replace("\\\\", " ").replace("$\\gamma$", "γ").replace("{[}", "[").replace("{]}", "]")
    return " ".join(cell.split())


def _value(text: str):
    if text.startswith("["):
        return tuple(float(v) for v in text.strip("[]").split(","))
    if text.endswith("episode") and text[0].isdigit():
        return int(text.split()[0])
    try:
        return int(text)
    except ValueError:
        try:
            return float(text)
        except ValueError:
            return text


def _table(tex: str, caption: str) -> list[list[str]]:
    end = tex.index(caption)
    start = tex.rindex("\\begin{tabular}{|", 0, end)
    body = tex[start:end].split("\\hline", 1)[1]
    rows = [r for r in body.split("\\hline") if "&" in r]
    return [[_clean(c) for c in r.strip().removesuffix("\\\\").split("&")] for r in rows]


@pytest.mark.skipif(not PAPER.exists(), reason="the paper's source is not beside this checkout")
def test_control_table_matches_paper():
    rows = _table(PAPER.read_text(), "\\caption{Hyper parameters used for control domains.")
    header, *rows = rows
    assert [h for h in header if h] == ["Cart Pole", "Acrobot", "Lunar Lander"]
    seen = set()
    for label, *values in rows:
        field = ROWS[label]
        seen.add(field)
        for env_id, text in zip(CONTROL_ENV_IDS, values):
            assert getattr(APPENDIX[env_id], field) == _value(text), (env_id, field, text)
    assert seen == set(ROWS.values())


@pytest.mark.skipif(not PAPER.exists(), reason="the paper's source is not beside this checkout")
def test_atari_table_matches_paper():
    rows = _table(PAPER.read_text(), "\\caption{Hyperparameters for Atari Experiments}")
    assert len(rows) == len(ATARI_ROWS)
    for label, text in rows:
        assert getattr(ATARI_APPENDIX, ATARI_ROWS[label]) == _value(text), (label, text)


def test_transcription_spot_values():
    # A few values read by hand, so the table is checked even without the paper's source.
    assert APPENDIX["Acrobot-v1"].transition_batch_size == 1024
    assert APPENDIX["LunarLander-v3"].reward_lr == 0.00025
    assert APPENDIX["CartPole-v1"].critic_lrs == (0.1, 0.05, 0.025, 0.01)
    assert ATARI_APPENDIX.latent_size == 2048


@pytest.mark.parametrize(
    "param,value,fragment",
    [
        (Param("env_id", "str", "", CONTROL_ENV_IDS), "Pong-v5", "'env_id' = 'Pong-v5'"),
        (Param("max_horizon", "int", "", minimum=1), 0, ">= 1"),
        (Param("runs", "int", "", minimum=1), -3, "'runs'"),
        (Param("runs", "int", "", minimum=1), 2.5, "expected int"),
        (Param("env_ids", "list[str]", "", CONTROL_ENV_IDS), "['CartPole-v1']", "a list arrived as a string"),
        (Param("flag", "bool", ""), "yes", "expected bool"),
        (Param("epsilon", "float", "", minimum=0, maximum=1), 1.5, "expected float in [0, 1]"),
        (Param("cap", "int", "", maximum=10), 11, "expected int <= 10"),
        (Param("kappas", "list[float]", "", minimum=0, maximum=1), [0.5, 2.0], "'kappas' = 2.0"),
    ],
)
def test_bad_parameters_name_the_parameter(param, value, fragment):
    with pytest.raises(ParameterError) as err:
        param.check(value)
    assert fragment in str(err.value)
    assert param.name in str(err.value)


def test_list_parameter_accepts_lists():
    assert Param("env_ids", "list[str]", "", CONTROL_ENV_IDS).check(("CartPole-v1",)) == ["CartPole-v1"]
