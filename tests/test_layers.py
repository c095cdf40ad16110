"""The package's layers: every import inside paperlib points down, or stays within its own subpackage."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from paperlib.config import repo_root

PACKAGE = Path(__file__).resolve().parents[1] / "paperlib"

# Lower numbers sit below. A module imports its own subpackage and lower layers only; the control and
# Breakout stacks share a layer and so never import each other.
LAYERS = {
    "__init__": 0,
    "config": 0,
    "domains": 0,
    "critics": 0,
    "util": 0,
    "evidence": 1,
    "control": 2,
    "breakout": 2,
    "plots": 3,
    "runners": 4,
}


def _unit(dotted: str) -> str:
    """The layer unit of a dotted name under paperlib: 'control' for paperlib.control.models."""
    parts = dotted.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in LAYERS else "__init__"


def violations(parts: tuple[str, ...], source: str) -> list[str]:
    """The imports of the module at ``parts`` (e.g. ('paperlib', 'control', 'models.py')) that point upward."""
    package = list(parts[:-1])
    here = _unit(".".join(package + [parts[-1].removesuffix(".py")]))
    targets = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = ".".join(package[: len(package) - node.level + 1])
                if node.module:
                    targets.append(f"{base}.{node.module}")
                else:
                    targets += [f"{base}.{a.name}" for a in node.names]
            elif node.module:
                targets.append(node.module)
        elif isinstance(node, ast.Import):
            targets += [a.name for a in node.names]
    out = []
    for target in (t for t in targets if t.split(".")[0] == "paperlib"):
        there = _unit(target)
        if not (there == here or LAYERS[there] < LAYERS[here] or LAYERS[there] == LAYERS[here] == 0):
            out.append(f"{'/'.join(parts)} ({here}) imports {target} ({there})")
    return out


MODULES = sorted(PACKAGE.rglob("*.py"))


def test_every_subpackage_has_a_layer():
    units = {p.relative_to(PACKAGE).parts[0].removesuffix(".py") for p in MODULES}
    assert units <= set(LAYERS), sorted(units - set(LAYERS))


@pytest.mark.parametrize("path", MODULES, ids=lambda p: p.relative_to(PACKAGE).as_posix())
def test_imports_point_down(path: Path):
    assert violations(path.relative_to(PACKAGE.parent).parts, path.read_text()) == []


@pytest.mark.parametrize(
    "parts, source",
    [
        (("paperlib", "evidence", "verdicts.py"), "from ..control.models import OneStepModel\n"),
        (("paperlib", "control", "models.py"), "from ..breakout import data\n"),
        (("paperlib", "util", "rng.py"), "def f():\n    from paperlib.runners.cli import main\n"),
        (("paperlib", "config.py"), "from .plots import style\n"),
    ],
)
def test_an_upward_import_is_caught(parts, source):
    assert len(violations(parts, source)) == 1


def test_paperlib_modules_says_what_every_module_holds():
    """`paperlib modules` (docs/engine.md's index) lists every module with a first docstring line."""
    from paperlib.runners.cli import module_lines

    lines = module_lines()
    assert len(lines) == len(list((repo_root() / "paperlib").rglob("*.py")))
    assert all(len(line.split(maxsplit=1)) == 2 for line in lines), [line for line in lines if len(line.split()) < 2]
