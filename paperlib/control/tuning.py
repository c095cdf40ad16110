"""Critic step sizes "tuned from the list" of the appendix on tuning seeds, and the committed evidence.

Two protocols, both fixed before their data (``PROTOCOLS``):

* ``domain`` (primary): one critic step size per domain, the TD(0) learner's best mean return AUC
  over the appendix's list, at the paper preset's episode budget, 20 runs per value. The paper
  "performed a fixed number of updates to the critic network, and just varied the type of updates":
  every critic of ``02_planning`` at every horizon, and the learner of ``01_accuracy``, use it
  (``domains.Domain.critic_lr``).
* ``learner`` (robustness, quick preset only): each (critic, n) its own best, at the quick preset's
  budget, 10 runs per value, n = 1, 3, 10; the multi-step critic at n = 1 takes the one-step critic's
  value, because there the two are the same estimator (``domains.Domain.learner_critic_lr``).

Every step size of one sweep runs on the same tuning seeds (common random numbers), so two values
are compared on the same environments and initial networks. No reported run uses a tuning seed.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from ..config import Param, repo_root
from ..domains import TerminationHyperparams, domain
from ..util.rng import run_seeds
from .experiments import TUNING_SEED
from .planning import CRITICS
from .planning_experiment import PlanningConfig, populations, run_planning


@dataclass(frozen=True)
class Protocol:
    """How a step size is chosen: the best mean return AUC over the appendix's list on tuning seeds."""

    name: str
    preset: str  # whose episodes per domain (Domain.episodes) it runs
    runs_per_lr: int
    horizons: tuple[int, ...]  # the horizons n tuned for the n-step and model-based critics
    critics: tuple[str, ...]
    summary: str

    def episodes(self, env_id: str) -> int:
        return domain(env_id).episodes[self.preset]


DOMAIN = Protocol(
    "domain",
    "paper",
    20,
    (),
    ("model_free",),
    "one step size per domain: TD(0)'s best return AUC, paper-preset episodes, 20 runs per value",
)
LEARNER = Protocol(
    "learner",
    "quick",
    10,
    (1, 3, 10),
    CRITICS,
    "one step size per (critic, n): its own best return AUC, quick-preset episodes, 10 runs per value",
)
PROTOCOLS: dict[str, Protocol] = {p.name: p for p in (DOMAIN, LEARNER)}


def tuned_horizons(protocol: Protocol, critic: str) -> tuple[int, ...]:
    """The horizons at which ``critic``'s step size is tuned: none for TD(0) (stored as 0); the
    multi-step critic leaves out n = 1, where it is the one-step critic's estimator."""
    if critic == "model_free":
        return (0,)
    if critic == "multi_step":
        return tuple(n for n in protocol.horizons if n > 1)
    return protocol.horizons


def check_protocol(name: str, critic: str) -> Protocol:
    protocol = Param("protocol", "str", "", tuple(PROTOCOLS)).check(name)
    Param("critic", "str", "", PROTOCOLS[protocol].critics).check(critic)
    return PROTOCOLS[protocol]


def tune_critic_lr(
    env_id: str,
    critic: str = "model_free",
    protocol: str = "domain",
    episodes: int | None = None,
    runs_per_lr: int | None = None,
    horizons: Sequence[int] | None = None,
    progress: bool = True,
) -> pd.DataFrame:
    """Sweep the appendix's critic step sizes for one critic on the tuning seeds.

    Per (horizon, step size): the mean over runs of the run's mean return over all episodes (its
    area under the learning curve, the selection criterion), its standard error over runs, and the
    mean over the last quarter of the episodes. Every (horizon, step size) has the same run seeds.
    """
    p = check_protocol(protocol, critic)
    lrs = domain(env_id).hp.critic_lrs
    episodes = episodes or p.episodes(env_id)
    R = runs_per_lr or p.runs_per_lr
    hs = tuple(horizons) if horizons is not None else tuned_horizons(p, critic)
    per_run = [lr for lr in lrs for _ in range(R)]
    parts = []
    for c, group in populations([critic], hs):
        cfg = PlanningConfig(env_id=env_id, critic=c, horizons=group, runs=len(per_run), episodes=episodes)
        seeds = run_seeds(TUNING_SEED, R) * (len(lrs) * len(group))
        parts.append(run_planning(cfg, progress, seeds=seeds, critic_lr=per_run * len(group)).returns)
    df = pd.concat(parts, ignore_index=True)
    df["critic_lr"] = [per_run[r] for r in df["run"]]
    keys = ["horizon", "critic_lr"]
    per_run_auc = df.groupby([*keys, "run"])["return"].mean()
    late = df[df["episode"] >= episodes * 3 // 4].groupby([*keys, "run"])["return"].mean()
    table = pd.DataFrame(
        {
            "auc": per_run_auc.groupby(keys).mean(),
            "auc_sem": per_run_auc.groupby(keys).sem(),
            "final": late.groupby(keys).mean(),
        }
    ).reset_index()
    return table.assign(env_id=env_id, critic=critic, episodes=episodes, runs=R, seed=TUNING_SEED, protocol=p.name)[
        ["env_id", "protocol", "critic", "horizon", "critic_lr", "auc", "auc_sem", "final", "episodes", "runs", "seed"]
    ]


def best_step_sizes(table: pd.DataFrame) -> dict[int, float]:
    """Per horizon of a tuning table: the step size with the highest mean return AUC."""
    return {int(h): float(g.loc[g["auc"].idxmax(), "critic_lr"]) for h, g in table.groupby("horizon")}


def tuning_dir() -> Path:
    """The committed tuning evidence: outputs/tuning/ of the checkout (not $PAPERLIB_OUTPUT_ROOT)."""
    return repo_root() / "outputs" / "tuning"


def tuning_path(env_id: str, protocol: str = "domain", critic: str = "model_free") -> Path:
    """Where the committed tuning table of one domain (``domain``) or (domain, critic) (``learner``) lives."""
    name = f"domain_lr_{env_id}.csv" if protocol == "domain" else f"learner_lr_{env_id}_{critic}.csv"
    return tuning_dir() / "planning" / name


def tuning_evidence(env_id: str) -> pd.DataFrame:
    """Every committed tuning table of ``env_id``, both protocols, one row per (critic, horizon, step size)."""
    paths = [tuning_path(env_id, "domain")] + [tuning_path(env_id, "learner", c) for c in LEARNER.critics]
    found = [pd.read_csv(path) for path in paths if path.exists()]
    return pd.concat(found, ignore_index=True) if found else pd.DataFrame()


def step_size_table(env_id: str) -> pd.DataFrame:
    """The critic step sizes ``02_planning`` uses on ``env_id`` under each protocol, each beside the best of
    the committed sweep it comes from, with that best's AUC (no such columns where none is committed)."""
    evidence = tuning_evidence(env_id)
    rows = [
        {"protocol": "domain", "critic": "every critic", "horizon": "every n", "critic_lr": domain(env_id).critic_lr}
    ]
    rows += [
        {"protocol": "learner", "critic": c, "horizon": n, "critic_lr": lr}
        for (c, n), lr in domain(env_id).learner_critic_lr.items()
    ]
    for row in rows:
        # The sweep behind the row: TD(0)'s for the domain; the multi-step critic at n = 1 has the one-step one's.
        critic, n = ("model_free", 0) if row["protocol"] == "domain" else (row["critic"], row["horizon"])
        critic = "one_step" if (critic, n) == ("multi_step", 1) else critic
        if evidence.empty:
            continue
        sweep = evidence[
            (evidence["protocol"] == row["protocol"]) & (evidence["critic"] == critic) & (evidence["horizon"] == n)
        ]
        if len(sweep):
            best = sweep.loc[sweep["auc"].idxmax()]
            row.update(best_in_sweep=float(best["critic_lr"]), best_auc=float(best["auc"]), runs=int(best["runs"]))
    return pd.DataFrame(rows)


REWARD_CHECK_RUNS = 4


def _check_run(env_id: str, runs: int, episodes: int, progress: bool, **config) -> tuple[pd.DataFrame, pd.DataFrame]:
    """A model check's population: one-step planning at n = 1 on the tuning seeds with ``config``; its
    diagnostics, all and of the second half of the episodes."""
    cfg = PlanningConfig(env_id, "one_step", (1,), runs, episodes, seed=TUNING_SEED, **config)
    d = run_planning(cfg, progress).diagnostics
    return d, d[d["episode"] >= episodes // 2]


def reward_check_lrs(env_id: str) -> tuple[float, ...]:
    """The reward step sizes the check compares on ``env_id``: the appendix's, and 10⁻², 10⁻³, 10⁻⁴."""
    return tuple(sorted({domain(env_id).hp.reward_lr, 1e-2, 1e-3, 1e-4}, reverse=True))


def reward_lr_check(
    env_id: str,
    lrs: Sequence[float] | None = None,
    episodes: int | None = None,
    runs: int = REWARD_CHECK_RUNS,
    progress: bool = True,
) -> pd.DataFrame:
    """The reward model's step size under Adam (the appendix gives one, not its optimiser): the reward
    model's held-out squared error (on each episode before it trains on it) at each of ``lrs`` (None:
    ``reward_check_lrs``), one-step planning at n = 1, tuning seeds, every value on the same seeds.
    ``best_reward_lr`` reads the result; ``reward_var`` is what predicting each episode's mean reward
    would score."""
    episodes = episodes or domain(env_id).episodes["quick"] // 2
    rows = []
    for lr in lrs or reward_check_lrs(env_id):
        d, late = _check_run(env_id, runs, episodes, progress, reward_lr=lr)
        rows.append(
            {
                "env_id": env_id,
                "reward_lr": lr,
                "appendix": lr == domain(env_id).hp.reward_lr,
                "reward_heads_mse_second_half": late["reward_heads_mse"].mean(),
                "reward_mse_second_half": late["reward_mse"].mean(),
                "reward_var_second_half": late["reward_var"].mean(),
                "reward_mse_max": d["reward_mse"].max(),
                "finite": bool(np.isfinite(d["reward_mse"]).all()),
                "episodes": episodes,
                "runs": runs,
                "seed": TUNING_SEED,
            }
        )
    return pd.DataFrame(rows)


def best_reward_lr(check: pd.DataFrame) -> float:
    """The rule: the step size whose reward heads' held-out error (given each transition's real outcome)
    over the second half of the episodes is lowest, among those whose error stayed finite (a tie: the
    appendix's). It replaced, before any reported run, a rule on the error mixed by the termination
    model's P̂, which on Lunar Lander is mostly that model's uncertainty at the ±100 terminal steps, the
    same at every reward step size (its pick, 10⁻³ there, is kept in docs/planning.md)."""
    ok = check[check["finite"]].sort_values(["reward_heads_mse_second_half", "appendix"], ascending=[True, False])
    return float(ok["reward_lr"].iloc[0])


TERMINATION_CHECK = ((1e-3, 20), (1e-2, 20), (1e-3, 100), (1e-2, 100))  # (step size, batches per episode)


def termination_check(
    env_id: str,
    settings: Sequence[tuple[float, int]] = TERMINATION_CHECK,
    episodes: int | None = None,
    runs: int = REWARD_CHECK_RUNS,
    progress: bool = True,
) -> pd.DataFrame:
    """The termination model's step size and updates per episode (the paper has no termination model):
    its held-out Brier score (on each episode before it trains on it) beside the episode's terminal rate
    (a constant prediction of that rate scores about the rate), one-step planning at n = 1, tuning seeds,
    every setting on the same seeds. ``best_termination`` reads the result."""
    episodes = episodes or domain(env_id).episodes["quick"] // 2
    rows = []
    for lr, batches in settings:
        termination = replace(TerminationHyperparams(), lr=lr, batches_per_episode=batches)
        _, late = _check_run(env_id, runs, episodes, progress, termination=termination)
        rows.append(
            {
                "env_id": env_id,
                "lr": lr,
                "batches_per_episode": batches,
                "ours_before": (lr, batches) == TERMINATION_CHECK[0],
                "brier_second_half": late["termination_brier"].mean(),
                "terminal_rate_second_half": late["terminal_rate"].mean(),
                "auroc_second_half": late["termination_auroc"].mean(),
                "episodes": episodes,
                "runs": runs,
                "seed": TUNING_SEED,
            }
        )
    return pd.DataFrame(rows)


def best_termination(check: pd.DataFrame) -> tuple[float, int]:
    """The rule, fixed before the check ran: the setting with the lowest held-out Brier score over the
    second half of the episodes (a tie: the setting used before the check)."""
    best = check.sort_values(["brier_second_half", "ours_before"], ascending=[True, False]).iloc[0]
    return float(best["lr"]), int(best["batches_per_episode"])


def termination_path(env_id: str) -> Path:
    """Where the committed termination check of one domain lives."""
    return tuning_dir() / f"termination_{env_id}.csv"


# `paperlib control --preset paper --output-dir outputs/investigations/control`: the n = 1 control of today's
# engine at the paper preset's episodes, beside a paper preset whose learners an older engine computed.
PAPER_CONTROL = Path("outputs") / "investigations" / "control"


def paper_scale_control(env_id: str) -> pd.DataFrame | None:
    """The committed control at the paper preset's episodes (``PAPER_CONTROL``) of ``env_id``, per run, if any."""
    path = repo_root() / PAPER_CONTROL / "paper" / "02_planning" / env_id / "control_runs.csv"
    return pd.read_csv(path) if path.exists() else None


def model_settings(env_id: str) -> pd.DataFrame:
    """The reward and termination models' settings on ``env_id`` beside the appendix's, where it gives one."""
    d = domain(env_id)
    hp, th = d.hp, d.termination
    rows = [
        ("reward model: optimiser", "not given", "Adam"),
        ("reward model: step size", hp.reward_lr, d.reward_lr),
        (
            "reward model: hidden units, batches per episode x size",
            f"{hp.reward_hidden}, {hp.reward_batches_per_episode} x {hp.reward_batch_size}",
            f"the appendix's; {hp.reward_batch_size} of each kind of transition",
        ),
        ("termination model: step size", "no termination model", th.lr),
        (
            "termination model: batches per episode x size",
            "no termination model",
            f"{th.batches_per_episode} x ({th.batch_size} terminal + {th.batch_size} other)",
        ),
    ]
    return pd.DataFrame(rows, columns=["setting", "appendix", "here"])


def termination_evidence(env_id: str) -> pd.DataFrame:
    """The committed termination check of ``env_id`` (``termination_path``), if any."""
    path = termination_path(env_id)
    return pd.read_csv(path) if path.exists() else pd.DataFrame()


def reward_lr_path(env_id: str) -> Path:
    """Where the committed reward step-size check of one domain lives."""
    return tuning_dir() / f"reward_lr_{env_id}.csv"


def reward_lr_evidence(env_id: str) -> pd.DataFrame:
    """The committed reward step-size check of ``env_id`` (``reward_lr_path``), if any."""
    path = reward_lr_path(env_id)
    return pd.read_csv(path) if path.exists() else pd.DataFrame()
