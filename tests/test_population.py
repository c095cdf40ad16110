"""A population of runs is R independent solo runs computed together."""

from dataclasses import replace

import pandas as pd
import torch

from paperlib.config import APPENDIX
from paperlib.control.experiments import AccuracyConfig, AccuracyExperiment
from paperlib.util.rng import RunStreams

# The appendix settings with fewer minibatches per episode, to keep the test fast.
FAST = replace(APPENDIX["CartPole-v1"], transition_batches_per_episode=5, critic_batches_per_episode=5)
CFG = AccuracyConfig(env_id="CartPole-v1", runs=3, episodes=2, max_horizon=4, hyperparams=FAST)


def _params(exp):
    nets = [exp.agent.actor, exp.agent.critic, *(m.net for m in exp.models.values())]
    return [p.detach() for net in nets for p in net.parameters()]


def _slice(p, run, runs):
    per = p.shape[0] // runs
    return p[run * per : (run + 1) * per]


def test_streams_are_per_run():
    a = RunStreams([1, 2, 3]).uniform("x", 5, shape=(4, 7))
    b = RunStreams([2]).uniform("x", 5, shape=(4, 7))
    c = RunStreams([9, 2, 3]).uniform("x", 5, shape=(4, 7))
    assert torch.equal(a[1], b[0])
    assert torch.equal(a[1:], c[1:]) and not torch.equal(a[0], c[0])
    assert not torch.equal(a[1], RunStreams([2]).uniform("x", 6, shape=(4, 7))[0])
    u = RunStreams([0]).uniform("big", shape=(100_000,))
    assert 0 <= float(u.min()) and float(u.max()) < 1 and abs(float(u.mean()) - 0.5) < 0.01


def test_run_r_of_a_population_equals_a_solo_run():
    # The appendix's 100 model updates per episode: rounding that depends on the population's size
    # (a batch of one network, the last elements of a fused kernel) shows within them.
    cfg = replace(CFG, hyperparams=None)
    seeds = [11, 22, 33]
    pop = AccuracyExperiment(cfg, seeds=seeds)
    solo = AccuracyExperiment(replace(cfg, runs=1), seeds=[22])
    for p, s in zip(_params(pop), _params(solo)):  # same initial weights
        torch.testing.assert_close(_slice(p, 1, 3), s, rtol=0, atol=0)
    for _ in range(2):  # first episode, first updates, second episode and its evaluation
        rp, rs = pop.step(), solo.step()
        T = int(rs.episodes.lengths[0])
        assert int(rp.episodes.lengths[1]) == T
        torch.testing.assert_close(rp.episodes.obs[1, : T + 1], rs.episodes.obs[0, : T + 1])
        assert torch.equal(rp.episodes.actions[1, :T], rs.episodes.actions[0, :T])
        for name in rs.measured:  # bit for bit: what lets a sweep split runs into blocks (paperlib.runners.sweep)
            assert torch.equal(rp.measured[name].mse[1], rs.measured[name].mse[0])
        for p, s in zip(_params(pop), _params(solo)):
            assert torch.equal(_slice(p, 1, 3), s)


def test_a_planning_learner_alone_equals_its_slots_in_a_population():
    """A block of a sweep runs one learner (critic, n) on some runs: its numbers are, bit for bit, those
    of the same runs at the same n in a population of several horizons and more runs."""
    from paperlib.control.planning_experiment import PlanningConfig, run_planning

    common = dict(env_id="CartPole-v1", critic="one_step", episodes=3, rollouts=2)
    pop = run_planning(PlanningConfig(horizons=(1, 2), runs=3, **common), progress=False)
    alone = run_planning(PlanningConfig(horizons=(2,), runs=1, first_run=1, **common), progress=False)
    for table in ("returns", "diagnostics"):
        want = getattr(pop, table).query("horizon == 2 and run == 1").reset_index(drop=True)
        pd.testing.assert_frame_equal(getattr(alone, table), want, check_exact=True)


def test_changing_one_seed_changes_nothing_in_the_others():
    a = AccuracyExperiment(CFG, seeds=[5, 6, 7])
    b = AccuracyExperiment(CFG, seeds=[99, 6, 7])
    for _ in range(2):
        ra, rb = a.step(), b.step()
    assert not torch.equal(ra.episodes.obs[0], rb.episodes.obs[0])
    for run in (1, 2):
        T = int(ra.episodes.lengths[run])
        assert torch.equal(ra.episodes.obs[run, : T + 1], rb.episodes.obs[run, : T + 1])
        for pa, pb in zip(_params(a), _params(b)):
            torch.testing.assert_close(_slice(pa, run, 3), _slice(pb, run, 3), rtol=1e-5, atol=1e-7)


def _lowbias32(x: int) -> int:
    x ^= x >> 16
    x = (x * 0x7FEB352D) & 0xFFFFFFFF
    x ^= x >> 15
    x = (x * 0x846CA68B) & 0xFFFFFFFF
    return x ^ (x >> 16)


def test_streams_are_the_documented_hash_chain():
    """A draw is lowbias32 chained over (seed, name, counters…) and mixed with the element index:
    a plain-Python reference of that chain must give the same bits (and so keeps them stable)."""
    from paperlib.util.rng import stream_key

    seeds, counters, n = [0, 7, 2**32 - 1], (3, 2**31 + 5, 11), 9
    got = RunStreams(seeds).bits("plan", *counters, shape=(n,))
    for r, seed in enumerate(seeds):
        h = _lowbias32(seed ^ 0x5BD1E995)
        for k in (stream_key("plan"), *counters):
            h = _lowbias32((_lowbias32(h ^ k) + 0x9E3779B9) & 0xFFFFFFFF)
        for i in range(n):
            x = _lowbias32(h ^ _lowbias32((i * 0x27D4EB2F + 0x165667B1) & 0xFFFFFFFF))
            assert int(got[r, i]) == _lowbias32((x + i) & 0xFFFFFFFF)
    again = RunStreams(seeds)  # the cached chain prefix must not leak between keys
    a = again.uniform("plan", 3, 4, shape=(5,))
    b = again.uniform("plan", 3, 5, shape=(5,))
    assert torch.equal(a, RunStreams(seeds).uniform("plan", 3, 4, shape=(5,))) and not torch.equal(a, b)


def test_time_sums_do_not_depend_on_padding():
    from paperlib.control.envs import time_sum

    g = torch.Generator().manual_seed(0)
    x = torch.randn(3, 37, generator=g)
    mask = torch.arange(37)[None] < torch.tensor([[37], [20], [5]])
    wider = torch.cat([x, torch.randn(3, 90, generator=g)], 1)  # a longer episode elsewhere pads further
    wider_mask = torch.cat([mask, torch.zeros(3, 90, dtype=torch.bool)], 1)
    assert torch.equal(time_sum(x, mask), time_sum(wider, wider_mask))
    assert torch.allclose(time_sum(x, mask), (x * mask).sum(1))


def test_a_sliced_multi_step_model_is_per_run_too():
    """With its heads in groups (H = 12: two groups), run r still equals a solo run bit for bit."""
    cfg = AccuracyConfig(env_id="CartPole-v1", runs=3, episodes=2, max_horizon=12)
    pop, solo = AccuracyExperiment(cfg, seeds=[11, 22, 33]), AccuracyExperiment(replace(cfg, runs=1), seeds=[22])
    assert len(pop.models["multi_step"].net.bounds) == 2
    for _ in range(2):
        rp, rs = pop.step(), solo.step()
    assert torch.equal(rp.measured["multi_step"].mse[1], rs.measured["multi_step"].mse[0])
    for p, s in zip(pop.models["multi_step"].net.parameters(), solo.models["multi_step"].net.parameters()):
        assert torch.equal(_slice(p, 1, 3), s)
