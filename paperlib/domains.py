"""The control domains: one record per environment holds everything the engine knows of it.

A domain is registered once (``register``) and read everywhere else through ``domain(env_id)``;
``CONTROL_ENV_IDS`` lists them in registration order. A domain of your own, in a module of your own,
is registered by naming that module in ``$PAPERLIB_DOMAINS`` (comma-separated): paperlib imports it
right after its own domains, in every process (a papermill kernel, a sweep worker) that imports paperlib.
"""

from __future__ import annotations

import importlib
import os
from dataclasses import dataclass, field
from typing import Mapping

from .config import APPENDIX, ControlHyperparams, Param

DOMAINS_ENV = "PAPERLIB_DOMAINS"


@dataclass(frozen=True)
class TerminationHyperparams:
    """The termination model's settings: ours, since the paper never mentions termination.

    Batches are class-stratified (``batch_size`` terminal and ``batch_size`` other transitions).
    """

    hidden: int = 64
    lr: float = 1e-3
    batches_per_episode: int = 20
    batch_size: int = 64


@dataclass(frozen=True)
class Domain:
    """One control domain: its gymnasium id, the appendix column, the settings the package chose for it
    (each with the check that chose it, see ``docs/engine.md``), and what the notebooks show of it."""

    env_id: str  # the gymnasium id, made with gymnasium.make
    label: str  # its name in figures and reports
    hp: ControlHyperparams  # the appendix's Table 1 column
    # Episodes per run of 01_accuracy and 02_planning per preset (smoke: the preset's own); the paper gives none.
    episodes: Mapping[str, int]
    # The critic step size of the primary protocol (01's learner; every critic of 02 at every n), "tuned
    # from the list" of the appendix by `paperlib tune-critic`: TD(0)'s best return AUC on the tuning seeds
    # at the paper preset's budget (outputs/tuning/planning/domain_lr_<env>.csv; tests/test_planning.py).
    critic_lr: float
    # The robustness protocol's step size of each learner (critic, n): its own best return AUC on tuning
    # seeds at the quick preset's budget (outputs/tuning/planning/learner_lr_<env>_<critic>.csv).
    learner_critic_lr: Mapping[tuple[str, int], float]
    # The reward model's Adam step size (`paperlib check-reward-lr`: the lowest held-out error of the
    # reward heads given the real outcome; outputs/tuning/reward_lr_<env>.csv). The appendix gives a step
    # size but not its optimiser, and under Adam its 0.1 keeps the error far above what smaller steps reach.
    reward_lr: float
    # The termination model's step size and updates (`paperlib check-termination`: the lowest held-out
    # Brier score; outputs/tuning/termination_<env>.csv).
    termination: TerminationHyperparams
    state_labels: tuple[str, ...]  # one per observation component
    positions: tuple[int, ...]  # what observe="positions" keeps: every component but the velocities
    # 05_beyond's episodes per preset where they are not ``episodes``'s (its quick preset is sized to fit
    # beside 01 and 02 in `make reproduce`).
    beyond_episodes: Mapping[str, int] = field(default_factory=dict)
    simulator: str | None = None  # the class of paperlib.control.dynamics with its dynamics in torch
    # Runs per sweep block where this domain's jobs are cut smaller than the notebook's (a block must
    # finish within a sitting: a task stopped before its end is run again whole).
    runs_per_task: Mapping[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if len(self.state_labels) <= max(self.positions, default=-1):
            raise ValueError(f"domain {self.env_id!r}: 'positions' {self.positions} index past its state labels")


DOMAINS: dict[str, Domain] = {}
CONTROL_ENV_IDS: tuple[str, ...] = ()  # the registered domains' ids, in registration order


def register(d: Domain) -> Domain:
    """Add a domain (a second registration of an id replaces the first)."""
    DOMAINS[d.env_id] = d
    global CONTROL_ENV_IDS
    CONTROL_ENV_IDS = tuple(DOMAINS)
    return d


def label(env_id: str) -> str:
    """The name of ``env_id`` in figures and reports; an id not registered here (Breakout's) without its
    namespace and version: "ALE/Breakout-v5" is "Breakout"."""
    if env_id in DOMAINS:
        return DOMAINS[env_id].label
    return env_id.rpartition("/")[2].rpartition("-v")[0] or env_id


def domain(env_id: str) -> Domain:
    """The record of ``env_id``, or a ParameterError naming the registered domains."""
    return DOMAINS[Param("env_id", "str", "control domain", tuple(DOMAINS)).check(env_id)]


register(
    Domain(
        env_id="CartPole-v1",
        label="Cart Pole",
        hp=APPENDIX["CartPole-v1"],
        episodes={"quick": 100, "paper": 300},
        critic_lr=0.025,
        learner_critic_lr={
            ("model_free", 0): 0.01,
            ("model_free_nstep", 1): 0.01,
            ("model_free_nstep", 3): 0.025,
            ("model_free_nstep", 10): 0.025,
            ("one_step", 1): 0.05,
            ("one_step", 3): 0.025,
            ("one_step", 10): 0.01,
            ("multi_step", 3): 0.025,
            ("multi_step", 10): 0.01,
        },
        reward_lr=0.01,
        termination=TerminationHyperparams(lr=1e-2, batches_per_episode=100),
        state_labels=("x", "ẋ", "θ", "θ̇"),
        positions=(0, 2),
        beyond_episodes={"quick": 30},
        simulator="CartPoleDynamics",
    )
)
register(
    Domain(
        env_id="Acrobot-v1",
        label="Acrobot",
        hp=APPENDIX["Acrobot-v1"],
        # Its episodes run to the 500-step limit while its policy is poor and its model batches are 8x
        # larger, so at the quick preset it gets fewer.
        episodes={"quick": 50, "paper": 300},
        critic_lr=0.001,
        learner_critic_lr={
            ("model_free", 0): 0.001,
            ("model_free_nstep", 1): 0.001,
            ("model_free_nstep", 3): 0.0025,
            ("model_free_nstep", 10): 0.005,
            ("one_step", 1): 0.005,
            ("one_step", 3): 0.001,
            ("one_step", 10): 0.005,
            ("multi_step", 3): 0.001,
            ("multi_step", 10): 0.0025,
        },
        reward_lr=0.01,
        termination=TerminationHyperparams(lr=1e-2, batches_per_episode=20),
        state_labels=("cos θ₁", "sin θ₁", "cos θ₂", "sin θ₂", "θ̇₁", "θ̇₂"),
        positions=(0, 1, 2, 3),
        beyond_episodes={"quick": 15},
        simulator="AcrobotDynamics",
    )
)
register(
    Domain(
        env_id="LunarLander-v3",
        label="Lunar Lander",
        hp=APPENDIX["LunarLander-v3"],
        episodes={"quick": 100, "paper": 1000},
        critic_lr=0.01,
        learner_critic_lr={
            ("model_free", 0): 0.025,
            ("model_free_nstep", 1): 0.025,
            ("model_free_nstep", 3): 0.025,
            ("model_free_nstep", 10): 0.01,
            ("one_step", 1): 0.025,
            ("one_step", 3): 0.025,
            ("one_step", 10): 0.01,
            ("multi_step", 3): 0.025,
            ("multi_step", 10): 0.025,
        },
        reward_lr=0.01,
        termination=TerminationHyperparams(lr=1e-3, batches_per_episode=20),
        state_labels=("x", "y", "vx", "vy", "angle", "angular velocity", "left leg", "right leg"),
        positions=(0, 1, 4, 6, 7),
        beyond_episodes={"quick": 30},
        # 1000 episodes a run (the others 300): its blocks are cut smaller (docs/sweep.md).
        runs_per_task={"01_accuracy": 5, "02_planning": 5},
    )
)

for _module in filter(None, (m.strip() for m in os.environ.get(DOMAINS_ENV, "").split(","))):
    importlib.import_module(_module)
