"""Breakout data, frame models and notebook 03 (smoke preset)."""
from __future__ import annotations

import inspect
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
import torch

from paperlib import breakout as B
from paperlib import breakout_experiment as V
from paperlib import frame_models as M
from paperlib.config import ATARI_APPENDIX, ParameterError

TINY = B.RecordConfig(episodes=3, max_episode_steps=40, epsilon=0.05, frame_skip=4, sticky_prob=0.0,
                      frame_size="32x32", grayscale=True, seed=0)


@pytest.fixture(autouse=True)
def _outputs(tmp_path, monkeypatch):
    monkeypatch.setenv("PAPERLIB_OUTPUT_ROOT", str(tmp_path / "outputs"))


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
def test_smoke_model_shapes(tmp_path):
    p = smoke_params(tmp_path)
    shape = (1, 32, 32)
    one, multi = (M.FrameNet(V.model_config(k, p, shape)) for k in V.MODELS)
    frames = torch.randint(0, 256, (3, p.history, *shape), dtype=torch.uint8)
    actions = torch.randint(0, B.N_ACTIONS, (3, p.max_horizon))
    assert M.predict_multi(multi, frames, actions).shape == (3, p.max_horizon, *shape)
    assert M.rollout(one, frames, actions).shape == (3, p.max_horizon, *shape)
    assert len(multi.gate.action) == p.max_horizon and len(one.gate.action) == 1
    with pytest.raises(ValueError):
        one(one.normalise(frames), actions)  # the one-step model has a single action layer


def test_paper_model_shapes():
    cfg = M.paper_config(horizons=10)
    assert (cfg.blocks, cfg.unit, cfg.latent, cfg.final_conv) == (
        ATARI_APPENDIX.down_sampling_residual_blocks, ATARI_APPENDIX.residual_unit_size,
        ATARI_APPENDIX.latent_size, ATARI_APPENDIX.final_conv_size)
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
    assert list(inspect.signature(net.forward).parameters) == ["frames", "actions"]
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
        assert torch.allclose(net.at(x, actions, horizon), picked, atol=1e-6)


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
    with pytest.raises(ParameterError, match="sticky_prob"):
        V.check_params(smoke_params(tmp_path, sticky_prob=1.5))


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
    assert c.shape == (V.CURVE_POINTS, 5) and c[-1, 0] == p.train_steps
    assert np.allclose(c[:, 3], c[0, 3])  # copying the last frame does not learn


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
    cfg = M.FrameModelConfig(frame_shape=(1, 32, 32), horizons=1, blocks=2, unit=4, latent=16, final_conv=4,
                             target="delta")
    torch.manual_seed(0)
    net = M.FrameNet(cfg)
    frames = torch.rand(2, 4, 1, 32, 32)
    out = net(frames, torch.zeros(2, 1, dtype=torch.long))
    assert (out[:, 0] - frames[:, -1]).abs().max() < 0.5 and not torch.equal(out[:, 0], frames[:, -1])
    out.sum().backward()
    assert net.encoder.fc.weight.grad.abs().sum() > 0  # a zero last layer would pass none back


# ---------------------------------------------------------------------------------- notebook
def test_notebook_smoke_run_writes_breakout_csv(tmp_path):
    import papermill

    out = tmp_path / "nb"
    papermill.execute_notebook(str(V.SPEC.path), str(tmp_path / "03.ipynb"), kernel_name="python3",
                               parameters={"preset": "smoke", "output_dir": str(out)}, progress_bar=False,
                               cwd=str(tmp_path))
    df = pd.read_csv(out / "breakout.csv")
    assert {"model", "horizon", "mse", "count"} <= set(df.columns)
    p = smoke_params(tmp_path)
    for model in V.MODELS:
        sub = df[df["model"] == model]
        assert sorted(sub["horizon"]) == list(range(1, p.max_horizon + 1))
        assert np.isfinite(sub["mse"]).all() and (sub["mse"] >= 0).all() and (sub["count"] > 0).all()
    assert (out / "breakout.csv.meta.json").exists()
    assert (out / "breakout_error_by_horizon.png").exists() and (out / "breakout_examples.png").exists()
