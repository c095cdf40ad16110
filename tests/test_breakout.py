"""Breakout data, frame models and notebook 03 (smoke preset)."""

from __future__ import annotations

import inspect
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
import torch

from paperlib.breakout import data as B
from paperlib.breakout import experiment as V
from paperlib.breakout import models as M
from paperlib.config import ATARI_APPENDIX, ParameterError

TINY = B.RecordConfig(
    episodes=3,
    max_episode_steps=40,
    epsilon=0.05,
    frame_skip=4,
    sticky_prob=0.0,
    frame_size="32x32",
    grayscale=True,
    seed=0,
)


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    # Tiny models run fastest on one thread, and a busy machine cannot oversubscribe it.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def tiny_data():
    return B.record(TINY, progress=False)


def smoke_params(tmp_path, **over):
    return V.SPEC.resolve(dict(preset="smoke", output_dir=str(tmp_path / "run"), **over))


# ---------------------------------------------------------------------------------- models
def test_the_multi_step_head_l_reads_only_the_first_l_actions_and_the_rollout_feeds_back(tmp_path):
    """Tˡ(s, a₀…a_{l−1}): changing a_j leaves the predictions of heads l <= j unchanged and changes the
    later ones; the one-step rollout's second frame is the model applied to the stack with its own
    first prediction pushed on."""
    p = smoke_params(tmp_path)
    shape = (1, 32, 32)
    torch.manual_seed(0)
    one, multi = (M.FrameNet(V.model_config(k, p, shape)) for k in V.MODELS)
    frames = torch.randint(0, 256, (3, p.history, *shape), dtype=torch.uint8)
    actions = torch.randint(0, B.N_ACTIONS, (3, p.max_horizon))
    j = p.max_horizon // 2
    changed = actions.clone()
    changed[:, j] = (changed[:, j] + 1) % B.N_ACTIONS
    with torch.no_grad():
        a, b = M.predict_multi(multi, frames, actions), M.predict_multi(multi, frames, changed)
    assert a.shape == (3, p.max_horizon, *shape)
    assert torch.equal(a[:, :j], b[:, :j]) and not torch.equal(a[:, j:], b[:, j:])
    out = M.rollout(one, frames, actions)
    assert out.shape == (3, p.max_horizon, *shape)
    with torch.no_grad():
        x = one.normalise(frames)
        x = torch.cat([x[:, 1:], (out[:, 0] - one.mean).unsqueeze(1)], 1)
        second = one.to_pixels(one(x, actions[:, 1:2])[:, 0])
    torch.testing.assert_close(out[:, 1], second)
    with pytest.raises(ValueError):
        one(one.normalise(frames), actions)  # the one-step model has a single action layer


def test_paper_model_shapes():
    cfg = M.paper_config(horizons=10)
    assert (cfg.blocks, cfg.unit, cfg.latent, cfg.final_conv) == (
        ATARI_APPENDIX.down_sampling_residual_blocks,
        ATARI_APPENDIX.residual_unit_size,
        ATARI_APPENDIX.latent_size,
        ATARI_APPENDIX.final_conv_size,
    )
    net = M.FrameNet(cfg)
    assert len(net.encoder.blocks) == 4 and len(net.decoder.blocks) == 4 and len(net.gate.action) == 10
    assert net.decoder.out.in_channels == 32 and net.encoder.fc.out_features == 2048
    frames = torch.zeros(1, 4, 3, 210, 160, dtype=torch.uint8)
    # One horizon keeps the CPU forward cheap; horizons share everything but the action layer.
    out = M.predict_multi(net, frames, torch.tensor([[B.FIRE]]))
    assert out.shape == (1, 1, 3, 210, 160)
    assert net.gate.action[9].in_features == 10 * B.N_ACTIONS


def _net(horizons, seed=0):
    torch.manual_seed(seed)
    cfg = M.FrameModelConfig(frame_shape=(1, 32, 32), horizons=horizons, unit=8, latent=32, final_conv=8)
    net = M.FrameNet(cfg, torch.full((1, 32, 32), 0.5))  # outputs mostly inside [0, 1]
    with torch.no_grad():  # make the gate's output depend visibly on every input
        for prm in net.parameters():
            prm.add_(0.05 * torch.randn_like(prm))
    return net


def test_multi_step_never_sees_its_own_or_future_frames(tiny_data):
    net = _net(horizons=4)
    assert list(inspect.signature(net.forward).parameters) == ["frames", "actions", "horizon"]  # no frame but the start
    data = B.FrameDataset(tiny_data, [0], history=4, horizon=4)
    starts = data.starts[::8][:3]  # windows 8 apart: no start's future is another's input
    frames, actions, targets = data.batch(starts)
    pred = M.predict_multi(net, frames, actions)
    # Altering the true future frames (the dataset's targets) changes nothing...
    data.frames[starts[:, None] + torch.arange(1, 5)] = 255 - data.frames[starts[:, None] + torch.arange(1, 5)]
    frames2, actions2, targets2 = data.batch(starts)
    assert not torch.equal(targets, targets2)
    assert torch.equal(M.predict_multi(net, frames2, actions2), pred)
    # ...and the prediction for horizon l depends on a_0..a_{l-1} only.
    later = actions.clone()
    later[:, 2:] = (later[:, 2:] + 1) % B.N_ACTIONS
    pred2 = M.predict_multi(net, frames, later)
    assert torch.equal(pred2[:, :2], pred[:, :2])
    assert not torch.allclose(pred2[:, 2:], pred[:, 2:])


def test_training_path_matches_prediction_path():
    net = _net(horizons=4)
    frames = torch.randint(0, 256, (8, 4, 1, 32, 32), dtype=torch.uint8)
    actions = torch.randint(0, B.N_ACTIONS, (8, 4))
    horizon = torch.arange(8) % 4 + 1
    with torch.no_grad():
        x = net.normalise(frames)
        picked = net(x, actions)[torch.arange(8), horizon - 1]
        assert torch.allclose(net(x, actions, horizon), picked, atol=1e-6)


def test_one_step_rollout_feeds_back_its_predictions():
    net = _net(horizons=1)
    frames = torch.randint(0, 256, (2, 4, 1, 32, 32), dtype=torch.uint8)
    actions = torch.tensor([[2, 3], [3, 2]])
    out = M.rollout(net, frames, actions)
    with torch.no_grad():
        x = net.normalise(frames)
        first = net.to_pixels(net(x, actions[:, :1])[:, 0])
        fed = torch.cat([x[:, 1:], (first - net.mean)[:, None]], 1)
        second = net.to_pixels(net(fed, actions[:, 1:2])[:, 0])
        other = torch.cat([x[:, 1:], net.normalise(frames[:, -1:])], 1)  # a true frame instead
        second_other = net.to_pixels(net(other, actions[:, 1:2])[:, 0])
    assert torch.allclose(out[:, 0], first) and torch.allclose(out[:, 1], second)
    assert not torch.allclose(out[:, 1], second_other)


def test_gate_is_one_linear_layer_per_horizon_on_its_action_prefix():
    net = _net(horizons=4)
    g = net.gate
    h = torch.randn(5, 32)
    actions = torch.randint(0, B.N_ACTIONS, (5, 4))
    onehot = torch.nn.functional.one_hot(actions, B.N_ACTIONS).float()
    with torch.no_grad():
        by_definition = torch.stack(
            [g.dec(g.enc(h) * g.action[l - 1](onehot[:, :l].flatten(1))) for l in range(1, 5)], 1
        )
        assert torch.allclose(g(h, actions), by_definition, atol=1e-6)
        horizon = torch.tensor([4, 1, 3, 2, 2])
        assert torch.allclose(g.at(h, actions, horizon), by_definition[torch.arange(5), horizon - 1], atol=1e-6)


def test_an_ensemble_member_is_the_frame_net_of_its_seed():
    cfg = M.FrameModelConfig(frame_shape=(1, 32, 32), horizons=3, unit=4, latent=16, final_conv=4, target="delta")
    state = torch.random.get_rng_state()
    ens = M.FrameEnsemble(cfg, [7, 3])
    assert torch.equal(torch.random.get_rng_state(), state)  # the caller's random state is untouched
    frames = torch.rand(2, 5, 4, 1, 32, 32)
    actions = torch.randint(0, B.N_ACTIONS, (2, 5, 3))
    horizon = torch.tensor([1, 2, 3, 1, 2])
    with torch.no_grad():
        out, at = ens(frames, actions), ens(frames, actions, horizon)
        for i, seed in enumerate([7, 3]):
            torch.manual_seed(seed)
            solo = M.FrameNet(cfg)
            assert torch.allclose(out[i], solo(frames[i], actions[i]), atol=1e-6)
            assert torch.allclose(at[i], solo(frames[i], actions[i], horizon), atol=1e-6)
            assert all(torch.equal(a, b) for a, b in zip(ens.member(i).parameters(), solo.parameters()))
        u8 = (frames * 255).to(torch.uint8)
        assert torch.allclose(M.rollout(ens, u8, actions)[1], M.rollout(ens.member(1), u8[1], actions[1]), atol=1e-6)
    assert not torch.allclose(out[0], out[1])  # other seeds, other models


def test_a_seed_trains_in_a_population_as_it_trains_alone(tmp_path, tiny_data):
    p = smoke_params(tmp_path, train_steps=4)
    data = B.FrameDataset(tiny_data, [0, 1], p.history, p.max_horizon)
    cpu = torch.device("cpu")
    pop, res = V.train("multi_step", data, p, cpu, progress=False, checkpoint=tmp_path / "pop.pt", seeds=[5, 9, 11])
    solo, res_solo = V.train("multi_step", data, p, cpu, progress=False, checkpoint=tmp_path / "solo.pt", seeds=[9])
    losses, losses_solo = np.asarray(res.losses), np.asarray(res_solo.losses)
    assert np.allclose(losses[:, 1], losses_solo[:, 0], rtol=1e-4)
    assert all(torch.allclose(a, b, atol=1e-5) for a, b in zip(pop.member(1).parameters(), solo.member(0).parameters()))
    # Independent seeds: other initial weights and other minibatches, so other losses from the first update.
    assert not np.allclose(losses[0, 0], losses[0, 2]) and not np.allclose(losses[:, 0], losses[:, 1])


# ---------------------------------------------------------------------------------- data
def test_train_and_test_episodes_are_disjoint(tiny_data):
    train_ids, test_ids = B.split_episodes(tiny_data.n_episodes, 1, seed=0)
    assert set(train_ids).isdisjoint(test_ids) and sorted(train_ids + test_ids) == [0, 1, 2]
    train = B.FrameDataset(tiny_data, train_ids, history=4, horizon=3)
    test = B.FrameDataset(tiny_data, test_ids, history=4, horizon=3)
    assert set(train.episode.tolist()).isdisjoint(test.episode.tolist())
    for ds in (train, test):  # no window crosses an episode boundary
        window = ds.starts[:, None] + torch.arange(-3, 4)[None, :]
        assert (ds.episode[window] == ds.episode[window[:, :1]]).all()
    with pytest.raises(ParameterError, match="test_episodes"):
        B.split_episodes(3, 3, seed=0)


def test_cache_refuses_data_made_with_other_parameters(tmp_path, monkeypatch):
    cfg = replace(TINY, episodes=1, max_episode_steps=20)
    directory = tmp_path / "cache"
    first = B.load_or_record(cfg, directory, progress=False)
    assert (directory / "manifest.json").exists() and (directory / "episodes.npz").exists()
    other = replace(cfg, epsilon=0.5)
    with pytest.raises(B.CacheMismatchError, match="epsilon"):
        B.load_or_record(other, directory, progress=False)
    # The same parameters load from disk (recording again would fail here).
    with monkeypatch.context() as m:
        m.setattr(B, "record", lambda *a, **k: pytest.fail("re-recorded a valid cache"))
        again = B.load_or_record(cfg, directory, progress=False)
    assert np.array_equal(again.frames, first.frames)
    rebuilt = B.load_or_record(other, directory, rebuild=True, progress=False)
    assert rebuilt.manifest["record"]["epsilon"] == 0.5
    assert B.load_or_record(other, directory, progress=False).manifest == rebuilt.manifest
    assert B.default_cache_dir(cfg) != B.default_cache_dir(other)
    assert str(B.default_cache_dir(cfg)).startswith(str(tmp_path / "outputs" / "cache" / "breakout"))


def test_controller_scores_more_than_random():
    cfg = replace(TINY, max_episode_steps=300)
    controller = B.policy_scores("controller", 2, cfg, seed=0)
    random = B.policy_scores("random", 2, cfg, seed=0)
    assert controller.mean() > random.mean() + 5, (controller, random)


def test_frames_and_recording_are_deterministic(tiny_data):
    again = B.record(TINY, progress=False)
    assert np.array_equal(again.frames, tiny_data.frames) and np.array_equal(again.actions, tiny_data.actions)
    assert tiny_data.frames.dtype == np.uint8 and tiny_data.frames.shape[1:] == (1, 32, 32)
    assert (tiny_data.actions[tiny_data.actions >= 0] < B.N_ACTIONS).all()


def test_bad_parameters_fail_before_work(tmp_path):
    with pytest.raises(ParameterError, match="frame_size"):
        smoke_params(tmp_path, frame_size="100x100")
    with pytest.raises(ParameterError, match="device"):
        smoke_params(tmp_path, device="tpu")
    with pytest.raises(ParameterError, match=r"'sticky_prob' = 1.5 .*is not allowed: expected float in \[0, 1\]"):
        smoke_params(tmp_path, sticky_prob=1.5)


# ---------------------------------------------------------------------------------- training
def test_training_is_deterministic_and_checkpoints_reload(tmp_path, tiny_data):
    p = smoke_params(tmp_path, train_steps=5)
    data = B.FrameDataset(tiny_data, [0, 1], p.history, p.max_horizon)
    cpu = torch.device("cpu")
    net_a, res_a = V.train("multi_step", data, p, cpu, progress=False, checkpoint=tmp_path / "a.pt")
    net_b, res_b = V.train("multi_step", data, p, cpu, progress=False, checkpoint=tmp_path / "b.pt")
    assert res_a.losses == res_b.losses and not res_a.loaded
    assert all(torch.equal(x, y) for x, y in zip(net_a.state_dict().values(), net_b.state_dict().values()))
    net_c, res_c = V.train("multi_step", data, p, cpu, progress=False, checkpoint=tmp_path / "a.pt")
    assert res_c.loaded and res_c.losses == res_a.losses
    assert all(torch.equal(x, y) for x, y in zip(net_a.state_dict().values(), net_c.state_dict().values()))
    p2 = smoke_params(tmp_path, train_steps=5, lr=2e-3)  # other parameters: trained anew
    assert not V.train("multi_step", data, p2, cpu, progress=False, checkpoint=tmp_path / "a.pt")[1].loaded
    p3 = smoke_params(tmp_path, train_steps=5, lr=2e-3, retrain=True)
    assert not V.train("multi_step", data, p3, cpu, progress=False, checkpoint=tmp_path / "a.pt")[1].loaded
    # Both models regress the same number of target frames per update.
    _, res_one = V.train("one_step", data, p, cpu, progress=False, checkpoint=tmp_path / "o.pt")
    assert res_one.target_frames == res_a.target_frames == p.batch_size * p.max_horizon


def test_held_out_learning_curve_does_not_change_training(tmp_path, tiny_data):
    p = smoke_params(tmp_path, train_steps=V.CURVE_POINTS)
    train = B.FrameDataset(tiny_data, [0, 1], p.history, p.max_horizon)
    test = B.FrameDataset(tiny_data, [2], p.history, p.max_horizon)
    cpu = torch.device("cpu")
    net_a, plain = V.train("one_step", train, p, cpu, progress=False, checkpoint=tmp_path / "p.pt")
    net_b, curved = V.train("one_step", train, p, cpu, progress=False, checkpoint=tmp_path / "q.pt", held_out=test)
    assert plain.losses == curved.losses and plain.held_out == []
    assert all(torch.equal(x, y) for x, y in zip(net_a.state_dict().values(), net_b.state_dict().values()))
    c = np.asarray(curved.held_out)
    assert c.shape == (V.CURVE_POINTS * p.seeds, 6) and c[-1, 0] == p.train_steps
    assert sorted(set(c[:, 1])) == V.model_seeds(p)
    assert np.allclose(c[:, 4], c[0, 4])  # copying the last frame does not learn


def test_a_checkpoint_of_another_initialisation_is_not_reused(tmp_path, tiny_data, monkeypatch):
    p = smoke_params(tmp_path, train_steps=3)
    data = B.FrameDataset(tiny_data, [0, 1], p.history, p.max_horizon)
    cpu = torch.device("cpu")
    assert not V.train("one_step", data, p, cpu, progress=False, checkpoint=tmp_path / "c.pt")[1].loaded
    assert V.train("one_step", data, p, cpu, progress=False, checkpoint=tmp_path / "c.pt")[1].loaded
    monkeypatch.setattr(M, "DELTA_OUT_SCALE", 0.0)
    monkeypatch.setattr(V, "DELTA_OUT_SCALE", 0.0)
    net, res = V.train("one_step", data, p, cpu, progress=False, checkpoint=tmp_path / "c.pt")
    assert not res.loaded


def test_an_untrained_delta_model_is_near_copying_the_last_frame_and_passes_gradient_back():
    cfg = M.FrameModelConfig(
        frame_shape=(1, 32, 32), horizons=1, blocks=2, unit=4, latent=16, final_conv=4, target="delta"
    )
    torch.manual_seed(0)
    net = M.FrameNet(cfg)
    frames = torch.rand(2, 4, 1, 32, 32)
    out = net(frames, torch.zeros(2, 1, dtype=torch.long))
    assert (out[:, 0] - frames[:, -1]).abs().max() < 0.5 and not torch.equal(out[:, 0], frames[:, -1])
    out.sum().backward()
    assert net.encoder.fc.weight.grad.abs().sum() > 0  # a zero last layer would pass none back


def _episodes(ratios: dict, episodes: int = 4) -> pd.DataFrame:
    """episode_errors rows where seed s's models have ``ratios[s][model]`` times copy-last's error at every h."""
    rows = []
    for seed, by_model in ratios.items():
        for e in range(episodes):
            for h in range(1, 11):
                for model, r in {**by_model, V.REFERENCE: 1.0}.items():
                    rows.append(
                        dict(
                            seed=seed,
                            episode=e,
                            model=model,
                            horizon=h,
                            mse=1e-4 * r * (1 + e),
                            paddle_error=r,
                            ball_error=r,
                            ball_found_rate=1 - r / 2,
                            ball_shown_rate=1.0,
                        )
                    )
    return pd.DataFrame(rows)


def test_trained_check_and_summaries_are_per_seed():
    eps = _episodes({0: {"one_step": 0.3, "multi_step": 0.2}, 7: {"one_step": 0.8, "multi_step": 0.4}})
    table = V.trained_table(eps).set_index(["model", "seed"])
    assert table.loc[("one_step", 0), "h1_vs_copy_last"] == pytest.approx(0.3)
    assert table["trained"].to_dict() == {
        ("one_step", 0): True,
        ("one_step", 7): False,
        ("multi_step", 0): True,
        ("multi_step", 7): True,
    }
    text = V.trained_check(eps)
    assert "NOT trained on 1 of 2 seeds" in text and "multi_step: held-out error at h = 1 is 0.20, 0.40" in text
    # The summary averages the seeds within an episode, then runs over episodes.
    s = V.summarise(eps).set_index(["model", "horizon"])
    assert s.loc[("one_step", 1), "mean"] == pytest.approx(1e-4 * 0.55 * 2.5)
    assert s.loc[("one_step", 1), "runs"] == 4 and (s["seeds"] == 2).all()
    # Per seed: seed 7's one-step model is not trained, so its comparisons are not testable (and so are
    # those on all seeds); seed 0's are, once its log ratio varies over episodes.
    eps.loc[eps["model"] == "multi_step", "mse"] *= 1 + 0.01 * eps.loc[eps["model"] == "multi_step", "episode"]
    by_seed = V.claims_by_seed(eps)
    assert list(by_seed["verdict"].columns) == ["all", 0, 7]
    assert by_seed.loc["breakout.multi_step_lower", ("verdict", 7)] == "not testable"
    assert by_seed.loc["breakout.multi_step_lower", ("verdict", "all")] == "not testable"
    expected = np.mean([np.log(0.3 / (0.2 * (1 + 0.01 * e))) for e in range(4)])
    assert by_seed.loc["breakout.multi_step_lower", ("estimate", 0)] == pytest.approx(expected)


# ---------------------------------------------------------------------------------- notebook
def test_notebook_smoke_run_writes_breakout_csv(smoke_reproduce, tmp_path):
    out = smoke_reproduce / "smoke" / "03_breakout"
    df = pd.read_csv(out / "breakout.csv")
    assert {"model", "horizon", "mean", "low", "high", "runs", "seeds"} <= set(df.columns)
    p = smoke_params(tmp_path)
    assert (df["seeds"] == p.seeds).all()
    for model in V.MODELS:
        sub = df[df["model"] == model]
        assert sorted(sub["horizon"]) == list(range(1, p.max_horizon + 1))
        assert np.isfinite(sub["mean"]).all() and (sub["mean"] >= 0).all() and (sub["runs"] > 0).all()
    episodes = pd.read_csv(out / "episode_errors.csv")
    assert sorted(episodes["seed"].unique()) == V.model_seeds(p)
    assert (out / "breakout.csv.meta.json").exists()
    assert (out / "breakout_error_by_horizon.png").exists() and (out / "breakout_examples.png").exists()
