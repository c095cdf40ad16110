"""Atomic result files: tidy CSV, figures and checkpoints, each with its parameters beside it."""

from __future__ import annotations

import json
import os
import platform
import tempfile
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence

from .. import __version__
from ..config import repo_root


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only if the block succeeds.

    A reader never sees a half-written file: either the old file, or the complete new one.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp" + path.suffix)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def ordered(df, by: Sequence[str], ranks: Mapping[str, Sequence[Any]] | None = None):
    """Rows sorted by the columns ``by``; a column named in ``ranks`` sorts by its values' positions there."""
    ranks = ranks or {}

    def key(col):
        return col.map({v: i for i, v in enumerate(ranks[col.name])}) if col.name in ranks else col

    return df.sort_values(list(by), key=key, kind="stable").reset_index(drop=True)


def atomic_write(path: str | os.PathLike, write: Callable[[Path], Any]) -> Path:
    """Call ``write(tmp_path)`` and move the result onto ``path`` atomically."""
    with atomic_path(path) as tmp:
        write(tmp)
    return Path(path)


def metadata(params: Mapping[str, Any] | None = None, **extra: Any) -> dict[str, Any]:
    """What made a result: parameters (a path inside the checkout relative to it: a result names
    repository paths, never the machine's), package versions, time and machine."""
    import numpy
    import torch

    checkout = f"{repo_root()}{os.sep}"
    meta = {
        "paperlib_version": __version__,
        "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": numpy.__version__,
        "machine": platform.machine(),
        "params": {k: v.removeprefix(checkout) if isinstance(v, str) else v for k, v in (params or {}).items()},
    }
    meta.update(extra)
    return meta


def meta_path(path: str | os.PathLike) -> Path:
    path = Path(path)
    return path.with_name(path.name + ".meta.json")


def read_meta(path: str | os.PathLike) -> dict[str, Any]:
    """The metadata written beside ``path`` by ``save_csv`` (empty if there is none)."""
    meta = meta_path(path)
    return json.loads(meta.read_text()) if meta.exists() else {}


def check_rows(table, columns: Sequence[str], expected: set[tuple], what: str = "the table") -> None:
    """Raise ValueError unless the distinct values of ``columns`` in ``table`` are exactly ``expected``."""
    have = set(table[list(columns)].itertuples(index=False, name=None))
    if have != expected:
        missing, extra = sorted(expected - have)[:3], sorted(have - expected)[:3]
        raise ValueError(
            f"{what} does not hold the rows expected: {len(expected - have)} {list(columns)} missing (e.g. {missing}),"
            f" {len(have - expected)} unexpected (e.g. {extra}); was every block of the sweep merged?"
        )


def write_json(path: str | os.PathLike, obj: Any) -> Path:
    text = json.dumps(obj, indent=2, sort_keys=True, default=str) + "\n"
    return atomic_write(path, lambda tmp: tmp.write_text(text))


def save_csv(df, path: str | os.PathLike, params: Mapping[str, Any] | None = None, **extra: Any) -> Path:
    """Write a tidy DataFrame as CSV, and ``<name>.meta.json`` beside it, both atomically.

    The metadata is written first, so a CSV that exists always has its parameters beside it.
    """
    write_json(meta_path(path), metadata(params, rows=len(df), columns=list(df.columns), **extra))
    return atomic_write(path, lambda tmp: df.to_csv(tmp, index=False))


def save_figure(
    fig,
    directory: str | os.PathLike,
    name: str,
    params: Mapping[str, Any] | None = None,
    formats: tuple[str, ...] = ("png", "pdf"),
) -> list[Path]:
    """Save a matplotlib figure as ``name.png`` and ``name.pdf`` (atomically) in ``directory``."""
    paths = []
    for fmt in formats:
        path = Path(directory) / f"{name}.{fmt}"
        atomic_write(
            path,
            lambda tmp, fmt=fmt: fig.savefig(
                tmp, format=fmt, bbox_inches="tight", dpi=120, metadata=_figure_metadata(fmt)
            ),
        )
        paths.append(path)
    if params is not None:
        write_json(meta_path(Path(directory) / name), metadata(params))
    return paths


def _figure_metadata(fmt: str) -> dict[str, Any]:
    # Drop the creation date so the same run gives byte-identical figures.
    if fmt == "pdf":
        return {"CreationDate": None}
    if fmt == "png":
        return {"Software": None}
    return {}


def save_torch(obj: Any, path: str | os.PathLike) -> Path:
    import torch

    return atomic_write(path, lambda tmp: torch.save(obj, tmp))
