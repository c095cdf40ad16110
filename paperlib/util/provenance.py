"""What computed a result: the commit of the checkout, the CPU, Python and the packages whose versions move numbers."""

from __future__ import annotations

import importlib.metadata
import platform
import subprocess
from functools import lru_cache
from pathlib import Path
from typing import Any, Sequence

import torch

# The packages whose versions can change a result's numbers.
ENGINE_PACKAGES = ("torch", "numpy", "scipy", "pandas", "gymnasium", "box2d", "ale-py")


def package_versions(names: Sequence[str] = ENGINE_PACKAGES) -> dict[str, str]:
    out = {}
    for name in names:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


@lru_cache(maxsize=1)
def cpu_kind() -> str:
    """The CPU's model name and torch's CPU capability (the vector unit its kernels use), e.g.
    "AMD EPYC (AVX2)": two machines of one kind compute the same bits; of two kinds, not always."""
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model} ({torch.backends.cpu.get_cpu_capability()})"


def _git(root: Path, *args: str) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def git_commit(root: Path) -> str | None:
    """The commit checked out at ``root`` (None outside a git checkout)."""
    return _git(root, "rev-parse", "HEAD")


def changed_files(since: str | None, paths: Sequence[Path], root: Path) -> list[str] | None:
    """Which of ``paths`` differ between commit ``since`` and the working tree at ``root`` (paths
    relative to it); None where that cannot be told (no commit, or one this checkout does not have)."""
    if not since or _git(root, "cat-file", "-e", f"{since}^{{commit}}") is None:
        return None
    rel = [str(Path(p).relative_to(root)) for p in paths]
    out = _git(root, "diff", "--name-only", since, "--", *rel)
    return None if out is None else sorted(out.splitlines())


def record(root: Path) -> dict[str, Any]:
    """What a run records beside its engine's hash: commit, CPU kind, Python, package versions."""
    return {
        "commit": git_commit(root),
        "cpu": cpu_kind(),
        "python": platform.python_version(),
        "packages": package_versions(),
    }
