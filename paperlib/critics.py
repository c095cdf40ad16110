"""The critics of the planning experiment: one record per critic target holds what it is and what it needs."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Critic:
    """One critic target G(s, a) of ``control.planning.critic_target``."""

    name: str
    label: str  # in figures and reports
    colour: str  # in figures (Okabe-Ito)
    paper: bool  # one of the paper's four (Section 4.2); the others are ``05_beyond``'s
    horizon: bool = True  # has an n (TD(0) has none)
    transition: str | None = None  # the transition model it learns ("one_step", "multi_step", "unrolled")
    simulator: bool = False  # takes reward and termination (the oracle: everything) from the simulator
    # Its networks depend on n (n heads, or a loss unrolled n steps): one population per horizon.
    per_horizon: bool = False

    @property
    def rolls_out(self) -> bool:
        """Whether its target is Algorithm 1's, a rollout of a model (learned, or the simulator)."""
        return self.transition is not None or self.name == "oracle"

    @property
    def learned_rt(self) -> bool:
        """Whether it learns reward and termination models beside its transition model."""
        return self.transition is not None and not self.simulator


CRITIC_RECORDS: dict[str, Critic] = {
    c.name: c
    for c in (
        Critic("model_free", "model-free TD(0)", "#000000", paper=True, horizon=False),
        Critic("model_free_nstep", "model-free n-step", "#009e73", paper=True),
        Critic("one_step", "one-step model", "#d55e00", paper=True, transition="one_step"),
        Critic("multi_step", "multi-step model", "#0072b2", paper=True, transition="multi_step", per_horizon=True),
        Critic("unrolled", "unrolled one-step model", "#cc79a7", paper=False, transition="unrolled", per_horizon=True),
        Critic(
            "one_step_true_rt",
            "one-step model, true r and done",
            "#e69f00",
            False,
            transition="one_step",
            simulator=True,
        ),
        Critic(
            "multi_step_true_rt",
            "multi-step model, true r and done",
            "#56b4e9",
            paper=False,
            transition="multi_step",
            simulator=True,
            per_horizon=True,
        ),
        Critic("oracle", "oracle (the simulator)", "#7f7f7f", paper=False, simulator=True),
    )
}
