"""Breakout data: the environment, the RAM, an ε-greedy ball-tracking controller, the episode cache, the dataset."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import torch
import torch.nn.functional as F
import tqdm

from ..config import ParameterError, output_root
from ..util.results import atomic_path, write_json

ENV_ID = "ALE/Breakout-v5"
NOOP, FIRE, RIGHT, LEFT = 0, 1, 2, 3
N_ACTIONS = 4
# Bump when recording changes what a cache holds, so old caches are refused, never reused.
RECORDER_VERSION = 1
FRAME_SIZES: tuple[str, ...] = ("210x160", "105x80", "84x84", "64x64", "48x48", "32x32")


# --------------------------------------------------------------------------------------------
# Environment
# --------------------------------------------------------------------------------------------
def make_env(frame_skip: int = 4, sticky_prob: float = 0.0, grayscale: bool = False):
    """``ALE/Breakout-v5`` with the given frame skip and sticky-action probability.

    v5's own default is sticky actions with p = 0.25; ours is 0 so the emulator is deterministic
    given the actions, which is what a deterministic (mean-predicting) frame model can fit.
    """
    import ale_py
    import gymnasium as gym

    gym.register_envs(ale_py)
    return gym.make(
        ENV_ID,
        frameskip=frame_skip,
        repeat_action_probability=sticky_prob,
        obs_type="grayscale" if grayscale else "rgb",
        full_action_space=False,
    )


# Breakout's RAM (checked against the frames): paddle left pixel = ram[72] - 47, ball left pixel
# = ram[99] - 49, ball top row = ram[101] + 9, ram[101] == 0 while no ball is in play.
def ram_objects(ram: np.ndarray) -> tuple[int, int, int, int]:
    """(paddle centre column, ball centre column, ball top row, ball in play) in native pixels."""
    ball_y = int(ram[101])
    return int(ram[72]) - 39, int(ram[99]) - 48, ball_y + 9, int(ball_y != 0)


# --------------------------------------------------------------------------------------------
# Policies
# --------------------------------------------------------------------------------------------
class BallTracker:
    """A competent Breakout controller: serve, then keep the paddle under the ball.

    It reads paddle and ball x from the emulator RAM, aims at where the ball will be one step on,
    and picks the move whose predicted paddle position is closest to that aim. The paddle has
    momentum (an action takes effect half-way through a 4-frame step), so the prediction uses the
    mean displacement measured for each (previous action, action) pair, plus the drift the move
    leaves for the next step. Tuned on seeds 1000-1003, never on the reported seeds.
    """

    # Mean paddle displacement (pixels per 4-frame step) by previous and current action.
    DISPLACEMENT = {
        NOOP: {NOOP: 0, RIGHT: 12, LEFT: -12},
        RIGHT: {NOOP: 10, RIGHT: 22, LEFT: -2},
        LEFT: {NOOP: -9, RIGHT: 2, LEFT: -20},
    }
    DRIFT = {NOOP: 0, RIGHT: 10, LEFT: -9}

    def __init__(self, frame_skip: int = 4):
        self.scale = frame_skip / 4  # displacements were measured at frame skip 4
        self.reset()

    def reset(self) -> None:
        self.prev_ball: tuple[int, int] | None = None
        self.prev_action = NOOP

    def observe(self, action: int) -> None:
        """Tell the controller which action was actually taken (the ε-greedy one may differ)."""
        self.prev_action = NOOP if action == FIRE else action

    def __call__(self, ram: np.ndarray) -> int:
        paddle, ball_x, ball_y, in_play = ram_objects(ram)
        prev, self.prev_ball = self.prev_ball, (ball_x, ball_y)
        if not in_play:
            return FIRE
        aim = ball_x + (ball_x - prev[0] if prev is not None else 0)
        d = self.DISPLACEMENT[self.prev_action]
        return min((NOOP, RIGHT, LEFT), key=lambda a: abs(paddle + self.scale * (d[a] + self.DRIFT[a]) - aim))


class EpsilonGreedy:
    """With probability ε a uniformly random action, otherwise the controller's."""

    def __init__(self, controller: BallTracker | None, epsilon: float, rng: np.random.Generator):
        self.controller, self.epsilon, self.rng = controller, epsilon, rng

    def reset(self) -> None:
        if self.controller is not None:
            self.controller.reset()

    def __call__(self, ram: np.ndarray) -> int:
        greedy = self.controller(ram) if self.controller is not None else None
        # Draw the coin every step, so the random stream does not depend on the controller.
        explore = self.rng.random() < self.epsilon
        action = int(self.rng.integers(N_ACTIONS))
        if greedy is not None and not explore:
            action = greedy
        if self.controller is not None:
            self.controller.observe(action)
        return action


def random_policy(rng: np.random.Generator) -> EpsilonGreedy:
    return EpsilonGreedy(None, 1.0, rng)


# --------------------------------------------------------------------------------------------
# Recording
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RecordConfig:
    """Everything that decides what the recorded episodes hold (the cache's manifest)."""

    episodes: int  # train + held-out, recorded in one sequence
    max_episode_steps: int | None
    epsilon: float
    frame_skip: int
    sticky_prob: float
    frame_size: str  # "HxW"
    grayscale: bool
    seed: int

    @property
    def shape(self) -> tuple[int, int, int]:
        h, w = (int(v) for v in self.frame_size.split("x"))
        return (1 if self.grayscale else 3, h, w)

    def manifest(self) -> dict[str, Any]:
        import ale_py
        import gymnasium

        return {
            "record": asdict(self),
            "env_id": ENV_ID,
            "recorder_version": RECORDER_VERSION,
            "ale_py": ale_py.__version__,
            "gymnasium": gymnasium.__version__,
        }

    def key(self) -> str:
        text = json.dumps(self.manifest(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:12]


@dataclass
class EpisodeData:
    """Recorded episodes, concatenated: frame i belongs to episode ``episode[i]``.

    ``actions[i]`` is the action taken at frame i (the last frame of an episode has none: -1);
    ``objects[i]`` holds (paddle column, ball column, ball row, ball in play) from the RAM.
    """

    frames: np.ndarray  # (N, C, H, W) uint8
    actions: np.ndarray  # (N,) int64
    rewards: np.ndarray  # (N,) float32, reward received on leaving frame i
    episode: np.ndarray  # (N,) int64
    objects: np.ndarray  # (N, 4) int16
    scores: np.ndarray  # (E,) float64, undiscounted score of each episode
    manifest: dict[str, Any]
    path: Path | None = None

    @property
    def n_episodes(self) -> int:
        return len(self.scores)

    def lengths(self) -> np.ndarray:
        """Steps (actions) per episode."""
        return np.bincount(self.episode, minlength=self.n_episodes) - 1


def resize_frames(obs: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
    """(T, 210, 160[, 3]) uint8 observations -> (T, C, H, W) uint8, area-averaged."""
    x = torch.from_numpy(obs)
    x = x[:, None] if x.ndim == 3 else x.permute(0, 3, 1, 2)
    if tuple(x.shape[2:]) != shape[1:]:
        x = F.interpolate(x.float(), size=shape[1:], mode="area").round_().clamp_(0, 255).to(torch.uint8)
    return x.contiguous().numpy()


def play(env, policy: EpsilonGreedy, max_steps: int | None, record: bool = True) -> dict[str, Any]:
    """One episode from ``env.reset()``; returns frames s_0..s_T, actions, rewards, RAM objects."""
    obs, _ = env.reset()
    policy.reset()
    ale = env.unwrapped.ale
    frames, actions, rewards, objects = [obs] if record else [], [], [], []
    score, steps = 0.0, 0
    while True:
        ram = ale.getRAM()
        objects.append(ram_objects(ram))
        action = policy(ram)
        obs, reward, terminated, truncated, _ = env.step(action)
        actions.append(action)
        rewards.append(reward)
        score += reward
        steps += 1
        if record:
            frames.append(obs)
        if terminated or truncated or (max_steps is not None and steps >= max_steps):
            objects.append(ram_objects(ale.getRAM()))
            break
    return {
        "frames": frames,
        "actions": actions,
        "rewards": rewards,
        "objects": objects,
        "score": score,
        "steps": steps,
    }


def record(cfg: RecordConfig, progress: bool = True) -> EpisodeData:
    """Play ``cfg.episodes`` ε-greedy controller episodes and keep their frames."""
    env = make_env(cfg.frame_skip, cfg.sticky_prob, cfg.grayscale)
    # Seed once after make; later resets continue the emulator's own stream (gymnasium's rule).
    env.reset(seed=cfg.seed)
    env.action_space.seed(cfg.seed)
    policy = EpsilonGreedy(BallTracker(cfg.frame_skip), cfg.epsilon, np.random.default_rng(cfg.seed))
    parts: dict[str, list] = {"frames": [], "actions": [], "rewards": [], "episode": [], "objects": []}
    scores = []
    for e in tqdm.tqdm(range(cfg.episodes), desc="recording Breakout", unit="episode", disable=not progress):
        ep = play(env, policy, cfg.max_episode_steps)
        T = ep["steps"]
        parts["frames"].append(resize_frames(np.stack(ep["frames"]), cfg.shape))
        parts["actions"].append(np.array(ep["actions"] + [-1], dtype=np.int64))
        parts["rewards"].append(np.array(ep["rewards"] + [0.0], dtype=np.float32))
        parts["episode"].append(np.full(T + 1, e, dtype=np.int64))
        parts["objects"].append(np.array(ep["objects"], dtype=np.int16))
        scores.append(ep["score"])
    env.close()
    cat = {k: np.concatenate(v) for k, v in parts.items()}
    return EpisodeData(scores=np.array(scores, dtype=np.float64), manifest=cfg.manifest(), **cat)


def policy_scores(policy: str, episodes: int, cfg: RecordConfig, seed: int, max_steps: int | None = None) -> np.ndarray:
    """Scores of ``episodes`` episodes of 'controller' (ε-greedy) or 'random', frames not kept."""
    if policy not in ("controller", "random"):
        raise ParameterError(
            f"parameter 'policy' = {policy!r} is not allowed: expected one of ['controller', 'random']"
        )
    env = make_env(cfg.frame_skip, cfg.sticky_prob, grayscale=True)
    env.reset(seed=seed)
    rng = np.random.default_rng([seed, 7])  # a stream apart from the recording's
    pi = EpsilonGreedy(BallTracker(cfg.frame_skip), cfg.epsilon, rng) if policy == "controller" else random_policy(rng)
    steps = cfg.max_episode_steps if max_steps is None else max_steps
    scores = [play(env, pi, steps, record=False)["score"] for _ in range(episodes)]
    env.close()
    return np.array(scores)


# --------------------------------------------------------------------------------------------
# The on-disk cache
# --------------------------------------------------------------------------------------------
class CacheMismatchError(RuntimeError):
    """A cache directory holds episodes recorded with other parameters."""


def cache_root() -> Path:
    """``<output_root>/cache/breakout``: shared by presets, redirected by $PAPERLIB_OUTPUT_ROOT."""
    return output_root() / "cache" / "breakout"


def default_cache_dir(cfg: RecordConfig) -> Path:
    # One directory per parameter set, so caches made with other parameters sit side by side.
    return cache_root() / f"{cfg.episodes}ep_{cfg.frame_size}_{'gray' if cfg.grayscale else 'rgb'}_{cfg.key()}"


def _diff(a: Mapping[str, Any], b: Mapping[str, Any], prefix: str = "") -> list[str]:
    out = []
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k), b.get(k)
        if isinstance(va, Mapping) and isinstance(vb, Mapping):
            out += _diff(va, vb, f"{prefix}{k}.")
        elif va != vb:
            out.append(f"{prefix}{k}: cache has {va!r}, requested {vb!r}")
    return out


def save_cache(data: EpisodeData, directory: Path) -> None:
    """Arrays first (compressed, atomically), the manifest last: no manifest, no cache."""
    directory.mkdir(parents=True, exist_ok=True)
    manifest_path = directory / "manifest.json"
    if manifest_path.exists():
        manifest_path.unlink()
    with atomic_path(directory / "episodes.npz") as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(
                fh,
                frames=data.frames,
                actions=data.actions,
                rewards=data.rewards,
                episode=data.episode,
                objects=data.objects,
                scores=data.scores,
            )
    write_json(manifest_path, dict(data.manifest, frames=int(len(data.frames)), scores=data.scores.tolist()))
    data.path = directory


def load_cache(directory: Path, cfg: RecordConfig) -> EpisodeData:
    """Load a cache, raising CacheMismatchError if its manifest was made with other parameters."""
    manifest = json.loads((directory / "manifest.json").read_text())
    wanted = cfg.manifest()
    stored = {k: manifest.get(k) for k in wanted}
    if stored != wanted:
        raise CacheMismatchError(
            f"the Breakout cache in {directory} was recorded with other parameters "
            f"({'; '.join(_diff(stored, wanted))}); pass rebuild=True (notebook: rebuild_data=True) "
            "to record it again, or use another directory"
        )
    with np.load(directory / "episodes.npz") as z:
        arrays = {k: z[k] for k in ("frames", "actions", "rewards", "episode", "objects", "scores")}
    return EpisodeData(manifest=wanted, path=directory, **arrays)


def load_or_record(
    cfg: RecordConfig, directory: str | Path | None = None, rebuild: bool = False, progress: bool = True
) -> EpisodeData:
    """The episodes for ``cfg``: from the cache if it was made with these parameters, else recorded.

    A directory whose manifest disagrees with ``cfg`` is refused (CacheMismatchError) unless
    ``rebuild``, which records again and overwrites it. It is never reused silently.
    """
    directory = Path(directory) if directory is not None else default_cache_dir(cfg)
    if (directory / "manifest.json").exists():
        try:
            return load_cache(directory, cfg)
        except CacheMismatchError:
            if not rebuild:
                raise
    data = record(cfg, progress=progress)
    save_cache(data, directory)
    return data


# --------------------------------------------------------------------------------------------
# Train / held-out split and the frame dataset
# --------------------------------------------------------------------------------------------
def split_episodes(n_episodes: int, test_episodes: int, seed: int) -> tuple[list[int], list[int]]:
    """Whole episodes to train on and to hold out, chosen by a seeded permutation."""
    if not 1 <= test_episodes < n_episodes:
        raise ParameterError(
            f"parameter 'test_episodes' = {test_episodes!r} is not allowed: expected "
            f"1 <= test_episodes < {n_episodes} recorded episodes"
        )
    order = np.random.default_rng([seed, 4]).permutation(n_episodes)
    return sorted(order[test_episodes:].tolist()), sorted(order[:test_episodes].tolist())


class FrameDataset:
    """Windows of ``history`` start frames, ``horizon`` actions and ``horizon`` future frames.

    The frames are decoded once into one uint8 tensor; a batch is an index gather into it, so the
    loader never decodes, copies whole episodes or converts more than the batch to float.
    A start index t is the last stacked frame: inputs s_{t-k+1..t}, actions a_t..a_{t+n-1},
    targets s_{t+1..t+n}, all from one episode.
    """

    def __init__(self, data: EpisodeData, episodes: Sequence[int], history: int, horizon: int):
        keep = np.isin(data.episode, np.asarray(episodes, dtype=np.int64))
        self.frames = torch.from_numpy(np.ascontiguousarray(data.frames[keep]))
        self.actions = torch.from_numpy(data.actions[keep])
        self.episode = torch.from_numpy(data.episode[keep])
        self.objects = torch.from_numpy(data.objects[keep].astype(np.int64))
        self.episodes = sorted(int(e) for e in episodes)
        self.source = data.manifest  # what recorded these frames (checkpoints key on it)
        self.history, self.horizon = history, horizon
        # Episodes are contiguous runs of frames: find each frame's episode start and end.
        ep = data.episode[keep]
        bounds = np.concatenate([[0], np.flatnonzero(np.diff(ep)) + 1, [len(ep)]])
        sizes = np.diff(bounds)
        first = torch.from_numpy(np.repeat(bounds[:-1], sizes))
        last = torch.from_numpy(np.repeat(bounds[1:] - 1, sizes))
        idx = torch.arange(len(ep))
        valid = (idx - first >= history - 1) & (idx + horizon <= last)
        self.starts = idx[valid]
        if len(self.starts) == 0:
            raise ValueError(f"no window of {history} frames + {horizon} steps fits in episodes {self.episodes}")

    @property
    def frame_shape(self) -> tuple[int, int, int]:
        return tuple(self.frames.shape[1:])

    def __len__(self) -> int:
        return len(self.starts)

    def batch(self, starts: torch.Tensor, horizon: int | None = None) -> tuple[torch.Tensor, ...]:
        """(inputs (B,k,C,H,W) uint8, actions (B,n) int64, targets (B,n,C,H,W) uint8)."""
        n = self.horizon if horizon is None else horizon
        k = self.history
        window = starts[:, None] + torch.arange(-k + 1, n + 1)[None, :]
        frames = self.frames[window]
        actions = self.actions[starts[:, None] + torch.arange(n)[None, :]]
        return frames[:, :k], actions, frames[:, k:]

    def mean_frame(self) -> torch.Tensor:
        """Per-pixel mean image in [0, 1] (Oh et al. subtract it from inputs and targets)."""
        total = torch.zeros(self.frame_shape, dtype=torch.float64)
        for chunk in self.frames.split(4096):
            total += chunk.double().sum(0)
        return (total / len(self.frames) / 255.0).float()
