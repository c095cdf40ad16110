"""The paper beside the reproduction: each figure of the paper with ours, its verdicts, and every departure."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from ..config import NotebookSpec
from ..domains import CONTROL_ENV_IDS
from ..evidence import report
from ..evidence.progress import DOMAIN_NOTEBOOKS
from .publish import PAGE, preset_claims

KINDS = {
    "correction": "a correction of the paper",
    "silent": "a choice where the paper is silent",
    "budget": "a budget: what this machine could run or obtain",
}


@dataclass(frozen=True, kw_only=True)
class PaperFigure:
    """A figure of the paper: its caption and sentences (quoted), our figures of it and the claims it carries."""

    name: str
    notebook: str
    caption: str
    sentences: str
    figures: tuple[str, ...]  # PNG names in the notebook's folder (each domain's, for the control notebooks)
    claims: tuple[str, ...] = ()  # claim_id prefixes; empty: every claim of the notebook


FIGURES = (
    PaperFigure(
        name="Fig. 3",
        notebook="01_accuracy",
        caption="Accuracy of one-step and multi-step models on Cart Pole (first row), Acrobot (second row), and "
        "Lunar Lander (third row). First column shows error when using the one-step model, while the second column "
        "shows error when using the multi-step model. Third column is area under the curve for each prediction "
        "horizon. Results are averaged over 50 runs. Lower is better.",
        sentences="The multi-step model generally performed better than the one-step model, other than when the "
        "horizon was short in the Acrobot problem.",
        figures=("accuracy.png",),
    ),
    PaperFigure(
        name="Fig. 4",
        notebook="02_planning",
        caption="Performance of actor critic based on different ways of training the critic on Cart Pole (first "
        "row), Acrobot (second row), and Lunar Lander (third row). The first column shows performance with a one-step "
        "model, and the second column shows performance with a multi-step model-based. The third column shows area "
        "under the curve. Results are averaged over 50 runs. Higher is better.",
        sentences="When planning with a one-step model, it was difficult to even outperform model-free learners, "
        "unless when we carefully chose the prediction horizon. On the other hand, planning with the multi-step model "
        "was clearly more effective than model-free baselines, and outperformed the one-step model except in the "
        "Acrobot domain and for small values of horizon. We also observed an inverted-U shape with respect to "
        "prediction horizon.",
        figures=("returns.png", "auc.png"),
    ),
    PaperFigure(
        name="Fig. 5",
        notebook="03_breakout",
        caption="Accuracy of one-step and multi-step models on Atari Breakout.",
        sentences="We observed that the one-step model performs well for the first 3 time steps, but then becomes "
        "inaccurate very quickly. […] The multi-step models' error is much lower than that of the one-step model, "
        "although the models increase in error slightly as the horizon increases.",
        figures=("breakout_error_by_horizon.png",),
        claims=(
            "breakout.one_step_good_early",
            "breakout.one_step_degrades",
            "breakout.multi_step_lower",
            "breakout.multi_step_grows_slowly",
        ),
    ),
    PaperFigure(
        name="Fig. 6",
        notebook="03_breakout",
        caption="Two examples of Atari Breakout results sampled from a held-out test set. On the first two column we "
        "see the input and (the true) output frames. The third column is a 10-step prediction made by the one-step "
        "model, and the last column is a 10-step prediction using the multi-step model. Clearly the multi-step model "
        "provides more useful predictions. We observed that the one-step model fails to accurately capture the ball "
        "in every example of our test set.",
        sentences="Rollouts using the one-step model did not accurately capture ball and paddle location as seen in "
        "Figure 6. On the other hand, the multi-step model accurately predicted the location of the paddle (and "
        "sometimes the ball).",
        figures=("breakout_examples.png", "breakout_objects.png"),
        claims=("breakout.paddle_multi_closer", "breakout.ball_multi_found_more"),
    ),
)


@dataclass(frozen=True, kw_only=True)
class Departure:
    """Where this reproduction does what the paper does not: ``kind`` one of ``KINDS``; ``code`` where it is;
    ``params`` (notebook, parameter names) whose preset values the page prints beside it."""

    kind: str
    notebook: str
    what: str
    code: str
    params: tuple[str, ...] = ()


DEPARTURES = (
    Departure(
        kind="correction",
        notebook="02_planning",
        what="The rollout's bootstrap is discounted by γⁿ, not the printed γⁿ⁻¹: after n rewards the value is n "
        'steps on, and the printed form has no fixed point at Q^π (00_theory shows both). `bootstrap="paper"` '
        "runs the printed form.",
        code="control.planning",
    ),
    Departure(
        kind="silent",
        notebook="02_planning",
        what="Termination: each model-based critic weights a rollout's rewards and bootstrap by the survival "
        "probability of a learned termination classifier (class-stratified batches, logit corrected by the "
        "buffer's terminal rate; its step size by a held-out Brier check on tuning seeds). The paper never "
        "mentions termination.",
        code="control.models.TerminationModel, Domain.termination",
    ),
    Departure(
        kind="silent",
        notebook="02_planning",
        what="The reward model R̂(s, a, s′): a second head for transitions into a terminal state, mixed by the "
        "termination probability; Adam with a step size per domain by a held-out check on tuning seeds.",
        code="control.models.RewardModel, Domain.reward_lr",
    ),
    Departure(
        kind="silent",
        notebook="02_planning",
        what="The bootstrap is the expectation Σₐ π(a|ŝₙ) Q(ŝₙ, a) of the algorithm's Q̂(ŝₙ, aₙ), as in the "
        "actor-critic's TD(0) target; K rollouts per target as the parameter `rollouts`.",
        code="control.planning",
        params=("rollouts",),
    ),
    Departure(
        kind="silent",
        notebook="02_planning",
        what="One critic step size per domain for every critic (the appendix's list, TD(0)'s best return AUC on "
        "tuning seeds); a robustness protocol gives each learner its own.",
        code="control.tuning, Domain.critic_lr",
    ),
    Departure(
        kind="silent",
        notebook="02_planning",
        what="A second model-free baseline, the n-step return from real experience at the model's n (no "
        "importance correction), beside TD(0): the paper does not say which model-free baselines it ran.",
        code="control.planning",
    ),
    Departure(
        kind="silent",
        notebook="01_accuracy",
        what="Both models standardise their inputs and regress a standardised target, the change from the start "
        "state (`delta`); the state itself (`absolute`) is run on Cart Pole as a comparison.",
        code="control.models",
        params=("target",),
    ),
    Departure(
        kind="silent",
        notebook="01_accuracy",
        what="The episodes per domain and the longest horizon H: the paper does not state them.",
        code="domains.Domain.episodes",
        params=("max_horizon",),
    ),
    Departure(
        kind="silent",
        notebook="02_planning",
        what="The planning horizons n: the paper does not list them.",
        code="control.planning_experiment",
        params=("horizons",),
    ),
    Departure(
        kind="silent",
        notebook="every notebook",
        what="Each claim's statistic, interval and decision rule (the paper reports no test): fixed in code before "
        "its data, with an equivalence margin added later and the earlier verdicts kept.",
        code="evidence.claims, evidence.previous_rules",
    ),
    Departure(
        kind="budget",
        notebook="01_accuracy",
        what="Runs per learner: the paper preset has the paper's 50, the quick preset fewer.",
        code="config presets",
        params=("runs",),
    ),
    Departure(
        kind="budget",
        notebook="03_breakout",
        what="The data: the paper's episodes came from a trained DQN acting ε-greedily; no trained agent can be "
        "downloaded here, so a hand-written ε-greedy controller plays them, and the smaller presets record fewer.",
        code="breakout.data",
        params=("episodes", "test_episodes"),
    ),
    Departure(
        kind="budget",
        notebook="03_breakout",
        what="Frames and network: the paper preset uses Oh et al.'s 210×160 RGB frames and widths; the quick preset "
        "area-averages to small grey frames with narrower layers, fewer blocks and a `delta` output, because it "
        "trains on a CPU. The paper preset has not been run here (it wants a GPU).",
        code="breakout.models, breakout.experiment",
        params=("frame_size", "grayscale", "residual_blocks", "target", "train_steps"),
    ),
    Departure(
        kind="silent",
        notebook="03_breakout",
        what="Sticky actions off (the emulator is then a deterministic function of the actions, so an error is the "
        "model's); the number of updates and of models per kind; the multi-step action encoding as one linear layer "
        "per horizon on the one-hot prefix (equal to the paper's zero-padded slots for a linear layer).",
        code="breakout.experiment",
        params=("sticky_prob", "seeds"),
    ),
)


def _spec(notebook: str) -> NotebookSpec:
    from .execution import specs_by_name

    return specs_by_name([notebook])[0]


def _preset_values(notebook: str, params: tuple[str, ...]) -> str:
    presets = _spec(notebook).presets
    return "; ".join(
        f"`{p}`: " + ", ".join(f"{preset} {presets[preset].get(p)!r}" for preset in ("quick", "paper")) for p in params
    )


def _figure_section(fig: PaperFigure, outputs: Path, claims: dict[str, pd.DataFrame]) -> list[str]:
    preset = "paper" if (outputs / "paper" / fig.notebook).exists() else "quick"
    why = "" if preset == "paper" else " (this notebook's paper preset has not been run)"
    domains = CONTROL_ENV_IDS if fig.notebook in DOMAIN_NOTEBOOKS else ("",)
    folders = [outputs / preset / fig.notebook / d for d in domains]
    lines = [
        f"## {fig.name} — `{fig.notebook}`",
        "",
        f"**The paper's caption.** *{fig.caption}*",
        "",
        f"**The paper says.** “{fig.sentences}”",
        "",
        f"**Ours, {preset} preset**{why}.",
        "",
    ]
    for folder in folders:
        for name in fig.figures:
            if (folder / name).exists():
                rel = (folder / name).relative_to(outputs).as_posix()
                lines += [f"![{fig.name}: {rel}]({rel})", ""]
    table = claims.get(preset)
    if table is not None:
        t = table[table["claim_id"].str.startswith(fig.claims)] if fig.claims else table
        results = report.results_markdown(t, fig.notebook, primary_only=True)
        if results:
            lines += [f"**Verdicts, {preset} preset.**", "", results, ""]
    return lines


def markdown(outputs: Path) -> str:
    """The page: per paper figure its caption, its sentences, our figures at the paper preset (the quick one
    where the paper preset has not been run) and the verdicts of its claims; then every departure by kind."""
    outputs = Path(outputs)
    claims = preset_claims(outputs)
    lines = [
        "# The paper beside the reproduction",
        "",
        "Written by `paperlib headlines` from the committed results (`paperlib.runners.beside`). Each figure of "
        "Asadi et al. (2018) with its caption and sentences, our figure of it and the verdicts of the claims it "
        "carries; then every place where this reproduction departs from the paper.",
        "",
    ]
    for fig in FIGURES:
        lines += _figure_section(fig, outputs, claims)
    lines += ["## Departures from the paper", ""]
    for kind, meaning in KINDS.items():
        lines += [f"**{kind.capitalize()}** — {meaning}:", ""]
        for d in (d for d in DEPARTURES if d.kind == kind):
            values = f" Presets: {_preset_values(d.notebook, d.params)}." if d.params else ""
            lines.append(f"- `{d.notebook}`: {d.what}{values} (`{d.code}`)")
        lines.append("")
    return "\n".join(lines)


def write(outputs: Path) -> Path:
    """``markdown`` written atomically to outputs/``PAGE``."""
    from ..util.results import atomic_write

    path = Path(outputs) / PAGE
    text = markdown(outputs)
    return atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))
