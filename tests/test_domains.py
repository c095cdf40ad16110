"""One record per domain and per critic: the engine reads nothing else of them, so a new domain runs 01 and 02."""

import json
import os
import textwrap

import pandas as pd
import pytest
from conftest import run_notebook

from paperlib.config import APPENDIX, ParameterError
from paperlib.control.planning_experiment import PlanningConfig, PlanningExperiment, populations
from paperlib.critics import CRITIC_RECORDS
from paperlib.domains import CONTROL_ENV_IDS, DOMAINS, domain, label

TOY = textwrap.dedent(
    '''
    """A domain of one's own: a cart on a line, pushed left or right, the episode over past |x| = 1."""
    from dataclasses import replace

    import gymnasium as gym
    import numpy as np

    from paperlib.config import APPENDIX
    from paperlib.domains import Domain, TerminationHyperparams, register


    class Walk(gym.Env):
        observation_space = gym.spaces.Box(-2.0, 2.0, (2,), np.float32)
        action_space = gym.spaces.Discrete(2)

        def reset(self, seed=None, options=None):
            super().reset(seed=seed)
            self.s = self.np_random.uniform(-0.1, 0.1, 2).astype(np.float32)
            return self.s.copy(), {}

        def step(self, action):
            x, v = (float(c) for c in self.s)
            v += (0.02 if action else -0.02) + float(self.np_random.normal(0.0, 0.01))
            self.s = np.clip(np.array([x + v, v], np.float32), -2.0, 2.0)
            return self.s.copy(), 1.0, bool(abs(self.s[0]) > 1.0), False, {}


    gym.register("ToyWalk-v0", entry_point="toy_domain:Walk", max_episode_steps=25)
    small = replace(
        APPENDIX["CartPole-v1"],
        transition_batches_per_episode=3,
        critic_batches_per_episode=3,
        reward_batches_per_episode=2,
        buffer_size=500,
    )
    register(
        Domain(
            env_id="ToyWalk-v0",
            label="Toy walk",
            hp=small,
            episodes={"quick": 6, "paper": 6},
            critic_lr=0.01,
            learner_critic_lr={("model_free", 0): 0.01}
            | {(c, n): 0.01 for c in ("model_free_nstep", "one_step", "multi_step") for n in (1, 3, 10)},
            reward_lr=0.01,
            termination=TerminationHyperparams(batches_per_episode=2),
            state_labels=("x", "v"),
            positions=(0,),
        )
    )
    '''
)


def test_every_domain_is_one_record_that_names_itself():
    assert CONTROL_ENV_IDS == tuple(DOMAINS) == ("CartPole-v1", "Acrobot-v1", "LunarLander-v3")
    for env_id in CONTROL_ENV_IDS:
        d = domain(env_id)
        assert d.env_id == env_id and d.hp is APPENDIX[env_id] and label(env_id) == d.label
        assert len(d.state_labels) > max(d.positions)
    with pytest.raises(ParameterError, match=r"'env_id' = 'Pong-v5'.*one of \['CartPole-v1'"):
        domain("Pong-v5")


@pytest.fixture
def toy_domain(tmp_path, monkeypatch):
    """The toy domain's module on the path, named in $PAPERLIB_DOMAINS: every kernel started now imports it."""
    (tmp_path / "toy_domain.py").write_text(TOY)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(tmp_path), os.environ.get("PYTHONPATH")])))
    monkeypatch.setenv("PAPERLIB_DOMAINS", "toy_domain")
    return "ToyWalk-v0"


def test_a_domain_registered_in_a_module_of_its_own_runs_01_and_02(toy_domain, tmp_path):
    acc = run_notebook("01_accuracy", tmp_path, env_id=toy_domain, runs=3)
    errors = pd.read_csv(acc / "accuracy.csv")
    assert set(errors["env_id"]) == {toy_domain} and set(errors["model"]) == {"one_step", "multi_step"}
    assert errors["mse"].notna().all()
    plan = run_notebook("02_planning", tmp_path, env_id=toy_domain)
    returns = pd.read_csv(plan / "planning.csv")
    assert set(returns["env_id"]) == {toy_domain} and set(returns["critic"]) >= {"model_free", "multi_step"}
    meta = json.loads((plan / "planning.csv.meta.json").read_text())
    assert meta["params"]["env_id"] == toy_domain


@pytest.mark.parametrize("critic", list(CRITIC_RECORDS))
def test_a_critic_learns_the_models_its_record_says_and_splits_as_it_says(critic):
    c = CRITIC_RECORDS[critic]
    exp = PlanningExperiment(
        PlanningConfig(env_id="CartPole-v1", critic=critic, horizons=(1, 3) if c.horizon else (0,))
    )
    expected = ({"transition"} if c.transition else set()) | ({"reward", "termination"} if c.learned_rt else set())
    assert set(exp.models) == expected
    if c.transition:
        assert exp.models["transition"].name == "transition" and (exp.models["transition"].horizon is None) == (
            c.transition != "multi_step"
        )
    split = populations([critic], [1, 3])
    assert split == (
        [(critic, (0,))] if not c.horizon else [(critic, (1,)), (critic, (3,))] if c.per_horizon else [(critic, (1, 3))]
    )
