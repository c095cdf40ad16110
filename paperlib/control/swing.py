"""Acrobot's swing and the horizon of a bootstrap: when learners leave the 500-step limit, and why n ≈ 7 is late.

Every Acrobot learner first plays episodes that end at the time limit (return −500) until its policy
pumps the links up to the goal. An n-step or an n-step model-based target credits the action aₜ only
through the state it bootstraps from, n steps on; the goal, and so the first values a critic learns
that are not −1 per step, are a function of the tip's height. The links swing with a period of about
13 steps of dt = 0.2 s, so the effect of aₜ on the height n steps later oscillates in n and nearly
vanishes near half a period and a whole one (``height_sensitivity``): there the bootstrap carries
little of what aₜ did, and the policy gradient little signal to pump with. ``escape_episodes`` measures
how long runs stay at the limit; ``horizon_scan`` runs the n-step return at every n of a range on seeds
no reported run uses (model-free: no model can be the cause).
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pandas as pd
import torch

from ..config import Param, repo_root
from .dynamics import AcrobotDynamics
from .planning_experiment import PlanningConfig, run_planning

ENV_ID = "Acrobot-v1"
LIMIT_RETURN = -500.0  # an episode cut by Acrobot-v1's 500-step limit
ESCAPE_STREAK = 5  # episodes in a row below the limit that mark a run's escape from it
SCAN_SEED = 3  # base seed of the scan: no reported run (seed 0) nor tuning run (seed 9) uses it
SCAN_HORIZONS = tuple(range(1, 15))
SCAN_RUNS, SCAN_EPISODES = 8, 160
SCAN_DIR = Path("outputs") / "investigations" / "acrobot_horizons"  # `paperlib scan-acrobot` commits here


def height(obs: torch.Tensor) -> torch.Tensor:
    """The tip's height above the pivot, −cos θ₁ − cos(θ₁ + θ₂), from Acrobot's observation (..., 6)."""
    c1, s1, c2, s2 = (obs[..., i].double() for i in range(4))
    return -c1 - (c1 * c2 - s1 * s2)


def height_sensitivity(horizons=SCAN_HORIZONS, episodes: int = 20, steps: int = 200, seed: int = 1) -> pd.DataFrame:
    """How much the first action moves the tip's height n steps later: from the states of ``episodes``
    random-policy episodes (the learners' first episodes are about that), the simulator stepped with
    a₀ = full torque one way and the other, then the same random actions; per n the mean over states of
    |Δ height(sₙ)|, and of |Δ| of the angles' cosines and sines and of the velocities."""
    Param("horizons", "list[int]", "", minimum=1).check(list(horizons))
    rng = np.random.default_rng(seed)
    env = gym.make(ENV_ID)
    starts = []
    env.reset(seed=seed)
    for _ in range(episodes):
        obs, _ = env.reset()
        for _ in range(steps):
            starts.append(obs)
            obs, *_ = env.step(int(rng.integers(3)))
    s0 = torch.as_tensor(np.array(starts), dtype=torch.float32)
    n_max = max(horizons)
    later = torch.as_tensor(rng.integers(3, size=(n_max, len(starts))))
    sim = AcrobotDynamics()
    paths = []
    for first in (0, 2):
        s, path = s0, []
        for i in range(n_max):
            s = sim.step(s, torch.full((len(starts),), first) if i == 0 else later[i])
            path.append(s)
        paths.append(torch.stack(path))
    a, b = paths
    rows = []
    for n in horizons:
        d = (a[n - 1].double() - b[n - 1].double()).abs()
        rows.append(
            {
                "horizon": n,
                "height": float((height(a[n - 1]) - height(b[n - 1])).abs().mean()),
                "angles": float(d[:, :4].sum(-1).mean()),
                "velocities": float(d[:, 4:].sum(-1).mean()),
                "states": len(starts),
            }
        )
    return pd.DataFrame(rows)


def escape_episodes(returns: pd.DataFrame) -> pd.DataFrame:
    """Per (critic, horizon, run): the first episode from which ``ESCAPE_STREAK`` episodes in a row end
    before the time limit (the run's number of episodes if it never does)."""
    rows = []
    for (critic, n, run), g in returns.groupby(["critic", "horizon", "run"]):
        below = (g.sort_values("episode")["return"].to_numpy() > LIMIT_RETURN).astype(int)
        streak = np.convolve(below, np.ones(ESCAPE_STREAK, dtype=int), "valid") == ESCAPE_STREAK
        first = int(np.argmax(streak)) if streak.any() else len(below)
        rows.append({"critic": critic, "horizon": int(n), "run": int(run), "escape": first, "episodes": len(below)})
    return pd.DataFrame(rows)


def escape_summary(escapes: pd.DataFrame) -> pd.DataFrame:
    """Per (critic, horizon): the median and mean escape episode over runs, and the runs still at the
    limit after a third of the episodes."""
    g = escapes.groupby(["critic", "horizon"])
    late = escapes.assign(late=escapes["escape"] > escapes["episodes"] / 3).groupby(["critic", "horizon"])["late"]
    return pd.DataFrame(
        {"median": g["escape"].median(), "mean": g["escape"].mean(), "late_runs": late.sum(), "runs": g.size()}
    ).reset_index()


def horizon_scan(
    horizons=SCAN_HORIZONS, runs: int = SCAN_RUNS, episodes: int = SCAN_EPISODES, progress: bool = True
) -> pd.DataFrame:
    """The n-step return from real experience at every n of ``horizons`` on Acrobot, one population
    (run r has the same seed at every n), base seed ``SCAN_SEED``: its returns table."""
    cfg = PlanningConfig(
        env_id=ENV_ID, critic="model_free_nstep", horizons=tuple(horizons), runs=runs, episodes=episodes, seed=SCAN_SEED
    )
    return run_planning(cfg, progress).returns


def committed_scan(root: Path | None = None) -> tuple[pd.DataFrame, pd.DataFrame] | None:
    """The committed scan (``SCAN_DIR``): each run's escape episode at each n, and ``height_sensitivity``."""
    folder = (root or repo_root()) / SCAN_DIR
    paths = folder / "escapes.csv", folder / "sensitivity.csv"
    return tuple(pd.read_csv(p) for p in paths) if all(p.exists() for p in paths) else None


def scan_correlation(escapes: pd.DataFrame, sensitivity: pd.DataFrame) -> str:
    """Spearman's rank correlation over n between the median escape episode and the height sensitivity."""
    med = escapes.groupby("horizon")["escape"].median()
    sens = sensitivity.set_index("horizon")["height"].reindex(med.index)
    rho = med.rank().corr(sens.rank())
    return (
        f"over n = {med.index.min()}..{med.index.max()}: Spearman's rank correlation of the median escape episode "
        f"with the first action's effect on the height n steps on: {rho:+.2f}; slowest n: "
        f"{int(med.idxmax())} (median {med.max():.0f} episodes), fastest n: {int(med.idxmin())} ({med.min():.0f})"
    )
