"""Learned models of a population's environments: transitions (one-step, multi-step, unrolled, linear), reward, ends.

Every model holds R independent sets of weights (one per run) and shares the interface
``predict`` / ``loss(windows)`` / ``update(buffer, episode)``; the transition models implement
``Transition``, which says how each rolls out.
"""

from __future__ import annotations

from typing import Callable, Protocol, Sequence

import torch
import torch.nn.functional as F

from ..config import TARGETS, Param
from ..util.rng import RunStreams
from .buffers import PopulationBuffer, Windows, encode_actions
from .nets import AdamGroups, HeadGroups, StackedAdam, StackedMLP, lanewise


def fit(model, sample: Callable[[int], Windows]) -> torch.Tensor:
    """The appendix's "batches of update per episode": ``model.batches`` Adam steps, batch b on ``sample(b)``.

    Returns the mean training loss (summed over runs) over the batches, a float64 scalar on the
    model's device: the loop itself never waits for the device.
    """
    total = torch.zeros((), dtype=torch.float64, device=model.streams.device)
    for b in range(model.batches):
        loss = model.loss(sample(b))
        model.opt.minimise(loss)
        total += loss.detach()
    return total / max(model.batches, 1)


def default_head_groups(heads: int) -> int:
    """How many groups of heads a multi-step model's first layer is cut into (nets.HeadGroups; 1: the
    dense layout): at 10 heads or fewer the groupings time alike, so dense; above, a group per six heads
    or so (``benchmarks/population.py`` times a training step dense and grouped; docs/performance.md)."""
    return 1 if heads <= 10 else max(1, round(heads / 6))


class Transition(Protocol):
    """What the accuracy measurement and the planning rollouts ask of a transition model (in the
    manner of mbrl-lib's ``Model``): its open-loop predictions along an action sequence, the next state
    of a policy-conditional rollout, and its training."""

    name: str
    horizon: int | None  # the longest action sequence it predicts along; None: any (a composed model)

    def predict(self, state: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """ŝ_l for l = 1…L along the actions: state (R, B, d), actions (R, B, L) -> (R, L, B, d)."""

    def next_state(self, i: int, states: list[torch.Tensor], actions: list[torch.Tensor]) -> torch.Tensor:
        """Step i of a rollout: [ŝ₀…ŝᵢ] (R, N, d) each, [a₀…aᵢ] (R, N) each -> ŝᵢ₊₁ (R, N, d)."""

    def loss(self, w: Windows) -> torch.Tensor:
        """The training loss on a batch of windows, summed over runs."""

    def update(self, buffer: PopulationBuffer, episode: int) -> torch.Tensor:
        """Train on the buffer after ``episode``; the mean loss."""


class Composed:
    """A one-step model's rollouts: ``step`` applied to its own output (Section 3.1)."""

    horizon = None

    def step(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def predict(self, state: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """ŝ_h = T̂¹(…T̂¹(T̂¹(s₀, a₀), a₁)…, a_{h−1}) for h = 1…L; actions (R, B, L) -> (R, L, B, d)."""
        preds, s = [], state
        for h in range(actions.shape[-1]):
            s = self.step(s, actions[..., h])
            preds.append(s)
        return torch.stack(preds, 1)

    def next_state(self, i: int, states: list[torch.Tensor], actions: list[torch.Tensor]) -> torch.Tensor:
        """ŝᵢ₊₁ = T̂¹(ŝᵢ, aᵢ): each prediction is fed back as the next input."""
        return self.step(states[i], actions[i])


class TransitionModel:
    """Shared machinery of T̂ˡ(s, a₀…a_{l−1}) for a set of horizons, one network per horizon.

    Inputs are the start state standardised with the buffer's state statistics, and the one-hot
    action slots; the network regresses the standardised target, either the change from the start
    state (``target="delta"``, s_{t+l} − s_t) or the state itself (``"absolute"``), by mean squared
    error (the paper's T̂ ≈ E[s_{t+l} | s_t, a_t…a_{t+l−1}]). Statistics are refreshed from the
    buffer before every update, for both kinds of model alike.

    Predictions are projected onto the observation space ``[low, high]`` (the environment's Box;
    infinite bounds leave a dimension free): no state outside it can occur, and without the
    projection a diverging one-step rollout overflows float32 within 20 steps on Lunar Lander.
    """

    def __init__(
        self,
        streams: RunStreams,
        name: str,
        obs_dim: int,
        n_actions: int,
        horizons: Sequence[int],
        hidden: int,
        lr: float,
        batches: int,
        batch_size: int,
        target: str = "delta",
        hidden_layers: int = 1,
        low: torch.Tensor | None = None,
        high: torch.Tensor | None = None,
        head_groups: int | None = None,
    ):
        Param("target", "str", "what the models regress", TARGETS).check(target)
        self.streams, self.name, self.target = streams, name, target
        self.obs_dim, self.n_actions = obs_dim, n_actions
        self.horizons = tuple(int(h) for h in horizons)  # host values: they key the buffer's caches
        dev = streams.device
        self.slots = max(self.horizons)
        self.batches, self.batch_size = batches, batch_size
        sizes = [obs_dim + self.slots * n_actions, *([hidden] * hidden_layers), obs_dim]
        R, H = streams.runs, len(self.horizons)
        # Drawn dense, then cut into groups of heads that read only the action slots they use
        # (nets.HeadGroups): the same initial weights whatever the grouping.
        dense = StackedMLP(streams, name, sizes, heads=H)
        groups = head_groups if head_groups is not None else default_head_groups(H)
        self.net = HeadGroups(dense, [obs_dim + h * n_actions for h in self.horizons], groups)
        self.opt = AdamGroups(self.net, lr, streams.runs)
        self.state_mean, self.state_std = torch.zeros(R, obs_dim, device=dev), torch.ones(R, obs_dim, device=dev)
        self.target_mean = torch.zeros(R, H, obs_dim, device=dev)
        self.target_std = torch.ones(R, H, obs_dim, device=dev)
        # Head l sees action slots 0..l−1 only (slots past l are zeroed, whatever they hold).
        slot_of = torch.arange(self.slots, device="cpu").repeat_interleave(n_actions)
        live = slot_of[None, :] < torch.tensor(self.horizons, device="cpu")[:, None]
        self.slot_mask = live.float()[:, None].to(dev)  # (H, 1, slots·A)
        self._head_of = {h: i for i, h in enumerate(self.horizons)}
        unbounded = torch.full((obs_dim,), float("inf"), device=dev)
        self.low = -unbounded if low is None else torch.as_tensor(low, device=dev).float()
        self.high = unbounded if high is None else torch.as_tensor(high, device=dev).float()
        self.updates = 0

    # -- the function itself ------------------------------------------------------------------
    def _inputs(self, start: torch.Tensor, onehots: torch.Tensor) -> list[torch.Tensor]:
        """start (R, H, B, d) raw, one-hot action slots (R, H, B, slots·A) -> the input of each group of
        heads, cut to the slots its heads use: (R, heads of the group, B, its width)."""
        x = (start - self.state_mean[:, None, None]) / self.state_std[:, None, None]
        d = self.obs_dim
        return [
            torch.cat([x[:, a:b], onehots[:, a:b, :, : w - d] * self.slot_mask[a:b, :, : w - d]], -1)
            for a, b, w in self.net.bounds
        ]

    def _heads(self, start: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """start (R, H, B, d) raw, actions (R, H, B, slots) -> predicted s_{t+l} (R, H, B, d) raw."""
        out = self.net(self._inputs(start, encode_actions(actions, self.n_actions)))
        out = out * self.target_std[:, :, None] + self.target_mean[:, :, None]
        return torch.clamp(start + out if self.target == "delta" else out, self.low, self.high)

    def predict_head(self, length: int, state: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """The one network T̂ˡ with l = ``length``: state (R, B, d), actions (R, B, l) -> ŝ_l (R, B, d).

        Only that network is evaluated, so a rollout that needs T̂¹, T̂², … in turn costs O(n).
        """
        i = self._head_of.get(length)
        if i is None or actions.shape[-1] != length:
            raise ValueError(
                f"parameter 'length' = {length} is not allowed: expected one of the model's "
                f"horizons {list(self.horizons)}, equal to the {actions.shape[-1]} actions given"
            )
        x = torch.zeros(*state.shape[:-1], self.obs_dim + self.slots * self.n_actions, device=state.device)
        x[..., : self.obs_dim] = (state - self.state_mean[:, None]) / self.state_std[:, None]
        x[..., self.obs_dim : self.obs_dim + length * self.n_actions] = encode_actions(actions, self.n_actions)
        out = self.net(x[:, None], head=i)[:, 0]
        out = out * self.target_std[:, i, None] + self.target_mean[:, i, None]
        return torch.clamp(state + out if self.target == "delta" else out, self.low, self.high)

    def _raw_target(self, w: Windows) -> torch.Tensor:
        return w.end - w.start if self.target == "delta" else w.end

    # -- training -------------------------------------------------------------------------------
    def loss(self, w: Windows) -> torch.Tensor:
        """Sum over runs and horizons of the mean squared error in standardised target units."""
        pred = self.net(self._inputs(w.start, w.action_onehots(self.n_actions)))
        goal = (self._raw_target(w) - self.target_mean[:, :, None]) / self.target_std[:, :, None]
        per_head = ((pred - goal) ** 2).mean((2, 3))  # (R, H)
        return (per_head * w.valid).sum()

    @torch.no_grad()
    def refresh_statistics(self, buffer: PopulationBuffer, episode: int, samples: int = 512) -> None:
        self.state_mean, self.state_std = buffer.state_stats()
        w = buffer.sample_windows(self.streams, (f"{self.name}/stats", episode), self.horizons, samples, self.slots)
        target = self._raw_target(w)
        mean, std = target.mean(2), target.std(2).clamp(min=1e-3)
        keep = w.valid[..., None]
        self.target_mean = torch.where(keep, mean, self.target_mean)
        self.target_std = torch.where(keep, std, self.target_std)

    def update(self, buffer: PopulationBuffer, episode: int) -> torch.Tensor:
        """The appendix's "batches of update per episode", each of ``batch_size`` windows per horizon."""
        self.refresh_statistics(buffer, episode)
        self.updates += self.batches
        return fit(
            self,
            lambda b: buffer.sample_windows(
                self.streams, (self.name, episode, b), self.horizons, self.batch_size, self.slots
            ),
        )


class OneStepModel(Composed, TransitionModel):
    """T̂¹(s, a) ≈ E[s_{t+1} | s_t, a_t]; n-step predictions feed its own output back (Section 3.1)."""

    def __init__(
        self,
        streams: RunStreams,
        obs_dim: int,
        n_actions: int,
        hidden: int,
        lr: float,
        batches: int,
        batch_size: int,
        target: str = "delta",
        name: str = "one_step",
        **bounds,
    ):
        super().__init__(streams, name, obs_dim, n_actions, [1], hidden, lr, batches, batch_size, target, **bounds)

    def step(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """state (R, B, d), action (R, B) -> T̂¹(s, a) (R, B, d)."""
        return self.predict_head(1, state, action[..., None])


class MultiStepModel(TransitionModel):
    """n distinct functions T̂ˡ(s, a₀…a_{l−1}), l = 1…n, each from the start state (Section 3.2).

    No prediction is ever fed back as an input: T̂ˡ sees only s₀ and the first l actions.
    """

    def __init__(
        self,
        streams: RunStreams,
        obs_dim: int,
        n_actions: int,
        horizon: int,
        hidden: int,
        lr: float,
        batches: int,
        batch_size: int,
        target: str = "delta",
        name: str = "multi_step",
        head_groups: int | None = None,
        **bounds,
    ):
        Param("horizon", "int", "number of multi-step functions", minimum=1).check(horizon)
        heads = range(1, horizon + 1)
        common = dict(target=target, head_groups=head_groups, **bounds)
        super().__init__(streams, name, obs_dim, n_actions, heads, hidden, lr, batches, batch_size, **common)

    @property
    def horizon(self) -> int:
        return self.slots

    def predict(self, state: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """T̂ˡ(s, a₀…a_{l−1}) for every l = 1…L: state (R, B, d), actions (R, B, L) -> (R, L, B, d)."""
        L = actions.shape[-1]
        if L > self.horizon:
            raise ValueError(f"an action sequence of {L} steps exceeds the model's horizon {self.horizon}")
        R, B = actions.shape[:2]
        padded = torch.full((R, B, self.slots), -1, dtype=torch.int64, device=actions.device)
        padded[..., :L] = actions
        start = state[:, None].expand(-1, self.slots, -1, -1)
        return self._heads(start, padded[:, None].expand(-1, self.slots, -1, -1))[:, :L]

    def next_state(self, i: int, states: list[torch.Tensor], actions: list[torch.Tensor]) -> torch.Tensor:
        """ŝᵢ₊₁ = T̂ⁱ⁺¹(s₀, a₀…aᵢ) (Section 3.2, Algorithm 1): never a prediction fed back as input, and
        step i evaluates the one network T̂ⁱ⁺¹ it needs."""
        return self.predict_head(i + 1, states[0], torch.stack(actions, -1))


class UnrolledModel(OneStepModel):
    """T̂¹(s, a) trained through its own rollouts: the error of its l-fold composition, averaged over
    l = 1…H (Abbeel, Coates, Quigley & Ng 2005; Venkatraman, Hebert & Bagnell 2015). Not the paper's.

    The one-step model's network and step size, composed like it for n-step predictions; only the
    loss differs. Each update rolls ``batch_size`` start states H steps along the executed actions, so
    it scores as many target states as a multi-step update (``batch_size`` per horizon) wherever the
    episode runs H steps on, and step l of every window comes from the one rollout. Step l is scored
    in the units of the l-step target (its standard deviation in the buffer, as the multi-step
    model's head l), so with H = 1 the loss is the one-step model's. The gradient runs back through
    the rollout by autograd: each composed step is a call of the stacked MLP, whose hand-written
    backward also returns the gradient of its input (``nets._StackedForward``), first derivatives
    being all this needs.
    """

    def __init__(
        self,
        streams: RunStreams,
        obs_dim: int,
        n_actions: int,
        horizon: int,
        hidden: int,
        lr: float,
        batches: int,
        batch_size: int,
        target: str = "delta",
        name: str = "unrolled",
        **bounds,
    ):
        Param("horizon", "int", "steps the loss unrolls", minimum=1).check(horizon)
        super().__init__(streams, obs_dim, n_actions, hidden, lr, batches, batch_size, target, name, **bounds)
        self.unroll = int(horizon)
        self.loss_scale = torch.ones(streams.runs, self.unroll, obs_dim, device=streams.device)

    def loss(self, w: Windows) -> torch.Tensor:
        """Sum over runs of the mean over l of the mean squared error of ŝ_l = T̂¹(…T̂¹(s_t, a_t)…) in
        l-step target units, each l over the windows whose episode has l steps on."""
        actions, truth, steps = w.path(self.unroll)  # (R, 1, B, H), (R, 1, B, H, d), (R, 1, B)
        s, errors = w.start[:, 0], []
        for l in range(self.unroll):
            # Past an episode's end the rollout goes on with action 0; those steps are not scored.
            s = self.step(s, actions[:, 0, :, l].clamp(min=0))
            errors.append((((s - truth[:, 0, :, l]) / self.loss_scale[:, l, None]) ** 2).mean(-1))
        sq = torch.stack(errors, -1)  # (R, B, H)
        live = torch.arange(self.unroll, device=sq.device) < steps[:, 0, :, None]
        per_l = torch.where(live, sq, torch.zeros_like(sq)).sum(1) / live.sum(1).clamp(min=1)  # (R, H)
        scored = live.any(1)
        per_run = (per_l * scored).sum(-1) / scored.sum(-1).clamp(min=1)
        return (per_run * w.valid[:, 0]).sum()

    @torch.no_grad()
    def refresh_statistics(self, buffer: PopulationBuffer, episode: int, samples: int = 512) -> None:
        """The network's statistics as the one-step model's, and the scale of each l-step target."""
        super().refresh_statistics(buffer, episode, samples)
        lengths = range(1, self.unroll + 1)
        w = buffer.sample_windows(self.streams, (f"{self.name}/scale", episode), lengths, samples, self.unroll)
        std = self._raw_target(w).std(2).clamp(min=1e-3)  # (R, H, d)
        self.loss_scale = torch.where(w.valid[..., None], std, self.loss_scale)
        self.loss_scale[:, 0] = self.target_std[:, 0]  # step 1 in the network's own units, exactly

    def update(self, buffer: PopulationBuffer, episode: int) -> torch.Tensor:
        self.refresh_statistics(buffer, episode)
        self.updates += self.batches
        return fit(
            self,
            lambda b: buffer.sample_windows(self.streams, (self.name, episode, b), [1], self.batch_size, self.unroll),
        )


class LinearModel(Composed):
    """A one-step linear model, s_{t+1} − s_t ≈ [s̃_t, onehot(a_t)] W (or s_{t+1} itself), fitted in
    closed form to every transition of each run's buffer after each episode. Not the paper's.

    Ridge least squares on the standardised state s̃ (the transition models' inputs), in float64; the
    one-hot action columns are each action's intercept, and the penalty, ``ridge`` × the number of
    transitions, is on the state's weights only: the reference that is well specified wherever the
    dynamics are linear. n-step predictions compose it, like the one-step model's, projected onto the
    observation space.
    """

    def __init__(
        self,
        streams: RunStreams,
        obs_dim: int,
        n_actions: int,
        target: str = "delta",
        ridge: float = 1e-6,
        name: str = "linear",
        low: torch.Tensor | None = None,
        high: torch.Tensor | None = None,
    ):
        Param("target", "str", "what the models regress", TARGETS).check(target)
        Param("ridge", "float", "ridge penalty per transition", minimum=0).check(ridge)
        self.streams, self.name, self.target, self.ridge = streams, name, target, ridge
        self.obs_dim, self.n_actions = obs_dim, n_actions
        R, dev, p = streams.runs, streams.device, obs_dim + n_actions
        self.weights = torch.zeros(R, p, obs_dim, dtype=torch.float64, device=dev)
        self.state_mean, self.state_std = torch.zeros(R, obs_dim, device=dev), torch.ones(R, obs_dim, device=dev)
        unbounded = torch.full((obs_dim,), float("inf"), device=dev)
        self.low = -unbounded if low is None else torch.as_tensor(low, device=dev).float()
        self.high = unbounded if high is None else torch.as_tensor(high, device=dev).float()
        self.updates = 0

    def _features(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """state (R, N, d), action (R, N) -> (R, N, d + A) float64."""
        x = (state - self.state_mean[:, None]) / self.state_std[:, None]
        return torch.cat([x, F.one_hot(action.clamp(min=0), self.n_actions).float()], -1).double()

    def step(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """state (R, B, d), action (R, B) -> ŝ_{t+1} (R, B, d)."""
        out = torch.bmm(self._features(state, action), self.weights).float()
        return torch.clamp(state + out if self.target == "delta" else out, self.low, self.high)

    def loss(self, w: Windows) -> torch.Tensor:
        """Sum over runs of the one-step mean squared error in units of each state component's std."""
        pred = self.step(w.start[:, 0], w.actions[:, 0, :, 0])
        sq = (((pred - w.end[:, 0]) / self.state_std[:, None]) ** 2).mean((1, 2))
        return (sq * w.valid[:, 0]).sum()

    @torch.no_grad()
    def update(self, buffer: PopulationBuffer, episode: int) -> torch.Tensor:
        """Refit on every stored transition of each run: (XᵀX + λnI′) W = XᵀY, I′ sparing the actions' columns."""
        self.state_mean, self.state_std = buffer.state_stats()
        used = buffer.occupied()
        X = self._features(buffer.obs, buffer.actions) * used[..., None]
        Y = (buffer.next_obs - buffer.obs if self.target == "delta" else buffer.next_obs).double() * used[..., None]
        p = X.shape[-1]
        penalty = torch.zeros(p, dtype=torch.float64, device=X.device)
        penalty[: self.obs_dim] = 1.0
        n = used.sum(1).double().clamp(min=1)
        gram = X.transpose(1, 2) @ X + (self.ridge * n)[:, None, None] * torch.diag(penalty)
        # A run with too few transitions for its features keeps a tiny floor on the diagonal: solvable.
        gram = gram + 1e-12 * torch.eye(p, dtype=torch.float64, device=X.device)
        self.weights = torch.linalg.solve(gram, X.transpose(1, 2) @ Y)
        self.updates += 1
        resid = ((X @ self.weights - Y) ** 2).sum((1, 2)) / (n * self.obs_dim)
        return resid.sum()


class RewardModel:
    """R̂(s, a, s') by mean squared error (appendix: one hidden layer of 128), a transition into a terminal
    state apart.

    A terminal step's reward is often not the others' (Lunar Lander replaces it by ±100, Acrobot pays 0
    instead of −1), rare, and a function of what ended the episode rather than of (s, a, s') alone: fitted
    with the others it dominates their squared error. So the network has two outputs, R̂₀ for transitions
    into a non-terminal state and R̂₁ for those into a terminal one, each regressed on its own half of a
    class-stratified batch (``batch_size`` of each, as the termination model's), and a prediction mixes
    them by the probability p that s' is terminal: r̂ = (1 − p)·R̂₀ + p·R̂₁, the expected reward under p.
    Like the transition models, it regresses standardised targets: each output is the buffer's mean
    reward of its kind of transition plus its standard deviation times the network's, so an untrained
    network predicts the mean and a reward that never varies (Cart Pole's) is predicted to within the
    floor of that deviation, whatever noise the optimiser's steps leave in the network.
    """

    def __init__(
        self,
        streams: RunStreams,
        obs_dim: int,
        n_actions: int,
        hidden: int,
        lr: float,
        batches: int,
        batch_size: int,
        name: str = "reward",
    ):
        self.streams, self.name, self.n_actions = streams, name, n_actions
        self.batches, self.batch_size = batches, batch_size
        self.net = StackedMLP(streams, name, [2 * obs_dim + n_actions, hidden, 2])
        self.opt = StackedAdam(self.net.parameters(), lr, streams.runs)
        self.state_mean = torch.zeros(streams.runs, obs_dim, device=streams.device)
        self.state_std = torch.ones(streams.runs, obs_dim, device=streams.device)
        self.reward_mean = torch.zeros(streams.runs, 2, device=streams.device)  # (R̂₀, R̂₁)'s targets
        self.reward_std = torch.ones(streams.runs, 2, device=streams.device)

    def _standard(self, s: torch.Tensor, a: torch.Tensor, s_next: torch.Tensor) -> torch.Tensor:
        m, sd = self.state_mean[:, None], self.state_std[:, None]
        x = torch.cat([(s - m) / sd, F.one_hot(a, self.n_actions).float(), (s_next - m) / sd], -1)
        return self.net(x[:, None])[:, 0]

    def heads(self, s: torch.Tensor, a: torch.Tensor, s_next: torch.Tensor) -> torch.Tensor:
        """(R̂₀, R̂₁): s, s_next (R, B, d), a (R, B) -> (R, B, 2)."""
        return self.reward_mean[:, None] + self.reward_std[:, None] * self._standard(s, a, s_next)

    def predict(self, s: torch.Tensor, a: torch.Tensor, s_next: torch.Tensor, p_terminal: torch.Tensor) -> torch.Tensor:
        """s, s_next (R, B, d), a (R, B), P(s_next terminal) (R, B) -> r̂ = (1 − p)·R̂₀ + p·R̂₁ (R, B)."""
        out = self.heads(s, a, s_next)
        return (1 - p_terminal) * out[..., 0] + p_terminal * out[..., 1]

    def loss(self, w: Windows) -> torch.Tensor:
        """Mean squared error of R̂₁ on the terminal group and of R̂₀ on the other, summed over the groups a
        run has and over runs."""
        R, G, B = w.reward.shape  # group 0 terminal, group 1 not (``PopulationBuffer.sample_by_outcome``)
        out = self._standard(w.prev.flatten(1, 2), w.actions[..., 0].flatten(1, 2), w.end.flatten(1, 2))
        out = out.reshape(R, G, B, 2)
        pred = torch.stack([out[:, 0, :, 1], out[:, 1, :, 0]], 1)
        mean, std = self.reward_mean.flip(-1)[..., None], self.reward_std.flip(-1)[..., None]  # per group
        return (((pred - (w.reward - mean) / std) ** 2).mean(-1) * w.valid).sum()

    @torch.no_grad()
    def refresh_statistics(self, buffer: PopulationBuffer) -> None:
        """The buffer's states' statistics, and the mean and deviation (floored at 1e-3) of the rewards of
        its transitions into non-terminal and into terminal states (0 and 1 where a run has none)."""
        self.state_mean, self.state_std = buffer.state_stats()
        occupied = buffer.occupied()
        for head, kind in enumerate((occupied & ~buffer.terminal, occupied & buffer.terminal)):
            w = kind.float()
            n = w.sum(1)
            mean = (buffer.rewards * w).sum(1) / n.clamp(min=1)
            std = ((((buffer.rewards - mean[:, None]) ** 2) * w).sum(1) / n.clamp(min=1)).sqrt().clamp(min=1e-3)
            self.reward_mean[:, head] = torch.where(n > 0, mean, 0.0)
            self.reward_std[:, head] = torch.where(n > 0, std, 1.0)

    def update(self, buffer: PopulationBuffer, episode: int) -> torch.Tensor:
        self.refresh_statistics(buffer)
        return fit(self, lambda b: buffer.sample_by_outcome(self.streams, (self.name, episode, b), self.batch_size))


class TerminationModel:
    """P̂(s' is terminal | s'): a classifier trained on class-balanced batches, calibrated to the buffer.

    Terminal transitions are about one in a few hundred, so each batch holds ``batch_size``
    terminal and ``batch_size`` non-terminal transitions of each run's buffer. A classifier trained
    on that 50/50 mixture learns logit P(y=1 | s', balanced) = logit P(y=1 | s') − logit π, with π
    the buffer's terminal rate; ``predict`` adds logit π back, so it returns the probability that a
    rollout's survival weight ∏(1 − p̂ⱼ) needs. A run whose buffer holds no terminal transition
    predicts 0: its data has never shown an episode end.
    """

    def __init__(
        self,
        streams: RunStreams,
        obs_dim: int,
        hidden: int,
        lr: float,
        batches: int,
        batch_size: int,
        name: str = "termination",
    ):
        self.streams, self.name = streams, name
        self.batches, self.batch_size = batches, batch_size
        self.net = StackedMLP(streams, name, [obs_dim, hidden, 1])
        self.opt = StackedAdam(self.net.parameters(), lr, streams.runs)
        self.state_mean = torch.zeros(streams.runs, obs_dim, device=streams.device)
        self.state_std = torch.ones(streams.runs, obs_dim, device=streams.device)
        self.prior_logit = torch.zeros(streams.runs, device=streams.device)  # logit π per run; −inf where π = 0

    def logits(self, s_next: torch.Tensor) -> torch.Tensor:
        """The classifier's logits on the balanced mixture (not calibrated): (R, B, d) -> (R, B)."""
        x = (s_next - self.state_mean[:, None]) / self.state_std[:, None]
        return self.net(x[:, None])[:, 0, :, 0]

    def predict(self, s_next: torch.Tensor) -> torch.Tensor:
        """s_next (R, B, d) -> calibrated probability that s_next is terminal (R, B)."""
        return lanewise(torch.sigmoid, self.logits(s_next) + self.prior_logit[:, None])

    def loss(self, w: Windows) -> torch.Tensor:
        """Mean cross-entropy over each group (terminal, not), summed over the groups a run has and over runs."""
        y = w.terminal.float()  # (R, 2, B): group 0 terminal, group 1 not
        logits = self.logits(w.end.flatten(1, 2)).reshape(y.shape)
        bce = F.binary_cross_entropy_with_logits(logits, y, reduction="none").mean(-1)  # (R, 2)
        return (bce * w.valid).sum()

    def update(self, buffer: PopulationBuffer, episode: int) -> torch.Tensor:
        self.state_mean, self.state_std = buffer.state_stats()
        pos, neg = (c.double() for c in buffer.terminal_counts())
        self.prior_logit = (pos.log() - neg.clamp(min=1).log()).float()  # log 0 = −inf: p̂ = 0
        return fit(self, lambda b: buffer.sample_by_outcome(self.streams, (self.name, episode, b), self.batch_size))
