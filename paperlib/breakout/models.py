"""Frame models after Oh et al. (2015): the one-step and multi-step networks, an ensemble of seeds, rollouts."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch.func import functional_call, stack_module_state, vmap

from ..config import ATARI_APPENDIX, TARGETS, ParameterError

# --------------------------------------------------------------------------------------------
# Architecture
# --------------------------------------------------------------------------------------------
DELTA_OUT_SCALE = 0.1  # the delta decoder's last layer: PyTorch's default init times this
ARCHITECTURE = 2  # bumped when a change to the networks makes earlier checkpoints wrong (2: linear last up-block)


@dataclass(frozen=True)
class FrameModelConfig:
    """Sizes of one frame model. ``horizons`` = number of action layers: 1 is the one-step model."""

    frame_shape: tuple[int, int, int]  # (C, H, W)
    history: int = 4
    n_actions: int = 4  # Breakout's minimal action set
    horizons: int = 1
    blocks: int = ATARI_APPENDIX.down_sampling_residual_blocks
    unit: int = ATARI_APPENDIX.residual_unit_size
    latent: int = ATARI_APPENDIX.latent_size
    final_conv: int = ATARI_APPENDIX.final_conv_size
    # "absolute": the decoder outputs the frame (Oh et al.); "delta": it outputs the change from
    # the last input frame, so an untrained model starts near "copy the last frame".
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
    """Residual block that doubles the resolution: a 3x3 deconv and a conv beside an upsampled 1x1.

    ``out_relu=False`` leaves the sum linear (the decoder's last block, which feeds the linear
    output layer)."""

    def __init__(self, c_in: int, c_out: int, out_relu: bool = True):
        super().__init__()
        self.deconv = nn.ConvTranspose2d(c_in, c_out, 3, stride=2, padding=1)
        self.conv = nn.Conv2d(c_out, c_out, 3, padding=1)
        self.skip = nn.Conv2d(c_in, c_out, 1)
        self.out_relu = out_relu

    def forward(self, x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        main = self.conv(F.relu(self.deconv(x, output_size=size)))
        # A 1x1 conv commutes with nearest upsampling: apply it at the low resolution, 4x cheaper.
        out = main + F.interpolate(self.skip(x), size=size, mode="nearest")
        return F.relu(out) if self.out_relu else out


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
        # The last block has no output ReLU. With one, its few channels (final_conv) could all go
        # silent on every input, and then no gradient reaches any layer: the model froze at
        # "nothing moves" (tuning seeds, quick preset, step size 2e-3: on 2 of 3 seeds at most 0.5%
        # of that block's units were ever positive on 64 training windows, and the gradient of the
        # encoder's fully connected layer had a norm of at most 3e-10, against 1.5e-5 on the seed
        # that learned). Its linear skip path always passes gradient back; Oh et al.'s decoder
        # likewise ends without a nonlinearity.
        last = cfg.blocks - 1
        self.blocks = nn.ModuleList(
            UpBlock(cfg.unit, cfg.final_conv if i == last else cfg.unit, out_relu=i < last) for i in range(cfg.blocks)
        )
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
        self.action = nn.ModuleList(
            nn.Linear(l * cfg.n_actions, cfg.latent, bias=False) for l in range(1, cfg.horizons + 1)
        )

    def _action_weights(self, slots: int) -> torch.Tensor:
        """Layers 1..n as one (n, latent, slots·A) tensor, layer l zero beyond its l slots.

        The zeros add exactly nothing, so each horizon still sees only its own prefix, and one
        tensor expression serves every horizon (no data-dependent indexing, so it runs under vmap).
        """
        width = slots * self.n_actions
        return torch.stack(
            [F.pad(layer.weight[:, :width], (0, width - min(width, layer.weight.shape[1]))) for layer in self.action]
        )

    def forward(self, h: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """h (B, latent), actions (B, L) -> (B, L, latent): one gated code per horizon l <= L."""
        L = actions.shape[1]
        onehot = F.one_hot(actions, self.n_actions).to(h.dtype).flatten(1)  # (B, L·A)
        action_factors = torch.einsum("lkj,bj->blk", self._action_weights(L)[:L], onehot)
        return self.dec(self.enc(h)[:, None] * action_factors)

    def at(self, h: torch.Tensor, actions: torch.Tensor, horizon: torch.Tensor) -> torch.Tensor:
        """Like forward, but one horizon per sample: sample i gets layer horizon[i] -> (B, latent)."""
        onehot = F.one_hot(actions, self.n_actions).to(h.dtype).flatten(1)
        action_factors = torch.einsum("bkj,bj->bk", self._action_weights(actions.shape[1])[horizon - 1], onehot)
        return self.dec(self.enc(h) * action_factors)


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
            # Small, not zero: an untrained model is close to "nothing moves" but its earlier layers get
            # gradient. A zero last layer passes none back, and the one-step model's 1-step targets (a few
            # changed pixels) never pulled it off that point (tuning seed 1000, 1,500 updates: held-out
            # h = 1 error 1.00x copying the last frame with zero init, 0.93x with this one).
            with torch.no_grad():
                self.decoder.out.weight.mul_(DELTA_OUT_SCALE)
            nn.init.zeros_(self.decoder.out.bias)

    def forward(self, frames: torch.Tensor, actions: torch.Tensor, horizon: torch.Tensor | None = None) -> torch.Tensor:
        """Predictions l = 1..L steps ahead (B, L, C, H, W), normalised; with ``horizon`` (B,), only
        the prediction horizon[i] steps ahead of sample i, (B, C, H, W) (what training regresses)."""
        # ``horizon`` is not read back to check it (no host synchronisation per update): it indexes
        # the action layers, and each must be at most actions.shape[1].
        if actions.shape[1] > self.cfg.horizons:
            raise ValueError(f"{actions.shape[1]} actions given to a model with {self.cfg.horizons} action layers")
        h = self.encoder(frames.flatten(1, 2))
        if horizon is None:
            B, L = actions.shape
            out = self.decoder(self.gate(h, actions).flatten(0, 1)).view(B, L, *self.cfg.frame_shape)
            last = frames[:, -1:]
        else:
            out, last = self.decoder(self.gate.at(h, actions, horizon)), frames[:, -1]
        return out + last if self.cfg.target == "delta" else out

    # Oh et al.: inputs and targets are pixels / 255 minus the per-pixel mean image.
    def normalise(self, frames_u8: torch.Tensor) -> torch.Tensor:
        return frames_u8.float() / 255.0 - self.mean

    def to_pixels(self, y: torch.Tensor) -> torch.Tensor:
        return (y + self.mean).clamp(0.0, 1.0)


class FrameEnsemble(nn.Module):
    """Independent frame models of one config, one per seed, trained in lockstep.

    The members' weights are stacked on a leading dimension (mbrl-lib's ensembles) and one
    :class:`FrameNet` forward runs for all of them under ``torch.func.vmap``, so the seeds of an
    experiment are a batch dimension. Member i is initialised exactly as ``FrameNet`` is after
    ``torch.manual_seed(seeds[i])``; the caller's random state is left as it was. Inputs and
    outputs carry the member dimension first: frames (S, B, k, C, H, W), actions (S, B, L).
    """

    def __init__(self, cfg: FrameModelConfig, seeds: list[int], mean_frame: torch.Tensor | None = None):
        super().__init__()
        if not seeds:
            raise ParameterError("parameter 'seeds' = [] is not allowed: expected at least one seed")
        self.cfg, self.seeds = cfg, [int(s) for s in seeds]
        nets = []
        for seed in self.seeds:
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(seed)
                nets.append(FrameNet(cfg, mean_frame))
        params, _ = stack_module_state(nets)
        self.names = list(params)
        self.weights = nn.ParameterList(nn.Parameter(v.detach()) for v in params.values())
        self.register_buffer("mean", nets[0].mean.clone())
        self._template = [nets[0].to("meta")]  # a list: the template's (meta) weights are not this module's

    def __len__(self) -> int:
        return len(self.seeds)

    def forward(self, frames: torch.Tensor, actions: torch.Tensor, horizon: torch.Tensor | None = None) -> torch.Tensor:
        """:meth:`FrameNet.forward` for every member: frames (S, B, k, C, H, W) normalised, actions
        (S, B, L) -> (S, B, L, C, H, W); with ``horizon`` (B,), shared by the members, (S, B, C, H, W)."""
        template = self._template[0]

        def one(weights, frames, actions):
            return functional_call(template, dict(zip(self.names, weights)), (frames, actions, horizon))

        return vmap(one)(tuple(self.weights), frames, actions)

    normalise = FrameNet.normalise
    to_pixels = FrameNet.to_pixels

    def member(self, i: int) -> FrameNet:
        """Member i as a plain :class:`FrameNet` (a copy of its weights)."""
        net = FrameNet(self.cfg, self.mean.detach().cpu().clone())
        net.load_state_dict({**{n: w[i].detach().cpu() for n, w in zip(self.names, self.weights)}, "mean": net.mean})
        return net.to(self.mean.device)


FrameModel = FrameNet | FrameEnsemble


@torch.no_grad()
def predict_multi(net: FrameModel, frames_u8: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """Multi-step predictions for l = 1..L in pixels [0, 1], straight from the start frames."""
    return net.to_pixels(net(net.normalise(frames_u8), actions))


@torch.no_grad()
def rollout(net: FrameModel, frames_u8: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """One-step rollout: predict s_{t+1}, push it onto the frame stack, repeat (pixels [0, 1]).

    Each fed-back frame is clipped to the valid pixel range first, a free repair that can only
    help the baseline. Frames are (..., k, C, H, W) and actions (..., L): a FrameEnsemble's member
    dimension passes through.
    """
    x = net.normalise(frames_u8)
    out = []
    for i in range(actions.shape[-1]):
        pixels = net.to_pixels(net(x, actions[..., i : i + 1])[..., 0, :, :, :])
        out.append(pixels)
        x = torch.cat([x[..., 1:, :, :, :], (pixels - net.mean).unsqueeze(-4)], -4)
    return torch.stack(out, -4)
