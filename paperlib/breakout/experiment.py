"""The Breakout experiment of notebook 03 (paper Figs. 5-6): its parameters, training both frame models, evaluation."""

from __future__ import annotations

import math
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pandas as pd
import torch
import tqdm

from ..config import (
    ATARI_APPENDIX,
    DEVICES,
    TARGETS,
    NotebookParams,
    NotebookSpec,
    Param,
    ParameterError,
    torch_threads,
)
from ..config import resolve_device as config_resolve_device
from ..evidence import claims
from ..evidence.claims.breakout import TRAINED, trained_table
from ..evidence.stats import CURVE_RESAMPLES, interval_table
from ..util.results import save_torch
from ..util.rng import RunStreams, run_seeds
from .data import (
    FRAME_SIZES,
    N_ACTIONS,
    EpisodeData,
    FrameDataset,
    RecordConfig,
    policy_scores,
    split_episodes,
)
from .models import ARCHITECTURE, DELTA_OUT_SCALE, FrameEnsemble, FrameModelConfig, predict_multi, rollout
from .objects import position_errors

MODELS: tuple[str, ...] = ("one_step", "multi_step")
REFERENCE = "copy_last"  # predicts that nothing moves: the error a model has to beat


@dataclass(frozen=True, kw_only=True)
class BreakoutParams(NotebookParams):
    """The parameters of a run of 03_breakout (``SPEC``), resolved and validated."""

    episodes: int
    test_episodes: int
    max_episode_steps: int | None
    epsilon: float
    frame_skip: int
    sticky_prob: float
    frame_size: str
    grayscale: bool
    history: int
    max_horizon: int
    target: str
    residual_blocks: int
    unit_size: int
    latent_size: int
    final_conv_size: int
    batch_size: int
    lr: float
    train_steps: int
    seeds: int
    eval_starts: int
    random_episodes: int
    example_rows: int
    device: str
    retrain: bool
    rebuild_data: bool


def model_config(kind: str, p: BreakoutParams, frame_shape: tuple[int, int, int]) -> FrameModelConfig:
    """The config of the ``one_step`` or ``multi_step`` model for resolved notebook parameters."""
    if kind not in MODELS:
        raise ParameterError(f"parameter 'kind' = {kind!r} is not allowed: expected one of {list(MODELS)}")
    return FrameModelConfig(
        frame_shape=tuple(frame_shape),
        history=p.history,
        n_actions=N_ACTIONS,
        horizons=1 if kind == "one_step" else p.max_horizon,
        blocks=p.residual_blocks,
        unit=p.unit_size,
        latent=p.latent_size,
        final_conv=p.final_conv_size,
        target=p.target,
    )


# --------------------------------------------------------------------------------------------
# Training
# --------------------------------------------------------------------------------------------
def resolve_device(name: str) -> torch.device:
    """'auto' -> cuda if available, else cpu; 'cuda' without a GPU is a ParameterError (config.resolve_device)."""
    return torch.device(config_resolve_device(name))


def model_seeds(p: BreakoutParams) -> list[int]:
    """The training seeds of the reported models: ``p.seeds`` of them from base seed ``p.seed``."""
    return run_seeds(p.seed, p.seeds)


@dataclass
class TrainResult:
    """What training one kind of model (all its seeds at once) cost and how its loss went."""

    kind: str
    seeds: list[int]
    steps: int
    batch_starts: int  # start states per update and seed (the same for both models)
    target_frames: int  # frames regressed per update and seed (one per start state)
    seconds: float
    frames_per_second: float  # target frames regressed per second of training, all seeds together
    device: str
    threads: int  # intra-op threads it trained with
    losses: list[list[float]]  # training MSE (normalised units) of each update, one column per seed
    # Rows (update, seed, held-out mse at h = 1, mean over h = 1..n, the same two for copying the last
    # frame), measured CURVE_POINTS times during training on CURVE_STARTS held-out start states.
    held_out: list[list[float]] = field(default_factory=list)
    loaded: bool = False  # True when read from a checkpoint instead of trained now


CURVE_POINTS, CURVE_STARTS = 12, 48


@torch.no_grad()
def _held_out_point(
    model: FrameEnsemble, kind: str, data: FrameDataset, starts: torch.Tensor, device: torch.device
) -> list[list[float]]:
    frames, actions, targets = (t.to(device) for t in data.batch(starts))
    truth = targets.float() / 255.0
    model.eval()
    pred = predictions({kind: model}, frames, actions)
    model.train()
    mse = {k: ((v - truth) ** 2).flatten(-3).mean(-1) for k, v in pred.items()}  # (S, B, n); reference (B, n)
    ref = mse[REFERENCE]
    return [
        [seed, float(mse[kind][s, :, 0].mean()), float(mse[kind][s].mean()), float(ref[:, 0].mean()), float(ref.mean())]
        for s, seed in enumerate(model.seeds)
    ]


def train(
    kind: str,
    data: FrameDataset,
    p: BreakoutParams,
    device: torch.device,
    progress: bool = True,
    checkpoint: str | Path | None = None,
    held_out: FrameDataset | None = None,
    seeds: list[int] | None = None,
) -> tuple[FrameEnsemble, TrainResult]:
    """Train the ``one_step`` or ``multi_step`` model, one member per seed (``seeds``, else
    :func:`model_seeds`), by mean squared error.

    Both models do ``p.train_steps`` Adam updates at ``p.lr`` on B·n start states per seed each
    (B = ``p.batch_size``), one target frame per start state, so each update costs the same and
    sees as many distinct states. The one-step model's target is always the next frame (the
    paper's baseline: 1-step transitions only). The multi-step model's horizons are dealt
    round-robin, l = 1..n, so every batch holds every horizon B times and its loss weighs them
    equally. Each seed draws its own start states from its own counter-based stream and its loss
    is its own mean, so a member trains exactly as it would alone (Adam is elementwise).
    With ``held_out``, the held-out error at every horizon is measured ``CURVE_POINTS`` times
    during training (its time is not counted in the throughput). A checkpoint made with the same
    parameters is loaded instead unless ``p.retrain``.
    """
    cfg = model_config(kind, p, data.frame_shape)
    seeds = model_seeds(p) if seeds is None else [int(s) for s in seeds]
    n = p.max_horizon
    batch_starts = p.batch_size * n
    horizon = torch.ones(batch_starts, dtype=torch.long) if kind == "one_step" else torch.arange(batch_starts) % n + 1
    width = int(horizon.max())
    key = {
        "kind": kind,
        "config": asdict(cfg),
        "architecture": ARCHITECTURE,
        "delta_out_scale": DELTA_OUT_SCALE,
        "data": data.source,
        "episodes": data.episodes,
        "steps": p.train_steps,
        "batch_starts": batch_starts,
        "horizons": horizon.tolist(),
        "lr": p.lr,
        "seeds": seeds,
        "held_out": None if held_out is None else [held_out.episodes, CURVE_POINTS, CURVE_STARTS],
    }
    path = Path(checkpoint) if checkpoint is not None else Path(p.output_dir) / "checkpoints" / f"{kind}.pt"
    if path.exists() and not p.retrain:
        saved = torch.load(path, map_location=device, weights_only=True)
        if saved["key"] == _jsonable(key):
            model = FrameEnsemble(cfg, seeds).to(device)
            model.load_state_dict(saved["state"])
            return model.eval(), TrainResult(**dict(saved["result"], loaded=True))

    # The same seeds for both kinds: member i of each starts from the same shared-layer weights.
    model = FrameEnsemble(cfg, seeds, data.mean_frame()).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=p.lr)
    streams = RunStreams(seeds)
    S, rows = len(seeds), torch.arange(len(seeds) * batch_starts)
    horizon_dev = horizon.to(device)
    pixels = math.prod(data.frame_shape)
    losses = torch.zeros(p.train_steps, S, device=device)  # read back every 100 updates, not every one
    curve, curve_seconds = [], 0.0
    curve_at = {round(p.train_steps * (i + 1) / CURVE_POINTS) for i in range(CURVE_POINTS)}  # ends at the last
    curve_starts = eval_starts(held_out, CURVE_STARTS) if held_out is not None else None
    if device.type == "cuda":
        torch.cuda.synchronize()
    start = time.perf_counter()
    bar = tqdm.tqdm(
        range(p.train_steps), desc=f"training {kind} ({S} seeds)", unit="update", disable=not progress, mininterval=10.0
    )
    for step in bar:
        idx = data.starts[streams.bits("breakout-batch", step, shape=(batch_starts,)) % len(data.starts)]
        frames, actions, targets = data.batch(idx.flatten(), width)
        target = targets[rows, horizon.repeat(S) - 1]
        frames, actions, target = (
            t.to(device, non_blocking=True).view(S, batch_starts, *t.shape[1:]) for t in (frames, actions, target)
        )
        pred = model(model.normalise(frames), actions, horizon_dev)
        # Oh et al.'s loss: squared error summed over a frame's pixels, here averaged over the start
        # states, each member its own. Not the per-pixel mean: its gradients are 1/pixels as large and
        # sit at Adam's epsilon (1e-8), which then damps the update of every deep layer.
        per_seed = (pred - model.normalise(target)).square().flatten(2).sum(-1).mean(-1)
        opt.zero_grad(set_to_none=True)
        per_seed.sum().backward()
        opt.step()
        losses[step] = per_seed.detach() / pixels  # logged per pixel, comparable with the held-out error
        if step % 100 == 99:
            bar.set_postfix(mse=f"{losses[step - 99 : step + 1].mean().item():.5f}", refresh=False)
        if curve_starts is not None and step + 1 in curve_at:
            t0 = time.perf_counter()
            curve += [[step + 1, *row] for row in _held_out_point(model, kind, held_out, curve_starts, device)]
            curve_seconds += time.perf_counter() - t0
    if device.type == "cuda":
        torch.cuda.synchronize()
    seconds = time.perf_counter() - start - curve_seconds
    result = TrainResult(
        kind=kind,
        seeds=seeds,
        steps=p.train_steps,
        batch_starts=batch_starts,
        target_frames=batch_starts,
        seconds=seconds,
        frames_per_second=p.train_steps * batch_starts * S / seconds,
        device=str(device),
        threads=torch.get_num_threads(),
        losses=losses.cpu().tolist(),
        held_out=curve,
    )
    model.eval()
    save_torch({"key": _jsonable(key), "state": model.state_dict(), "result": asdict(result)}, path)
    return model, result


def _jsonable(obj: Any) -> Any:
    """Tuples -> lists, so a key compares equal after a save/load round trip."""
    if isinstance(obj, Mapping):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    return obj


def throughput_table(results: Mapping[str, TrainResult]) -> pd.DataFrame:
    """One row per model: seeds, updates, target frames per update and seed, seconds, frames/s (all
    seeds together), device and threads."""
    return pd.DataFrame(
        [
            {
                "model": r.kind,
                "seeds": len(r.seeds),
                "updates": r.steps,
                "target_frames_per_update_and_seed": r.target_frames,
                "seconds": round(r.seconds, 1),
                "frames_per_second": round(r.frames_per_second, 1),
                "device": r.device,
                "threads": r.threads,
                "from_checkpoint": r.loaded,
            }
            for r in results.values()
        ]
    )


# --------------------------------------------------------------------------------------------
# Evaluation on the held-out episodes
# --------------------------------------------------------------------------------------------
def eval_starts(data: FrameDataset, count: int) -> torch.Tensor:
    """``count`` start states spread evenly over the held-out windows (all of them if fewer)."""
    pos = np.unique(np.linspace(0, len(data.starts) - 1, min(count, len(data.starts))).round().astype(int))
    return data.starts[torch.from_numpy(pos)]


@torch.no_grad()
def predictions(
    models: Mapping[str, FrameEnsemble], frames: torch.Tensor, actions: torch.Tensor
) -> dict[str, torch.Tensor]:
    """Each model's predictions (S, B, n, C, H, W) in pixels, one per seed, for the executed action
    sequences of frames (B, k, C, H, W) and actions (B, n), which every seed gets; the reference "copy
    last frame" does not depend on a seed: (B, n, C, H, W)."""
    out = {}
    for kind, m in models.items():
        f, a = frames.expand(len(m), *frames.shape), actions.expand(len(m), *actions.shape)  # views, no copies
        out[kind] = rollout(m, f, a) if m.cfg.horizons == 1 else predict_multi(m, f, a)
    out[REFERENCE] = (frames[:, -1:].float() / 255.0).expand(-1, actions.shape[1], -1, -1, -1)
    return out


@torch.no_grad()
def evaluate(
    models: Mapping[str, FrameEnsemble],
    data: FrameDataset,
    starts: torch.Tensor,
    device: torch.device,
    batch: int = 64,
    progress: bool = True,
) -> pd.DataFrame:
    """Per-sample held-out error: one row per (seed, model, start, horizon): mse per pixel in [0, 1]²,
    and where the prediction puts the paddle and the ball against the true frame
    (``breakout.objects.position_errors``: native pixels). Every seed is evaluated on the same start
    states; copying the last frame does not depend on the seed and is computed once, then listed under
    every seed."""
    for m in models.values():
        m.eval()
    seeds = next(iter(models.values())).seeds
    rows = []
    n = data.horizon
    for chunk in tqdm.tqdm(starts.split(batch), desc="evaluating", unit="batch", disable=not progress):
        frames, actions, targets = (t.to(device) for t in data.batch(chunk))
        truth = (targets.float() / 255.0).cpu().numpy()
        for kind, p_kind in predictions(models, frames, actions).items():
            p_np = p_kind.cpu().numpy() if kind != REFERENCE else p_kind[None].cpu().numpy()
            # float64, as the CSV that the report reads back holds: the notebook's claims and the report's
            # then start from the same numbers.
            mse = ((p_np - truth) ** 2).reshape(*p_np.shape[:3], -1).mean(-1, dtype=np.float64)  # (S, B, n)
            for s in range(len(p_np)):
                for l in range(n):
                    objects = position_errors(p_np[s, :, l], truth[:, l])
                    for seed in seeds if kind == REFERENCE else [seeds[s]]:
                        rows.append(
                            pd.DataFrame(
                                {
                                    "seed": seed,
                                    "model": kind,
                                    "start": chunk.numpy(),
                                    "episode": data.episode[chunk].numpy(),
                                    "horizon": l + 1,
                                    "mse": mse[s, :, l],
                                    **objects,
                                }
                            )
                        )
    return pd.concat(rows, ignore_index=True)


# The per-episode columns of episode_errors.
METRICS = ("mse", "paddle_error", "ball_error", "ball_found_rate", "ball_shown_rate")


def episode_errors(samples: pd.DataFrame) -> pd.DataFrame:
    """Per seed, held-out episode, model and horizon, over the episode's start states: the mean pixel
    error, the mean paddle error, of the true frames showing a ball the fraction whose prediction puts
    it within ``breakout.objects.FOUND_WITHIN`` pixels (``ball_found_rate``) or shows one anywhere
    (``ball_shown_rate``), and the mean ball error where both show one. Start states of one episode
    share its frames, so the claims resample episodes, not start states."""
    g = samples.groupby(["seed", "episode", "model", "horizon"])
    out = g[["mse", "paddle_error", "ball_error"]].mean()
    balls = g["ball_in_true"].sum().replace(0, np.nan)
    out["ball_found_rate"] = g["ball_found"].sum() / balls
    out["ball_shown_rate"] = g["ball_shown"].sum() / balls
    return out.reset_index()


def seed_means(episodes: pd.DataFrame) -> pd.DataFrame:
    """``episode_errors`` averaged over the seeds: one row per (episode, model, horizon), the unit the
    intervals resample (every seed is evaluated on the same held-out episodes)."""
    return episodes.groupby(["episode", "model", "horizon"])[list(METRICS)].mean().reset_index()


def _model_order(df: pd.DataFrame) -> pd.DataFrame:
    order = {m: i for i, m in enumerate((*MODELS, REFERENCE))}
    return df.sort_values(
        ["model", "horizon"], key=lambda c: c.map(order) if c.name == "model" else c, ignore_index=True
    )


def summarise(episodes: pd.DataFrame) -> pd.DataFrame:
    """Per (model, horizon): held-out mse per pixel, the mean over held-out episodes of its mean over
    seeds, with a 95% bootstrap interval over episodes (``runs`` = episodes, ``seeds`` = seeds)."""
    out = interval_table(seed_means(episodes), ["model", "horizon"], "mse", resamples=CURVE_RESAMPLES)
    return _model_order(out.assign(seeds=episodes["seed"].nunique()))


def object_summary(episodes: pd.DataFrame) -> pd.DataFrame:
    """Per (model, horizon) and object metric: the mean over held-out episodes of the seeds' mean,
    with a 95% bootstrap interval over episodes (``runs`` = episodes, ``seeds`` = seeds)."""
    long = seed_means(episodes).melt(
        id_vars=["episode", "model", "horizon"],
        value_vars=["paddle_error", "ball_found_rate", "ball_error"],
        var_name="metric",
    )
    out = interval_table(long, ["metric", "model", "horizon"], "value", resamples=CURVE_RESAMPLES)
    return out.assign(seeds=episodes["seed"].nunique())


def training_summary(results: Mapping[str, TrainResult]) -> pd.DataFrame:
    """Per model and seed: training error over the first 10% and the last 5% of the updates, and the
    held-out error at h = 1 relative to copying the last frame at the first and the last curve point."""
    rows = []
    for kind, r in results.items():
        losses = np.asarray(r.losses)
        curve = pd.DataFrame(r.held_out, columns=["update", "seed", "h1", "mean", "ref_h1", "ref_mean"])
        for s, seed in enumerate(r.seeds):
            c = curve[curve["seed"] == seed]
            rows.append(
                {
                    "model": kind,
                    "seed": seed,
                    "train_mse_first_10pc": losses[: max(1, r.steps // 10), s].mean(),
                    "train_mse_last_5pc": losses[-max(1, r.steps // 20) :, s].mean(),
                    "held_out_h1_vs_copy_first": (c["h1"] / c["ref_h1"]).iloc[0] if len(c) else np.nan,
                    "held_out_h1_vs_copy_last": (c["h1"] / c["ref_h1"]).iloc[-1] if len(c) else np.nan,
                }
            )
    return pd.DataFrame(rows)


def trained_check(episodes: pd.DataFrame) -> str:
    """Plainly, per model: on how many seeds its held-out error at h = 1 is at most ``TRAINED`` times
    copying the last frame's; a model that is not has learned little of the dynamics, and a
    comparison with it says little about compounding errors."""
    table = trained_table(episodes)
    lines = []
    for kind, g in table.groupby("model", sort=False):
        ratios = ", ".join(f"{r:.2f}" for r in g["h1_vs_copy_last"])
        k, n = int(g["trained"].sum()), len(g)
        verdict = (
            "trained on every seed"
            if k == n
            else f"NOT trained on {n - k} of {n} seeds at this preset (above {TRAINED} x): its claims are weak evidence"
        )
        lines.append(
            f"{kind}: held-out error at h = 1 is {ratios} x copying the last frame (seeds "
            f"{', '.join(str(s) for s in g['seed'])}): {verdict}."
        )
    return "\n".join(lines)


def claims_by_seed(episodes: pd.DataFrame) -> pd.DataFrame:
    """Each Breakout claim evaluated on each seed alone (its estimate and verdict), beside the claim on
    all seeds: whether a verdict rests on every seed or on their average."""
    rows = []
    for seed, g in [("all", episodes), *episodes.groupby("seed")]:
        table = claims.evaluate("03_breakout", {"episode_errors": g})
        rows += [
            {"claim_id": r.claim_id, "seed": seed, "estimate": r.estimate, "verdict": r.verdict}
            for r in table.itertuples()
        ]
    wide = pd.DataFrame(rows).pivot(index="claim_id", columns="seed", values=["estimate", "verdict"])
    return wide.reindex(columns=["all", *sorted(episodes["seed"].unique())], level=1)


@torch.no_grad()
def examples(
    models: Mapping[str, FrameEnsemble],
    data: FrameDataset,
    starts: torch.Tensor,
    rows: int,
    horizon: int,
    device: torch.device,
    seed: int,
    member: int = 0,
) -> dict[str, Any]:
    """Example rows for Fig. 6: input frame, true frame h steps on, both models' h-step predictions by
    the models of seed number ``member``.

    Drawn at random (seeded) among the evaluated start states whose frame h steps on has the
    ball in play, so each row shows a ball to predict.
    """
    ball = data.objects[:, 3]
    pool = starts[(ball[starts + horizon] == 1)]
    pool = pool if len(pool) >= rows else starts
    pick = pool[
        torch.from_numpy(
            np.sort(np.random.default_rng([seed, 6]).choice(len(pool), min(rows, len(pool)), replace=False))
        )
    ]
    frames, actions, targets = (t.to(device) for t in data.batch(pick, horizon))
    preds = predictions(models, frames, actions)
    to_np = lambda x: x.cpu().numpy()  # noqa: E731
    return {
        "start": to_np(pick),
        "horizon": horizon,
        "seed": next(iter(models.values())).seeds[member],
        "input": to_np(frames[:, -1].float() / 255.0),
        "true": to_np(targets[:, -1].float() / 255.0),
        **{kind: to_np(preds[kind][member, :, -1]) for kind in MODELS},
    }


def train_both(
    data: FrameDataset,
    p: BreakoutParams,
    device: torch.device,
    progress: bool = True,
    held_out: FrameDataset | None = None,
) -> tuple[dict[str, FrameEnsemble], dict[str, TrainResult]]:
    """Train (or load) the one-step and the multi-step model under the same budget, each with its
    held-out learning curve when ``held_out`` is given.

    On the CPU with T >= 2 intra-op threads the two kinds train side by side in two threads with
    T // 2 intra-op threads each: on the 2-core machine that does 1.2-1.3x the work per second of one
    after the other with both threads (3 seeds, 64x64 frames), because these small convolutions
    use a second thread poorly. Each kind's numbers depend only on its own seeds and thread count.
    """
    kinds = list(MODELS)
    threads = torch.get_num_threads()
    if device.type != "cpu" or threads < 2:
        out = {kind: train(kind, data, p, device, progress=progress, held_out=held_out) for kind in kinds}
    else:

        def one(kind: str):
            with torch_threads(threads // 2):  # a thread's own intra-op setting, then the process's again
                return train(kind, data, p, device, progress=progress, held_out=held_out)

        with torch_threads(threads // 2), ThreadPoolExecutor(len(kinds)) as pool:
            futures = {kind: pool.submit(one, kind) for kind in kinds}
            out = {kind: f.result() for kind, f in futures.items()}
    return {k: v[0] for k, v in out.items()}, {k: v[1] for k, v in out.items()}


def size_table(p: BreakoutParams, paper: Mapping[str, Any]) -> pd.DataFrame:
    """This run's data and model sizes beside the paper preset's (what a smaller preset shrinks)."""
    names = [
        "episodes",
        "test_episodes",
        "max_episode_steps",
        "frame_size",
        "grayscale",
        "history",
        "max_horizon",
        "target",
        "residual_blocks",
        "unit_size",
        "latent_size",
        "final_conv_size",
        "batch_size",
        "lr",
        "train_steps",
    ]
    return pd.DataFrame(
        [
            {"parameter": n, "paper preset": paper[n], "this run": getattr(p, n), "same": paper[n] == getattr(p, n)}
            for n in names
        ]
    )


# --------------------------------------------------------------------------------------------
# The notebook's parameters
# --------------------------------------------------------------------------------------------
def record_config(p: BreakoutParams) -> RecordConfig:
    """The recording parameters of a resolved notebook run (train and held-out together)."""
    return RecordConfig(
        episodes=p.episodes + p.test_episodes,
        max_episode_steps=p.max_episode_steps,
        epsilon=p.epsilon,
        frame_skip=p.frame_skip,
        sticky_prob=p.sticky_prob,
        frame_size=p.frame_size,
        grayscale=p.grayscale,
        seed=p.seed,
    )


_A = ATARI_APPENDIX
# What every preset shares; each preset below lists only what sets it apart.
_SHARED = dict(
    seed=0,
    epsilon=0.05,
    frame_skip=4,
    sticky_prob=0.0,
    history=4,
    example_rows=2,
    device="auto",
    retrain=False,
    rebuild_data=False,
)
SPEC = NotebookSpec(
    name="03_breakout",
    title="Atari Breakout: one-step vs multi-step frame prediction (paper Figs. 5-6)",
    params=(
        Param("episodes", "int", "training episodes recorded (the paper: 100)", minimum=1),
        Param("test_episodes", "int", "held-out episodes recorded besides them", minimum=1),
        Param(
            "max_episode_steps", "int", "cap on an episode's steps; None: play to game over", minimum=1, nullable=True
        ),
        Param("epsilon", "float", "ε of the ε-greedy controller that records the data", minimum=0, maximum=1),
        Param("frame_skip", "int", "emulator frames per step (v5 default 4)", minimum=1),
        Param("sticky_prob", "float", "sticky-action probability (v5 default 0.25; ours 0)", minimum=0, maximum=1),
        Param("frame_size", "str", "frame height x width after area resizing", FRAME_SIZES),
        Param("grayscale", "bool", "one luminance channel instead of RGB"),
        Param("history", "int", "stacked input frames (Oh et al.: 4)", minimum=1),
        Param("max_horizon", "int", "n: steps predicted ahead", minimum=1),
        Param(
            "target",
            "str",
            "decoder output: the frame (absolute, Oh et al.) or its change from the last input frame (delta)",
            TARGETS,
        ),
        Param("residual_blocks", "int", "down- and up-sampling residual blocks (paper: 4)", minimum=1),
        Param("unit_size", "int", "residual unit channels (paper: 128)", minimum=1),
        Param("latent_size", "int", "latent and gate factors (paper: 2048)", minimum=1),
        Param("final_conv_size", "int", "channels of the last up-sampling block (paper: 32)", minimum=1),
        Param(
            "batch_size",
            "int",
            "start states per horizon per update: an update holds batch_size x max_horizon (paper: 4)",
            minimum=1,
        ),
        Param("lr", "float", "Adam step size, the same for both models (paper: 1e-4)", minimum=0),
        Param("train_steps", "int", "updates per model, the same for both", minimum=1),
        Param("seeds", "int", "models trained per kind, one per seed, in lockstep", minimum=1),
        Param("eval_starts", "int", "held-out start states evaluated (evenly spaced)", minimum=1),
        Param("random_episodes", "int", "episodes of the random policy and controller scored", minimum=1),
        Param("example_rows", "int", "example rows in the Fig. 6 panel", minimum=1),
        Param("device", "str", "where the models train; auto: cuda if available", DEVICES),
        Param("retrain", "bool", "train again even if a checkpoint with these parameters exists"),
        Param("rebuild_data", "bool", "record again if the cache was made with other parameters"),
    ),
    presets={
        "smoke": dict(
            _SHARED,
            episodes=2,
            test_episodes=1,
            max_episode_steps=120,
            frame_size="32x32",
            grayscale=True,
            max_horizon=4,
            target="delta",
            residual_blocks=3,
            unit_size=8,
            latent_size=64,
            final_conv_size=8,
            batch_size=1,
            lr=5e-4,
            train_steps=20,
            seeds=2,
            eval_starts=24,
            random_episodes=2,
        ),
        "quick": dict(
            _SHARED,
            episodes=10,
            test_episodes=8,
            max_episode_steps=2000,
            frame_size="64x64",
            grayscale=True,
            max_horizon=10,
            target="delta",
            residual_blocks=3,
            unit_size=16,
            latent_size=512,
            final_conv_size=8,
            batch_size=1,
            lr=1e-3,
            train_steps=4000,
            seeds=3,
            eval_starts=800,
            random_episodes=10,
        ),
        "paper": dict(
            _SHARED,
            episodes=100,
            test_episodes=10,
            max_episode_steps=None,
            frame_size="210x160",
            grayscale=False,
            max_horizon=10,
            target="absolute",
            residual_blocks=_A.down_sampling_residual_blocks,
            unit_size=_A.residual_unit_size,
            latent_size=_A.latent_size,
            final_conv_size=_A.final_conv_size,
            batch_size=_A.batch_size,
            lr=_A.adam_lr,
            train_steps=200_000,
            seeds=3,
            eval_starts=5000,
            random_episodes=30,
        ),
    },
    config=BreakoutParams,
)


def check_params(p: BreakoutParams) -> None:
    """Checks that span parameters (SPEC checks each alone); raises ParameterError."""
    if p.max_episode_steps is not None and p.max_episode_steps < p.history + p.max_horizon:
        raise ParameterError(
            f"parameter 'max_episode_steps' = {p.max_episode_steps!r} is not allowed: "
            f"expected >= history + max_horizon = {p.history + p.max_horizon}"
        )


def train_test(data: EpisodeData, p: BreakoutParams) -> tuple[FrameDataset, FrameDataset]:
    """The training and held-out datasets, split by whole episodes (seeded by ``p.seed``)."""
    train_ids, test_ids = split_episodes(data.n_episodes, p.test_episodes, p.seed)
    return (
        FrameDataset(data, train_ids, p.history, p.max_horizon),
        FrameDataset(data, test_ids, p.history, p.max_horizon),
    )


def score_table(data: EpisodeData, p: BreakoutParams) -> pd.DataFrame:
    """Mean score per episode: the ε-greedy controller (the recorded episodes) against random play.

    The random policy plays ``p.random_episodes`` episodes under the same settings and step cap.
    """
    cfg = record_config(p)
    random = policy_scores("random", p.random_episodes, cfg, seed=p.seed)
    rows = [("controller (ε-greedy, recorded data)", data.scores, data.lengths()), ("uniform random", random, None)]
    return pd.DataFrame(
        [
            {
                "policy": name,
                "episodes": len(s),
                "mean_score": float(np.mean(s)),
                "std_score": float(np.std(s)),
                "min_score": float(np.min(s)),
                "max_score": float(np.max(s)),
                "mean_steps": float(np.mean(lengths)) if lengths is not None else np.nan,
            }
            for name, s, lengths in rows
        ]
    )
