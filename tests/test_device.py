"""A control population on a device: every tensor placed there, the host waiting for it once per
environment step, the same numbers as on the CPU; and a GPU asked for without one fails first."""

from collections import Counter
from dataclasses import replace

import numpy as np
import pytest
import torch
from torch.overrides import TorchFunctionMode

from paperlib.config import APPENDIX, ParameterError, resolve_device
from paperlib.control import experiments, planning_experiment
from paperlib.control.experiments import AccuracyConfig, AccuracyExperiment, run_accuracy
from paperlib.control.planning import CRITICS
from paperlib.control.planning_experiment import PlanningConfig, PlanningExperiment, run_planning
from paperlib.runners.cli import main
from paperlib.runners.sweep import build_tasks
from paperlib.util.rng import RunStreams

FAST = replace(
    APPENDIX["CartPole-v1"],
    transition_batches_per_episode=4,
    critic_batches_per_episode=4,
    reward_batches_per_episode=2,
)
# H = 12: the multi-step model's heads in two groups (models.default_head_groups), both layouts' code.
ACCURACY = AccuracyConfig(runs=2, episodes=3, max_horizon=12, hyperparams=FAST)
PLANNING = {
    c: PlanningConfig(critic=c, horizons=(0,) if c == "model_free" else (3,) if c == "multi_step" else (1, 3), runs=2,
                      episodes=3, hyperparams=FAST)
    for c in CRITICS
}  # fmt: skip
KINDS = ["accuracy", *CRITICS]

DEVICES = [
    "cpu",
    pytest.param(
        "cuda", marks=pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device on this machine")
    ),
]


def _experiment(kind: str, device: str = "cpu"):
    if kind == "accuracy":
        return AccuracyExperiment(replace(ACCURACY, device=device))
    return PlanningExperiment(replace(PLANNING[kind], device=device))


def _optimizers(exp) -> list:
    opts = [exp.agent.actor_opt, exp.agent.critic_opt]
    for model in exp.models.values():
        opts += getattr(model.opt, "opts", [model.opt])  # AdamGroups holds one per group of heads
    return opts


def _tensors(exp) -> dict[str, torch.Tensor]:
    """Every tensor the population holds: weights, optimizer state, buffer, model statistics."""
    found = {}
    holders = {"agent": exp.agent, "buffer": exp.buffer, **{f"model {k}": m for k, m in exp.models.items()}}
    for name, obj in holders.items():
        for attr, value in vars(obj).items():
            if isinstance(value, torch.Tensor):
                found[f"{name}.{attr}"] = value
    for i, opt in enumerate(_optimizers(exp)):
        for j, t in enumerate([*opt.params, *opt.m, *opt.v, opt.first_step, *opt._steps]):
            found[f"optimizer {i} tensor {j}"] = t
    return found


def _outcome(records) -> list[torch.Tensor]:
    out = []
    for rec in records:
        out += [
            rec.episodes.obs,
            rec.episodes.actions,
            *(v.mse if hasattr(v, "mse") else v for v in rec.measured.values()),
        ]
    return [t.detach().cpu() for t in out]


def _same(a: list[torch.Tensor], b: list[torch.Tensor]) -> bool:
    """Equal bit for bit, NaN (a horizon longer than the episode) where NaN."""
    return len(a) == len(b) and all(
        x.shape == y.shape and bool((x == y).logical_or(x.isnan() & y.isnan()).all()) for x, y in zip(a, b)
    )


@pytest.mark.parametrize("device", DEVICES)
def test_a_population_on_a_device_gives_the_cpu_numbers(device):
    """Same seeds on ``device`` and on the CPU: equal episodes and errors within float32 rounding
    (rtol 1e-3; on the CPU itself, equal bit for bit); every tensor of the population on ``device``.
    On a GPU, a rounding difference in π could flip one sampled action (u against the CDF) and with it
    an episode; at 2 runs × 3 episodes that is unlikely, and it would fail here, not pass silently."""
    acc = run_accuracy(replace(ACCURACY, device=device), progress=False)
    ref = run_accuracy(ACCURACY, progress=False)
    assert acc.returns[["run", "episode", "length"]].equals(ref.returns[["run", "episode", "length"]])
    torch.testing.assert_close(
        torch.tensor(acc.errors["mse"].to_numpy()), torch.tensor(ref.errors["mse"].to_numpy()), rtol=1e-3, atol=1e-6
    )
    plan, ref = (run_planning(replace(PLANNING["multi_step"], device=d), progress=False) for d in (device, "cpu"))
    assert plan.returns[["run", "episode", "length"]].equals(ref.returns[["run", "episode", "length"]])
    for column in ("value_mean", "reward_mse", "transition_mse"):
        torch.testing.assert_close(
            torch.tensor(plan.diagnostics[column].to_numpy()),
            torch.tensor(ref.diagnostics[column].to_numpy()),
            rtol=1e-3,
            atol=1e-6,
        )
    if device == "cpu":
        assert acc.errors["mse"].equals(run_accuracy(ACCURACY, progress=False).errors["mse"])
    for kind in KINDS:
        exp = _experiment(kind, device)
        exp.step()
        exp.step()
        misplaced = {k: t.device for k, t in _tensors(exp).items() if t.device.type != device}
        assert not misplaced, (kind, misplaced)


@pytest.mark.parametrize("kind", KINDS)
def test_every_tensor_is_created_on_the_population_device(kind):
    """The CUDA path's placement, checked on a CPU: with ``meta`` as torch's default device, a tensor
    created without naming the population's device would be a meta tensor, and the first operation
    that mixed it with real ones would fail. The population runs, and computes the CPU's numbers."""
    ref = _experiment(kind)
    expected = _outcome([ref.step() for _ in range(3)])
    with torch.device("meta"):
        exp = _experiment(kind)
        got = _outcome([exp.step() for _ in range(3)])
    assert _same(got, expected)


class HostReads(TorchFunctionMode):
    """Counts the calls through which the host reads tensor values: each waits for the device there."""

    READS = {"item", "tolist", "numpy", "cpu", "__bool__", "__float__", "__int__", "__index__", "nonzero"}

    def __init__(self):
        super().__init__()
        self.count = Counter()

    def __torch_function__(self, func, types, args=(), kwargs=None):
        name = getattr(func, "__name__", "")
        if name in self.READS:
            self.count[name] += 1
        if name in ("__getitem__", "__setitem__"):  # a boolean mask's size is read on the host
            index = args[1] if isinstance(args[1], tuple) else (args[1],)
            self.count["boolean index"] += any(isinstance(i, torch.Tensor) and i.dtype == torch.bool for i in index)
        return func(*args, **(kwargs or {}))


@pytest.mark.parametrize("kind", KINDS)
def test_an_episode_reads_the_device_once_per_step(kind):
    """With the optimizers as a GPU runs them (no host reads), an episode of the population reads
    tensor values on the host only for the actions the environments need (``.cpu().numpy()``, once per
    step): storing the episode, no minibatch, model or optimizer step waits for the device. That way
    of running computes what the CPU's way computes, bit for bit."""
    exp, ref = _experiment(kind), _experiment(kind)
    for opt in _optimizers(exp):
        assert opt.host_reads  # a CPU population reads freely; a GPU one does not
        opt.host_reads = False
    for _ in range(3):
        reads = HostReads()
        with reads:
            rec = exp.step()
        steps = int(rec.episodes.lengths.max())  # the steps played (a planning episode is padded past them)
        assert +reads.count == Counter({"cpu": steps, "numpy": steps}), (kind, rec.episode)
        assert _same(_outcome([rec]), _outcome([ref.step()]))


class BlockingCopies(TorchFunctionMode):
    """Records every copy from the host to another device that the host waits for: ``.to(device)`` or
    ``copy_`` without ``non_blocking=True``, and ``torch.tensor``/``as_tensor`` of host data on a device."""

    def __init__(self):
        super().__init__()
        self.seen: list[str] = []

    def __torch_function__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        name = getattr(func, "__name__", "")
        if name == "to" and isinstance(args[0], torch.Tensor):
            target = kwargs.get("device") or next((a for a in args[1:] if isinstance(a, (str, torch.device))), None)
            target = args[1].device if len(args) > 1 and isinstance(args[1], torch.Tensor) else target
            if target is not None and args[0].device.type == "cpu" and torch.device(target).type != "cpu":
                self._blocking(kwargs.get("non_blocking", False), "Tensor.to")
        elif name == "copy_" and args[0].device.type != "cpu" and args[1].device.type == "cpu":
            self._blocking(kwargs.get("non_blocking", args[2] if len(args) > 2 else False), "copy_")
        elif name in ("tensor", "as_tensor") and kwargs.get("device") is not None:
            data = args[0]
            on_device = isinstance(data, torch.Tensor) and data.device == torch.device(kwargs["device"])
            if torch.device(kwargs["device"]).type != "cpu" and not on_device:
                self._blocking(False, f"torch.{name}")
        return func(*args, **kwargs)

    def _blocking(self, non_blocking: bool, what: str) -> None:
        if not non_blocking:
            self.seen.append(what)


@pytest.mark.parametrize("kind", KINDS)
def test_an_episode_on_a_device_never_waits_for_it(kind, monkeypatch):
    """The CUDA path's host traffic, checked on a CPU: the population on the ``meta`` device, whose
    tensors have shapes and no values, so any read of a device value on the host raises; and no copy
    to the device is one the host waits for. The environments, which need real actions, step with
    uniformly random host actions while the policy is still evaluated and sampled on the device."""
    for module in (experiments, planning_experiment):  # meta is not a device the configs offer users
        monkeypatch.setattr(module, "check_population_device", lambda device: device)
    exp = _experiment(kind, "meta")
    act, rng = exp.agent.act, np.random.default_rng(0)

    def host_actions(obs, episode, t):
        assert act(obs, episode, t).device.type == "meta"
        return torch.from_numpy(rng.integers(exp.envs.n_actions, size=len(exp.seeds)))

    exp.agent.act = host_actions
    for _ in range(3):
        copies = BlockingCopies()
        with copies:
            rec = exp.step()
        assert copies.seen == [], (kind, rec.episode, copies.seen)
        assert rec.episode == 0 or all(getattr(v, "mse", v).device.type == "meta" for v in rec.measured.values())


@pytest.mark.parametrize("spec", [experiments.SPEC, planning_experiment.SPEC], ids=lambda s: s.name)
def test_a_gpu_asked_for_without_one_fails_before_any_work(spec, monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(ParameterError, match="'device' = 'cuda' is not allowed here: torch sees no CUDA device"):
        spec.resolve({"preset": "smoke", "device": "cuda"})
    with pytest.raises(ParameterError, match=r"'device' = 'tpu'.*expected one of \['auto', 'cpu', 'cuda'\]"):
        spec.resolve({"preset": "smoke", "device": "tpu"})
    assert spec.resolve({"preset": "smoke", "device": "auto"}).device == "auto"
    assert resolve_device("auto") == "cpu" and spec.resolve({"preset": "smoke"}).device == "cpu"


def test_a_population_takes_a_resolved_device():
    with pytest.raises(ParameterError, match=r"'device' = 'auto'.*expected one of \['cpu', 'cuda'\]"):
        AccuracyConfig(device="auto")
    with pytest.raises(ParameterError, match="'device'"):
        PlanningConfig(critic="model_free", horizons=(0,), device="gpu")


def test_the_cli_passes_a_device_to_the_notebooks_that_take_one(tmp_path, monkeypatch, capsys):
    tasks = build_tasks("smoke", device="cpu")
    with_device = {t.notebook for t in tasks if t.parameters.get("device") == "cpu"}
    assert with_device == {"01_accuracy", "02_planning", "03_breakout", "05_beyond"}
    assert all("device" not in t.parameters for t in build_tasks("smoke"))  # the presets' own
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(ParameterError, match="'device' = 'cuda'"):
        build_tasks("smoke", device="cuda")
    assert main(["reproduce", "--only", "01_accuracy", "--device", "cuda", "--output-dir", str(tmp_path)]) == 2
    assert "'device' = 'cuda' is not allowed here" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())  # nothing ran


def test_draws_hashed_on_the_device_equal_the_hosts():
    """A population off the CPU hashes its random numbers in torch where its tensors live
    (``RunStreams.hash_on_host`` False); the bits are numpy's, for every shape, dtype and key."""
    host = RunStreams([0, 5, 2**32 - 1, 123456])
    device = RunStreams([0, 5, 2**32 - 1, 123456])
    device.hash_on_host = False
    for name, counters, shape in [("act", (3, 7), ()), ("x", (), (5,)), ("critic", (10, 2), (30, 128))]:
        assert torch.equal(host.bits(name, *counters, shape=shape), device.bits(name, *counters, shape=shape))
        for dtype in (torch.float32, torch.float64):
            a, b = (s.uniform(name, *counters, shape=shape, dtype=dtype) for s in (host, device))
            assert a.dtype == b.dtype == dtype and torch.equal(a, b)
    probs = torch.softmax(torch.randn(4, 9, 3, generator=torch.Generator().manual_seed(0)), -1)
    assert torch.equal(host.categorical(probs, "c", 1), device.categorical(probs, "c", 1))
    assert RunStreams([1], "meta").hash_on_host is False and RunStreams([1]).hash_on_host
