"""Typed configuration: the paper's appendix tables as data, presets, and notebook-parameter validation."""

from __future__ import annotations

import os
from contextlib import contextmanager
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence

PRESETS: tuple[str, ...] = ("smoke", "quick", "paper")
DEFAULT_PRESET = "quick"
TARGETS: tuple[str, ...] = ("delta", "absolute")
DEVICES: tuple[str, ...] = ("auto", "cpu", "cuda")  # where a notebook's tensors live; auto: cuda if available


# --------------------------------------------------------------------------------------------
# Appendix, Table 1: hyperparameters for the control domains (one column per domain).
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ControlHyperparams:
    """One column of the paper's Table 1 ("Hyper parameters used for control domains")."""

    gamma: float
    critic_hidden_layers: int
    critic_hidden: int
    critic_lrs: tuple[float, ...]  # "tuned from the list"
    critic_batches_per_episode: int
    critic_batch_size: int
    actor_hidden_layers: int
    actor_hidden: int
    actor_lr: float
    actor_batches_per_episode: int
    actor_batch_size: str  # "length of episode"
    transition_hidden_layers: int
    transition_hidden: int
    transition_lr: float  # "optimized for one-step model"
    transition_batches_per_episode: int
    transition_batch_size: int
    reward_hidden_layers: int
    reward_hidden: int
    reward_lr: float
    reward_batches_per_episode: int
    reward_batch_size: int
    buffer_size: int
    target_update_episodes: int


APPENDIX: dict[str, ControlHyperparams] = {
    "CartPole-v1": ControlHyperparams(
        gamma=0.9999,
        critic_hidden_layers=1,
        critic_hidden=64,
        critic_lrs=(0.1, 0.05, 0.025, 0.01),
        critic_batches_per_episode=20,
        critic_batch_size=32,
        actor_hidden_layers=1,
        actor_hidden=64,
        actor_lr=0.005,
        actor_batches_per_episode=1,
        actor_batch_size="length of episode",
        transition_hidden_layers=1,
        transition_hidden=64,
        transition_lr=0.001,
        transition_batches_per_episode=100,
        transition_batch_size=128,
        reward_hidden_layers=1,
        reward_hidden=128,
        reward_lr=0.1,
        reward_batches_per_episode=10,
        reward_batch_size=128,
        buffer_size=8000,
        target_update_episodes=1,
    ),
    "Acrobot-v1": ControlHyperparams(
        gamma=0.9999,
        critic_hidden_layers=1,
        critic_hidden=64,
        critic_lrs=(0.005, 0.0025, 0.001, 0.0005),
        critic_batches_per_episode=20,
        critic_batch_size=32,
        actor_hidden_layers=1,
        actor_hidden=64,
        actor_lr=0.0005,
        actor_batches_per_episode=1,
        actor_batch_size="length of episode",
        transition_hidden_layers=1,
        transition_hidden=64,
        transition_lr=0.01,
        transition_batches_per_episode=20,
        transition_batch_size=1024,
        reward_hidden_layers=1,
        reward_hidden=128,
        reward_lr=0.1,
        reward_batches_per_episode=10,
        reward_batch_size=128,
        buffer_size=5000,
        target_update_episodes=1,
    ),
    "LunarLander-v3": ControlHyperparams(
        gamma=0.9999,
        critic_hidden_layers=1,
        critic_hidden=64,
        critic_lrs=(0.025, 0.01, 0.005),
        critic_batches_per_episode=20,
        critic_batch_size=32,
        actor_hidden_layers=1,
        actor_hidden=64,
        actor_lr=0.001,
        actor_batches_per_episode=1,
        actor_batch_size="length of episode",
        transition_hidden_layers=1,
        transition_hidden=64,
        transition_lr=0.001,
        transition_batches_per_episode=100,
        transition_batch_size=128,
        reward_hidden_layers=1,
        reward_hidden=128,
        reward_lr=0.00025,
        reward_batches_per_episode=10,
        reward_batch_size=128,
        buffer_size=20000,
        target_update_episodes=1,
    ),
}


# --------------------------------------------------------------------------------------------
# Appendix, Table 2: hyperparameters for the Atari experiments.
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class AtariHyperparams:
    """The paper's Table 2 ("Hyperparameters for Atari Experiments")."""

    batch_size: int = 4
    down_sampling_residual_blocks: int = 4
    up_sampling_residual_blocks: int = 4
    residual_unit_size: int = 128
    latent_size: int = 2048
    final_conv_size: int = 32
    adam_lr: float = 1e-4


ATARI_APPENDIX = AtariHyperparams()


# --------------------------------------------------------------------------------------------
# Notebook parameters: declared per notebook, validated before any work starts.
# --------------------------------------------------------------------------------------------
class ParameterError(ValueError):
    """A notebook or CLI parameter has a value outside what is allowed."""


def _describe(value: Any) -> str:
    return f"{value!r} ({type(value).__name__})"


@dataclass(frozen=True)
class Param:
    """One notebook parameter: its type, what is allowed, and its help line.

    ``kind`` is one of ``str``, ``int``, ``float``, ``bool``, ``list[str]``, ``list[int]``,
    ``path``. A parameter whose value is ``None`` in the notebook takes the preset's value.
    """

    name: str
    kind: str
    help: str
    choices: tuple[Any, ...] | None = None
    minimum: float | None = None
    maximum: float | None = None  # inclusive, like minimum
    nullable: bool = False  # ``None`` is a legal final value (e.g. output_dir, device)

    def allowed(self) -> str:
        parts = [self.kind]
        if self.choices is not None:
            parts = [
                f"one of {list(self.choices)}"
                if not self.kind.startswith("list")
                else f"a list of values from {list(self.choices)}"
            ]
        if self.minimum is not None and self.maximum is not None:
            parts.append(f"in [{self.minimum:g}, {self.maximum:g}]")
        elif self.minimum is not None:
            parts.append(f">= {self.minimum:g}")
        elif self.maximum is not None:
            parts.append(f"<= {self.maximum:g}")
        if self.nullable:
            parts.append("or None")
        return " ".join(parts)

    def fail(self, value: Any, why: str = "") -> ParameterError:
        msg = f"parameter {self.name!r} = {_describe(value)} is not allowed: expected {self.allowed()}"
        return ParameterError(msg + (f"; {why}" if why else ""))

    def check(self, value: Any) -> Any:
        """Return the value (coerced where harmless, e.g. int -> float) or raise ParameterError."""
        if value is None:
            if self.nullable:
                return None
            raise self.fail(value, "no value given and the preset sets none")
        if self.kind.startswith("list"):
            if isinstance(value, str):
                raise self.fail(
                    value, f"a list arrived as a string; with papermill pass lists as YAML: -y '{self.name}: [a, b]'"
                )
            if not isinstance(value, (list, tuple)):
                raise self.fail(value)
            item_kind = self.kind[5:-1]
            item = Param(self.name, item_kind, self.help, self.choices, self.minimum, self.maximum)
            items = [item.check(v) for v in value]
            if not items:
                raise self.fail(value, "the list is empty")
            return list(items)
        if self.kind == "bool":
            if not isinstance(value, bool):
                raise self.fail(value)
        elif self.kind == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                raise self.fail(value)
        elif self.kind == "float":
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise self.fail(value)
            value = float(value)
        elif self.kind in ("str", "path"):
            if not isinstance(value, (str, os.PathLike)):
                raise self.fail(value)
            value = str(value)
        else:  # pragma: no cover - a programming error in a spec
            raise TypeError(f"unknown parameter kind {self.kind!r}")
        if self.choices is not None and value not in self.choices:
            raise self.fail(value)
        if self.minimum is not None and value < self.minimum:
            raise self.fail(value)
        if self.maximum is not None and value > self.maximum:
            raise self.fail(value)
        return value


COMMON_PARAMS: tuple[Param, ...] = (
    Param("preset", "str", "size of the run; None: $PAPERLIB_PRESET, else 'quick'", PRESETS),
    Param("seed", "int", "base seed of the reported runs", minimum=0),
    Param(
        "output_dir",
        "path",
        "where results go; None: outputs/local/<preset>/<notebook>/[<env_id>/] (never a preset's committed folder)",
        nullable=True,
    ),
)


# The parameters of a notebook whose runs `paperlib sweep` can split into blocks (01, 02).
BLOCK_PARAMS: tuple[Param, ...] = (
    Param(
        "first_run",
        "int",
        "index of the first run: runs first_run … first_run + runs − 1, each its own seed",
        minimum=0,
    ),
    Param("from_sweep", "bool", "read the raw tables `paperlib sweep` merged into output_dir instead of running"),
)


# The device parameter of the control notebooks (01, 02). Their presets say "cpu": the committed
# results are CPU runs, and a GPU's speed on these small networks has not been measured here.
CONTROL_DEVICE_PARAM = Param(
    "device",
    "str",
    "where the population's tensors live (the environments run on the host); auto: cuda if available",
    DEVICES,
)


def run_blocks(runs: int, size: int) -> list[tuple[int, int]]:
    """Runs 0 … runs − 1 cut into blocks of at most ``size``: (first run, count) of each."""
    Param("runs_per_task", "int", "", minimum=1).check(size)
    return [(first, min(size, runs - first)) for first in range(0, runs, size)]


@dataclass(frozen=True)
class Block:
    """One task of `paperlib sweep`: a run of a notebook on part of a job (some runs of one population).

    ``parameters`` override the job's; ``tables`` maps each raw table the run writes to the job's table
    it is merged into; ``work`` is its share of the job's computation (for the cost estimate);
    ``label`` says in a few characters which part it is (it goes into the task's name).
    """

    parameters: Mapping[str, Any]
    tables: Mapping[str, str]
    work: float
    label: str


@dataclass(frozen=True, kw_only=True)
class NotebookParams:
    """A notebook run's resolved, validated parameters, as the engine receives them: each notebook
    subclasses this with one typed field per parameter it declares (``NotebookSpec.config``)."""

    preset: str
    seed: int
    output_dir: str

    def as_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class NotebookSpec:
    """A notebook's parameters, its presets, and the jobs `paperlib reproduce` runs for it."""

    name: str  # file stem, e.g. "01_accuracy"
    title: str
    params: tuple[Param, ...]
    presets: Mapping[str, Mapping[str, Any]]  # preset -> {param: value}
    # How `paperlib sweep` splits a job (its resolved parameters, runs per task) into blocks; None: the
    # job is one task. A notebook with blocks takes BLOCK_PARAMS.
    blocks: Callable[[Any, int], Sequence[Block]] | None = None
    # What a block runs instead of the notebook (in a sweep worker's own process): the function the
    # notebook's cells call to compute and write its raw tables, (parameters, folder, progress) -> result.
    block_tables: Callable[[Any, Path, bool], Any] | None = None
    # Raw table -> the function that puts its rows in the notebook's order: a merge of blocks applies
    # it, and so does the one-process run, so that both write the same file.
    table_order: Mapping[str, Callable[[Any], Any]] = field(default_factory=dict)
    # The typed parameters ``resolve`` returns: one field per parameter, the common ones included.
    config: type[NotebookParams] = NotebookParams
    # The parameter naming a job's domain (its results' subfolder), for a notebook run once per domain:
    # one job per value the parameter allows.
    domain_param: str | None = None
    # preset -> domain -> {param: value}: what a preset gives one domain over its own values. With
    # ``presets`` the one source of a run's parameters, whichever way it is started (`resolve`).
    domains: Mapping[str, Mapping[str, Mapping[str, Any]]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        names = {p.name for p in self.all_params}
        typed = {f.name for f in fields(self.config)}
        assert typed == names, f"{self.name}: {self.config.__name__} has {sorted(typed ^ names)} unlike its params"
        for preset, values in self.presets.items():
            assert preset in PRESETS, (self.name, preset)
            unknown = set(values) - names
            assert not unknown, f"{self.name}: preset {preset} sets unknown {sorted(unknown)}"
        assert not self.domains or self.domain_param, f"{self.name}: domains without a domain_param"
        assert (self.blocks is None) == (self.block_tables is None), f"{self.name}: blocks need block_tables"
        for preset, per_domain in self.domains.items():
            assert preset in self.presets, (self.name, preset)
            assert set(per_domain) <= set(self.domain_values()), (self.name, preset, sorted(per_domain))
            for domain, values in per_domain.items():
                unknown = set(values) - names | ({self.domain_param} & set(values))
                assert not unknown, f"{self.name}: preset {preset}, {domain} sets {sorted(unknown)}"

    def domain_values(self) -> tuple[Any, ...]:
        """The domains this notebook runs once each (the choices of ``domain_param``); () if none."""
        if self.domain_param is None:
            return ()
        return tuple(next(p for p in self.all_params if p.name == self.domain_param).choices)

    def jobs(self, preset: str) -> list[dict[str, Any]]:
        """The runs `paperlib reproduce` and `paperlib sweep` make of this notebook at ``preset``: one per
        domain, giving the domain alone (everything else is the preset's, as `resolve` gives it to any
        run), with its subfolder as "subdir"; else one run with "subdir" empty."""
        if self.domain_param is None:
            return [{"subdir": ""}]
        return [{"subdir": str(d), self.domain_param: d} for d in self.domain_values()]

    def preset_values(self, preset: str, domain: Any = None) -> dict[str, Any]:
        """What ``preset`` gives a run of ``domain`` (None: the preset's own domain), before validation."""
        values = dict(self.presets[preset])
        if self.domain_param is not None:
            domain = values.get(self.domain_param) if domain is None else domain
            values.update(self.domains.get(preset, {}).get(domain, {}))
        return values

    @property
    def all_params(self) -> tuple[Param, ...]:
        return COMMON_PARAMS + self.params

    @property
    def path(self) -> Path:
        return notebooks_dir() / f"{self.name}.ipynb"

    def resolve(self, given: Mapping[str, Any]) -> Any:
        """Validate this notebook's parameters into its ``config``; see :func:`resolve`."""
        return resolve(self, given)


def repo_root() -> Path:
    """The checkout holding this package (where notebooks/ and outputs/ live)."""
    return Path(__file__).resolve().parents[1]


def notebooks_dir() -> Path:
    return repo_root() / "notebooks"


def output_root() -> Path:
    """$PAPERLIB_OUTPUT_ROOT, else the checkout's outputs/ folder."""
    env = os.environ.get("PAPERLIB_OUTPUT_ROOT")
    return Path(env) if env else repo_root() / "outputs"


def default_preset() -> str:
    """The preset a notebook runs at when none is given: $PAPERLIB_PRESET, else 'quick'."""
    return os.environ.get("PAPERLIB_PRESET") or DEFAULT_PRESET


def resolve(spec: NotebookSpec, given: Mapping[str, Any]) -> NotebookParams:
    """Validate a notebook's parameters (e.g. its ``globals()``) against its spec.

    Explicit (non-None) values override the preset's values for the run's domain (``spec.domains``
    over ``spec.presets``); every value is checked, and the first bad one raises ParameterError
    naming the parameter, the value and what is allowed.
    """
    params = {p.name: p for p in spec.all_params}
    preset = params["preset"].check(given.get("preset") or default_preset())
    if preset not in spec.presets:
        raise params["preset"].fail(preset, f"notebook {spec.name} defines {sorted(spec.presets)}")
    values: dict[str, Any] = {"preset": preset}
    domain = given.get(spec.domain_param) if spec.domain_param else None
    if domain is not None:
        domain = params[spec.domain_param].check(domain)  # before it picks the domain's preset values
    defaults = spec.preset_values(preset, domain)
    for name, param in params.items():
        if name == "preset":
            continue
        value = given.get(name)
        if value is None:
            value = defaults.get(name)
        values[name] = param.check(value)
    if "device" in values:
        resolve_device(values["device"])  # a GPU asked for and absent fails here, before any work
    out = values["output_dir"]
    values["output_dir"] = str(Path(out) if out else local_output_dir(spec, preset, values))
    return spec.config(**values)


LOCAL = "local"  # outputs/local/: the runs started without an output_dir


def results_dir(root: Path, spec: NotebookSpec, preset: str, domain: str | None = None) -> Path:
    """The one folder of a notebook's results under ``root``: <root>/<preset>/<notebook>/[<domain>/].
    Every runner writes a (notebook, preset, domain) there, so a rerun replaces it."""
    folder = Path(root) / preset / spec.name
    return folder / domain if domain else folder


def local_output_dir(spec: NotebookSpec, preset: str, values: Mapping[str, Any]) -> Path:
    """Where a run started without an output_dir (Jupyter, papermill) writes: the same layout under
    outputs/local/, never a preset's own folder, whose results `paperlib reproduce` and `paperlib
    sweep` write by naming it (the quick preset's are committed)."""
    return results_dir(
        output_root() / LOCAL, spec, preset, values.get(spec.domain_param) if spec.domain_param else None
    )


def resolve_device(name: str) -> str:
    """A ``device`` parameter as the device its tensors go to: 'auto' is 'cuda' if torch sees a GPU, else
    'cpu'; 'cuda' without one is a ParameterError, raised before any work."""
    import torch  # here, so that reading a config never imports torch

    param = Param("device", "str", "", DEVICES)
    param.check(name)
    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        raise ParameterError(
            "parameter 'device' = 'cuda' is not allowed here: torch sees no CUDA device on this machine; "
            "expected one of ['auto', 'cpu']"
        )
    return name


@contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """Run a block with ``n`` intra-op threads (None: torch's own setting), then restore it."""
    import torch  # here, so that reading a config never imports torch

    before = torch.get_num_threads()
    if n is not None:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)
