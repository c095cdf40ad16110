"""`make paper-check`: committed sweep blocks merged again, or run again, in a scratch folder; the tables compared."""

from __future__ import annotations

import argparse
import io
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any, Sequence

import pandas as pd

from ..config import repo_root
from ..util.provenance import cpu_kind
from .sweep import (
    PACKED,
    Task,
    build_tasks,
    connect,
    execute_task,
    is_done,
    packed_files,
    run_sweep,
    task_dir,
    task_record,
)


def committed_tables(base: Path, notebooks: Sequence[str]) -> list[Path]:
    """The CSV files git holds under ``base/<notebook>/`` for each notebook: the summaries and claims
    its merges wrote and the report reads."""
    root = repo_root()
    folders = [str((base / n).relative_to(root)) for n in notebooks]
    listed = subprocess.run(["git", "ls-files", "--", *folders], cwd=root, capture_output=True, text=True, check=True)
    return sorted(root / p for p in listed.stdout.splitlines() if p.endswith(".csv"))


def finished_jobs(tasks: Sequence[Task], base: Path) -> tuple[list[Task], dict[str, int]]:
    """The blocks and merges of the jobs whose every block is finished under ``base``, and for each
    other job ("<notebook> <job>") how many of its blocks are not."""
    left: dict[tuple[str, str], int] = {}
    for t in tasks:
        left.setdefault((t.notebook, t.job), 0)
        if t.kind == "block" and not is_done(base, t):
            left[(t.notebook, t.job)] += 1
    keep = [t for t in tasks if left[(t.notebook, t.job)] == 0]
    return keep, {f"{nb} {job}": n for (nb, job), n in left.items() if n}


def remerge(tasks: Sequence[Task], base: Path, tables: Sequence[Path], client: Any) -> dict[Path, bool]:
    """Run the merges of ``tasks`` again in a scratch copy of ``base``'s packed blocks and say, for each
    of ``tables`` (files under ``base``), whether the merge wrote the same bytes."""
    missing = [t.name for t in tasks if t.kind == "block" and not is_done(base, t)]
    if missing:
        raise FileNotFoundError(f"{len(missing)} blocks are not finished under {base} (e.g. {missing[0]})")
    with tempfile.TemporaryDirectory() as tmp:
        scratch = Path(tmp) / base.name
        for path in packed_files(base, tasks):
            (scratch / path.relative_to(base)).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(path, scratch / path.relative_to(base))
        result = run_sweep(tasks, scratch, client, progress=False)
        if not result.ok:
            raise RuntimeError(f"the merges failed: {result.failed} {result.skipped}")
        return {t: (scratch / t.relative_to(base)).read_bytes() == t.read_bytes() for t in tables}


def reexecute(task: Task, base: Path) -> dict[str, Any]:
    """Run a committed block again with today's engine in a scratch folder and compare each raw table it
    writes with the committed one, byte for byte (decompressed; a table's measured ``seconds`` column, a
    wall time, left out). Returns the block's name, each table's verdict, the CPU kinds (the recorded
    one, this machine's), the engine hashes and the seconds it took. Bits are comparable only on the CPU
    kind that computed them: another may round differently."""
    import lzma

    recorded = task_record(base, task.name)
    with tempfile.TemporaryDirectory() as tmp:
        record = execute_task(task, tmp)
        tables = {}
        for written in task.tables:
            name = written + PACKED
            again = lzma.decompress((task_dir(Path(tmp), task.name) / name).read_bytes())
            then = lzma.decompress((task_dir(base, task.name) / name).read_bytes())
            tables[written] = _computed(again) == _computed(then)
    return {
        "block": task.name,
        "tables": tables,
        "cpu": (recorded.get("cpu") or "not recorded", record["cpu"]),
        "engine": (recorded["engine"]["sources"], record["engine"]["sources"]),
        "seconds": record["seconds"],
    }


def _computed(raw: bytes) -> bytes:
    """A raw table's bytes without its measured ``seconds`` column, if it has one (02's timings.csv)."""
    table = pd.read_csv(io.BytesIO(raw))
    return table.drop(columns="seconds").to_csv(index=False).encode() if "seconds" in table else raw


def reexecution_text(result: dict[str, Any]) -> str:
    then, now = result["cpu"]
    same_cpu = then == now
    lines = [
        f"{'same' if equal else 'DIFFERENT':<9} {result['block']}/{table}" for table, equal in result["tables"].items()
    ]
    engines = f"engine {result['engine'][0]} recorded, today's {result['engine'][1]}"
    where = (
        f"on the CPU kind that computed it ({now})"
        if same_cpu
        else f"on {now}; the block records {then}: bits compare only on one CPU kind, so a difference here "
        "need not be the engine's"
    )
    verdict = "identical" if all(result["tables"].values()) else "not identical"
    lines.append(f"paperlib: re-executed in {result['seconds']:.0f} s {where}; {engines}: {verdict}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="paper")
    parser.add_argument("--only", nargs="+", default=["01_accuracy", "02_planning"], metavar="NOTEBOOK")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--reexecute",
        nargs="+",
        metavar="BLOCK",
        help="committed blocks (names, or a unique part of one) to run again with today's engine, compared byte "
        "for byte, instead of the merges",
    )
    args = parser.parse_args(argv)
    base = repo_root() / "outputs" / args.preset
    if args.reexecute:
        blocks = [t for t in build_tasks(args.preset, args.only) if t.kind == "block" and is_done(base, t)]
        chosen = []
        for part in args.reexecute:
            found = [t for t in blocks if part in t.name]
            if len(found) != 1:
                print(
                    f"paperlib: parameter '--reexecute' = {part!r} is not allowed: expected the name (or a unique part "
                    f"of it) of one finished block of {args.only} under {base}; it matches {len(found)}",
                    file=sys.stderr,
                )
                return 2
            chosen += found
        print(f"paperlib: this machine: {cpu_kind()}")
        results = [reexecute(t, base) for t in chosen]
        for r in results:
            print(reexecution_text(r))
        return 0 if all(all(r["tables"].values()) for r in results) else 1
    tasks, waiting = finished_jobs(
        [t for t in build_tasks(args.preset, args.only) if t.kind in ("block", "merge")], base
    )
    for job, left in waiting.items():
        print(f"paperlib: not checked: {job}, {left} blocks not finished")
    folders = {(t.notebook, t.job) for t in tasks}
    tables = [t for t in committed_tables(base, args.only) if tuple(t.relative_to(base).parts[:2]) in folders]
    if not tables:
        print(f"paperlib: no committed tables of a finished job under {base} for {args.only}", file=sys.stderr)
        return 1
    client, cluster = connect(None, args.workers)
    try:
        same = remerge(tasks, base, tables, client)
    finally:
        client.close()
        cluster.close()
    for path, equal in same.items():
        print(f"{'same' if equal else 'DIFFERENT':<9} {path.relative_to(repo_root())}")
    print(f"paperlib: {sum(same.values())} of {len(same)} committed tables merged again byte for byte")
    return 0 if all(same.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
