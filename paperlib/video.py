"""Action-conditional frame models after Oh et al. (2015): one-step and multi-step, their training and evaluation."""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pandas as pd
import torch
import torch.nn as nn
import torch.nn.functional as F
import tqdm

from .breakout import N_ACTIONS, FrameDataset
from .config import ATARI_APPENDIX, TARGETS, ParameterError
from .results import save_torch

MODELS: tuple[str, ...] = ("one_step", "multi_step")
REFERENCE = "copy_last"  # predicts that nothing moves: the error a model has to beat


# --------------------------------------------------------------------------------------------
# Architecture
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FrameModelConfig:
    """Sizes of one frame model. ``horizons`` = number of action layers: 1 is the one-step model."""

    frame_shape: tuple[int, int, int]  # (C, H, W)
    history: int = 4
    n_actions: int = N_ACTIONS
    horizons: int = 1
    blocks: int = ATARI_APPENDIX.down_sampling_residual_blocks
    unit: int = ATARI_APPENDIX.residual_unit_size
    latent: int = ATARI_APPENDIX.latent_size
    final_conv: int = ATARI_APPENDIX.final_conv_size
    # "absolute": the decoder outputs the frame (Oh et al.); "delta": it outputs the change from
    # the last input frame, so an untrained model starts as "copy the last frame".
    target: str = "absolute"

    def sizes(self) -> list[tuple[int, int]]:
        """Spatial size at the input and after each down-sampling block (stride 2, 'same' padding)."""
        sizes = [tuple(self.frame_shape[1:])]
        for _ in range(self.blocks):
            h, w = sizes[-1]
            sizes.append(((h + 1) // 2, (w + 1) // 2))
        return sizes


def paper_config(horizons: int, frame_shape: tuple[int, int, int] = (3, 210, 160)) -> FrameModelConfig:
    """The appendix's Table 2 sizes on Oh et al.'s 210x160 RGB frames."""
    return FrameModelConfig(frame_shape=frame_shape, horizons=horizons)


class DownBlock(nn.Module):
    """Residual block that halves the resolution: two 3x3 convs beside a strided 1x1 projection."""

    def __init__(self, c_in: int, c_out: int):
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride=2, padding=1)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, padding=1)
        self.skip = nn.Conv2d(c_in, c_out, 1, stride=2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.conv2(F.relu(self.conv1(x))) + self.skip(x))


class UpBlock(nn.Module):
    """Residual block that doubles the resolution: a 3x3 deconv and a conv beside an upsampled 1x1."""

    def __init__(self, c_in: int, c_out: int):
        super().__init__()
        self.deconv = nn.ConvTranspose2d(c_in, c_out, 3, stride=2, padding=1)
        self.conv = nn.Conv2d(c_out, c_out, 3, padding=1)
        self.skip = nn.Conv2d(c_in, c_out, 1)

    def forward(self, x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        main = self.conv(F.relu(self.deconv(x, output_size=size)))
        # A 1x1 conv commutes with nearest upsampling: apply it at the low resolution, 4x cheaper.
        return F.relu(main + F.interpolate(self.skip(x), size=size, mode="nearest"))


class Encoder(nn.Module):
    """Stacked frames -> latent h (conv encoder + fully connected layer, Oh et al.)."""

    def __init__(self, cfg: FrameModelConfig):
        super().__init__()
        c_in = cfg.history * cfg.frame_shape[0]
        self.blocks = nn.ModuleList(DownBlock(c_in if i == 0 else cfg.unit, cfg.unit) for i in range(cfg.blocks))
        h, w = cfg.sizes()[-1]
        self.fc = nn.Linear(cfg.unit * h * w, cfg.latent)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for block in self.blocks:
            x = block(x)
        return F.relu(self.fc(x.flatten(1)))


class Decoder(nn.Module):
    """Latent -> frame: fully connected back to the feature map, up-sampling blocks, final conv."""

    def __init__(self, cfg: FrameModelConfig):
        super().__init__()
        self.sizes = cfg.sizes()
        self.unit = cfg.unit
        h, w = self.sizes[-1]
        self.fc = nn.Linear(cfg.latent, cfg.unit * h * w)
        self.blocks = nn.ModuleList(UpBlock(cfg.unit, cfg.final_conv if i == cfg.blocks - 1 else cfg.unit)
                                    for i in range(cfg.blocks))
        self.out = nn.Conv2d(cfg.final_conv, cfg.frame_shape[0], 3, padding=1)  # no output nonlinearity

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        h, w = self.sizes[-1]
        x = F.relu(self.fc(z)).view(-1, self.unit, h, w)
        for i, block in enumerate(self.blocks):
            x = block(x, self.sizes[-2 - i])
        return self.out(x)


class ActionGate(nn.Module):
    """Multiplicative action transformation h_dec = W_dec((W_enc h) ⊙ (W_a^l a_{0:l})) + b.

    Oh et al.'s gate with one action layer per horizon l = 1..n: the paper's "n distinct linear
    layers". Layer l reads the one-hot actions a_0..a_{l-1} concatenated (the zero-padded n-slot
    encoding with the always-zero slots dropped, which changes nothing for a linear layer), so
    the multi-step model is n distinct functions T^l(s, a_0..a_{l-1}) sharing encoder and decoder.
    """

    def __init__(self, cfg: FrameModelConfig):
        super().__init__()
        self.n_actions = cfg.n_actions
        self.enc = nn.Linear(cfg.latent, cfg.latent, bias=False)
        self.dec = nn.Linear(cfg.latent, cfg.latent)
        self.action = nn.ModuleList(nn.Linear(l * cfg.n_actions, cfg.latent, bias=False)
                                    for l in range(1, cfg.horizons + 1))

    def forward(self, h: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """h (B, latent), actions (B, L) -> (B, L, latent): one gated code per horizon l <= L."""
        factors = self.enc(h)
        onehot = F.one_hot(actions, self.n_actions).to(h.dtype)
        out = [self.dec(factors * self.action[l - 1](onehot[:, :l].flatten(1)))
               for l in range(1, actions.shape[1] + 1)]
        return torch.stack(out, 1)

    def at(self, h: torch.Tensor, actions: torch.Tensor, horizon: torch.Tensor) -> torch.Tensor:
        """Like forward, but one horizon per sample: sample i gets layer horizon[i] -> (B, latent)."""
        factors = self.enc(h)
        onehot = F.one_hot(actions, self.n_actions).to(h.dtype)
        out = torch.empty_like(factors)
        for l in horizon.unique().tolist():
            rows = horizon == l
            out[rows] = self.dec(factors[rows] * self.action[l - 1](onehot[rows, :l].flatten(1)))
        return out


class FrameNet(nn.Module):
    """f(s_{t-k+1..t}, a_t..a_{t+L-1}) -> predicted s_{t+1..t+L} (normalised), L <= horizons.

    The forward pass sees only the start frames and the actions, never a future or predicted
    frame: with horizons = n this is the multi-step model; the one-step model is the same network
    with horizons = 1, rolled out by :func:`rollout`.
    """

    def __init__(self, cfg: FrameModelConfig, mean_frame: torch.Tensor | None = None):
        super().__init__()
        self.cfg = cfg
        # Shared layers first, so both models start from the same encoder/decoder weights.
        self.encoder = Encoder(cfg)
        self.decoder = Decoder(cfg)
        self.gate = ActionGate(cfg)
        self.register_buffer("mean", mean_frame if mean_frame is not None else torch.zeros(cfg.frame_shape))
        if cfg.target not in TARGETS:
            raise ParameterError(f"parameter 'target' = {cfg.target!r} is not allowed: expected one of {list(TARGETS)}")
        if cfg.target == "delta":
            nn.init.zeros_(self.decoder.out.weight)
            nn.init.zeros_(self.decoder.out.bias)

    def forward(self, frames: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        if actions.shape[1] > self.cfg.horizons:
            raise ValueError(f"{actions.shape[1]} actions given to a model with {self.cfg.horizons} action layers")
        B, k = frames.shape[:2]
        z = self.gate(self.encoder(frames.flatten(1, 2)), actions)
        out = self.decoder(z.flatten(0, 1)).view(B, actions.shape[1], *self.cfg.frame_shape)
        return out + frames[:, -1:] if self.cfg.target == "delta" else out

    def at(self, frames: torch.Tensor, actions: torch.Tensor, horizon: torch.Tensor) -> torch.Tensor:
        """The prediction for horizon[i] steps ahead of sample i only, (B, C, H, W) (for training)."""
        if int(horizon.max()) > self.cfg.horizons:
            raise ValueError(f"horizon {int(horizon.max())} asked of a model with {self.cfg.horizons} action layers")
        out = self.decoder(self.gate.at(self.encoder(frames.flatten(1, 2)), actions, horizon))
        return out + frames[:, -1] if self.cfg.target == "delta" else out

    # Oh et al.: inputs and targets are pixels / 255 minus the per-pixel mean image.
    def normalise(self, frames_u8: torch.Tensor) -> torch.Tensor:
        return frames_u8.float() / 255.0 - self.mean

    def to_pixels(self, y: torch.Tensor) -> torch.Tensor:
        return (y + self.mean).clamp(0.0, 1.0)


@torch.no_grad()
def predict_multi(net: FrameNet, frames_u8: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """Multi-step predictions for l = 1..L in pixels [0, 1], straight from the start frames."""
    return net.to_pixels(net(net.normalise(frames_u8), actions))


@torch.no_grad()
def rollout(net: FrameNet, frames_u8: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """One-step rollout: predict s_{t+1}, push it onto the frame stack, repeat (pixels [0, 1]).

    Each fed-back frame is clipped to the valid pixel range first, a free repair that can only
    help the baseline.
    """
    x = net.normalise(frames_u8)
    out = []
    for i in range(actions.shape[1]):
        pixels = net.to_pixels(net(x, actions[:, i:i + 1])[:, 0])
        out.append(pixels)
        x = torch.cat([x[:, 1:], (pixels - net.mean)[:, None]], 1)
    return torch.stack(out, 1)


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
    loaded: bool = False  # True when read from a checkpoint instead of trained now


def train(kind: str, data: FrameDataset, p, device: torch.device, progress: bool = True,
          checkpoint: str | Path | None = None) -> tuple[FrameNet, TrainResult]:
    """Train the ``one_step`` or ``multi_step`` model on ``data`` by mean squared error.

    Both models do ``p.train_steps`` Adam updates at ``p.lr`` on B·n start states each (B =
    ``p.batch_size``), one target frame per start state, so each update costs the same and sees as
    many distinct states. The one-step model's target is always the next frame (the paper's
    baseline: 1-step transitions only). The multi-step model's horizons are dealt round-robin,
    l = 1..n, so every batch holds every horizon B times and its loss weighs them equally.
    A checkpoint made with the same parameters is loaded instead unless ``p.retrain``.
    """
    cfg = model_config(kind, p, data.frame_shape)
    n = p.max_horizon
    batch_starts = p.batch_size * n
    horizon = torch.ones(batch_starts, dtype=torch.long) if kind == "one_step" else \
        torch.arange(batch_starts) % n + 1
    key = {"kind": kind, "config": asdict(cfg), "data": data.source, "episodes": data.episodes,
           "steps": p.train_steps, "batch_starts": batch_starts, "horizons": horizon.tolist(), "lr": p.lr,
           "seed": p.seed}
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
    if device.type == "cuda":
        torch.cuda.synchronize()
    seconds = time.perf_counter() - start
    result = TrainResult(kind=kind, steps=p.train_steps, batch_starts=batch_starts, target_frames=batch_starts,
                         seconds=seconds, frames_per_second=p.train_steps * batch_starts / seconds,
                         device=str(device), losses=losses.cpu().tolist())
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
    """Per-sample held-out error: one row per (model, start, horizon), mse per pixel in [0, 1]²."""
    for net in nets.values():
        net.eval()
    rows = []
    n = data.horizon
    for chunk in tqdm.tqdm(starts.split(batch), desc="evaluating", unit="batch", disable=not progress):
        frames, actions, targets = (t.to(device) for t in data.batch(chunk))
        truth = targets.float() / 255.0
        for kind, pred in predictions(nets, frames, actions).items():
            mse = ((pred - truth) ** 2).flatten(2).mean(-1).cpu().numpy()  # (B, n)
            for l in range(n):
                rows.append(pd.DataFrame({"model": kind, "start": chunk.numpy(),
                                          "episode": data.episode[chunk].numpy(), "horizon": l + 1,
                                          "mse": mse[:, l]}))
    return pd.concat(rows, ignore_index=True)


def summarise(samples: pd.DataFrame) -> pd.DataFrame:
    """Per (model, horizon): mean mse over held-out samples, its standard error, the count."""
    g = samples.groupby(["model", "horizon"], sort=False)["mse"]
    out = g.agg(mse="mean", sem="sem", count="count").reset_index()
    order = {m: i for i, m in enumerate((*MODELS, REFERENCE))}
    return out.sort_values(["model", "horizon"], key=lambda c: c.map(order) if c.name == "model" else c,
                           ignore_index=True)


def episode_errors(samples: pd.DataFrame) -> pd.DataFrame:
    """Per held-out episode, model and horizon: the mean error over the episode's start states. Start
    states of one episode share its frames, so the claims resample episodes, not start states."""
    return samples.groupby(["episode", "model", "horizon"], as_index=False)["mse"].mean()


def training_summary(results: Mapping[str, TrainResult]) -> str:
    """A sentence per model on how far its training error fell (first 10% vs last 5% of updates).

    Both models start at (delta target) or pass through a plateau where they predict "nothing moves";
    a fall of under 10% means the model has barely left it, and its results say little.
    """
    lines = []
    for kind, r in results.items():
        first = float(np.mean(r.losses[:max(1, r.steps // 10)]))
        last = float(np.mean(r.losses[-max(1, r.steps // 20):]))
        drop = 1 - last / first
        verdict = ("has barely left its starting plateau" if drop < 0.10 else "learned well past its start")
        lines.append(f"{kind}: training MSE {first:.3g} (first 10% of updates) -> {last:.3g} (last 5%), "
                     f"a {100 * drop:.0f}% fall: it {verdict}.")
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


def train_both(data: FrameDataset, p, device: torch.device, progress: bool = True
               ) -> tuple[dict[str, FrameNet], dict[str, TrainResult]]:
    """Train (or load) the one-step and the multi-step model under the same budget."""
    nets, results = {}, {}
    for kind in MODELS:
        nets[kind], results[kind] = train(kind, data, p, device, progress=progress)
    return nets, results


def size_table(p, paper: Mapping[str, Any]) -> pd.DataFrame:
    """This run's data and model sizes beside the paper preset's (what a smaller preset shrinks)."""
    names = ["episodes", "test_episodes", "max_episode_steps", "frame_size", "grayscale", "history",
             "max_horizon", "target", "residual_blocks", "unit_size", "latent_size", "final_conv_size", "batch_size",
             "lr", "train_steps"]
    return pd.DataFrame([{"parameter": n, "paper preset": paper[n], "this run": getattr(p, n),
                          "same": paper[n] == getattr(p, n)} for n in names])
