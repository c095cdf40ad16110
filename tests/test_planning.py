"""Planning (Algorithm 1): targets against hand-computed cases, termination, budgets, seeds, the notebook."""

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
import torch

from paperlib.config import APPENDIX, ParameterError
from paperlib.control.agent import MeanActorCritic
from paperlib.control.buffers import PopulationBuffer
from paperlib.control.envs import EnvPopulation, Episodes
from paperlib.control.experiments import TUNING_SEED
from paperlib.control.models import Composed, MultiStepModel, OneStepModel, TerminationModel
from paperlib.control.planning import CRITICS, algorithm1_target, bootstrap_exponent, n_step_target
from paperlib.control.planning_experiment import (
    CONTROL_VARIANTS,
    SPEC,
    PlanningConfig,
    PlanningExperiment,
    episode_auroc,
    learner_critic_lr,
    populations,
    robustness_populations,
    run_planning,
    run_planning_grid,
    run_robustness,
)
from paperlib.control.rollout import policy_rollout
from paperlib.control.tuning import (
    DOMAIN,
    LEARNER,
    PROTOCOLS,
    TERMINATION_CHECK,
    best_reward_lr,
    best_step_sizes,
    best_termination,
    reward_check_lrs,
    reward_lr_evidence,
    termination_evidence,
    tuned_horizons,
    tuning_path,
)
from paperlib.domains import CONTROL_ENV_IDS, DOMAINS, TerminationHyperparams, domain
from paperlib.util.rng import RunStreams, run_seeds

A_MAT = np.array([[0.9, 0.2], [-0.2, 0.9]])
B_MAT = np.array([[0.3, -0.3], [0.1, 0.2]])  # column j: the push of action j
C_REW = np.array([1.0, -0.5])  # r(s, a, s') = c·s'
V_VEC = np.array([2.0, 1.0])  # V(s) = v·s
GAMMA = 0.9

FAST = replace(
    APPENDIX["CartPole-v1"],
    transition_batches_per_episode=4,
    critic_batches_per_episode=3,
    reward_batches_per_episode=2,
)


class Stepper(Composed):
    """A transition model from a hand-written step (s, a) -> s′."""

    def __init__(self, step):
        self.step = step


def linear_world(action_of_state=None, terminal=None):
    """A fake agent and sampler on s' = A s + B[:, a] with r = c·s', V = v·s: a deterministic policy
    taking action 0, or ``action_of_state``; survival from ``terminal`` (None: never ends)."""
    A, B, c, v = (torch.tensor(x, dtype=torch.float32) for x in (A_MAT, B_MAT, C_REW, V_VEC))

    def probs(s):
        a = torch.zeros(s.shape[:-1], dtype=torch.int64) if action_of_state is None else action_of_state(s)
        return torch.nn.functional.one_hot(a, 2).float()

    agent = SimpleNamespace(gamma=GAMMA, streams=RunStreams([3, 4]), probs=probs, expected_q=lambda s: s @ v)

    def sampler(s0, a0, n, key):
        return policy_rollout(
            Stepper(lambda s, a: s @ A.T + B.T[a]),
            probs,
            s0,
            a0,
            n,
            agent.streams,
            key,
            reward=lambda s, a, s1, p: s1 @ c,
            terminal=terminal,
        )

    return agent, sampler


def hand_target(s0, a0, n, exponent):
    """Σ_{i<n} γⁱ rᵢ + γ^exponent V(sₙ) along the policy's actions, in float64 by a plain loop."""
    s, a, g = np.array(s0, dtype=float), int(a0), 0.0
    for i in range(n):
        s = A_MAT @ s + B_MAT[:, a]
        g += GAMMA**i * (C_REW @ s)
        a = 0
    return g + GAMMA**exponent * (V_VEC @ s)


def windows_of(s0, a0):
    return SimpleNamespace(start=s0[:, None], actions=a0[:, None, :, None])


@pytest.mark.parametrize("bootstrap", ["gamma_n", "paper"])
@pytest.mark.parametrize("n", [1, 2, 5])
def test_algorithm1_equals_the_hand_computed_n_step_return(n, bootstrap):
    agent, sampler = linear_world()
    s0 = torch.tensor([[[1.0, -2.0], [0.5, 0.3]], [[-1.0, 0.0], [2.0, 1.0]]])  # (R=2, B=2, d=2)
    a0 = torch.tensor([[1, 0], [0, 1]])
    g = algorithm1_target(agent, sampler, n, rollouts=1, bootstrap=bootstrap)(windows_of(s0, a0), 0, 0)
    k = n if bootstrap == "gamma_n" else n - 1
    assert bootstrap_exponent(n, bootstrap) == k
    expected = [[hand_target(s0[r, b].tolist(), a0[r, b], n, k) for b in range(2)] for r in range(2)]
    torch.testing.assert_close(g[:, 0].double(), torch.tensor(expected), rtol=1e-5, atol=1e-5)


def test_per_run_horizons_equal_separate_horizons():
    agent, sampler = linear_world()
    s0, a0 = torch.randn(2, 3, 2), torch.tensor([[0, 1, 1], [1, 0, 1]])
    both = algorithm1_target(agent, sampler, [2, 4])(windows_of(s0, a0), 0, 0)
    for r, n in enumerate([2, 4]):
        alone = algorithm1_target(agent, sampler, n)(windows_of(s0, a0), 0, 0)
        torch.testing.assert_close(both[r], alone[r])


def test_a_predicted_terminal_stops_reward_and_bootstrap():
    # The state's first coordinate counts steps (s' = s + e₀): terminal from step 2 on, half-terminal at 1.
    agent = SimpleNamespace(
        gamma=GAMMA,
        streams=RunStreams([0]),
        probs=lambda s: torch.full((*s.shape[:-1], 2), 0.5),
        expected_q=lambda s: torch.full(s.shape[:-1], 100.0),
    )
    p_end = {1: 0.5, 2: 1.0}

    def terminal(s):
        return torch.tensor([p_end.get(int(round(float(x))), 0.0) for x in s[..., 0].flatten()]).view(s.shape[:-1])

    def sampler(s0, a0, n, key):
        return policy_rollout(
            Stepper(lambda s, a: s + torch.tensor([1.0, 0.0])),
            agent.probs,
            s0,
            a0,
            n,
            agent.streams,
            key,
            reward=lambda s, a, s1, p: torch.ones(s1.shape[:-1]),
            terminal=terminal,
        )

    s0, a0 = torch.zeros(1, 1, 2), torch.zeros(1, 1, dtype=torch.int64)
    for n, expected in [(1, 1 + GAMMA * 0.5 * 100), (2, 1 + GAMMA * 0.5 + 0.0), (5, 1 + GAMMA * 0.5)]:
        g = algorithm1_target(agent, sampler, n)(windows_of(s0, a0), 0, 0)
        assert float(g) == pytest.approx(expected), n


def test_k_rollouts_are_averaged():
    # A policy that follows the sign of a coin: the K rollouts differ; the target is their mean.
    agent, _ = linear_world()
    agent.probs = lambda s: torch.full((*s.shape[:-1], 2), 0.5)
    A, B, c, v = (torch.tensor(x, dtype=torch.float32) for x in (A_MAT, B_MAT, C_REW, V_VEC))
    seen = {}

    def sampler(s0, a0, n, key):
        ro = policy_rollout(
            Stepper(lambda s, a: s @ A.T + B.T[a]),
            agent.probs,
            s0,
            a0,
            n,
            agent.streams,
            key,
            reward=lambda s, a, s1, p: s1 @ c,
        )
        seen["ro"] = ro
        return ro

    s0, a0 = torch.randn(2, 4, 2), torch.zeros(2, 4, dtype=torch.int64)
    g = algorithm1_target(agent, sampler, 3, rollouts=5)(windows_of(s0, a0), 0, 0)
    ro = seen["ro"]
    assert ro.states.shape[2] == 20 and not torch.equal(ro.actions[:, :, :4], ro.actions[:, :, 4:8])
    per = (GAMMA ** torch.arange(3.0)[None, :, None] * ro.rewards).sum(1) + GAMMA**3 * (ro.states[:, 3] @ v)
    torch.testing.assert_close(g[:, 0], per.view(2, 5, 4).mean(1))


def recorded_buffer(terminated: bool) -> PopulationBuffer:
    """Two runs, one episode each of 6 steps with rewards 1, 2, 3, …; s_t = (t, 0)."""
    obs = torch.stack([torch.arange(7.0), torch.zeros(7)], -1)[None].repeat(2, 1, 1)
    ep = Episodes(
        obs,
        torch.zeros(2, 6, dtype=torch.int64),
        torch.arange(1.0, 7.0)[None].repeat(2, 1),
        torch.tensor([6, 6]),
        torch.tensor([terminated, terminated]),
    )
    buffer = PopulationBuffer(2, 20, 2)
    buffer.add(ep)
    return buffer


@pytest.mark.parametrize("terminated", [True, False])
def test_n_step_return_stops_at_the_episode_end(terminated):
    buffer = recorded_buffer(terminated)
    agent = SimpleNamespace(gamma=GAMMA, streams=RunStreams([0, 1]), expected_q=lambda s: 10 * s[..., 0])
    w = buffer.sample_windows(agent.streams, ("t", 0), [1], 64)
    t = w.start[:, 0, :, 0]  # (R, B) the start step
    g = n_step_target(agent, 3)(w, 0, 0)[:, 0]
    for r in range(2):
        for b in range(64):
            t0 = int(t[r, b])
            m = min(3, 6 - t0)
            ret = sum(GAMMA**j * (t0 + j + 1) for j in range(m))
            end_is_terminal = terminated and t0 + m == 6
            expected = ret + (0.0 if end_is_terminal else GAMMA**m * 10 * (t0 + m))
            assert float(g[r, b]) == pytest.approx(expected, rel=1e-5), (t0, terminated)


def test_one_step_n_step_return_is_td0():
    exp = PlanningExperiment(PlanningConfig(critic="model_free", horizons=(0,), runs=2, episodes=2, hyperparams=FAST))
    exp.step()
    w = exp.buffer.sample_windows(exp.streams, ("critic", 1, 0), [1], 32)
    torch.testing.assert_close(n_step_target(exp.agent, 1)(w, 1, 0), exp.agent.td_target(w, 1, 0))


def _fast(env_id: str):
    """The appendix's settings of ``env_id`` with few updates per episode, and a termination model to match."""
    hp = replace(
        APPENDIX[env_id], transition_batches_per_episode=4, critic_batches_per_episode=3, reward_batches_per_episode=2
    )
    return dict(hyperparams=hp, termination=TerminationHyperparams(batches_per_episode=2))


@pytest.mark.parametrize("env_id", ["CartPole-v1", "Acrobot-v1", "LunarLander-v3"])
def test_the_n1_control_with_every_part_real_is_td0_bit_for_bit(env_id):
    """The one-step critic at n = 1 with the sampled transition's real s', r and terminal flag computes
    TD(0)'s target: every critic weight and every return equal to TD(0)'s, in a population of all eight
    variants; with nothing real, the one-step critic's own."""
    runs, episodes = 2, 3
    fast = _fast(env_id)
    td0 = PlanningExperiment(PlanningConfig(env_id, "model_free", (0,), runs, episodes, **fast))
    one = PlanningExperiment(PlanningConfig(env_id, "one_step", (1,), runs, episodes, **fast))
    control = PlanningExperiment(
        PlanningConfig(env_id, "one_step", (1,), runs, episodes, **fast, real=CONTROL_VARIANTS)
    )
    real_all, none = CONTROL_VARIANTS.index("s+r+done"), CONTROL_VARIANTS.index("none")
    for _ in range(episodes):
        returns = [exp.step().episodes.returns() for exp in (td0, one, control)]
        by_variant = returns[2].view(len(CONTROL_VARIANTS), runs)
        assert torch.equal(by_variant[real_all], returns[0]) and torch.equal(by_variant[none], returns[1])
    for a, b, c in zip(td0.agent.critic.parameters(), one.agent.critic.parameters(), control.agent.critic.parameters()):
        c = c.detach().view(len(CONTROL_VARIANTS), runs, *c.shape[1:])
        assert torch.equal(c[real_all], a.detach().view(runs, *a.shape[1:]))
        assert torch.equal(c[none], b.detach().view(runs, *b.shape[1:]))
    assert not torch.equal(c[none], c[real_all])  # the learned parts do change the critic


def test_the_same_estimator_gives_the_same_numbers_in_any_population():
    """TD(0) alone against the n-step return at n = 1 beside n = 3, and the one-step critic at n = 1 beside
    n = 3 against the multi-step critic at n = 1 alone: run for run the same critic weights, although the
    populations' longest episodes differ (episodes are padded to the step limit, so no shape depends on them).
    Padded to each population's longest, the actors differ in the last bits within these episodes."""
    fast = _fast("CartPole-v1")
    runs, episodes = 2, 8
    pairs = [
        (("model_free", (0,)), ("model_free_nstep", (1, 3))),
        (("multi_step", (1,)), ("one_step", (1, 3))),
    ]
    for (c1, h1), (c2, h2) in pairs:
        alone = PlanningExperiment(PlanningConfig("CartPole-v1", c1, h1, runs, episodes, **fast))
        among = PlanningExperiment(PlanningConfig("CartPole-v1", c2, h2, runs, episodes, **fast))
        longest_differs = False
        for _ in range(episodes):
            a, b = alone.step().episodes, among.step().episodes
            longest_differs |= int(a.lengths.max()) != int(b.lengths.max())
            assert torch.equal(a.returns(), b.returns()[:runs]), (c1, c2)
        pairs_of_weights = zip(
            alone.agent.critic.parameters() + alone.agent.actor.parameters(),
            among.agent.critic.parameters() + among.agent.actor.parameters(),
        )
        for x, y in pairs_of_weights:
            assert torch.equal(x.detach(), y.detach().view(len(h2) * runs, *y.shape[1:])[:runs].reshape(x.shape))
        assert longest_differs, "the populations never differed in their longest episode: the test shows nothing"


def test_the_actors_gradient_depends_on_how_far_its_episode_is_padded():
    """Why every planning population pads its episodes to the step limit: the actor's gradient sums over an
    episode's steps in a matrix product, which rounds differently for another padded length (here 216
    steps as they are and padded to Cart Pole's 500), so unpadded, run r's actor would depend on how long
    the other runs' episodes were. Padded by ``play``, an episode has the limit's length whatever happens."""
    agent = MeanActorCritic(RunStreams([0, 1]), 4, 2, APPENDIX["CartPole-v1"], 0.01)
    obs = torch.randn(2, 217, 4, generator=torch.Generator().manual_seed(0))

    def gradient(padded: int) -> list[torch.Tensor]:
        o = torch.zeros(2, padded + 1, 4)
        o[:, :217] = obs
        ep = Episodes(
            o,
            torch.zeros(2, padded, dtype=torch.int64),
            torch.zeros(2, padded),
            torch.tensor([216, 213]),
            torch.ones(2, dtype=torch.bool),
        )
        agent.actor_opt.zero_grad()
        agent.actor_loss(ep).backward()
        return [p.grad.clone() for p in agent.actor.parameters()]

    a, b = gradient(216), gradient(500)
    assert all(torch.allclose(x, y) for x, y in zip(a, b)) and not all(torch.equal(x, y) for x, y in zip(a, b))
    envs = EnvPopulation("CartPole-v1", [0, 1])
    ep = envs.play(lambda o, t: torch.zeros(2, dtype=torch.int64), pad=True)
    assert ep.actions.shape == (2, envs.max_steps) and int(ep.lengths.max()) < envs.max_steps


def test_the_control_command_writes_what_a_notebook_run_without_a_control_reads(tmp_path):
    import json

    from paperlib.control.planning_experiment import load_control_runs
    from paperlib.runners.cli import main

    args = ["control", "--preset", "smoke", "--env-id", "CartPole-v1", "--runs", "2", "--output-dir", str(tmp_path)]
    assert main(args) == 0
    out = tmp_path / "smoke" / "02_planning" / "CartPole-v1"
    runs = load_control_runs(out)
    assert set(runs["real"]) == set(CONTROL_VARIANTS) and len(runs) == 2 * len(CONTROL_VARIANTS)
    meta = json.loads((out / "control_runs.csv.meta.json").read_text())
    assert meta["written_by"] == "paperlib control" and meta["control_runs"] == 2 and meta["engine"]
    assert meta["params"]["control_runs"] == SPEC.presets["smoke"]["control_runs"]  # the reading run's


def test_the_control_is_of_the_one_step_critic_at_n_1_only():
    with pytest.raises(ParameterError, match="'real'"):
        PlanningConfig(critic="multi_step", horizons=(1,), real=CONTROL_VARIANTS)
    with pytest.raises(ParameterError, match="'real'"):
        PlanningConfig(critic="one_step", horizons=(1, 3), real=("none", "s"))
    with pytest.raises(ParameterError, match="'real'"):
        PlanningConfig(critic="one_step", horizons=(1,), real=("none", "everything"))


def test_the_reward_and_termination_settings_are_the_best_of_their_committed_checks():
    """Each domain's reward step size and termination settings are what the committed checks' rules pick
    (tuning seeds, every setting on the same seeds)."""
    for env_id in CONTROL_ENV_IDS:
        rewards, ends = reward_lr_evidence(env_id), termination_evidence(env_id)
        assert set(rewards["reward_lr"]) == set(reward_check_lrs(env_id)) and (rewards["seed"] == TUNING_SEED).all()
        assert domain(env_id).reward_lr == best_reward_lr(rewards), env_id
        th = domain(env_id).termination
        assert set(zip(ends["lr"], ends["batches_per_episode"])) == set(TERMINATION_CHECK)
        assert (ends["seed"] == TUNING_SEED).all() and (th.lr, th.batches_per_episode) == best_termination(ends)


def test_every_critic_performs_the_same_number_of_critic_updates():
    counts = {}
    for critic, horizons in populations(CRITICS, [2]):
        exp = PlanningExperiment(PlanningConfig(critic=critic, horizons=horizons, runs=2, hyperparams=FAST))
        for _ in range(2):
            exp.step()
        counts[critic] = exp.agent.critic_opt.t
    assert set(counts.values()) == {2 * FAST.critic_batches_per_episode}, counts


def test_single_head_evaluation_equals_all_heads():
    streams = RunStreams([0, 1])
    model = MultiStepModel(streams, 2, 2, horizon=5, hidden=8, lr=1e-3, batches=1, batch_size=4)
    model.target_std.uniform_(0.5, 2.0)  # per-head statistics must be the head's own
    model.target_mean.normal_()
    policy = lambda s: torch.softmax(torch.stack([s[..., 0], -s[..., 1]], -1), -1)  # noqa: E731
    s0, a0 = torch.randn(2, 6, 2), torch.randint(0, 2, (2, 6))
    ro = policy_rollout(model, policy, s0, a0, 5, streams, ("plan", 0))
    for i in range(1, 6):  # ŝᵢ = T̂ⁱ(s₀, a₀…a_{i−1}), from the predict that evaluates every head
        every_head = model.predict(s0, ro.actions[:, :i].permute(0, 2, 1))[:, i - 1]
        torch.testing.assert_close(ro.states[:, i], every_head)
    one = OneStepModel(streams, 2, 2, hidden=8, lr=1e-3, batches=1, batch_size=4)
    torch.testing.assert_close(one.step(s0, a0), one._heads(s0[:, None], a0[:, None, :, None])[:, 0])


def test_samplers_share_their_random_draws():
    streams = RunStreams([5, 6])
    one = OneStepModel(streams, 2, 2, hidden=8, lr=1e-3, batches=1, batch_size=4)
    multi = MultiStepModel(streams, 2, 2, horizon=4, hidden=8, lr=1e-3, batches=1, batch_size=4)
    coin = lambda s: torch.tensor([0.5, 0.5]).expand(*s.shape[:-1], 2)  # noqa: E731 - any state, same probs
    s0, a0 = torch.randn(2, 16, 2), torch.randint(0, 2, (2, 16))
    a = policy_rollout(one, coin, s0, a0, 4, streams, ("plan", 3, 1)).actions
    b = policy_rollout(multi, coin, s0, a0, 4, streams, ("plan", 3, 1)).actions
    c = policy_rollout(multi, coin, s0, a0, 4, streams, ("plan", 3, 2)).actions
    assert torch.equal(a, b) and not torch.equal(b, c)


def test_termination_model_is_calibrated_and_discriminates():
    """Terminal states (s₀ > 1) are 1 in 50 transitions of a recorded buffer; the calibrated
    probability must rank them first and average to the buffer's rate."""
    g = torch.Generator().manual_seed(0)
    runs, T = 2, 50
    buffer = PopulationBuffer(runs, 5000, 2)
    for _ in range(60):
        obs = torch.rand(runs, T + 1, 2, generator=g)  # non-terminal states in [0, 1)²
        obs[:, T, 0] += 1.5  # the last one is terminal
        buffer.add(
            Episodes(
                obs,
                torch.zeros(runs, T, dtype=torch.int64),
                torch.zeros(runs, T),
                torch.full((runs,), T),
                torch.ones(runs, dtype=torch.bool),
            )
        )
    model = TerminationModel(RunStreams([1, 2]), 2, hidden=32, lr=3e-3, batches=300, batch_size=64)
    model.update(buffer, 0)
    torch.testing.assert_close(model.prior_logit, torch.full((runs,), float(np.log(1 / 49))))
    obs = torch.rand(runs, T + 1, 2, generator=g)
    obs[:, T, 0] += 1.5
    p = model.predict(obs[:, 1:])
    terminal = torch.zeros(runs, T, dtype=torch.bool)
    terminal[:, -1] = True
    assert (episode_auroc(p, terminal, torch.ones(runs, T, dtype=torch.bool)) > 0.99).all()
    assert (p[:, -1] > 0.5).all() and (p[:, :-1].mean(1) < 0.02).all()
    never = recorded_buffer(terminated=False)  # a buffer that never saw an episode end predicts 0
    model.update(never, 1)
    assert float(model.predict(torch.randn(runs, 5, 2)).max().detach()) == 0.0


def test_episode_auroc_counts_the_negatives_below_the_terminal_state():
    p = torch.tensor([[0.1, 0.3, 0.2, 0.25], [0.1, 0.2, 0.0, 0.0]])
    terminal = torch.tensor([[False, False, False, True], [False, False, False, False]])
    mask = torch.tensor([[True] * 4, [True, True, False, False]])
    auc = episode_auroc(p, terminal, mask)
    assert float(auc[0]) == pytest.approx(2 / 3) and torch.isnan(auc[1])


def test_a_population_of_horizons_equals_one_population_per_horizon():
    cfg = PlanningConfig(critic="one_step", horizons=(1, 3), runs=2, episodes=2, hyperparams=FAST)
    both = run_planning(cfg, progress=False)
    for n in (1, 3):
        alone = run_planning(replace(cfg, horizons=(n,)), progress=False)
        a = both.returns[both.returns["horizon"] == n].reset_index(drop=True)
        pd.testing.assert_frame_equal(a, alone.returns)
        d = both.diagnostics[both.diagnostics["horizon"] == n].reset_index(drop=True)
        pd.testing.assert_frame_equal(d, alone.diagnostics, rtol=1e-4)


def test_same_seed_same_numbers():
    cfg = PlanningConfig(critic="multi_step", horizons=(2,), runs=2, episodes=3, hyperparams=FAST)
    a, b = run_planning(cfg, progress=False), run_planning(cfg, progress=False)
    pd.testing.assert_frame_equal(a.returns, b.returns)
    pd.testing.assert_frame_equal(a.diagnostics, b.diagnostics)
    c = run_planning(replace(cfg, seed=1), progress=False)
    assert not a.diagnostics["value_mean"].equals(c.diagnostics["value_mean"])


def test_tuning_and_reported_seeds_are_disjoint():
    tuning = set(run_seeds(TUNING_SEED, max(p.runs_per_lr for p in PROTOCOLS.values())))
    for preset, values in SPEC.presets.items():
        reported = set(PlanningConfig(runs=values["runs"], seed=values["seed"]).slot_seeds())
        assert not tuning & reported, preset
    with pytest.raises(ParameterError, match="'seed'.*reserved for tuning"):
        SPEC.resolve({"preset": "smoke", "seed": TUNING_SEED})


def test_the_domain_step_size_is_the_best_of_its_committed_sweep():
    """The primary protocol: TD(0)'s best return AUC over the appendix's list, every value on 20 runs of the
    same tuning seeds at the paper preset's budget; the learner of 01_accuracy uses it too."""
    for env_id in CONTROL_ENV_IDS:
        lr = domain(env_id).critic_lr
        table = pd.read_csv(tuning_path(env_id, "domain"))
        assert set(table["critic_lr"]) == set(APPENDIX[env_id].critic_lrs)
        assert (table["seed"] == TUNING_SEED).all() and (table["runs"] == DOMAIN.runs_per_lr).all()
        assert (table["episodes"] == DOMAIN.episodes(env_id)).all() and set(table["critic"]) == {"model_free"}
        assert best_step_sizes(table) == {0: lr}, env_id


def test_learner_step_sizes_are_the_best_of_their_committed_sweeps():
    for env_id in CONTROL_ENV_IDS:
        chosen = domain(env_id).learner_critic_lr
        for critic in LEARNER.critics:
            table = pd.read_csv(tuning_path(env_id, "learner", critic))
            assert set(table["critic_lr"]) == set(APPENDIX[env_id].critic_lrs)
            assert (table["seed"] == TUNING_SEED).all() and (table["runs"] == LEARNER.runs_per_lr).all()
            assert tuple(sorted(set(table["horizon"]))) == tuned_horizons(LEARNER, critic)
            for n, lr in best_step_sizes(table).items():
                assert chosen[(critic, n)] == lr, (env_id, critic, n)
        assert {k for k in chosen} == {(c, n) for c in LEARNER.critics for n in tuned_horizons(LEARNER, c)}


def test_the_n_equals_1_one_step_and_multi_step_critics_share_their_step_size():
    """At n = 1 the two critics are the same estimator: under either protocol they get one step size."""
    for env_id in CONTROL_ENV_IDS:
        for step_sizes in ("domain", "per_learner"):
            lrs = [
                PlanningConfig(env_id=env_id, critic=c, horizons=(1,), step_sizes=step_sizes).slot_critic_lrs()
                for c in ("one_step", "multi_step")
            ]
            assert lrs[0] == lrs[1], (env_id, step_sizes)
        assert learner_critic_lr(env_id, "multi_step", 1) == domain(env_id).learner_critic_lr[("one_step", 1)]
    with pytest.raises(ParameterError, match="'horizons'.*tuned step size"):
        learner_critic_lr("CartPole-v1", "one_step", 2)
    with pytest.raises(ParameterError, match="'horizons'.*tuned step size"):
        SPEC.resolve({"preset": "smoke", "horizons": [1, 2], "robustness": True})


def test_robustness_reruns_only_the_learners_whose_step_size_differs(monkeypatch):
    """Every learner of the robustness grid at its own step size: the learners whose own step size is the
    domain's are their primary runs, bit for bit the same as running them again at that step size."""
    env_id = "CartPole-v1"
    d = domain(env_id)
    own = {k: d.critic_lr for k in d.learner_critic_lr} | {("one_step", 3): 0.1}
    monkeypatch.setitem(DOMAINS, env_id, replace(d, learner_critic_lr=own))
    kw = dict(env_id=env_id, critics=["model_free", "one_step"], horizons=[1, 3], runs=2, episodes=3, hyperparams=FAST)
    assert robustness_populations(env_id, kw["critics"], kw["horizons"]) == [("one_step", (3,))]
    primary = run_planning_grid(progress=False, **kw)
    robust = run_robustness(primary, progress=False, **kw)
    again = run_planning_grid(progress=False, **kw, step_sizes="per_learner")
    pd.testing.assert_frame_equal(robust.returns, again.returns)
    r = robust.returns
    assert set(r.loc[(r["critic"] == "one_step") & (r["horizon"] == 3), "critic_lr"]) == {0.1}
    kept = r[(r["critic"] != "one_step") | (r["horizon"] != 3)].reset_index(drop=True)
    p = primary.returns
    pd.testing.assert_frame_equal(kept, p[(p["critic"] != "one_step") | (p["horizon"] != 3)].reset_index(drop=True))


@pytest.mark.parametrize(
    "bad,fragment",
    [
        ({"critics": ["model_free", "dyna"]}, "'critics'"),
        ({"bootstrap": "gamma_n_minus_1"}, "'bootstrap'"),
        ({"horizons": [0, 2]}, "'horizons'"),
        ({"horizons": [2, 2]}, "'horizons'"),
        ({"rollouts": 0}, "'rollouts'"),
        ({"horizons": "[1, 2]"}, "as YAML"),
    ],
)
def test_bad_parameters_fail_before_any_work(bad, fragment):
    with pytest.raises(ParameterError, match=fragment):
        SPEC.resolve({"preset": "smoke", **bad})


def test_config_checks_its_horizons():
    with pytest.raises(ParameterError, match="'horizons'"):
        PlanningConfig(critic="model_free", horizons=(3,))
    with pytest.raises(ParameterError, match="'horizons'"):
        PlanningConfig(critic="one_step", horizons=(0,))


def test_notebook_writes_planning_csv(planning_run):
    out = planning_run
    df = pd.read_csv(out / "planning.csv")
    smoke = SPEC.presets["smoke"]
    assert list(df.columns[:6]) == ["env_id", "run", "episode", "horizon", "critic", "return"]
    assert set(df["critic"]) == set(smoke["critics"]) and set(df["run"]) == set(range(smoke["runs"]))
    assert set(df.loc[df["critic"] == "model_free", "horizon"]) == {0}
    for critic in ("model_free_nstep", "one_step", "multi_step"):
        assert set(df.loc[df["critic"] == critic, "horizon"]) == set(smoke["horizons"])
    assert len(df) == df[["critic", "horizon", "run", "episode"]].drop_duplicates().shape[0]
    assert set(df["episode"]) == set(range(smoke["episodes"]))
    diag = pd.read_csv(out / "diagnostics.csv")
    model_rows = diag[diag["critic"].isin(["one_step", "multi_step"])]
    assert model_rows[["reward_mse", "termination_brier", "transition_mse"]].notna().all().all()
    assert diag.loc[diag["critic"] == "model_free", "reward_mse"].isna().all()
    claims = pd.read_csv(out / "claims.csv")
    assert len(claims) == 11 and set(claims["verdict"]) == {"not testable"}  # 2 runs: no interval estimate
    robust = pd.read_csv(out / "auc_runs_per_learner.csv")  # the robustness protocol: every learner
    assert len(robust) == len(pd.read_csv(out / "auc_runs.csv")) and "critic_lr" in robust
    auc_runs = pd.read_csv(out / "auc_runs.csv")
    assert len(auc_runs) == df[["critic", "horizon", "run"]].drop_duplicates().shape[0]
    assert (out / "auc.png").exists() and (out / "returns.png").exists() and (out / "diagnostics.png").exists()
