"""The Breakout experiment of notebook 03 (paper Figs. 5-6): its parameters, training both frame models, evaluation."""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pandas as pd
import torch
import torch.nn.functional as F
import tqdm

from .breakout import (DEVICES, FRAME_SIZES, N_ACTIONS, EpisodeData, FrameDataset, RecordConfig, policy_scores,
                       split_episodes)
from .breakout_objects import position_errors
from .config import ATARI_APPENDIX, TARGETS, NotebookSpec, Param, ParameterError
from .frame_models import DELTA_OUT_SCALE, FrameModelConfig, FrameNet, predict_multi, rollout
from .results import save_torch
from .stats import CURVE_RESAMPLES, interval_table

MODELS: tuple[str, ...] = ("one_step", "multi_step")
REFERENCE = "copy_last"  # predicts that nothing moves: the error a model has to beat


def model_config(kind: str, p, frame_shape: tuple[int, int, int]) -> FrameModelConfig:
    """The config of the ``one_step`` or ``multi_step`` model for resolved notebook parameters."""
    if kind not in MODELS:
        raise ParameterError(f"parameter 'kind' = {kind!r} is not allowed: expected one of {list(MODELS)}")
    return FrameModelConfig(frame_shape=tuple(frame_shape), history=p.history, n_actions=N_ACTIONS,
                            horizons=1 if kind == "one_step" else p.max_horizon, blocks=p.residual_blocks,
                            unit=p.unit_size, latent=p.latent_size, final_conv=p.final_conv_size,
                            target=p.target)


# --------------------------------------------------------------------------------------------
# Training
# --------------------------------------------------------------------------------------------
def resolve_device(name: str) -> torch.device:
    """'auto' -> cuda if available, else cpu; 'cuda' without a GPU is a ParameterError."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ParameterError("parameter 'device' = 'cuda' is not allowed here: no CUDA device is "
                             "available; expected one of ['auto', 'cpu']")
    if name not in ("cpu", "cuda"):
        raise ParameterError(f"parameter 'device' = {name!r} is not allowed: expected one of "
                             "['auto', 'cpu', 'cuda']")
    return torch.device(name)


@dataclass
class TrainResult:
    """What training one model cost and how its loss went."""

    kind: str
    steps: int
    batch_starts: int  # start states per update (the same for both models)
    target_frames: int  # frames regressed per update (one per start state)
    seconds: float
    frames_per_second: float  # target frames regressed per second of training
    device: str
    losses: list[float]  # training MSE (normalised units) of each update
    # (update, held-out mse at h = 1, mean over h = 1..n, the same two for copying the last frame),
    # CURVE_POINTS times during training on CURVE_STARTS held-out start states; empty without held-out data.
    held_out: list[list[float]] = field(default_factory=list)
    loaded: bool = False  # True when read from a checkpoint instead of trained now


CURVE_POINTS, CURVE_STARTS = 20, 64


@torch.no_grad()
def _held_out_point(net: FrameNet, kind: str, data: FrameDataset, starts: torch.Tensor,
                    device: torch.device) -> list[float]:
    frames, actions, targets = (t.to(device) for t in data.batch(starts))
    truth = targets.float() / 255.0
    net.eval()
    pred = predictions({kind: net}, frames, actions)
    net.train()
    mse = {k: ((v - truth) ** 2).flatten(2).mean(-1) for k, v in pred.items()}  # (B, n)
    return [float(mse[kind][:, 0].mean()), float(mse[kind].mean()), float(mse[REFERENCE][:, 0].mean()),
            float(mse[REFERENCE].mean())]


def train(kind: str, data: FrameDataset, p, device: torch.device, progress: bool = True,
          checkpoint: str | Path | None = None, held_out: FrameDataset | None = None
          ) -> tuple[FrameNet, TrainResult]:
    """Train the ``one_step`` or ``multi_step`` model on ``data`` by mean squared error.

    Both models do ``p.train_steps`` Adam updates at ``p.lr`` on B·n start states each (B =
    ``p.batch_size``), one target frame per start state, so each update costs the same and sees as
    many distinct states. The one-step model's target is always the next frame (the paper's
    baseline: 1-step transitions only). The multi-step model's horizons are dealt round-robin,
    l = 1..n, so every batch holds every horizon B times and its loss weighs them equally.
    With ``held_out``, the held-out error at every horizon is measured ``CURVE_POINTS`` times during
    training (its time is not counted in the throughput). A checkpoint made with the same parameters
    is loaded instead unless ``p.retrain``.
    """
    cfg = model_config(kind, p, data.frame_shape)
    n = p.max_horizon
    batch_starts = p.batch_size * n
    horizon = torch.ones(batch_starts, dtype=torch.long) if kind == "one_step" else \
        torch.arange(batch_starts) % n + 1
    key = {"kind": kind, "config": asdict(cfg), "delta_out_scale": DELTA_OUT_SCALE, "data": data.source,
           "episodes": data.episodes, "steps": p.train_steps, "batch_starts": batch_starts,
           "horizons": horizon.tolist(), "lr": p.lr, "seed": p.seed,
           "held_out": None if held_out is None else [held_out.episodes, CURVE_POINTS, CURVE_STARTS]}
    path = Path(checkpoint) if checkpoint is not None else Path(p.output_dir) / "checkpoints" / f"{kind}.pt"
    if path.exists() and not p.retrain:
        saved = torch.load(path, map_location=device, weights_only=True)
        if saved["key"] == _jsonable(key):
            net = FrameNet(cfg).to(device)
            net.load_state_dict(saved["state"])
            return net, TrainResult(**dict(saved["result"], loaded=True))

    torch.manual_seed(p.seed)  # the same seed for both: the shared layers start identical
    net = FrameNet(cfg, data.mean_frame()).to(device)
    opt = torch.optim.Adam(net.parameters(), lr=p.lr)
    gen = torch.Generator().manual_seed(p.seed + 1)
    horizon_dev = horizon.to(device)
    losses = torch.zeros(p.train_steps, device=device)  # read back every 100 updates, not every one
    curve, curve_seconds = [], 0.0
    every = max(1, p.train_steps // CURVE_POINTS)
    curve_starts = eval_starts(held_out, CURVE_STARTS) if held_out is not None else None
    if device.type == "cuda":
        torch.cuda.synchronize()
    start = time.perf_counter()
    bar = tqdm.tqdm(range(p.train_steps), desc=f"training {kind}", unit="update", disable=not progress,
                    mininterval=2.0)
    for step in bar:
        idx = data.starts[torch.randint(len(data.starts), (batch_starts,), generator=gen)]
        frames, actions, targets = data.batch(idx, int(horizon.max()))
        target = targets[torch.arange(batch_starts), horizon - 1]
        frames, actions, target = (t.to(device, non_blocking=True) for t in (frames, actions, target))
        loss = F.mse_loss(net.at(net.normalise(frames), actions, horizon_dev), net.normalise(target))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        losses[step] = loss.detach()
        if step % 100 == 99:
            bar.set_postfix(mse=f"{losses[step - 99:step + 1].mean().item():.5f}", refresh=False)
        if curve_starts is not None and (step + 1) % every == 0:
            t0 = time.perf_counter()
            curve.append([step + 1, *_held_out_point(net, kind, held_out, curve_starts, device)])
            curve_seconds += time.perf_counter() - t0
    if device.type == "cuda":
        torch.cuda.synchronize()
    seconds = time.perf_counter() - start - curve_seconds
    result = TrainResult(kind=kind, steps=p.train_steps, batch_starts=batch_starts, target_frames=batch_starts,
                         seconds=seconds, frames_per_second=p.train_steps * batch_starts / seconds,
                         device=str(device), losses=losses.cpu().tolist(), held_out=curve)
    net.eval()
    save_torch({"key": _jsonable(key), "state": net.state_dict(), "result": asdict(result)}, path)
    return net, result


def _jsonable(obj: Any) -> Any:
    """Tuples -> lists, so a key compares equal after a save/load round trip."""
    if isinstance(obj, Mapping):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    return obj


def throughput_table(results: Mapping[str, TrainResult]) -> pd.DataFrame:
    """One row per model: updates, target frames per update, seconds, frames/s, device."""
    return pd.DataFrame([{"model": r.kind, "updates": r.steps, "start_states_per_update": r.batch_starts,
                          "target_frames_per_update": r.target_frames, "seconds": round(r.seconds, 1),
                          "frames_per_second": round(r.frames_per_second, 1), "device": r.device,
                          "final_train_mse": float(np.mean(r.losses[-max(1, r.steps // 20):])),
                          "from_checkpoint": r.loaded} for r in results.values()])


# --------------------------------------------------------------------------------------------
# Evaluation on the held-out episodes
# --------------------------------------------------------------------------------------------
def eval_starts(data: FrameDataset, count: int) -> torch.Tensor:
    """``count`` start states spread evenly over the held-out windows (all of them if fewer)."""
    pos = np.unique(np.linspace(0, len(data.starts) - 1, min(count, len(data.starts))).round().astype(int))
    return data.starts[torch.from_numpy(pos)]


@torch.no_grad()
def predictions(nets: Mapping[str, FrameNet], frames: torch.Tensor, actions: torch.Tensor) -> dict[str, torch.Tensor]:
    """Each model's predictions (B, n, C, H, W) in pixels for the executed action sequence."""
    out = {}
    for kind, net in nets.items():
        out[kind] = rollout(net, frames, actions) if net.cfg.horizons == 1 else predict_multi(net, frames, actions)
    out[REFERENCE] = (frames[:, -1:].float() / 255.0).expand(-1, actions.shape[1], -1, -1, -1)
    return out


@torch.no_grad()
def evaluate(nets: Mapping[str, FrameNet], data: FrameDataset, starts: torch.Tensor, device: torch.device,
             batch: int = 64, progress: bool = True) -> pd.DataFrame:
    """Per-sample held-out error: one row per (model, start, horizon): mse per pixel in [0, 1]², and
    where the prediction puts the paddle and the ball against the true frame
    (``breakout_objects.position_errors``: native pixels)."""
    for net in nets.values():
        net.eval()
    rows = []
    n = data.horizon
    for chunk in tqdm.tqdm(starts.split(batch), desc="evaluating", unit="batch", disable=not progress):
        frames, actions, targets = (t.to(device) for t in data.batch(chunk))
        truth = targets.float() / 255.0
        true_np = truth.cpu().numpy()
        for kind, pred in predictions(nets, frames, actions).items():
            mse = ((pred - truth) ** 2).flatten(2).mean(-1).cpu().numpy()  # (B, n)
            pred_np = pred.cpu().numpy()
            for l in range(n):
                objects = position_errors(pred_np[:, l], true_np[:, l])
                rows.append(pd.DataFrame({"model": kind, "start": chunk.numpy(),
                                          "episode": data.episode[chunk].numpy(), "horizon": l + 1,
                                          "mse": mse[:, l], **objects}))
    return pd.concat(rows, ignore_index=True)


def summarise(samples: pd.DataFrame) -> pd.DataFrame:
    """Per (model, horizon): mean mse over held-out samples, its standard error, the count."""
    g = samples.groupby(["model", "horizon"], sort=False)["mse"]
    out = g.agg(mse="mean", sem="sem", count="count").reset_index()
    order = {m: i for i, m in enumerate((*MODELS, REFERENCE))}
    return out.sort_values(["model", "horizon"], key=lambda c: c.map(order) if c.name == "model" else c,
                           ignore_index=True)


def episode_errors(samples: pd.DataFrame) -> pd.DataFrame:
    """Per held-out episode, model and horizon, over the episode's start states: the mean pixel error,
    the mean paddle error, the fraction of the true frames showing a ball in which the prediction shows
    it too (``ball_found_rate``), and the mean ball error where it does. Start states of one episode
    share its frames, so the claims resample episodes, not start states."""
    g = samples.groupby(["episode", "model", "horizon"])
    out = g[["mse", "paddle_error", "ball_error"]].mean()
    out["ball_found_rate"] = g["ball_found"].sum() / g["ball_in_true"].sum().replace(0, np.nan)
    return out.reset_index()


def object_summary(episodes: pd.DataFrame) -> pd.DataFrame:
    """Per (model, horizon) and object metric: the mean over held-out episodes with a 95% bootstrap
    interval over episodes (``runs`` = episodes)."""
    long = episodes.melt(id_vars=["episode", "model", "horizon"],
                         value_vars=["paddle_error", "ball_found_rate", "ball_error"], var_name="metric")
    return interval_table(long, ["metric", "model", "horizon"], "value", resamples=CURVE_RESAMPLES)


def training_summary(results: Mapping[str, TrainResult]) -> str:
    """A sentence per model on its training error: first 10% against last 5% of the updates."""
    lines = []
    for kind, r in results.items():
        first = float(np.mean(r.losses[:max(1, r.steps // 10)]))
        last = float(np.mean(r.losses[-max(1, r.steps // 20):]))
        lines.append(f"{kind}: training MSE {first:.3g} (first 10% of updates) -> {last:.3g} (last 5%).")
    return "\n".join(lines)


TRAINED = 0.5  # a model is trained when its held-out error at h = 1 is at most half of copying the last frame


def trained_check(summary: pd.DataFrame) -> str:
    """Plainly, per model: its held-out error at h = 1 against copying the last frame, and whether it
    reaches ``TRAINED`` (at most half of it); a model that does not has learned little of the dynamics,
    and a comparison with it says little about compounding errors."""
    at1 = summary[summary["horizon"] == 1].set_index("model")["mse"]
    lines = []
    for kind in MODELS:
        ratio = at1[kind] / at1[REFERENCE]
        verdict = ("trained (at most half)" if ratio <= TRAINED else
                   "NOT trained at this preset: above half, so this preset cannot test the paper's claim about it")
        lines.append(f"{kind}: held-out error at h = 1 is {ratio:.2f} x copying the last frame: {verdict}.")
    return "\n".join(lines)


@torch.no_grad()
def examples(nets: Mapping[str, FrameNet], data: FrameDataset, starts: torch.Tensor, rows: int, horizon: int,
             device: torch.device, seed: int) -> dict[str, Any]:
    """Example rows for Fig. 6: input frame, true frame h steps on, both models' h-step predictions.

    Drawn at random (seeded) among the evaluated start states whose frame h steps on has the
    ball in play, so each row shows a ball to predict.
    """
    ball = data.objects[:, 3]
    pool = starts[(ball[starts + horizon] == 1)]
    pool = pool if len(pool) >= rows else starts
    pick = pool[torch.from_numpy(np.sort(np.random.default_rng([seed, 6]).choice(len(pool), min(rows, len(pool)),
                                                                                 replace=False)))]
    frames, actions, targets = (t.to(device) for t in data.batch(pick, horizon))
    preds = predictions(nets, frames, actions)
    to_np = lambda x: x.cpu().numpy()  # noqa: E731
    return {"start": to_np(pick), "horizon": horizon, "input": to_np(frames[:, -1].float() / 255.0),
            "true": to_np(targets[:, -1].float() / 255.0),
            **{kind: to_np(preds[kind][:, -1]) for kind in MODELS}}


def train_both(data: FrameDataset, p, device: torch.device, progress: bool = True,
               held_out: FrameDataset | None = None) -> tuple[dict[str, FrameNet], dict[str, TrainResult]]:
    """Train (or load) the one-step and the multi-step model under the same budget, each with its
    held-out learning curve when ``held_out`` is given."""
    nets, results = {}, {}
    for kind in MODELS:
        nets[kind], results[kind] = train(kind, data, p, device, progress=progress, held_out=held_out)
    return nets, results


def size_table(p, paper: Mapping[str, Any]) -> pd.DataFrame:
    """This run's data and model sizes beside the paper preset's (what a smaller preset shrinks)."""
    names = ["episodes", "test_episodes", "max_episode_steps", "frame_size", "grayscale", "history",
             "max_horizon", "target", "residual_blocks", "unit_size", "latent_size", "final_conv_size", "batch_size",
             "lr", "train_steps"]
    return pd.DataFrame([{"parameter": n, "paper preset": paper[n], "this run": getattr(p, n),
                          "same": paper[n] == getattr(p, n)} for n in names])


# --------------------------------------------------------------------------------------------
# The notebook's parameters
# --------------------------------------------------------------------------------------------
def record_config(p) -> RecordConfig:
    """The recording parameters of a resolved notebook run (train and held-out together)."""
    return RecordConfig(episodes=p.episodes + p.test_episodes, max_episode_steps=p.max_episode_steps,
                        epsilon=p.epsilon, frame_skip=p.frame_skip, sticky_prob=p.sticky_prob,
                        frame_size=p.frame_size, grayscale=p.grayscale, seed=p.seed)


_A = ATARI_APPENDIX
SPEC = NotebookSpec(
    name="03_breakout",
    title="Atari Breakout: one-step vs multi-step frame prediction (paper Figs. 5-6)",
    params=(
        Param("episodes", "int", "training episodes recorded (the paper: 100)", minimum=1),
        Param("test_episodes", "int", "held-out episodes recorded besides them", minimum=1),
        Param("max_episode_steps", "int", "cap on an episode's steps; None: play to game over",
              minimum=1, nullable=True),
        Param("epsilon", "float", "ε of the ε-greedy controller that records the data", minimum=0),
        Param("frame_skip", "int", "emulator frames per step (v5 default 4)", minimum=1),
        Param("sticky_prob", "float", "sticky-action probability (v5 default 0.25; ours 0)", minimum=0),
        Param("frame_size", "str", "frame height x width after area resizing", FRAME_SIZES),
        Param("grayscale", "bool", "one luminance channel instead of RGB"),
        Param("history", "int", "stacked input frames (Oh et al.: 4)", minimum=1),
        Param("max_horizon", "int", "n: steps predicted ahead", minimum=1),
        Param("target", "str", "decoder output: the frame (absolute, Oh et al.) or its change from "
                               "the last input frame (delta)", TARGETS),
        Param("residual_blocks", "int", "down- and up-sampling residual blocks (paper: 4)", minimum=1),
        Param("unit_size", "int", "residual unit channels (paper: 128)", minimum=1),
        Param("latent_size", "int", "latent and gate factors (paper: 2048)", minimum=1),
        Param("final_conv_size", "int", "channels of the last up-sampling block (paper: 32)", minimum=1),
        Param("batch_size", "int", "start states per horizon per update: an update holds "
                                   "batch_size x max_horizon (paper: 4)", minimum=1),
        Param("lr", "float", "Adam step size, the same for both models (paper: 1e-4)", minimum=0),
        Param("train_steps", "int", "updates per model, the same for both", minimum=1),
        Param("eval_starts", "int", "held-out start states evaluated (evenly spaced)", minimum=1),
        Param("random_episodes", "int", "episodes of the random policy and controller scored", minimum=1),
        Param("example_rows", "int", "example rows in the Fig. 6 panel", minimum=1),
        Param("device", "str", "where the models train; auto: cuda if available", DEVICES),
        Param("retrain", "bool", "train again even if a checkpoint with these parameters exists"),
        Param("rebuild_data", "bool", "record again if the cache was made with other parameters"),
    ),
    presets={
        "smoke": dict(seed=0, episodes=2, test_episodes=1, max_episode_steps=120, epsilon=0.05,
                      frame_skip=4, sticky_prob=0.0, frame_size="32x32", grayscale=True, history=4,
                      max_horizon=4, target="delta", residual_blocks=3, unit_size=8, latent_size=64,
                      final_conv_size=8, batch_size=1, lr=5e-4, train_steps=20, eval_starts=24,
                      random_episodes=2, example_rows=2, device="auto", retrain=False, rebuild_data=False),
        "quick": dict(seed=0, episodes=10, test_episodes=4, max_episode_steps=2000, epsilon=0.05,
                      frame_skip=4, sticky_prob=0.0, frame_size="64x64", grayscale=True, history=4,
                      max_horizon=10, target="delta", residual_blocks=3, unit_size=16, latent_size=512,
                      final_conv_size=8, batch_size=1, lr=5e-4, train_steps=5000, eval_starts=400,
                      random_episodes=10, example_rows=2, device="auto", retrain=False, rebuild_data=False),
        "paper": dict(seed=0, episodes=100, test_episodes=10, max_episode_steps=None, epsilon=0.05,
                      frame_skip=4, sticky_prob=0.0, frame_size="210x160", grayscale=False, history=4,
                      max_horizon=10, target="absolute", residual_blocks=_A.down_sampling_residual_blocks,
                      unit_size=_A.residual_unit_size, latent_size=_A.latent_size,
                      final_conv_size=_A.final_conv_size, batch_size=_A.batch_size, lr=_A.adam_lr,
                      train_steps=200_000, eval_starts=5000, random_episodes=30, example_rows=2,
                      device="auto", retrain=False, rebuild_data=False),
    },
)


def check_params(p) -> None:
    """Checks that span parameters (SPEC checks each alone); raises ParameterError."""
    if p.sticky_prob > 1:
        raise ParameterError(f"parameter 'sticky_prob' = {p.sticky_prob!r} is not allowed: expected a "
                             "probability in [0, 1]")
    if p.epsilon > 1:
        raise ParameterError(f"parameter 'epsilon' = {p.epsilon!r} is not allowed: expected a "
                             "probability in [0, 1]")
    if p.max_episode_steps is not None and p.max_episode_steps < p.history + p.max_horizon:
        raise ParameterError(f"parameter 'max_episode_steps' = {p.max_episode_steps!r} is not allowed: "
                             f"expected >= history + max_horizon = {p.history + p.max_horizon}")


def train_test(data: EpisodeData, p) -> tuple[FrameDataset, FrameDataset]:
    """The training and held-out datasets, split by whole episodes (seeded by ``p.seed``)."""
    train_ids, test_ids = split_episodes(data.n_episodes, p.test_episodes, p.seed)
    return (FrameDataset(data, train_ids, p.history, p.max_horizon),
            FrameDataset(data, test_ids, p.history, p.max_horizon))


def score_table(data: EpisodeData, p) -> pd.DataFrame:
    """Mean score per episode: the ε-greedy controller (the recorded episodes) against random play.

    The random policy plays ``p.random_episodes`` episodes under the same settings and step cap.
    """
    cfg = record_config(p)
    random = policy_scores("random", p.random_episodes, cfg, seed=p.seed)
    rows = [("controller (ε-greedy, recorded data)", data.scores, data.lengths()),
            ("uniform random", random, None)]
    return pd.DataFrame([{"policy": name, "episodes": len(s), "mean_score": float(np.mean(s)),
                          "std_score": float(np.std(s)), "min_score": float(np.min(s)),
                          "max_score": float(np.max(s)),
                          "mean_steps": float(np.mean(lengths)) if lengths is not None else np.nan}
                         for name, s, lengths in rows])
