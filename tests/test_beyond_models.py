"""Beyond the paper: the one-step model trained through its rollouts, the linear model, partial observability."""

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
import torch

from paperlib.config import APPENDIX
from paperlib.control.buffers import PopulationBuffer
from paperlib.control.envs import EnvPopulation, Episodes
from paperlib.control.experiments import AccuracyConfig, AccuracyExperiment
from paperlib.control.models import LinearModel, OneStepModel, UnrolledModel
from paperlib.domains import CONTROL_ENV_IDS, domain
from paperlib.util.rng import RunStreams

HP = dict(hidden=16, lr=1e-3, batches=2, batch_size=8)


def _linear_episodes(runs=2, T=40, d=3, A=2, seed=0) -> tuple[Episodes, np.ndarray, np.ndarray]:
    """Episodes of s' = M s + B[a] (no noise), and M, B."""
    rng = np.random.default_rng(seed)
    M = np.eye(d) + 0.05 * rng.standard_normal((d, d))
    B = rng.standard_normal((A, d))
    obs = np.zeros((runs, T + 1, d), dtype=np.float32)
    actions = rng.integers(0, A, size=(runs, T))
    obs[:, 0] = rng.standard_normal((runs, d))
    for t in range(T):
        obs[:, t + 1] = obs[:, t] @ M.T + B[actions[:, t]]
    ep = Episodes(
        torch.from_numpy(obs),
        torch.from_numpy(actions),
        torch.zeros(runs, T),
        torch.full((runs,), T),
        torch.zeros(runs, dtype=torch.bool),
    )
    return ep, M, B


def _buffer(ep: Episodes) -> PopulationBuffer:
    buf = PopulationBuffer(ep.runs, 200, ep.obs.shape[-1])
    buf.add(ep)
    return buf


def _copy_weights(dst: OneStepModel, src: OneStepModel) -> None:
    for a, b in zip(dst.net.parameters(), src.net.parameters()):
        a.data.copy_(b.data)
    for name in ("state_mean", "state_std", "target_mean", "target_std"):
        setattr(dst, name, getattr(src, name).clone())


def test_the_unrolled_loss_at_one_step_is_the_one_step_loss():
    ep, _, _ = _linear_episodes()
    buf, streams = _buffer(ep), RunStreams([1, 2])
    one = OneStepModel(streams, 3, 2, **HP)
    unrolled = UnrolledModel(streams, 3, 2, 1, **HP)
    one.refresh_statistics(buf, 0)
    unrolled.refresh_statistics(buf, 0)
    _copy_weights(unrolled, one)
    unrolled.loss_scale[:, 0] = one.target_std[:, 0]
    w = buf.sample_windows(streams, ("w", 0), [1], 16, 1)
    torch.testing.assert_close(unrolled.loss(w), one.loss(w), rtol=1e-5, atol=1e-6)


def _autograd_unrolled_loss(model: UnrolledModel, w) -> torch.Tensor:
    """The same loss with plain autograd ops (matmul, relu) instead of the stacked MLP's own backward."""
    params = model.net.parameters()
    n = len(params) // 2
    weights, biases = params[:n], params[n:]
    actions, truth, steps = w.path(model.unroll)
    s, errs = w.start[:, 0], []
    A, d = model.n_actions, model.obs_dim
    for l in range(model.unroll):
        x = torch.cat(
            [
                (s - model.state_mean[:, None]) / model.state_std[:, None],
                torch.nn.functional.one_hot(actions[:, 0, :, l].clamp(min=0), A).float(),
            ],
            -1,
        )
        x = torch.cat([x, torch.zeros(*x.shape[:-1], model.slots * A + d - x.shape[-1])], -1)
        h = x
        for i, (W, b) in enumerate(zip(weights, biases)):
            h = h @ W + b
            if i < n - 1:
                h = torch.relu(h)
        out = h * model.target_std[:, 0, None] + model.target_mean[:, 0, None]
        s = torch.clamp(s + out, model.low, model.high)
        errs.append((((s - truth[:, 0, :, l]) / model.loss_scale[:, l, None]) ** 2).mean(-1))
    sq = torch.stack(errs, -1)
    live = torch.arange(model.unroll) < steps[:, 0, :, None]
    per_l = torch.where(live, sq, torch.zeros_like(sq)).sum(1) / live.sum(1).clamp(min=1)
    scored = live.any(1)
    return ((per_l * scored).sum(-1) / scored.sum(-1).clamp(min=1) * w.valid[:, 0]).sum()


def test_the_unrolled_gradient_is_autograds():
    ep, _, _ = _linear_episodes(T=12)
    buf, streams = _buffer(ep), RunStreams([3, 4])
    model = UnrolledModel(streams, 3, 2, 5, **HP)
    model.refresh_statistics(buf, 0)
    w = buf.sample_windows(streams, ("w", 0), [1], 16, 5)
    params = model.net.parameters()
    ours = torch.autograd.grad(model.loss(w), params)
    plain = torch.autograd.grad(_autograd_unrolled_loss(model, w), params)
    assert any(float(g.abs().max()) > 0 for g in ours)
    for a, b in zip(ours, plain):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)


def test_the_linear_model_fits_a_linear_system_exactly():
    ep, M, B = _linear_episodes(d=3, A=2)
    buf = _buffer(ep)
    model = LinearModel(RunStreams([1, 2]), 3, 2, ridge=0.0)
    model.update(buf, 0)
    s = torch.randn(2, 5, 3)
    a = torch.randint(0, 2, (2, 5))
    want = s.double() @ torch.from_numpy(M.T) + torch.from_numpy(B)[a]
    torch.testing.assert_close(model.step(s, a).double(), want, rtol=1e-4, atol=1e-4)
    # The closed form is least squares: numpy's solution of the same features and targets.
    X = model._features(buf.obs[:, :40], buf.actions[:, :40])[0].numpy()
    Y = (buf.next_obs[0, :40] - buf.obs[0, :40]).double().numpy()
    torch.testing.assert_close(model.weights[0], torch.from_numpy(np.linalg.lstsq(X, Y, rcond=None)[0]))
    assert float(model.update(buf, 1)) < 1e-10  # the residual it reports


@pytest.mark.parametrize("env_id", CONTROL_ENV_IDS)
def test_positions_hides_the_velocities_from_everything(env_id):
    full = EnvPopulation(env_id, [5, 6])
    part = EnvPopulation(env_id, [5, 6], observe="positions")
    keep = list(domain(env_id).positions)
    assert part.obs_dim == len(keep) < full.obs_dim and part.low.shape == (len(keep),)
    widths = []
    a, b = (
        full.play(lambda o, t: torch.zeros(2, dtype=torch.int64)),
        part.play(lambda o, t: (widths.append(o.shape[-1]), torch.zeros(2, dtype=torch.int64))[1]),
    )
    assert set(widths) == {len(keep)}  # what the agent is shown at every step
    assert torch.equal(b.obs, a.obs[..., keep])  # the same states, velocities dropped
    with pytest.raises(ValueError, match="observed components"):
        PopulationBuffer(2, 1000, full.obs_dim).add(b)


def test_positions_reach_every_model_and_the_agent_narrow():
    cfg = AccuracyConfig(
        env_id="CartPole-v1",
        runs=2,
        episodes=2,
        max_horizon=3,
        observe="positions",
        models=("one_step", "multi_step", "unrolled", "linear"),
        hyperparams=replace(APPENDIX["CartPole-v1"], transition_batches_per_episode=2, critic_batches_per_episode=2),
    )
    exp = AccuracyExperiment(cfg)
    for _ in range(2):
        rec = exp.step()
    assert exp.envs.obs_dim == 2 and exp.buffer.obs.shape[-1] == 2
    assert exp.agent.actor.sizes[0] == 2 and exp.agent.critic.sizes[0] == 2
    for name, model in exp.models.items():
        assert model.obs_dim == 2, name
        assert torch.isfinite(rec.measured[name].mse).all(), name


def test_run_r_of_a_population_equals_a_solo_run_for_the_new_models():
    hp = replace(APPENDIX["CartPole-v1"], transition_batches_per_episode=10, critic_batches_per_episode=5)
    cfg = AccuracyConfig(
        env_id="CartPole-v1", runs=3, episodes=2, max_horizon=4, hyperparams=hp, models=("unrolled", "linear")
    )
    pop = AccuracyExperiment(cfg, seeds=[11, 22, 33])
    solo = AccuracyExperiment(replace(cfg, runs=1), seeds=[22])
    for _ in range(3):
        rp, rs = pop.step(), solo.step()
        for name in rs.measured:
            assert torch.equal(rp.measured[name].mse[1], rs.measured[name].mse[0]), name
    for p, s in zip(pop.models["unrolled"].net.parameters(), solo.models["unrolled"].net.parameters()):
        per = p.shape[0] // 3
        assert torch.equal(p[per : 2 * per], s)
    assert torch.equal(pop.models["linear"].weights[1], solo.models["linear"].weights[0])


# Random simulator states: Cart Pole's within its limits, Acrobot's anywhere (many of them terminal).
STATES = {
    "CartPole-v1": lambda rng, n: rng.uniform([-2.4, -2, -0.2, -2], [2.4, 2, 0.2, 2], (n, 4)),
    "Acrobot-v1": lambda rng, n: rng.uniform([-np.pi, -np.pi, -12, -28], [np.pi, np.pi, 12, 28], (n, 4)),
}


@pytest.mark.parametrize("env_id", ["CartPole-v1", "Acrobot-v1"])
def test_the_oracle_steps_as_the_simulator_does(env_id):
    """The simulator set to a state and stepped, against the batched equations from its observation."""
    import gymnasium as gym

    from paperlib.control.dynamics import true_dynamics

    env, true = gym.make(env_id).unwrapped, true_dynamics(env_id)
    rng = np.random.default_rng(0)
    rows, actions, nexts, rewards, ends = [], [], [], [], []
    env.reset(seed=3)
    for state in STATES[env_id](rng, 500):
        env.state = state.copy()
        obs = np.array(state, dtype=np.float32) if env_id == "CartPole-v1" else env._get_ob()
        if env_id == "CartPole-v1":
            env.steps_beyond_terminated = None
        a = int(rng.integers(env.action_space.n))
        nxt, r, term, _, _ = env.step(a)
        rows.append(obs), actions.append(a), nexts.append(nxt), rewards.append(r), ends.append(term)
    s, a = torch.as_tensor(np.array(rows)), torch.as_tensor(actions)
    torch.testing.assert_close(true.step(s, a), torch.as_tensor(np.array(nexts)), rtol=0, atol=1e-4)
    s_next = torch.as_tensor(np.array(nexts))
    assert torch.equal(true.terminal(s_next), torch.as_tensor(ends).float())
    assert torch.equal(true.reward(s, a, s_next), torch.as_tensor(rewards, dtype=torch.float32))
    assert any(ends), "the check saw terminal states"


@pytest.mark.parametrize("critic", ["unrolled", "one_step_true_rt", "multi_step_true_rt", "oracle"])
def test_the_critics_beyond_the_paper_are_deterministic_and_finite(critic):
    """The same seed gives the same returns and diagnostics, bit for bit, and every value is finite."""
    from paperlib.control.planning_experiment import PlanningConfig, run_planning

    cfg = PlanningConfig(critic=critic, horizons=(1, 3), runs=2, episodes=3)
    first, second = (run_planning(cfg, progress=False) for _ in range(2))
    pd.testing.assert_frame_equal(first.returns, second.returns)
    pd.testing.assert_frame_equal(first.diagnostics, second.diagnostics)
    assert set(first.returns["critic"]) == {critic} and len(first.returns) == 2 * 2 * 3
    assert np.isfinite(first.diagnostics["value_mean"]).all()
    if critic != "oracle":
        assert np.isfinite(first.diagnostics["transition_mse"]).all()


def test_the_oracle_needs_a_simulator_paperlib_has():
    from paperlib.config import ParameterError
    from paperlib.control.planning_experiment import PlanningConfig, PlanningExperiment

    with pytest.raises(ParameterError, match="env_id"):
        PlanningExperiment(PlanningConfig(env_id="LunarLander-v3", critic="oracle", horizons=(1,), runs=1))
