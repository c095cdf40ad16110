"""The population episode loop, and the accuracy experiment (paper Fig. 3) on it.

Every run of an experiment is a slice of one population: R agents, R environments, R buffers
and R sets of model weights, trained in lockstep, one episode at a time.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping, Sequence

import pandas as pd
import torch
from tqdm import tqdm

from ..config import (
    BLOCK_PARAMS,
    CONTROL_DEVICE_PARAM,
    DEVICES,
    PRESETS,
    TARGETS,
    Block,
    ControlHyperparams,
    NotebookParams,
    NotebookSpec,
    Param,
    resolve_device,
    run_blocks,
    torch_threads,
)
from ..domains import CONTROL_ENV_IDS, domain
from ..util.results import check_rows, ordered, read_meta, save_csv
from ..util.rng import RunStreams, run_seeds
from .agent import MeanActorCritic, TargetFn
from .buffers import PopulationBuffer
from .envs import OBSERVE, EnvPopulation, Episodes, check_env_id
from .models import LinearModel, MultiStepModel, OneStepModel, UnrolledModel
from .rollout import HorizonErrors, prediction_errors

TUNING_SEED = 9  # base seed of every tuning run; reported runs never use it


# Intra-op threads of the control experiments' runners (``threads=None``: torch's own setting). Their
# tensors are small, and each operation that wakes a second OpenMP thread pays for it (the measurements:
# docs/performance.md, "Threads"); one thread also makes a run's numbers independent of the machine's core
# count and leaves the other cores to other runs.
CONTROL_THREADS = 1


@dataclass(frozen=True)
class AccuracyConfig:
    """One accuracy experiment: a population of ``runs`` runs of ``episodes`` episodes each."""

    env_id: str = "CartPole-v1"
    runs: int = 10
    episodes: int = 100
    max_horizon: int = 20
    seed: int = 0
    first_run: int = 0  # runs first_run … first_run + runs − 1 (a block of a sweep): run r has seed r's stream
    target: str = "delta"  # both models regress s_{t+l} − s_t ("delta") or s_{t+l} ("absolute")
    critic_lr: float | None = None  # None: the domain's (domains.Domain.critic_lr)
    transition_lr: float | None = None  # None: the appendix value (tuned for the one-step model)
    hyperparams: ControlHyperparams | None = None  # None: the appendix column of env_id
    device: str = "cpu"  # where the population's tensors live (the environments run on the host)
    # Beyond the paper: which transition models learn beside the agent, and what of the state they and
    # the agent see (envs.OBSERVE). The paper's: the one-step and multi-step models, full observations.
    models: tuple[str, ...] = ("one_step", "multi_step")
    observe: str = "full"

    def __post_init__(self) -> None:
        check_env_id(self.env_id)
        for name in self.models:
            Param("models", "str", "", MODELS).check(name)
        Param("observe", "str", "", OBSERVE).check(self.observe)
        Param("runs", "int", "", minimum=1).check(self.runs)
        Param("episodes", "int", "", minimum=1).check(self.episodes)
        Param("max_horizon", "int", "", minimum=1).check(self.max_horizon)
        Param("seed", "int", "", minimum=0).check(self.seed)
        Param("first_run", "int", "", minimum=0).check(self.first_run)
        Param("target", "str", "", TARGETS).check(self.target)
        check_population_device(self.device)

    @property
    def hp(self) -> ControlHyperparams:
        return self.hyperparams or domain(self.env_id).hp


def check_population_device(device: str) -> str:
    """A population's device is a resolved one ('auto' is resolved by ``config.resolve_device``)."""
    return Param("device", "str", "", tuple(d for d in DEVICES if d != "auto")).check(device)


@dataclass
class EpisodeRecord:
    """What one lockstep episode produced: the episodes, and what was measured on them before training."""

    episode: int
    episodes: Episodes
    measured: dict[str, Any] = field(default_factory=dict)


class PopulationExperiment:
    """The protocol of Section 4, one lockstep episode of every run per ``step``:

    1. every run plays one episode with its current policy;
    2. ``measure`` evaluates the learned functions on that episode (skipped at episode 0, when
       they have seen no data), so every measurement is on data they have not trained on;
    3. only then does the episode enter the buffer; the models update on it, then the
       actor-critic, whose critic regresses ``target_fn`` (None: TD(0)) and may plan with them.

    Subclasses set ``models`` and ``target_fn`` and override ``measure``. Every tensor of the
    population lives on ``device``; the environments run on the host (``EnvPopulation.play``).
    ``pad_episodes``: every episode padded to the step limit, so that run r computes the same bits
    whatever the other runs of its population do (``EnvPopulation.play``); without it, to the
    population's longest episode, as the committed results of ``01_accuracy`` were computed.
    """

    def __init__(
        self,
        env_id: str,
        seeds: Sequence[int],
        hp: ControlHyperparams,
        critic_lr: float | Sequence[float],
        device: str = "cpu",
        observe: str = "full",
        pad_episodes: bool = False,
    ):
        self.hp, self.seeds, self.pad_episodes = hp, list(seeds), pad_episodes
        self.device = torch.device(check_population_device(device))
        self.streams = RunStreams(self.seeds, self.device)
        self.envs = EnvPopulation(env_id, self.seeds, observe)
        self.agent = MeanActorCritic(self.streams, self.envs.obs_dim, self.envs.n_actions, hp, critic_lr)
        self.buffer = PopulationBuffer(len(self.seeds), hp.buffer_size, self.envs.obs_dim, self.device)
        self.models: dict[str, Any] = {}
        self.target_fn: TargetFn | None = None
        self.episode = 0

    def measure(self, ep: Episodes) -> dict[str, Any]:
        return {}

    def step(self) -> EpisodeRecord:
        e = self.episode
        ep = self.envs.play(lambda obs, t: self.agent.act(obs, e, t), self.device, self.pad_episodes)
        record = EpisodeRecord(e, ep, self.measure(ep) if e > 0 else {})
        self.buffer.add(ep)
        for model in self.models.values():
            model.update(self.buffer, e)
        self.agent.update(ep, self.buffer, e, self.target_fn)
        self.episode += 1
        return record


class AccuracyExperiment(PopulationExperiment):
    """Section 4.1: after each episode both models are measured on it, for h = 1…H, before training on it."""

    def __init__(
        self,
        cfg: AccuracyConfig,
        seeds: list[int] | None = None,
        critic_lr: float | list[float] | None = None,
        with_models: bool = True,
    ):
        self.cfg = cfg
        hp = cfg.hp
        lr = critic_lr if critic_lr is not None else (cfg.critic_lr or domain(cfg.env_id).critic_lr)
        seeds = seeds if seeds is not None else run_seeds(cfg.seed, cfg.runs, cfg.first_run)
        super().__init__(cfg.env_id, seeds, hp, lr, cfg.device, cfg.observe)
        d, A = self.envs.obs_dim, self.envs.n_actions
        common = transition_kwargs(hp, self.envs, cfg.target, cfg.transition_lr)
        build = {
            "one_step": lambda: OneStepModel(self.streams, d, A, **common),
            "multi_step": lambda: MultiStepModel(self.streams, d, A, cfg.max_horizon, **common),
            "unrolled": lambda: UnrolledModel(self.streams, d, A, cfg.max_horizon, **common),
            "linear": lambda: LinearModel(self.streams, d, A, cfg.target, low=common["low"], high=common["high"]),
        }
        self.models = {name: build[name]() for name in cfg.models} if with_models else {}

    def measure(self, ep: Episodes) -> dict[str, HorizonErrors]:
        return {name: prediction_errors(model, ep, self.cfg.max_horizon) for name, model in self.models.items()}


def transition_kwargs(
    hp: ControlHyperparams, envs: EnvPopulation, target: str = "delta", lr: float | None = None
) -> dict[str, Any]:
    """The appendix's transition-function settings (its step size unless ``lr``), bounded by the observation space."""
    return dict(
        hidden=hp.transition_hidden,
        lr=lr or hp.transition_lr,
        batches=hp.transition_batches_per_episode,
        batch_size=hp.transition_batch_size,
        target=target,
        low=envs.low,
        high=envs.high,
    )


@dataclass
class AccuracyResult:
    config: AccuracyConfig
    errors: pd.DataFrame  # env_id, run, episode, horizon, model, mse, n_states
    returns: pd.DataFrame  # env_id, run, episode, return, length, terminated
    seconds: float


def _error_rows(cfg: AccuracyConfig, rec: EpisodeRecord) -> list[pd.DataFrame]:
    frames = []
    for model, err in rec.measured.items():
        R, H = err.mse.shape
        frames.append(
            pd.DataFrame(
                {
                    "env_id": cfg.env_id,
                    "run": (cfg.first_run + torch.arange(R)).repeat_interleave(H).numpy(),
                    "episode": rec.episode,
                    "horizon": torch.arange(1, H + 1).repeat(R).numpy(),
                    "model": model,
                    "mse": err.mse.flatten().double().cpu().numpy(),
                    "n_states": err.count.flatten().cpu().numpy(),
                }
            )
        )
    return frames


def run_accuracy(
    cfg: AccuracyConfig,
    progress: bool = True,
    seeds: list[int] | None = None,
    critic_lr: float | list[float] | None = None,
    with_models: bool = True,
    threads: int | None = CONTROL_THREADS,
) -> AccuracyResult:
    """Run the whole accuracy experiment; rows with no start state far enough from the end are dropped.

    ``with_models=False`` runs the actor-critic alone (its learning curve, or a step-size sweep).
    """
    exp = AccuracyExperiment(cfg, seeds, critic_lr, with_models)
    errors, returns = [], []
    start = time.perf_counter()
    bar = tqdm(
        range(cfg.episodes), desc=f"{cfg.env_id} R={len(exp.seeds)} {cfg.target}", disable=not progress, mininterval=2.0
    )
    for _ in bar:
        with torch_threads(threads):
            rec = exp.step()
        errors += _error_rows(cfg, rec)
        ep = rec.episodes
        returns.append(
            pd.DataFrame(
                {
                    "env_id": cfg.env_id,
                    "run": range(cfg.first_run, cfg.first_run + ep.runs),
                    "episode": rec.episode,
                    "return": ep.returns().double().cpu().numpy(),
                    "length": ep.lengths.cpu().numpy(),
                    "terminated": ep.terminated.cpu().numpy(),
                }
            )
        )
        bar.set_postfix(mean_return=f"{float(ep.returns().mean()):.1f}")
    err_df = (
        pd.concat(errors, ignore_index=True)
        if errors
        else pd.DataFrame(columns=["env_id", "run", "episode", "horizon", "model", "mse", "n_states"])
    )
    err_df = error_order(err_df[err_df["n_states"] > 0])
    return AccuracyResult(cfg, err_df, return_order(pd.concat(returns)), time.perf_counter() - start)


# The transition models an accuracy experiment can train: the paper's two, then two beyond it.
MODELS = ("one_step", "multi_step", "unrolled", "linear")


def error_order(errors: pd.DataFrame) -> pd.DataFrame:
    """The rows of an errors table in the order ``run_accuracy`` measures them: by episode, model, run, horizon."""
    return ordered(errors, ["episode", "model", "run", "horizon"], {"model": MODELS})


def return_order(returns: pd.DataFrame) -> pd.DataFrame:
    return ordered(returns, ["episode", "run"])


def load_accuracy(cfg: AccuracyConfig, out: Path, suffix: str = "") -> AccuracyResult:
    """The result of ``cfg`` from the raw tables `paperlib sweep` merged into ``out``
    (accuracy<suffix>.csv, returns<suffix>.csv), checked to hold every run and episode of ``cfg``;
    seconds: the blocks' total."""
    paths = out / f"accuracy{suffix}.csv", out / f"returns{suffix}.csv"
    err, returns = (pd.read_csv(path) for path in paths)
    runs = range(cfg.first_run, cfg.first_run + cfg.runs)
    check_rows(
        returns,
        ("env_id", "run", "episode"),
        {(cfg.env_id, r, e) for r in runs for e in range(cfg.episodes)},
        str(paths[1]),
    )
    check_rows(err, ("env_id", "run"), {(cfg.env_id, r) for r in runs}, str(paths[0]))  # short episodes lack some h
    return AccuracyResult(cfg, err, returns, float(read_meta(paths[0]).get("seconds", float("nan"))))


def save_accuracy(result: AccuracyResult | Any, out: Path, params: Mapping[str, Any]) -> None:
    """An accuracy run's raw tables in ``out``: accuracy.csv (with its seconds) and returns.csv."""
    save_csv(result.errors, out / "accuracy.csv", params, seconds=result.seconds)
    save_csv(result.returns, out / "returns.csv", params)


def accuracy_tables(p: AccuracyParams, out: Path, progress: bool = True) -> AccuracyResult:
    """The raw tables of a run of 01 (a block's, in a sweep), written in ``out``: computed, or with
    ``p.from_sweep`` read from what the sweep merged there."""
    cfg = accuracy_config(p)
    result = load_accuracy(cfg, out) if p.from_sweep else run_accuracy(cfg, progress)
    save_accuracy(result, out, p.as_dict())
    return result


def domain_presets(extra: Mapping[str, Mapping[str, Mapping[str, Any]]] | None = None) -> dict[str, dict[str, dict]]:
    """A control notebook's ``NotebookSpec.domains``: each preset's episodes per domain
    (``domains.Domain.episodes``), with ``extra`` (preset -> domain -> parameters) on top."""
    extra, out = extra or {}, {}
    for preset in PRESETS:
        for env_id in CONTROL_ENV_IDS:
            given = domain(env_id).episodes
            values = dict(episodes=given[preset]) if preset in given else {}
            values.update(extra.get(preset, {}).get(env_id, {}))
            if values:
                out.setdefault(preset, {})[env_id] = values
    return out


# Cart Pole also runs the other target (the delta/absolute comparison).
ACCURACY_DOMAINS = domain_presets({preset: {"CartPole-v1": dict(compare_targets=True)} for preset in PRESETS})


@dataclass(frozen=True, kw_only=True)
class AccuracyParams(NotebookParams):
    """The parameters of a run of 01_accuracy (``SPEC``), resolved and validated."""

    env_id: str
    runs: int
    episodes: int
    max_horizon: int
    target: str
    compare_targets: bool
    device: str
    first_run: int
    from_sweep: bool


def _accuracy_blocks(p: AccuracyParams, runs_per_task: int) -> list[Block]:
    """A job of 01 as sweep tasks: its runs in blocks, for its target and, if it compares targets,
    the other one (merged into accuracy_<other>.csv, as the notebook names it, and returns_<other>.csv)."""
    targets = [p.target] + [t for t in TARGETS if t != p.target and p.compare_targets]
    blocks = []
    for target in targets:
        suffix = "" if target == p.target else f"_{target}"
        tables = {"accuracy.csv": f"accuracy{suffix}.csv", "returns.csv": f"returns{suffix}.csv"}
        for first, count in run_blocks(p.runs, runs_per_task):
            params = dict(target=target, first_run=first, runs=count, compare_targets=False)
            label = f"{target}-runs{first}-{first + count - 1}"
            blocks.append(Block(params, tables, work=count * p.episodes * p.max_horizon, label=label))
    return blocks


_ACCURACY_QUICK = dict(
    seed=0,
    env_id="CartPole-v1",
    runs=10,
    max_horizon=20,
    target="delta",
    compare_targets=False,
    device="cpu",
    first_run=0,
    from_sweep=False,
)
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
        CONTROL_DEVICE_PARAM,
        *BLOCK_PARAMS,
    ),
    presets={
        "smoke": {**_ACCURACY_QUICK, "runs": 3, "episodes": 4, "max_horizon": 5},
        "quick": _ACCURACY_QUICK,
        "paper": {**_ACCURACY_QUICK, "runs": 50, "max_horizon": 30},
    },
    domains=ACCURACY_DOMAINS,
    blocks=_accuracy_blocks,
    block_tables=accuracy_tables,
    config=AccuracyParams,
    domain_param="env_id",
    table_order={"accuracy.csv": error_order, "returns.csv": return_order},
)


def accuracy_config(p: AccuracyParams) -> AccuracyConfig:
    """The experiment a notebook's resolved parameters describe."""
    return AccuracyConfig(
        env_id=p.env_id,
        runs=p.runs,
        episodes=p.episodes,
        max_horizon=p.max_horizon,
        seed=p.seed,
        first_run=p.first_run,
        target=p.target,
        device=resolve_device(p.device),
    )


def other_target(cfg: AccuracyConfig) -> AccuracyConfig:
    return replace(cfg, target=next(t for t in TARGETS if t != cfg.target))
