"""The planning experiment (paper Fig. 4): MAC whose critic learns from model-free or model-based targets.

A learner is (critic, horizon n); each of its R runs has its own environment, buffer,
actor-critic and models, on the shared episode loop of ``experiments.PopulationExperiment``.
Learners whose networks do not depend on n (model_free_nstep, one_step) share one population
with the horizon on the run axis; the multi-step model has n networks, so each of its horizons
is a population of its own (``populations``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import pandas as pd
import torch
from tqdm import tqdm

from ..config import (
    BLOCK_PARAMS,
    CONTROL_DEVICE_PARAM,
    Block,
    ControlHyperparams,
    NotebookParams,
    NotebookSpec,
    Param,
    resolve_device,
    run_blocks,
    torch_threads,
)
from ..critics import CRITIC_RECORDS
from ..domains import CONTROL_ENV_IDS, TerminationHyperparams, domain
from ..util.results import check_rows, ordered, save_csv
from ..util.rng import run_seeds
from .dynamics import true_dynamics
from .envs import Episodes, check_env_id, time_sum
from .experiments import (
    CONTROL_THREADS,
    TUNING_SEED,
    PopulationExperiment,
    check_population_device,
    domain_presets,
    transition_kwargs,
)
from .models import MultiStepModel, OneStepModel, RewardModel, TerminationModel, UnrolledModel
from .planning import ALL_CRITICS, BOOTSTRAPS, CRITICS, LEARNED_TRANSITION, TRUE_RT_CRITICS, critic_target
from .rollout import REAL_PARTS, prediction_errors

PLANNING_CRITICS = tuple(c.name for c in CRITIC_RECORDS.values() if c.rolls_out)  # Algorithm 1's critics

# The n = 1 control: the one-step critic at n = 1 with each subset of its learned parts (rollout.REAL_PARTS:
# next state, reward, terminal flag) replaced by the sampled transition's real one. "none" is the one-step
# critic itself; "s+r+done" computes TD(0)'s target, bit for bit.
CONTROL_VARIANTS = ("none", "s", "r", "done", "s+r", "s+done", "r+done", "s+r+done")

STEP_SIZES = ("domain", "per_learner")  # PlanningConfig.step_sizes: the primary protocol, or the robustness one


def learner_critic_lr(env_id: str, critic: str, n: int) -> float:
    """The robustness protocol's step size of learner (critic, n) on ``env_id`` (``Domain.learner_critic_lr``).
    The multi-step critic at n = 1 is the one-step critic's estimator and takes its value."""
    key = ("one_step", 1) if (critic, n) == ("multi_step", 1) else (critic, n)
    tuned = domain(env_id).learner_critic_lr
    if key not in tuned:
        horizons = sorted({h for c, h in tuned if c == critic})
        raise Param("horizons", "list[int]", "", minimum=1).fail(
            [n], f"step_sizes='per_learner' has a tuned step size for {critic!r} at n in {horizons} only"
        )
    return tuned[key]


@dataclass(frozen=True)
class PlanningConfig:
    """One population of the planning experiment: ``runs`` runs of MAC with one critic target at each
    of ``horizons`` (run slot j is horizon ``horizons[j // runs]``, run ``j % runs``)."""

    env_id: str = "CartPole-v1"
    critic: str = "multi_step"
    horizons: tuple[int, ...] = (3,)  # n of the target; (0,) for model_free (TD(0) has none)
    runs: int = 5
    episodes: int = 100
    rollouts: int = 1  # K of Algorithm 1
    bootstrap: str = "gamma_n"  # γⁿ (correct) or "paper" (γⁿ⁻¹ as printed)
    seed: int = 0
    first_run: int = 0  # runs first_run … first_run + runs − 1 (a block of a sweep), each with its own seed
    critic_lr: float | None = None  # None: as ``step_sizes`` says
    step_sizes: str = "domain"  # domain: Domain.critic_lr for every learner; per_learner: learner_critic_lr
    reward_lr: float | None = None  # None: Domain.reward_lr
    termination: TerminationHyperparams | None = None  # None: Domain.termination
    hyperparams: ControlHyperparams | None = None  # None: the appendix column of env_id
    device: str = "cpu"  # where the population's tensors live (the environments run on the host)
    # The n = 1 control's variants on the run axis (CONTROL_VARIANTS; critic one_step, n = 1 only), slot j
    # of variant j // runs: ("none",) is the plain critic.
    real: tuple[str, ...] = ("none",)

    def __post_init__(self) -> None:
        check_env_id(self.env_id)
        check_population_device(self.device)
        Param("critic", "str", "", ALL_CRITICS).check(self.critic)
        Param("bootstrap", "str", "", BOOTSTRAPS).check(self.bootstrap)
        Param("step_sizes", "str", "", STEP_SIZES).check(self.step_sizes)
        for name in ("runs", "episodes", "rollouts"):
            Param(name, "int", "", minimum=1).check(getattr(self, name))
        Param("seed", "int", "", minimum=0).check(self.seed)
        Param("first_run", "int", "", minimum=0).check(self.first_run)
        object.__setattr__(self, "horizons", tuple(self.horizons))
        param = Param("horizons", "list[int]", "", minimum=0)
        param.check(list(self.horizons))
        if self.critic == "model_free" and self.horizons != (0,):
            raise param.fail(list(self.horizons), "critic 'model_free' (TD(0)) has no horizon: expected [0]")
        if self.critic != "model_free" and (min(self.horizons) < 1 or len(set(self.horizons)) < len(self.horizons)):
            raise param.fail(list(self.horizons), f"critic {self.critic!r} needs distinct horizons >= 1")
        object.__setattr__(self, "real", tuple(self.real))
        real = Param("real", "list[str]", "", CONTROL_VARIANTS)
        real.check(list(self.real))
        if len(set(self.real)) < len(self.real):
            raise real.fail(list(self.real), "values must be distinct")
        if self.real != ("none",) and (self.critic != "one_step" or self.horizons != (1,)):
            raise real.fail(list(self.real), "the n = 1 control is of critic 'one_step' at horizons [1] only")

    @property
    def hp(self) -> ControlHyperparams:
        return self.hyperparams or domain(self.env_id).hp

    def slot_horizons(self) -> torch.Tensor:
        """The horizon of every run slot, (len(real) · len(horizons) · runs,)."""
        return torch.tensor(self.horizons, device="cpu").repeat_interleave(self.runs).repeat(len(self.real))

    def slot_real(self) -> list[str]:
        """The n = 1 control variant of every run slot."""
        return [v for v in self.real for _ in range(len(self.horizons) * self.runs)]

    def slot_critic_lrs(self) -> float | list[float]:
        """The critic step size of every run slot: the domain's, or each learner's own (``step_sizes``)."""
        if self.critic_lr is not None:
            return self.critic_lr
        if self.step_sizes == "domain":
            return domain(self.env_id).critic_lr
        return [learner_critic_lr(self.env_id, self.critic, n) for n in self.slot_horizons().tolist()]

    def slot_seeds(self) -> list[int]:
        """Run r has the same seed at every horizon (and in every critic's population): paired runs."""
        return run_seeds(self.seed, self.runs, self.first_run) * (len(self.horizons) * len(self.real))


class PlanningExperiment(PopulationExperiment):
    """Section 4.2: the critic's target G comes from ``critic``; model-based critics learn their
    transition model (one-step or multi-step), reward model and termination model on the agent's
    own data, update them first after each episode, then plan with them (Algorithm 1).

    Both transition models draw from one stream name ("transition"): at n = 1 the one-step and
    the multi-step learner are the same computation when their critic step sizes agree, and at
    every n their first networks start from the same weights (common random numbers).
    """

    def __init__(
        self, cfg: PlanningConfig, seeds: Sequence[int] | None = None, critic_lr: float | Sequence[float] | None = None
    ):
        self.cfg = cfg
        hp = cfg.hp
        seeds = list(seeds) if seeds is not None else cfg.slot_seeds()
        if len(seeds) != len(cfg.real) * len(cfg.horizons) * cfg.runs:
            raise ValueError(
                f"parameter 'seeds' has {len(seeds)} values: expected one per run slot "
                f"({len(cfg.real)} variants x {len(cfg.horizons)} horizons x {cfg.runs} runs)"
            )
        lr = critic_lr if critic_lr is not None else cfg.slot_critic_lrs()
        super().__init__(cfg.env_id, seeds, hp, lr, cfg.device, pad_episodes=True)
        self.horizon = cfg.slot_horizons()
        self._own_horizon = (self.horizon[:, None] - 1).to(self.device)  # sent once: measure reads by it
        d, A = self.envs.obs_dim, self.envs.n_actions
        kind = LEARNED_TRANSITION.get(cfg.critic)
        if kind is not None:
            common = transition_kwargs(hp, self.envs)
            build = {
                "multi_step": lambda: MultiStepModel(
                    self.streams, d, A, max(cfg.horizons), name="transition", **common
                ),
                "one_step": lambda: OneStepModel(self.streams, d, A, name="transition", **common),
                "unrolled": lambda: UnrolledModel(self.streams, d, A, max(cfg.horizons), name="transition", **common),
            }
            self.models = {"transition": build[kind]()}
        if kind is not None and cfg.critic not in TRUE_RT_CRITICS:
            th = cfg.termination or domain(cfg.env_id).termination
            self.models |= {
                "reward": RewardModel(
                    self.streams,
                    d,
                    A,
                    hp.reward_hidden,
                    cfg.reward_lr or domain(cfg.env_id).reward_lr,
                    hp.reward_batches_per_episode,
                    hp.reward_batch_size,
                ),
                "termination": TerminationModel(
                    self.streams, d, th.hidden, th.lr, th.batches_per_episode, th.batch_size
                ),
            }
        n = self.horizon if cfg.critic != "model_free" else 1
        true = true_dynamics(cfg.env_id) if cfg.critic in TRUE_RT_CRITICS else None
        real = None
        if cfg.real != ("none",):
            parts = [[part in v.split("+") for part in REAL_PARTS] for v in cfg.slot_real()]
            real = torch.tensor(parts, dtype=torch.bool, device="cpu").to(self.device)
        self.target_fn = critic_target(
            cfg.critic, self.agent, n, cfg.rollouts, cfg.bootstrap, **self.models, true=true, real=real
        )

    @torch.no_grad()
    def measure(self, ep: Episodes) -> dict[str, torch.Tensor]:
        """Per run, on the episode just played (before anything trains on it): the critic's value
        against the true discounted return on the states it visited, and each model's held-out error:
        the reward model's squared error beside the variance of the episode's rewards (what predicting
        their mean would score), mixed by the termination model's P̂ as a target mixes it and, apart,
        given the real outcome (its two heads' own error); the termination model's Brier score beside
        the episode's terminal rate, its mean probability and AUROC; the transition model's error at
        the run's own n."""
        mask = ep.step_mask()
        T = mask.sum(1).clamp(min=1)
        states = ep.obs[:, :-1]
        q = self.agent.q(states).gather(-1, ep.actions[..., None])[..., 0]
        out = {
            "value_mean": time_sum(q, mask) / T,
            "return_mean": time_sum(discounted_returns(ep, self.agent.gamma), mask) / T,
        }
        if "reward" not in self.models:
            return out | self._transition_error(ep)
        nxt = ep.obs[:, 1:]
        p = self.models["termination"].predict(nxt)
        r_hat = self.models["reward"].predict(states, ep.actions, nxt, p)
        r_mean = time_sum(ep.rewards, mask) / T
        out["reward_mse"] = time_sum((r_hat - ep.rewards) ** 2, mask) / T
        y = ep.terminal_step()
        heads = self.models["reward"].predict(states, ep.actions, nxt, y.float())  # given the real outcome
        out["reward_heads_mse"] = time_sum((heads - ep.rewards) ** 2, mask) / T
        out["reward_var"] = time_sum((ep.rewards - r_mean[:, None]) ** 2, mask) / T
        out["termination_brier"] = time_sum((p - y.float()) ** 2, mask) / T
        out["termination_p_mean"] = time_sum(p, mask) / T
        out["terminal_rate"] = time_sum(y.float(), mask) / T
        out["termination_auroc"] = episode_auroc(p, y, mask)
        return out | self._transition_error(ep)

    def _transition_error(self, ep: Episodes) -> dict[str, torch.Tensor]:
        """The transition model's held-out error at each run's own n (none without a learned one)."""
        if "transition" not in self.models:
            return {}
        mse = prediction_errors(self.models["transition"], ep, max(self.cfg.horizons)).mse
        return {"transition_mse": mse.gather(1, self._own_horizon)[:, 0]}


def discounted_returns(ep: Episodes, gamma: float) -> torch.Tensor:
    """Σ_{k≥t} γ^{k−t} r_k to the episode's end, for every step t of every run: (R, T_max)."""
    r = (ep.rewards * ep.step_mask()).double()
    g = torch.zeros(r.shape[0], dtype=torch.float64, device=r.device)
    out = torch.zeros_like(r)
    for t in reversed(range(r.shape[1])):
        g = r[:, t] + gamma * g
        out[:, t] = g
    return out.float()


def episode_auroc(p: torch.Tensor, terminal: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """AUROC of P̂(terminal) on one episode per run: the fraction of its non-terminal transitions
    scored below its terminal one (ties count ½); NaN for an episode that did not terminate."""
    pos = torch.where(terminal, p, 0.0).sum(1)
    neg = mask & ~terminal
    below = ((p < pos[:, None]).float() + 0.5 * (p == pos[:, None]).float()) * neg
    auc = below.sum(1) / neg.sum(1).clamp(min=1)
    return torch.where(terminal.any(1) & (neg.sum(1) > 0), auc, float("nan"))


@dataclass
class PlanningResult:
    returns: pd.DataFrame  # env_id, run, episode, horizon, critic, return, length, terminated
    diagnostics: pd.DataFrame  # env_id, run, episode, horizon, critic, value_mean, return_mean, model errors
    seconds: pd.DataFrame  # env_id, critic, horizon, seconds


def run_planning(
    cfg: PlanningConfig,
    progress: bool = True,
    seeds: Sequence[int] | None = None,
    critic_lr: float | Sequence[float] | None = None,
    threads: int | None = CONTROL_THREADS,
) -> PlanningResult:
    """Run one population for ``cfg.episodes`` episodes; rows carry each slot's run and horizon."""
    exp = PlanningExperiment(cfg, seeds, critic_lr)
    slots = len(exp.seeds)
    run, horizon = [cfg.first_run + j % cfg.runs for j in range(slots)], exp.horizon.numpy()
    lrs = critic_lr if critic_lr is not None else cfg.slot_critic_lrs()
    lrs = list(lrs) if isinstance(lrs, (list, tuple)) else [lrs] * slots

    control = {"real": cfg.slot_real()} if cfg.real != ("none",) else {}

    def rows(episode: int, **columns: Any) -> pd.DataFrame:  # the tidy key columns first
        keys = {"env_id": cfg.env_id, "run": run, "episode": episode, "horizon": horizon, "critic": cfg.critic}
        return pd.DataFrame({**keys, **control, **columns})

    returns, diagnostics = [], []
    start = time.perf_counter()
    bar = tqdm(
        range(cfg.episodes),
        desc=f"{cfg.env_id} {cfg.critic} n={list(cfg.horizons)}",
        disable=not progress,
        mininterval=2.0,
    )
    for _ in bar:
        with torch_threads(threads):
            rec = exp.step()
        ep = rec.episodes
        returns.append(
            rows(
                rec.episode,
                **{
                    "return": ep.returns().double().cpu().numpy(),
                    "length": ep.lengths.cpu().numpy(),
                    "terminated": ep.terminated.cpu().numpy(),
                    "critic_lr": lrs,
                },
            )
        )
        if rec.measured:
            diagnostics.append(rows(rec.episode, **{k: v.double().cpu().numpy() for k, v in rec.measured.items()}))
        bar.set_postfix(mean_return=f"{float(ep.returns().mean()):.1f}")
    seconds = time.perf_counter() - start
    return PlanningResult(
        pd.concat(returns, ignore_index=True),
        pd.concat(diagnostics, ignore_index=True) if diagnostics else pd.DataFrame(),
        pd.DataFrame(
            [
                {
                    "env_id": cfg.env_id,
                    "critic": cfg.critic,
                    "horizons": " ".join(map(str, cfg.horizons)),
                    "first_run": cfg.first_run,
                    "runs": cfg.runs,
                    "episodes": cfg.episodes,
                    "seconds": seconds,
                }
            ]
        ),
    )


def populations(critics: Sequence[str], horizons: Sequence[int]) -> list[tuple[str, tuple[int, ...]]]:
    """The populations of a sweep as (critic, horizons): model_free once (no horizon); model_free_nstep
    and one_step each one population over all horizons (their networks do not depend on n); the
    multi-step model one population per horizon (it has n networks), and so the unrolled model (its loss
    unrolls n steps)."""
    out: list[tuple[str, tuple[int, ...]]] = []
    for critic in ALL_CRITICS:  # the canonical order, whatever order they were asked in
        if critic not in critics:
            continue
        if critic == "model_free":
            out.append((critic, (0,)))
        elif CRITIC_RECORDS[critic].per_horizon:
            out += [(critic, (n,)) for n in horizons]
        else:
            out.append((critic, tuple(horizons)))
    return out


def run_planning_grid(
    env_id: str, critics: Sequence[str], horizons: Sequence[int], progress: bool = True, **config: Any
) -> PlanningResult:
    """Every learner of the sweep (``populations``), results concatenated."""
    parts = [
        run_planning(PlanningConfig(env_id=env_id, critic=c, horizons=hs, **config), progress)
        for c, hs in populations(critics, horizons)
    ]
    return PlanningResult(
        *(planning_order(pd.concat([getattr(p, f) for p in parts])) for f in ("returns", "diagnostics")),
        pd.concat([p.seconds for p in parts], ignore_index=True),
    )


def robustness_populations(
    env_id: str, critics: Sequence[str], horizons: Sequence[int]
) -> list[tuple[str, tuple[int, ...]]]:
    """The populations the robustness protocol must run: the learners whose own tuned step size
    (``learner_critic_lr``) is not the domain's. Every other learner's robustness run is its primary
    run: the same seeds and the same step size give the same numbers."""
    out = []
    for critic, hs in populations(critics, horizons):
        own = [n for n in hs if learner_critic_lr(env_id, critic, n) != domain(env_id).critic_lr]
        if own:
            out.append((critic, tuple(own)))
    return out


def run_robustness(primary: PlanningResult, progress: bool = True, **config: Any) -> PlanningResult:
    """The planning grid under the robustness protocol (each learner its own tuned step size): the
    learners of ``robustness_populations`` run now, the others are taken from ``primary``.
    ``config`` are ``run_planning_grid``'s keywords, as for the primary grid."""
    env_id, critics, horizons = config["env_id"], config["critics"], config["horizons"]
    rest = {k: v for k, v in config.items() if k not in ("env_id", "critics", "horizons")}
    rerun = robustness_populations(env_id, critics, horizons)
    parts = [
        run_planning(PlanningConfig(env_id=env_id, critic=c, horizons=hs, step_sizes="per_learner", **rest), progress)
        for c, hs in rerun
    ]
    replaced = {(c, n) for c, hs in rerun for n in hs}

    def kept(t: pd.DataFrame) -> pd.DataFrame:
        return t[[(c, n) not in replaced for c, n in zip(t["critic"], t["horizon"])]] if len(t) else t

    tables = [
        planning_order(pd.concat([kept(getattr(primary, f)), *(getattr(p, f) for p in parts)], ignore_index=True))
        for f in ("returns", "diagnostics")
    ]
    seconds = pd.concat([p.seconds for p in parts], ignore_index=True) if parts else primary.seconds.iloc[:0]
    return PlanningResult(*tables, seconds)


def run_control(
    env_id: str, runs: int, episodes: int, seed: int = 0, device: str = "cpu", progress: bool = True
) -> PlanningResult:
    """The n = 1 control: the one-step critic at n = 1 in every variant of ``CONTROL_VARIANTS``, one
    population (variant on the run axis); run r has the seed of run r of every learner of the grid."""
    cfg = PlanningConfig(
        env_id=env_id,
        critic="one_step",
        horizons=(1,),
        runs=runs,
        episodes=episodes,
        seed=seed,
        device=device,
        real=CONTROL_VARIANTS,
    )
    return run_planning(cfg, progress)


def planning_control(p: "PlanningParams") -> PlanningResult | None:
    """The control of a notebook run, when ``p.control_runs`` > 0 (else None): ``run_control`` at its episodes."""
    if not p.control_runs:
        return None
    return run_control(p.env_id, p.control_runs, p.episodes, p.seed, resolve_device(p.device))


def load_control_runs(out: Path) -> pd.DataFrame | None:
    """The control's per-run AUCs in ``out`` (``control_runs.csv``: as a notebook run or `paperlib control`
    wrote it), or None."""
    path = out / "control_runs.csv"
    return pd.read_csv(path) if path.exists() else None


def planning_order(table: pd.DataFrame) -> pd.DataFrame:
    """Rows of a returns or diagnostics table by critic (in CRITICS order), horizon, episode, run."""
    return ordered(table, ["critic", "horizon", "episode", "run"], {"critic": ALL_CRITICS}) if len(table) else table


@dataclass(frozen=True, kw_only=True)
class PlanningParams(NotebookParams):
    """The parameters of a run of 02_planning (``SPEC``), resolved and validated."""

    env_id: str
    runs: int
    episodes: int
    horizons: list[int]
    critics: list[str]
    rollouts: int
    bootstrap: str
    device: str
    robustness: bool
    control_runs: int
    first_run: int
    from_sweep: bool


def load_planning(p: PlanningParams, out: Path) -> PlanningResult:
    """The result of a notebook run from the raw tables `paperlib sweep` merged into ``out``, checked
    to hold every learner, run and episode that ``p`` asks for."""
    returns, diagnostics, seconds = (pd.read_csv(out / f) for f in ("planning.csv", "diagnostics.csv", "timings.csv"))
    learners = [(c, n) for c, hs in populations(p.critics, p.horizons) for n in hs]
    runs = range(p.first_run, p.first_run + p.runs)
    for table, name, episodes in ((returns, "planning.csv", 0), (diagnostics, "diagnostics.csv", 1)):
        expected = {(c, n, r, e) for c, n in learners for r in runs for e in range(episodes, p.episodes)}
        check_rows(table, ("critic", "horizon", "run", "episode"), expected, str(out / name))
    return PlanningResult(returns, diagnostics, seconds)


def planning_tables(
    p: PlanningParams | Any, out: Path, progress: bool = True, config: Callable[[Any], dict] | None = None
) -> PlanningResult:
    """The raw tables of a planning run (a block's, in a sweep), written in ``out``: planning.csv,
    diagnostics.csv and timings.csv, computed from ``config(p)`` (None: ``planning_config``), or with
    ``p.from_sweep`` read from what the sweep merged there."""
    result = (
        load_planning(p, out)
        if p.from_sweep
        else run_planning_grid(progress=progress, **(config or planning_config)(p))
    )
    for name, table in (("planning", result.returns), ("diagnostics", result.diagnostics), ("timings", result.seconds)):
        save_csv(table, out / f"{name}.csv", p.as_dict())
    return result


def _planning_blocks(p: PlanningParams, runs_per_task: int) -> list[Block]:
    """A job of 02 as sweep tasks: each population of ``populations`` (a critic over the horizons it
    shares one population for, or the multi-step model at one n) alone, its runs in blocks. Run r
    keeps its seed in every block, so learners stay paired by seed."""
    tables = {name: name for name in ("planning.csv", "diagnostics.csv", "timings.csv")}
    blocks = []
    for critic, horizons in populations(p.critics, p.horizons):
        learner = {"critics": [critic], "horizons": list(horizons) if critic != "model_free" else list(p.horizons)}
        cost = sum(1 + n if critic in PLANNING_CRITICS else 1 for n in horizons)  # rollouts grow with n
        name = critic if critic == "model_free" else f"{critic}-n{'_'.join(map(str, horizons))}"
        for first, count in run_blocks(p.runs, runs_per_task):
            # A block runs the primary protocol only; the robustness learners and the n = 1 control run in
            # the merge, over all runs (a preset without a control gives its blocks no such parameter).
            params = {**learner, "first_run": first, "runs": count, "robustness": False}
            params |= {"control_runs": 0} if p.control_runs else {}
            blocks.append(Block(params, tables, count * p.episodes * cost, f"{name}-runs{first}-{first + count - 1}"))
    return blocks


_PLANNING_QUICK = dict(
    seed=0,
    env_id="CartPole-v1",
    runs=10,
    horizons=[1, 3, 10],
    critics=list(CRITICS),
    rollouts=1,
    bootstrap="gamma_n",
    device="cpu",
    robustness=True,
    control_runs=10,
    first_run=0,
    from_sweep=False,
)


class PlanningSpec(NotebookSpec):
    """NotebookSpec plus this notebook's cross-parameter checks (all before any work)."""

    def resolve(self, given: Mapping[str, Any]) -> PlanningParams:
        p = super().resolve(given)
        params = {q.name: q for q in self.all_params}
        if p.seed == TUNING_SEED:
            raise params["seed"].fail(
                p.seed, f"base seed {TUNING_SEED} is reserved for tuning runs; reported runs never use it"
            )
        for name in ("horizons", "critics"):
            values = getattr(p, name)
            if len(set(values)) != len(values):
                raise params[name].fail(values, "values must be distinct")
        if p.robustness:
            for critic, hs in populations(p.critics, p.horizons):
                for n in hs:
                    learner_critic_lr(p.env_id, critic, n)  # a horizon without a tuned step size fails here
        return p


SPEC = PlanningSpec(
    name="02_planning",
    title="Planning with the models: critic targets from model-free, one-step and multi-step rollouts (paper Fig. 4)",
    params=(
        Param("env_id", "str", "control domain", CONTROL_ENV_IDS),
        Param("runs", "int", "independent runs per learner (paired by seed across learners)", minimum=1),
        Param("episodes", "int", "episodes per run", minimum=1),
        Param("horizons", "list[int]", "horizons n of the n-step and model-based targets", minimum=1),
        Param("critics", "list[str]", "critic targets compared", choices=CRITICS),
        Param("rollouts", "int", "K, model rollouts averaged per target (Algorithm 1)", minimum=1),
        Param("bootstrap", "str", "gamma_n: γⁿ Q̂(sₙ,aₙ) (correct); paper: γⁿ⁻¹ as printed", BOOTSTRAPS),
        CONTROL_DEVICE_PARAM,
        Param(
            "robustness",
            "bool",
            "also run every learner at its own tuned step size (needs the tuned horizons 1, 3, 10)",
        ),
        Param(
            "control_runs",
            "int",
            "runs of the n = 1 control (the one-step critic with its learned parts replaced by the real ones); "
            "0: read what `paperlib control` wrote, if anything",
            minimum=0,
        ),
        *BLOCK_PARAMS,
    ),
    presets={
        "smoke": {**_PLANNING_QUICK, "runs": 2, "episodes": 3, "horizons": [1, 3], "control_runs": 2},
        "quick": _PLANNING_QUICK,
        "paper": {
            **_PLANNING_QUICK,
            "runs": 50,
            "horizons": [1, 2, 3, 5, 7, 10],
            "robustness": False,
            "control_runs": 0,
        },
    },
    domains=domain_presets(),
    blocks=_planning_blocks,
    block_tables=planning_tables,
    config=PlanningParams,
    domain_param="env_id",
    table_order={"planning.csv": planning_order, "diagnostics.csv": planning_order},
)


def planning_config(p: PlanningParams) -> dict[str, Any]:
    """The sweep a notebook's resolved parameters describe, as ``run_planning_grid`` keywords."""
    return dict(
        env_id=p.env_id,
        critics=p.critics,
        horizons=p.horizons,
        runs=p.runs,
        episodes=p.episodes,
        rollouts=p.rollouts,
        bootstrap=p.bootstrap,
        seed=p.seed,
        first_run=p.first_run,
        device=resolve_device(p.device),
    )
