"""05_beyond's experiments: four transition models under two observation settings, Algorithm 1 beside its ceiling.

Not the paper's. The accuracy part is ``experiments.run_accuracy`` with every model of
``experiments.MODELS`` learning beside one agent, once per observation setting (``envs.OBSERVE``);
the planning part is ``planning_experiment.run_planning_grid`` with the paper's four critics and
those of ``planning.BEYOND_CRITICS``, under the primary step-size protocol of ``02_planning``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import pandas as pd

from ..config import (
    BLOCK_PARAMS,
    CONTROL_DEVICE_PARAM,
    PRESETS,
    Block,
    NotebookParams,
    NotebookSpec,
    Param,
    resolve_device,
    run_blocks,
)
from ..domains import CONTROL_ENV_IDS, domain
from ..util.results import check_rows, ordered, read_meta
from .dynamics import ORACLE_ENV_IDS
from .envs import OBSERVE
from .experiments import MODELS, TUNING_SEED, AccuracyConfig, run_accuracy, save_accuracy
from .planning import ALL_CRITICS, TRUE_RT_CRITICS
from .planning_experiment import (
    PLANNING_CRITICS,
    PlanningResult,
    planning_order,
    planning_tables,
    populations,
)

PARTS = ("accuracy", "planning")  # what a run of 05 computes (a sweep block computes one)


def _critics(env_id: str, quick: bool) -> list[str]:
    """The critics a preset plans with on ``env_id``: those needing the simulator's dynamics only where
    paperlib has them in torch (``Domain.simulator``); at the quick preset a domain without them (Lunar
    Lander, whose episodes are the longest) plans with TD(0), the multi-step and the unrolled model only."""
    if env_id in ORACLE_ENV_IDS:
        return list(ALL_CRITICS)
    if quick:
        return ["model_free", "multi_step", "unrolled"]
    return [c for c in ALL_CRITICS if c not in TRUE_RT_CRITICS]


def _beyond_domains() -> dict[str, dict[str, dict]]:
    """Each preset's episodes (``Domain.beyond_episodes``, else ``Domain.episodes``: the paper preset
    gives 01's and 02's) and critics per domain; at smoke, the critics of a domain without a simulator."""
    out: dict[str, dict[str, dict]] = {}
    for preset in PRESETS:
        for env_id in CONTROL_ENV_IDS:
            d = domain(env_id)
            episodes = d.beyond_episodes.get(preset, d.episodes.get(preset))
            critics = dict(critics=_critics(env_id, preset == "quick"))
            if episodes is not None:
                out.setdefault(preset, {})[env_id] = dict(episodes=episodes) | critics
            elif env_id not in ORACLE_ENV_IDS:
                out.setdefault(preset, {})[env_id] = critics
    return out


BEYOND_DOMAINS = _beyond_domains()


@dataclass(frozen=True, kw_only=True)
class BeyondParams(NotebookParams):
    """The parameters of a run of 05_beyond (``SPEC``), resolved and validated."""

    env_id: str
    runs: int
    episodes: int
    parts: list[str]
    max_horizon: int
    models: list[str]
    observations: list[str]
    horizons: list[int]
    critics: list[str]
    device: str
    first_run: int
    from_sweep: bool


@dataclass
class AccuracyTables:
    """Every model's errors and every run's returns, under each observation setting (column ``observe``)."""

    errors: pd.DataFrame  # env_id, observe, run, episode, horizon, model, mse, n_states
    returns: pd.DataFrame  # env_id, observe, run, episode, return, length, terminated
    seconds: float


def error_order(errors: pd.DataFrame) -> pd.DataFrame:
    return ordered(errors, ["observe", "episode", "model", "run", "horizon"], {"observe": OBSERVE, "model": MODELS})


def return_order(returns: pd.DataFrame) -> pd.DataFrame:
    return ordered(returns, ["observe", "episode", "run"], {"observe": OBSERVE})


def accuracy_configs(p: BeyondParams) -> list[AccuracyConfig]:
    """One accuracy experiment per observation setting, every model of ``p.models`` beside one agent."""
    return [
        AccuracyConfig(
            env_id=p.env_id,
            runs=p.runs,
            episodes=p.episodes,
            max_horizon=p.max_horizon,
            seed=p.seed,
            first_run=p.first_run,
            models=tuple(p.models),
            observe=observe,
            device=resolve_device(p.device),
        )
        for observe in p.observations
    ]


def run_beyond_accuracy(p: BeyondParams, progress: bool = True) -> AccuracyTables:
    """The accuracy part: 01's protocol (same error, same AUC) with every model, under each setting."""
    parts = [(cfg.observe, run_accuracy(cfg, progress)) for cfg in accuracy_configs(p)]
    errors = pd.concat([r.errors.assign(observe=o) for o, r in parts], ignore_index=True)
    returns = pd.concat([r.returns.assign(observe=o) for o, r in parts], ignore_index=True)
    return AccuracyTables(
        _observe_first(error_order(errors)), _observe_first(return_order(returns)), sum(r.seconds for _, r in parts)
    )


def _observe_first(table: pd.DataFrame) -> pd.DataFrame:
    return table[["env_id", "observe", *[c for c in table.columns if c not in ("env_id", "observe")]]]


def load_beyond_accuracy(p: BeyondParams, out: Path) -> AccuracyTables:
    """The accuracy part from the raw tables `paperlib sweep` merged into ``out``, checked to hold every
    run and episode of every setting ``p`` asks for."""
    paths = out / "accuracy.csv", out / "returns.csv"
    errors, returns = (pd.read_csv(path) for path in paths)
    runs = range(p.first_run, p.first_run + p.runs)
    check_rows(
        returns,
        ("observe", "run", "episode"),
        {(o, r, e) for o in p.observations for r in runs for e in range(p.episodes)},
        str(paths[1]),
    )
    check_rows(
        errors,
        ("observe", "model", "run"),
        {(o, m, r) for o in p.observations for m in p.models for r in runs},
        str(paths[0]),
    )
    return AccuracyTables(errors, returns, float(read_meta(paths[0]).get("seconds", float("nan"))))


def planning_config(p: BeyondParams) -> dict[str, Any]:
    """The planning part as ``run_planning_grid`` keywords (02's primary protocol: the domain's step size)."""
    return dict(
        env_id=p.env_id,
        critics=p.critics,
        horizons=p.horizons,
        runs=p.runs,
        episodes=p.episodes,
        seed=p.seed,
        first_run=p.first_run,
        device=resolve_device(p.device),
    )


def accuracy_part(p: BeyondParams, out: Path, progress: bool = True) -> AccuracyTables | None:
    """The accuracy part of this run, its raw tables written in ``out`` (accuracy.csv, returns.csv):
    computed, read from a sweep's merge, or None if ``p.parts`` lacks it."""
    if "accuracy" not in p.parts:
        return None
    tables = load_beyond_accuracy(p, out) if p.from_sweep else run_beyond_accuracy(p, progress)
    save_accuracy(tables, out, p.as_dict())
    return tables


def planning_part(p: BeyondParams, out: Path, progress: bool = True) -> PlanningResult | None:
    """The planning part of this run, its raw tables written in ``out`` (``planning_tables``): computed,
    read from a sweep's merge, or None if ``p.parts`` lacks it."""
    return planning_tables(p, out, progress, planning_config) if "planning" in p.parts else None


def beyond_tables(p: BeyondParams, out: Path, progress: bool = True) -> tuple[Any, Any]:
    """The raw tables of the parts ``p.parts`` names (a sweep's block computes one), written in ``out``."""
    return accuracy_part(p, out, progress), planning_part(p, out, progress)


def observation_table(env_ids: tuple[str, ...] = CONTROL_ENV_IDS) -> pd.DataFrame:
    """What ``observe="positions"`` keeps of each domain's observation (``Domain.positions``)."""
    rows = []
    for env_id in env_ids:
        d = domain(env_id)
        rows.append(
            {
                "env_id": env_id,
                "kept": ", ".join(n for i, n in enumerate(d.state_labels) if i in d.positions),
                "hidden": ", ".join(n for i, n in enumerate(d.state_labels) if i not in d.positions),
            }
        )
    return pd.DataFrame(rows)


def _beyond_blocks(p: BeyondParams, runs_per_task: int) -> list[Block]:
    """A job of 05 as sweep tasks: the accuracy part per observation setting, the planning part per
    population of ``populations``, each with its runs in blocks (run r keeps its seed in every block)."""
    blocks = []
    accuracy = {"accuracy.csv": "accuracy.csv", "returns.csv": "returns.csv"}
    planning = {"planning.csv": "planning.csv", "diagnostics.csv": "diagnostics.csv", "timings.csv": "timings.csv"}
    for first, count in run_blocks(p.runs, runs_per_task):
        runs = dict(first_run=first, runs=count)
        if "accuracy" in p.parts:
            for observe in p.observations:
                work = count * p.episodes * p.max_horizon * len(p.models)
                blocks.append(
                    Block(
                        {**runs, "parts": ["accuracy"], "observations": [observe]},
                        accuracy,
                        work,
                        f"{observe}-runs{first}-{first + count - 1}",
                    )
                )
        if "planning" in p.parts:
            for critic, horizons in populations(p.critics, p.horizons):
                learner = {"critics": [critic], "horizons": list(horizons) if critic != "model_free" else p.horizons}
                cost = sum(1 + n if critic in PLANNING_CRITICS else 1 for n in horizons)
                name = critic if critic == "model_free" else f"{critic}-n{'_'.join(map(str, horizons))}"
                blocks.append(
                    Block(
                        {**runs, **learner, "parts": ["planning"]},
                        planning,
                        count * p.episodes * cost,
                        f"{name}-runs{first}-{first + count - 1}",
                    )
                )
    return blocks


_BEYOND_QUICK = dict(
    seed=0,
    env_id="CartPole-v1",
    runs=5,
    parts=list(PARTS),
    max_horizon=10,
    models=list(MODELS),
    observations=list(OBSERVE),
    horizons=[1, 3, 10],
    device="cpu",
    first_run=0,
    from_sweep=False,
)


class BeyondSpec(NotebookSpec):
    """NotebookSpec plus this notebook's cross-parameter checks (all before any work)."""

    def resolve(self, given: Mapping[str, Any]) -> BeyondParams:
        p = super().resolve(given)
        params = {q.name: q for q in self.all_params}
        if p.seed == TUNING_SEED:
            raise params["seed"].fail(
                p.seed, f"base seed {TUNING_SEED} is reserved for tuning runs; reported runs never use it"
            )
        for name in ("parts", "models", "observations", "horizons", "critics"):
            values = getattr(p, name)
            if len(set(values)) != len(values):
                raise params[name].fail(values, "values must be distinct")
        needs = [c for c in p.critics if c in TRUE_RT_CRITICS]
        if "planning" in p.parts and needs and p.env_id not in ORACLE_ENV_IDS:
            raise params["critics"].fail(
                p.critics,
                f"{needs} need the simulator's dynamics in torch, which paperlib has for {list(ORACLE_ENV_IDS)} only",
            )
        return p


SPEC = BeyondSpec(
    name="05_beyond",
    title="Beyond the paper: the model or the loss, the ceiling of a perfect model, and partial observability",
    params=(
        Param("env_id", "str", "control domain", CONTROL_ENV_IDS),
        Param("runs", "int", "independent runs per population (paired by seed across models and learners)", minimum=1),
        Param("episodes", "int", "episodes per run, in both parts", minimum=1),
        Param("parts", "list[str]", "what to compute: the accuracy part, the planning part", PARTS),
        Param("max_horizon", "int", "accuracy: largest horizon H (the multi-step and unrolled models' n)", minimum=1),
        Param("models", "list[str]", "accuracy: the transition models learning beside the agent", MODELS),
        Param("observations", "list[str]", "accuracy: what the agent and the models see", OBSERVE),
        Param("horizons", "list[int]", "planning: horizons n of the n-step and model-based targets", minimum=1),
        Param("critics", "list[str]", "planning: critic targets compared", ALL_CRITICS),
        CONTROL_DEVICE_PARAM,
        *BLOCK_PARAMS,
    ),
    presets={
        "smoke": {
            **_BEYOND_QUICK,
            "runs": 2,
            "episodes": 3,
            "max_horizon": 4,
            "horizons": [1, 3],
            "critics": list(ALL_CRITICS),
        },
        "quick": _BEYOND_QUICK,
        "paper": {**_BEYOND_QUICK, "runs": 50, "max_horizon": 30, "horizons": [1, 2, 3, 5, 7, 10]},
    },
    domains=BEYOND_DOMAINS,
    blocks=_beyond_blocks,
    block_tables=beyond_tables,
    config=BeyondParams,
    domain_param="env_id",
    table_order={
        "accuracy.csv": error_order,
        "returns.csv": return_order,
        "planning.csv": planning_order,
        "diagnostics.csv": planning_order,
    },
)
