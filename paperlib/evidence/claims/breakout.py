"""03_breakout's claims on per seed and held-out episode means ("episode_errors": seed, episode, model, horizon,
...)."""

from __future__ import annotations

from typing import Callable

import numpy as np
import pandas as pd

from ..verdicts import Claim, Crossed, Tables, wide
from .accuracy import long_horizons

BREAKOUT_ENV = "ALE/Breakout-v5"
EARLY = [1, 2, 3]  # "performs well for the first 3 time steps"
TRAINED = 0.5  # a model is trained when its held-out h = 1 error is at most this fraction of copy-last's
BREAKOUT_SENTENCE = (
    "the one-step model performs well for the first 3 time steps, but then becomes inaccurate very "
    "quickly. ... The multi-step models' error is much lower than that of the one-step model, "
    "although the models increase in error slightly as the horizon increases."
)
OBJECTS_SENTENCE = (
    "Rollouts using the one-step model did not accurately capture ball and paddle location ... "
    "the multi-step model accurately predicted the location of the paddle (and sometimes the ball)."
)
Value = Callable[[str, list[int]], np.ndarray]  # (model, horizons) -> per (seed, episode) mean over them
# For "mse" the value is the mean over the horizons of log(error).


def _good_early(log_error: Value, n: int) -> np.ndarray:
    return log_error("copy_last", EARLY) - log_error("one_step", EARLY)


def _degrades(log_error: Value, n: int) -> np.ndarray:
    long = long_horizons(n)
    return (log_error("one_step", long) - log_error("copy_last", long)) - (
        log_error("one_step", EARLY) - log_error("copy_last", EARLY)
    )


def _multi_lower(log_error: Value, n: int) -> np.ndarray:
    return log_error("one_step", long_horizons(n)) - log_error("multi_step", long_horizons(n))


def _grows_slowly(log_error: Value, n: int) -> np.ndarray:
    """The growth of each model's error from h = 1 to h = n in pixel error, not as a ratio (a ratio
    err(n)/err(1) rewards a model whose h = 1 error is worse), scaled by copy-last's error at h = n
    so that every unit weighs alike."""
    mse = lambda m, h: np.exp(log_error(m, [h]))  # noqa: E731
    growth = lambda m: mse(m, n) - mse(m, 1)  # noqa: E731
    return (growth("one_step") - growth("multi_step")) / mse("copy_last", n)


def _paddle_closer(mean: Value, n: int) -> np.ndarray:
    return mean("one_step", long_horizons(n)) - mean("multi_step", long_horizons(n))


def _ball_found_more(mean: Value, n: int) -> np.ndarray:
    return mean("multi_step", long_horizons(n)) - mean("one_step", long_horizons(n))


def trained_table(episodes: pd.DataFrame) -> pd.DataFrame:
    """Per model and seed: held-out error at h = 1 (mean over episodes) over copying the last frame's,
    and whether it reaches ``TRAINED`` (at most half of it)."""
    at1 = episodes[episodes["horizon"] == 1].groupby(["seed", "model"])["mse"].mean().unstack()
    rows = [
        {"model": kind, "seed": seed, "h1_vs_copy_last": at1.loc[seed, kind] / at1.loc[seed, "copy_last"]}
        for kind in ("one_step", "multi_step")
        for seed in at1.index
    ]
    out = pd.DataFrame(rows)
    return out.assign(trained=out["h1_vs_copy_last"] <= TRAINED)


def _breakout_claim(
    *,
    claim_id: str,
    description: str,
    statistic: str,
    per_unit: Callable[[Value, int], np.ndarray],
    value: str = "mse",
    paper: str = BREAKOUT_SENTENCE,
    compares: bool = True,
    why: str = "",
    units: str = "ln(error ratio)",
) -> Claim:
    """A claim on per (seed, held-out episode) means of ``value`` over sets of horizons; a claim that
    ``compares`` the two models is not testable unless every seed of both passes ``trained_check``."""

    def measure(t: Tables) -> dict[str, Crossed]:
        e = t["episode_errors"]
        if "seed" not in e:
            e = e.assign(seed=0)
        n = int(e["horizon"].max())
        if min(long_horizons(n)) <= max(EARLY):  # the long horizons must not overlap h = 1..3: n >= 6
            return {BREAKOUT_ENV: Crossed(np.empty((0, 0)), blocked=f"needs long horizons beyond h = 3; n = {n}")}
        if value not in e:
            return {BREAKOUT_ENV: Crossed(np.empty((0, 0)), blocked=f"no column {value!r} in the summary")}
        blocked = ""
        if compares:
            check = trained_table(e)
            failed = check[~check["trained"]]
            if len(failed):
                blocked = (
                    "not both models trained: "
                    + ", ".join(
                        f"{r.model} seed {r.seed} h=1 {r.h1_vs_copy_last:.2f}x copy-last" for r in failed.itertuples()
                    )
                    + f" (needs <= {TRAINED})"
                )
        w = wide(e, ["seed", "episode"], ["model", "horizon"], value, "episode_errors")
        lift = np.log if value == "mse" else np.asarray
        values = per_unit(lambda model, hs: lift(w[model][hs].to_numpy()).mean(1), n)
        grid = pd.Series(values, index=w.index).unstack("episode")  # (seeds, episodes)
        detail = f"n = {n}; long horizons {n // 2 + 1}..{n}"
        return {BREAKOUT_ENV: Crossed(grid.to_numpy(), detail, blocked)}

    return Claim(
        claim_id=f"breakout.{claim_id}",
        notebook="03_breakout",
        paper=paper,
        description=description,
        statistic=statistic,
        unit="seed x held-out episode",
        units=units,
        direction=">",
        measure=measure,
        reads=("episode_errors",),
        scope="held-out episodes",
        why=why,
    )


_GATE_WHY = f"compares the two models: not testable unless both are trained (h = 1 error <= {TRAINED}x copy-last)"
BREAKOUT = (
    _breakout_claim(
        claim_id="one_step_good_early",
        description="one-step model beats copying the last frame at h = 1..3",
        statistic="mean over h = 1..3 of log(copy-last error / one-step error)",
        per_unit=_good_early,
        compares=False,
    ),
    _breakout_claim(
        claim_id="one_step_degrades",
        description="one-step error relative to copy-last rises from h = 1..3 to long horizons",
        statistic="mean over h > n/2 of log(one-step / copy-last) minus the same over h = 1..3",
        per_unit=_degrades,
        compares=False,
    ),
    _breakout_claim(
        claim_id="multi_step_lower",
        description="multi-step error lower than one-step at long horizons (h > n/2)",
        statistic="mean over h > n/2 of log(one-step error / multi-step error)",
        per_unit=_multi_lower,
        why=_GATE_WHY,
    ),
    _breakout_claim(
        claim_id="multi_step_grows_slowly",
        description="multi-step error grows less from h = 1 to h = n than one-step (absolute growth)",
        statistic="[(one-step(n) - one-step(1)) - (multi-step(n) - multi-step(1))] / copy-last(n)",
        per_unit=_grows_slowly,
        units="copy-last's error at h = n",
        why=(_grows_slowly.__doc__ or "").replace("\n    ", " ") + "; " + _GATE_WHY,
    ),
    _breakout_claim(
        claim_id="paddle_multi_closer",
        description="multi-step predictions put the paddle closer to where it is (h > n/2)",
        statistic="mean over h > n/2 of one-step minus multi-step paddle error (native pixels)",
        per_unit=_paddle_closer,
        units="native pixels",
        value="paddle_error",
        paper=OBJECTS_SENTENCE,
        why=_GATE_WHY,
    ),
    _breakout_claim(
        claim_id="ball_multi_found_more",
        description="multi-step predictions find the ball more often (within 4 native pixels, h > n/2)",
        statistic="mean over h > n/2 of multi-step minus one-step fraction of true balls found within 4 px",
        per_unit=_ball_found_more,
        units="fraction of balls",
        value="ball_found_rate",
        paper=OBJECTS_SENTENCE,
        why="a ball counts only near its true position (breakout.objects.FOUND_WITHIN), so copying the last frame "
        "does not find a moving ball; " + _GATE_WHY,
    ),
)
