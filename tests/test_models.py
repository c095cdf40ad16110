"""Models, buffers and rollouts: shapes, a linear system's n-step map, episode boundaries, sampling."""

import torch

from paperlib.control.buffers import PopulationBuffer
from paperlib.control.envs import Episodes
from paperlib.control.models import MultiStepModel, OneStepModel, RewardModel, TerminationModel, encode_actions
from paperlib.control.rollout import policy_rollout, prediction_errors
from paperlib.util.rng import RunStreams

A_MAT = torch.tensor([[0.9, 0.2], [-0.2, 0.9]])
B_MAT = torch.tensor([[0.3, -0.3], [0.1, 0.2]])  # column j: the push of action j


def linear_episodes(runs: int, T: int, seed: int, terminal_at: float | None = None) -> Episodes:
    """Random-action episodes of the deterministic system s' = A s + B[:, a]."""
    g = torch.Generator().manual_seed(seed)
    obs = torch.zeros(runs, T + 1, 2)
    obs[:, 0] = torch.randn(runs, 2, generator=g)
    acts = torch.randint(0, 2, (runs, T), generator=g)
    for t in range(T):
        obs[:, t + 1] = obs[:, t] @ A_MAT.T + B_MAT.T[acts[:, t]]
    return Episodes(obs, acts, obs[:, 1:, 0].clone(), torch.full((runs,), T), torch.zeros(runs, dtype=torch.bool))


def true_n_step(s: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    for j in range(actions.shape[-1]):
        s = s @ A_MAT.T + B_MAT.T[actions[..., j]]
    return s


def test_encode_actions_zero_pads_unused_slots():
    enc = encode_actions(torch.tensor([[1, 0, -1]]), 2)
    assert enc.tolist() == [[0, 1, 1, 0, 0, 0]]


def test_multi_step_model_recovers_the_n_step_map_of_a_linear_system():
    runs, n = 2, 4
    streams = RunStreams([1, 2])
    buffer = PopulationBuffer(runs, 4000, 2)
    for e in range(10):
        buffer.add(linear_episodes(runs, 200, seed=e))
    model = MultiStepModel(streams, 2, 2, horizon=n, hidden=64, lr=3e-3, batches=600, batch_size=128)
    model.update(buffer, episode=0)
    test = linear_episodes(runs, 50, seed=123)
    s0 = test.obs[:, :40]
    acts = torch.stack([test.actions[:, t : t + 40] for t in range(n)], -1)  # (R, 40, n)
    pred = model.predict(s0, acts)  # (R, n, 40, 2)
    for l in range(1, n + 1):
        truth = true_n_step(s0, acts[..., :l])
        rel = ((pred[:, l - 1] - truth) ** 2).mean() / truth.var()
        assert rel < 0.01, (l, float(rel))


def test_one_step_rollout_feeds_predictions_back_and_multi_step_does_not():
    streams = RunStreams([0])
    one = OneStepModel(streams, 2, 2, hidden=8, lr=1e-3, batches=1, batch_size=4)
    multi = MultiStepModel(streams, 2, 2, horizon=3, hidden=8, lr=1e-3, batches=1, batch_size=4)
    s = torch.randn(1, 5, 2)
    acts = torch.randint(0, 2, (1, 5, 3))
    roll = one.predict(s, acts)
    manual = one.step(one.step(s, acts[..., 0]), acts[..., 1])
    torch.testing.assert_close(roll[:, 1], manual)
    # T̂² depends only on s₀ and a₀, a₁: changing a₂ leaves it alone, changing s₀ does not.
    base = multi.predict(s, acts)
    flipped = acts.clone()
    flipped[..., 2] = 1 - flipped[..., 2]
    torch.testing.assert_close(multi.predict(s, flipped)[:, :2], base[:, :2])
    assert not torch.allclose(multi.predict(s + 1, acts)[:, 1], base[:, 1])


def test_training_inputs_show_head_l_only_its_first_l_actions():
    """The loss reads one-hot action windows from the buffer's table, uncut; the model's slot mask
    must give exactly the input of the per-head cut actions (slots ≥ l empty)."""
    buffer = PopulationBuffer(2, 300, 2)
    for e in range(3):
        buffer.add(linear_episodes(2, 40, seed=e))
    model = MultiStepModel(
        RunStreams([0, 1]), 2, 2, horizon=6, hidden=8, lr=1e-3, batches=1, batch_size=16, head_groups=3
    )
    for e in range(3):  # the buffer's table must follow each new episode
        w = buffer.sample_windows(model.streams, ("test", e), model.horizons, 16, model.slots)
        x = (w.start - model.state_mean[:, None, None]) / model.state_std[:, None, None]
        cut = torch.cat([x, encode_actions(w.actions, 2)], -1)  # slots ≥ l are -1: no action
        inputs = model._inputs(w.start, w.action_onehots(2))  # one per group of heads, cut to its width
        assert [b for _, b, _ in model.net.bounds][-1] == 6 and len(inputs) == len(model.net.bounds) > 1
        for x_g, (a, b, width) in zip(inputs, model.net.bounds):
            assert torch.equal(x_g, cut[:, a:b, :, :width])
            assert not cut[:, a:b, :, width:].any()  # what the cut drops is slots its heads never see
        assert not torch.equal(w.action_onehots(2), encode_actions(w.actions, 2))  # the mask did the cutting
        buffer.add(linear_episodes(2, 40, seed=10 + e))


def test_windows_never_cross_an_episode_boundary():
    runs, cap = 2, 97  # a capacity that wraps mid-episode
    buffer = PopulationBuffer(runs, cap, 2)
    g = torch.Generator().manual_seed(0)
    for e in range(12):
        lengths = torch.randint(3, 30, (runs,), generator=g)
        T = int(lengths.max())
        obs = torch.zeros(runs, T + 1, 2)
        obs[..., 0] = e  # episode id
        obs[..., 1] = torch.arange(T + 1).float()  # time step
        buffer.add(
            Episodes(
                obs,
                torch.zeros(runs, T, dtype=torch.int64),
                torch.zeros(runs, T),
                lengths,
                torch.ones(runs, dtype=torch.bool),
            )
        )
        w = buffer.sample_windows(RunStreams([3, 4]), ("test", e), torch.arange(1, 11), 64)
        same_episode = w.start[..., 0] == w.end[..., 0]
        steps = w.end[..., 1] - w.start[..., 1]
        ok = same_episode & (steps == w.length[None, :, None])
        assert ok[w.valid].all()


def test_prediction_errors_use_only_states_inside_the_episode():
    ep = linear_episodes(2, 12, seed=0)
    ep.lengths = torch.tensor([12, 5])
    streams = RunStreams([0, 1])
    model = MultiStepModel(streams, 2, 2, horizon=8, hidden=8, lr=1e-3, batches=1, batch_size=4)
    err = prediction_errors(model, ep, 8)
    assert err.count[0].tolist() == [12 - h + 1 for h in range(1, 9)]
    assert err.count[1].tolist() == [5, 4, 3, 2, 1, 0, 0, 0]
    assert torch.isnan(err.mse[1, 5:]).all() and torch.isfinite(err.mse[0]).all()


def test_policy_conditional_sampling_shapes_and_determinism():
    streams = RunStreams([0, 1])
    multi = MultiStepModel(streams, 2, 2, horizon=4, hidden=8, lr=1e-3, batches=1, batch_size=4)
    one = OneStepModel(streams, 2, 2, hidden=8, lr=1e-3, batches=1, batch_size=4)
    policy = lambda s: torch.softmax(torch.stack([s[..., 0], -s[..., 0]], -1), -1)  # noqa: E731
    s0, a0 = torch.randn(2, 6, 2), torch.zeros(2, 6, dtype=torch.int64)
    for model in (multi, one):
        ro = policy_rollout(model, policy, s0, a0, 4, streams, ("plan", 0))
        assert ro.states.shape == (2, 5, 6, 2) and ro.actions.shape == (2, 5, 6)
        assert ro.rewards.shape == (2, 4, 6) and ro.alive.shape == (2, 5, 6) and bool((ro.alive == 1).all())
        again = policy_rollout(model, policy, s0, a0, 4, streams, ("plan", 0))
        assert torch.equal(ro.states, again.states) and torch.equal(ro.actions, again.actions)
    # The multi-step sample of ŝ_i is T̂ⁱ(s₀, a₀…a_{i−1}) for the actions it sampled.
    ro = policy_rollout(multi, policy, s0, a0, 4, streams, ("plan", 0))
    torch.testing.assert_close(ro.states[:, 3], multi.predict(s0, ro.actions[:, :3].permute(0, 2, 1))[:, 2])
    # The one-step sample feeds each prediction back: ŝ₂ = T̂¹(T̂¹(s₀, a₀), a₁).
    ro = policy_rollout(one, policy, s0, a0, 4, streams, ("plan", 0))
    torch.testing.assert_close(ro.states[:, 2], one.step(one.step(s0, a0), ro.actions[:, 1]))


def test_reward_and_termination_models_learn():
    runs = 2
    streams = RunStreams([5, 6])
    buffer = PopulationBuffer(runs, 5000, 2)
    for e in range(20):
        ep = linear_episodes(runs, 100, seed=e)
        ep.terminated = torch.ones(runs, dtype=torch.bool)  # the last state of each episode is terminal
        ep.rewards[:, -1] = 50.0 + ep.rewards[:, -1]  # and its reward is another kind: +50
        buffer.add(ep)
    reward = RewardModel(streams, 2, 2, hidden=128, lr=3e-3, batches=400, batch_size=128)
    reward.update(buffer, 0)
    w = buffer.sample_by_outcome(streams, ("check", 0), 256)  # group 0 terminal, group 1 not
    p = w.terminal.float()
    pred = torch.stack([reward.predict(w.prev[:, g], w.actions[:, g, :, 0], w.end[:, g], p[:, g]) for g in (0, 1)], 1)
    for g in (0, 1):  # each kind of transition to within 5% of its own rewards' variance
        mse = ((pred[:, g] - w.reward[:, g]) ** 2).mean()
        assert float(mse.detach()) < 0.05 * float(w.reward[:, g].var()), g
    # Mixed by p, a prediction is the expected reward: halfway between the two kinds at p = 1/2.
    half = reward.predict(w.prev[:, 0], w.actions[:, 0, :, 0], w.end[:, 0], torch.full_like(p[:, 0], 0.5))
    heads = reward.heads(w.prev[:, 0], w.actions[:, 0, :, 0], w.end[:, 0])
    torch.testing.assert_close(half, heads.mean(-1))
    term = TerminationModel(streams, 2, hidden=32, lr=1e-3, batches=5, batch_size=64)
    term.update(buffer, 0)
    torch.testing.assert_close(term.prior_logit, torch.full((runs,), float(torch.tensor(1 / 99).log())))
    w = buffer.sample_by_outcome(streams, ("check", 1), 32)
    assert w.terminal[:, 0].all() and not w.terminal[:, 1].any() and w.valid.all()


def test_a_reward_that_never_varies_is_predicted_to_within_its_floor():
    """Cart Pole's reward is 1 on every step: standardised targets leave the optimiser's noise 1e-3 of it."""
    streams = RunStreams([7])
    buffer = PopulationBuffer(1, 2000, 2)
    for e in range(5):
        ep = linear_episodes(1, 100, seed=e)
        ep.rewards.fill_(1.0)
        ep.terminated = torch.ones(1, dtype=torch.bool)
        buffer.add(ep)
    reward = RewardModel(streams, 2, 2, hidden=128, lr=0.1, batches=30, batch_size=128)  # a large Adam step
    reward.update(buffer, 0)
    w = buffer.sample_windows(streams, ("check", 0), [1], 256)
    r = reward.predict(w.prev[:, 0], w.actions[:, 0, :, 0], w.end[:, 0], torch.rand(1, 256))
    assert float((r.detach() - 1).abs().max()) < 0.01


def test_predictions_stay_inside_the_observation_space():
    streams = RunStreams([0])
    low, high = torch.tensor([-1.0, -float("inf")]), torch.tensor([1.0, float("inf")])
    one = OneStepModel(streams, 2, 2, hidden=8, lr=1e-3, batches=1, batch_size=4, low=low, high=high)
    one.target_std.fill_(100.0)  # an untrained, wildly scaled model
    roll = one.predict(torch.randn(1, 16, 2), torch.randint(0, 2, (1, 16, 10)))
    assert roll[..., 0].abs().max() <= 1.0 and roll[..., 1].abs().max() > 1.0


class _Exact:
    """A multi-step "model" that knows the system: T^l(s, a_0..a_{l-1}) exactly."""

    def predict(self, state: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        acts = actions.clamp(min=0)  # -1 marks actions past an episode's end, whose errors are not counted
        return torch.stack([true_n_step(state, acts[..., :l]) for l in range(1, actions.shape[-1] + 1)], 1)


class _NoChange:
    """A multi-step "model" that predicts that nothing moves."""

    def predict(self, state: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return state[:, None].expand(-1, actions.shape[-1], -1, -1)


def test_prediction_errors_are_zero_for_the_true_model_and_by_hand_for_no_change():
    ep = linear_episodes(2, 12, seed=3)
    ep.lengths = torch.tensor([12, 7])
    H = 6
    exact = prediction_errors(_Exact(), ep, H)
    assert torch.isfinite(exact.mse).all() and float(exact.mse.abs().max()) < 1e-10
    # The one-step model, given the true one-step map, must also be exact: only if its rollout feeds
    # each prediction back is ŝ_h = s_{t+h}.
    one = OneStepModel(RunStreams([0, 1]), 2, 2, hidden=8, lr=1e-3, batches=1, batch_size=4)
    one.step = lambda s, a: true_n_step(s, a.clamp(min=0)[..., None])
    assert float(prediction_errors(one, ep, H).mse.abs().max()) < 1e-10
    # "Nothing moves": the error at h is the mean over t <= T - h of |s_{t+h} - s_t|² / d, by hand.
    still = prediction_errors(_NoChange(), ep, H)
    for r in range(2):
        T = int(ep.lengths[r])
        for h in range(1, H + 1):
            sq = [float(((ep.obs[r, t + h] - ep.obs[r, t]) ** 2).mean()) for t in range(T - h + 1)]
            assert abs(float(still.mse[r, h - 1]) - sum(sq) / len(sq)) < 1e-6, (r, h)
            assert int(still.count[r, h - 1]) == len(sq)


def test_one_step_rollout_of_a_linear_map_is_its_matrix_power():
    one = OneStepModel(RunStreams([0]), 2, 2, hidden=8, lr=1e-3, batches=1, batch_size=4)
    one.step = lambda s, a: s @ A_MAT.T  # a known one-step model that ignores the action
    s = torch.randn(1, 4, 2)
    out = one.predict(s, torch.zeros(1, 4, 5, dtype=torch.int64))
    for h in range(1, 6):
        torch.testing.assert_close(out[:, h - 1], s @ torch.linalg.matrix_power(A_MAT, h).T)


def test_action_windows_stop_at_the_episode_end_and_wrap_only_in_a_ring():
    from paperlib.control.envs import action_windows

    actions = torch.tensor([[0, 1, 2, 3]])
    two_episodes = torch.tensor([[2, 1, 2, 1]])  # steps left from each index to its episode's end
    want = [[0, 1], [1, -1], [2, 3], [3, -1]]
    assert action_windows(actions, two_episodes, 2).tolist() == [want]
    ring = torch.tensor([[1, 2, 1, 2]])  # a ring buffer: one episode in slots 1-2, one from slot 3 over slot 0
    assert action_windows(actions, ring, 2, circular=True).tolist() == [[[0, -1], [1, 2], [2, -1], [3, 0]]]
    assert action_windows(actions, ring, 2).tolist()[0][3] == [3, -1]  # no wrap on an episode's axis


def test_sliced_first_layer_equals_the_dense_one():
    """Groups of heads whose first layer reads only their live action slots (nets.HeadGroups) compute
    the dense layout's loss and gradients, and train to the same predictions."""
    buffer = PopulationBuffer(3, 300, 2)
    for e in range(3):
        buffer.add(linear_episodes(3, 40, seed=e))
    streams = RunStreams([4, 5, 6])
    dense, sliced = (
        MultiStepModel(streams, 2, 2, horizon=12, hidden=16, lr=1e-2, batches=1, batch_size=32, head_groups=g)
        for g in (1, 4)
    )
    assert len(dense.net.bounds) == 1 and len(sliced.net.bounds) == 4
    w = buffer.sample_windows(streams, ("test", 0), dense.horizons, 32, dense.slots)
    loss_d, loss_s = dense.loss(w), sliced.loss(w)
    torch.testing.assert_close(loss_s, loss_d, rtol=1e-6, atol=0)
    loss_d.backward()
    loss_s.backward()
    first = dense.net.nets[0].weights[0].grad.view(3, 12, -1, 16)
    for net, (a, b, width) in zip(sliced.net.nets, sliced.net.bounds):
        torch.testing.assert_close(net.weights[0].grad.view(3, b - a, width, 16), first[:, a:b, :width])
        assert not first[:, a:b, width:].any()  # the dense layer's cut-away weights get no gradient
        for p_s, p_d in zip(net.parameters()[1:], dense.net.nets[0].parameters()[1:]):
            per = p_d.shape[0] // 3
            dense_rows = p_d.grad.view(3, per, *p_d.shape[1:])[:, a:b].reshape(-1, *p_d.shape[1:])
            torch.testing.assert_close(p_s.grad, dense_rows)
    for model in (dense, sliced):
        for step in range(5):
            model.opt.minimise(model.loss(buffer.sample_windows(streams, ("fit", step), model.horizons, 32, 12)))
    start, actions = w.start[:, 0], w.actions[:, -1]
    torch.testing.assert_close(sliced.predict(start, actions), dense.predict(start, actions), rtol=1e-5, atol=1e-6)
