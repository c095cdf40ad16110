"""The accuracy experiment (paper Fig. 3): one-step vs multi-step error by horizon while MAC learns.

Every run of the experiment is a slice of one population: R agents, R environments, R buffers
and R sets of model weights, trained in lockstep, one episode at a time.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import pandas as pd
import torch
from tqdm import tqdm

from .agent import MeanActorCritic
from .buffers import PopulationBuffer
from .config import APPENDIX, CONTROL_ENV_IDS, TARGETS, ControlHyperparams, NotebookSpec, Param
from .envs import EnvPopulation, Episodes, check_env_id
from .models import MultiStepModel, OneStepModel
from .rng import RunStreams
from .rollout import HorizonErrors, prediction_errors

# Critic step size per domain, "tuned from the list" of the appendix (config.APPENDIX) by
# `paperlib tune-critic` on the tuning seeds (TUNING_SEED), best area under the learning curve:
#   Cart Pole, 200 episodes, 5 runs per step size:  0.01: 209, 0.025: 241, 0.05: 218, 0.1: 184
#   Acrobot, 100 episodes, 4 runs:  0.0005: -493, 0.001: -493, 0.0025: -372, 0.005: -499
#   Lunar Lander, 200 episodes, 3 runs:  0.005: -210, 0.01: -177, 0.025: -190
CRITIC_LR: dict[str, float] = {"CartPole-v1": 0.025, "Acrobot-v1": 0.0025, "LunarLander-v3": 0.01}
TUNING_SEED = 9  # base seed of every tuning run; reported runs never use it


def run_seeds(seed: int, runs: int) -> list[int]:
    """Seeds of the runs of an experiment with base ``seed`` (disjoint across base seeds)."""
    return [seed * 10_000 + r for r in range(runs)]


@dataclass(frozen=True)
class AccuracyConfig:
    """One accuracy experiment: a population of ``runs`` runs of ``episodes`` episodes each."""

    env_id: str = "CartPole-v1"
    runs: int = 10
    episodes: int = 100
    max_horizon: int = 20
    seed: int = 0
    target: str = "delta"  # both models regress s_{t+l} − s_t ("delta") or s_{t+l} ("absolute")
    critic_lr: float | None = None  # None: CRITIC_LR[env_id]
    transition_lr: float | None = None  # None: the appendix value (tuned for the one-step model)
    hyperparams: ControlHyperparams | None = None  # None: the appendix column of env_id

    def __post_init__(self) -> None:
        check_env_id(self.env_id)
        Param("runs", "int", "", minimum=1).check(self.runs)
        Param("episodes", "int", "", minimum=1).check(self.episodes)
        Param("max_horizon", "int", "", minimum=1).check(self.max_horizon)
        Param("seed", "int", "", minimum=0).check(self.seed)
        Param("target", "str", "", TARGETS).check(self.target)

    @property
    def hp(self) -> ControlHyperparams:
        return self.hyperparams or APPENDIX[self.env_id]


@dataclass
class EpisodeRecord:
    """What one lockstep episode produced: the episodes, and both models' errors measured on them."""

    episode: int
    episodes: Episodes
    errors: dict[str, HorizonErrors] = field(default_factory=dict)


class AccuracyExperiment:
    """Section 4.1's protocol, one episode per ``step``:

    1. every run plays one episode with its current policy;
    2. both models are measured on that episode, for h = 1…H (skipped at episode 0, when the
       models have seen no data);
    3. only then does the episode enter the buffer, and the actor-critic and both models update.
    """

    def __init__(self, cfg: AccuracyConfig, seeds: list[int] | None = None,
                 critic_lr: float | list[float] | None = None, with_models: bool = True):
        self.cfg = cfg
        hp = cfg.hp
        self.seeds = seeds if seeds is not None else run_seeds(cfg.seed, cfg.runs)
        self.streams = RunStreams(self.seeds)
        self.envs = EnvPopulation(cfg.env_id, self.seeds)
        d, A = self.envs.obs_dim, self.envs.n_actions
        lr = critic_lr if critic_lr is not None else (cfg.critic_lr or CRITIC_LR[cfg.env_id])
        self.agent = MeanActorCritic(self.streams, d, A, hp, lr)
        self.buffer = PopulationBuffer(len(self.seeds), hp.buffer_size, d)
        model_lr = cfg.transition_lr or hp.transition_lr
        common = dict(hidden=hp.transition_hidden, lr=model_lr, batches=hp.transition_batches_per_episode,
                      batch_size=hp.transition_batch_size, target=cfg.target,
                      low=self.envs.low, high=self.envs.high)
        self.models = {"one_step": OneStepModel(self.streams, d, A, **common),
                       "multi_step": MultiStepModel(self.streams, d, A, cfg.max_horizon, **common)
                       } if with_models else {}
        self.episode = 0

    def step(self) -> EpisodeRecord:
        e = self.episode
        ep = self.envs.play(lambda obs, t: self.agent.act(obs, e, t))
        record = EpisodeRecord(e, ep)
        if e > 0:
            for name, model in self.models.items():
                record.errors[name] = prediction_errors(model, ep, self.cfg.max_horizon)
        self.buffer.add(ep)
        self.agent.update(ep, self.buffer, e)
        for model in self.models.values():
            model.update(self.buffer, e)
        self.episode += 1
        return record


@dataclass
class AccuracyResult:
    config: AccuracyConfig
    errors: pd.DataFrame  # env_id, run, episode, horizon, model, mse, n_states
    returns: pd.DataFrame  # env_id, run, episode, return, length, terminated
    seconds: float


def _error_rows(cfg: AccuracyConfig, rec: EpisodeRecord) -> list[pd.DataFrame]:
    frames = []
    for model, err in rec.errors.items():
        R, H = err.mse.shape
        frames.append(pd.DataFrame({
            "env_id": cfg.env_id, "run": torch.arange(R).repeat_interleave(H).numpy(),
            "episode": rec.episode, "horizon": torch.arange(1, H + 1).repeat(R).numpy(),
            "model": model, "mse": err.mse.flatten().double().numpy(),
            "n_states": err.count.flatten().numpy()}))
    return frames


def run_accuracy(cfg: AccuracyConfig, progress: bool = True, seeds: list[int] | None = None,
                 critic_lr: float | list[float] | None = None, with_models: bool = True) -> AccuracyResult:
    """Run the whole accuracy experiment; rows with no start state far enough from the end are dropped.

    ``with_models=False`` runs the actor-critic alone (its learning curve, or a step-size sweep).
    """
    exp = AccuracyExperiment(cfg, seeds, critic_lr, with_models)
    errors, returns = [], []
    start = time.perf_counter()
    bar = tqdm(range(cfg.episodes), desc=f"{cfg.env_id} R={len(exp.seeds)} {cfg.target}",
               disable=not progress, mininterval=2.0)
    for _ in bar:
        rec = exp.step()
        errors += _error_rows(cfg, rec)
        ep = rec.episodes
        returns.append(pd.DataFrame({"env_id": cfg.env_id, "run": range(ep.runs), "episode": rec.episode,
                                     "return": ep.returns().double().numpy(), "length": ep.lengths.numpy(),
                                     "terminated": ep.terminated.numpy()}))
        bar.set_postfix(mean_return=f"{float(ep.returns().mean()):.1f}")
    err_df = pd.concat(errors, ignore_index=True) if errors else pd.DataFrame(
        columns=["env_id", "run", "episode", "horizon", "model", "mse", "n_states"])
    err_df = err_df[err_df["n_states"] > 0].reset_index(drop=True)
    return AccuracyResult(cfg, err_df, pd.concat(returns, ignore_index=True), time.perf_counter() - start)


def tune_critic_lr(env_id: str, episodes: int, runs_per_lr: int, progress: bool = True) -> pd.DataFrame:
    """Sweep the appendix's critic step sizes as one population, on tuning seeds only.

    Returns the mean return over all episodes (area under the learning curve) and over the last
    quarter of the episodes, per step size.
    """
    lrs = APPENDIX[env_id].critic_lrs
    seeds = run_seeds(TUNING_SEED, len(lrs) * runs_per_lr)
    per_run = [lr for lr in lrs for _ in range(runs_per_lr)]
    cfg = AccuracyConfig(env_id=env_id, runs=len(seeds), episodes=episodes, max_horizon=1, seed=TUNING_SEED)
    result = run_accuracy(cfg, progress, seeds=seeds, critic_lr=per_run, with_models=False)
    df = result.returns.assign(critic_lr=lambda d: [per_run[r] for r in d["run"]])
    per_run_auc = df.groupby(["critic_lr", "run"])["return"].mean()
    late = df[df["episode"] >= episodes * 3 // 4].groupby(["critic_lr", "run"])["return"].mean()
    return pd.DataFrame({"auc": per_run_auc.groupby("critic_lr").mean(),
                         "auc_sem": per_run_auc.groupby("critic_lr").sem(),
                         "final": late.groupby("critic_lr").mean()}).reset_index()


# Episodes per domain for `paperlib reproduce` (the notebook's own default is the preset's value).
# Acrobot's episodes run to the 500-step limit while its policy is poor and its model batches are
# 8x larger, so at the quick preset it gets fewer; the paper gives no episode counts.
JOB_EPISODES = {
    "smoke": {},
    "quick": {"CartPole-v1": 100, "Acrobot-v1": 50, "LunarLander-v3": 100},
    "paper": {"CartPole-v1": 300, "Acrobot-v1": 300, "LunarLander-v3": 1000},
}


def _accuracy_jobs(preset: str) -> list[dict]:
    jobs = []
    for env_id in CONTROL_ENV_IDS:
        job = {"subdir": env_id, "env_id": env_id}
        if env_id in JOB_EPISODES[preset]:
            job["episodes"] = JOB_EPISODES[preset][env_id]
        jobs.append(job)
    jobs[0]["compare_targets"] = True  # the delta/absolute comparison, on Cart Pole
    return jobs


SPEC = NotebookSpec(
    name="01_accuracy",
    title="Accuracy of one-step vs multi-step models while MAC learns (paper Fig. 3)",
    params=(
        Param("env_id", "str", "control domain", CONTROL_ENV_IDS),
        Param("runs", "int", "independent runs, trained as one population", minimum=1),
        Param("episodes", "int", "episodes per run", minimum=1),
        Param("max_horizon", "int", "largest prediction horizon H (= multi-step functions n)", minimum=1),
        Param("target", "str", "what both models regress", TARGETS),
        Param("compare_targets", "bool", "also run the other target setting and compare"),
    ),
    presets={
        "smoke": dict(seed=0, env_id="CartPole-v1", runs=2, episodes=4, max_horizon=5, target="delta",
                      compare_targets=False),
        "quick": dict(seed=0, env_id="CartPole-v1", runs=10, episodes=100, max_horizon=20, target="delta",
                      compare_targets=False),
        "paper": dict(seed=0, env_id="CartPole-v1", runs=50, episodes=300, max_horizon=30, target="delta",
                      compare_targets=False),
    },
    jobs=_accuracy_jobs,
)


def accuracy_config(p) -> AccuracyConfig:
    """The experiment a notebook's resolved parameters describe."""
    return AccuracyConfig(env_id=p.env_id, runs=p.runs, episodes=p.episodes, max_horizon=p.max_horizon,
                          seed=p.seed, target=p.target)


def other_target(cfg: AccuracyConfig) -> AccuracyConfig:
    return replace(cfg, target=next(t for t in TARGETS if t != cfg.target))
