"""What computed each result of a preset (engine, commit, CPU, packages), and what of the engine changed since."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pandas as pd

from ..config import repo_root
from ..evidence.report import sweep_jobs
from ..util import provenance as run_record
from ..util.provenance import changed_files
from ..util.results import read_meta
from .execution import spec_module
from .publish import STAMP, engine_modules, experiment_modules, notebook_stamp, source_stamp

# Engine hashes of results recorded before a run recorded its commit, with a commit whose engine has
# that hash (checked by tests/test_provenance.py against git): where a result's commit comes from then.
ENGINES = Path("outputs") / "engines.csv"
COLUMNS = ["notebook", "job", "computed by", "engine", "commit", "cpu", "packages", "today", "changed since"]


def known_commits(root: Path | None = None) -> dict[str, str]:
    path = (root or repo_root()) / ENGINES
    return dict(pd.read_csv(path, dtype=str)[["engine", "commit"]].values) if path.exists() else {}


def _short_packages(packages: dict[str, str] | None) -> str:
    return " ".join(f"{k}={v}" for k, v in sorted((packages or {}).items()) if k in ("torch", "numpy", "gymnasium"))


def _row(notebook: str, job: str, by: str, engine: str, record: dict[str, Any], packages, today: str, modules, root):
    commit = record.get("commit") or known_commits(root).get(engine.split("/")[0])
    changed = None if engine == today else changed_files(commit, modules, root)
    return {
        "notebook": notebook,
        "job": job,
        "computed by": by,
        "engine": engine,
        "commit": commit[:10] if commit else "not recorded",
        "cpu": record.get("cpu") or "not recorded",
        "packages": _short_packages(packages),
        "today": "current" if engine == today else "older",
        "changed since": "" if engine == today else ("unknown" if changed is None else ", ".join(changed) or "none"),
    }


def _block_rows(records: list[dict[str, Any]], root: Path) -> list[dict[str, Any]]:
    """Sweep blocks' records grouped by notebook, job, engine, commit and CPU: one row each (``_row``)."""
    from .sweep import engine_version

    groups: dict[tuple, list[dict]] = {}
    for record in records:
        task, engine = record["task"], (record.get("engine") or {}).get("sources", "not recorded")
        key = (task["notebook"], task["job"], engine, record.get("commit"), record.get("cpu"))
        groups.setdefault(key, []).append(record)
    rows = []
    for (notebook, job, engine, _, _), group in groups.items():
        modules = [m for m in experiment_modules(spec_module(notebook), root) if "plots" not in m.parts]
        today = engine_version(notebook, root, block=True)["sources"]
        runs = sum(int(r["task"]["parameters"].get("runs", 0)) for r in group)
        by = f"{len(group)} sweep blocks ({runs} run slots)"
        packages = (group[0].get("engine") or {}).get("packages")
        rows.append(_row(notebook, job, by, engine, group[0], packages, today, modules, root))
    return rows


def of_table(table: Path, root: Path | None = None) -> pd.DataFrame:
    """What computes a notebook run's raw table: the sweep blocks a merge wrote it from (its ``.meta.json``
    names them), as ``preset_provenance`` gives them; for a table the run computes itself (not there
    yet, or written by a run), one row: this run, today's engine."""
    from .sweep import task_record

    root = root or repo_root()
    blocks = read_meta(Path(table)).get("blocks") if Path(table).exists() else None
    if not blocks:
        here = {"notebook": "", "job": "", "computed by": "this notebook run", "today": "current"}
        now = run_record.record(root)
        return pd.DataFrame([here | {"commit": (now["commit"] or "not recorded")[:10], "cpu": now["cpu"]}])
    base = next(p for p in Path(table).parents if (p / "sweep" / "tasks").is_dir())
    return pd.DataFrame(_block_rows([task_record(base, name) for name in blocks], root), columns=COLUMNS)


def preset_provenance(base: Path, root: Path | None = None) -> pd.DataFrame:
    """One row per notebook, job and engine that computed the results under ``base`` (outputs/<preset>/):
    the finished sweep blocks, grouped by the engine, commit and CPU they record, and each executed
    notebook; with whether today's engine is theirs and, where not, the engine modules changed since
    their commit (``util.provenance.changed_files``): a block's engine is its experiment's modules,
    figures excluded (``sweep.engine_version``); a notebook's, every module it runs (``publish.stamp``)."""
    import nbformat

    root = root or repo_root()
    base = Path(base)
    records = [json.loads(p.read_text()) for p in sorted((base / "sweep" / "tasks").glob("*/task.json"))]
    rows = _block_rows([r for r in records if r["task"]["kind"] == "block"], root)
    for path in sorted((base / "notebooks").glob("*.ipynb")):
        stamp = nbformat.read(path, as_version=4).metadata.get(STAMP, {})
        name, _, job = path.stem.partition("--")
        source = root / "notebooks" / f"{name}.ipynb"
        # A notebook run is computed by the engine it runs and by the notebook's own cells.
        engine = f"{stamp.get('sources', 'not recorded')}/{stamp.get('notebook', 'not recorded')}"
        today = f"{source_stamp(source, root)}/{notebook_stamp(source)}"
        modules = [*engine_modules(source, root), source]
        rows.append(_row(name, job, "notebook run", engine, stamp, stamp.get("packages"), today, modules, root))
    return pd.DataFrame(rows, columns=COLUMNS)


BEGIN, END = "<!-- provenance:begin -->", "<!-- provenance:end -->"


def notes(table: pd.DataFrame) -> dict[str, str]:
    """notebook -> a sentence for its README line where a result of it was computed by an older engine."""
    out = {}
    for notebook, rows in table[table["today"] == "older"].groupby("notebook", sort=False):
        commits = ", ".join(sorted(set(rows["commit"])))
        out[notebook] = f"*Computed by an older engine (commit {commits}): see REPORT.md, what computed these results.*"
    return out


def engine_hash(root: Path | None = None) -> str:
    """One hash of every module of the engine (``paperlib/``, figures included) as the checkout has it."""
    from .publish import modules_stamp

    root = root or repo_root()
    return modules_stamp(sorted((root / "paperlib").rglob("*.py")), root)


def computed(base: Path) -> dict[str, Any]:
    """What the results under ``base`` (outputs/<preset>/) record of their computation: the first and last
    date a table was written or a sweep task finished, the Python versions of the executed notebooks and
    sweep tasks that say, and the core-hours: each finished task's own seconds (sweep/tasks.csv) and the wall
    seconds of each notebook run (timings.csv) that no finished task counts already."""
    import nbformat

    base = Path(base)
    dates = [
        read_meta(p.with_name(p.name.removesuffix(".meta.json"))).get("created_utc")
        for p in base.glob("*/**/*.meta.json")
        if "sweep" not in p.relative_to(base).parts
    ]
    pythons = {
        nbformat.read(p, as_version=4).metadata.get(STAMP, {}).get("python")
        for p in (base / "notebooks").glob("*.ipynb")
    }
    for path in (base / "sweep" / "tasks").glob("*/task.json"):
        record = json.loads(path.read_text())
        dates.append(record.get("finished_utc"))
        pythons.add(record.get("python"))
    seconds, swept = 0.0, set()
    jobs = sweep_jobs(base)
    if jobs is not None:
        jobs = jobs[jobs["tasks done"] > 0]
        seconds += float(jobs["core-hours"].sum()) * 3600
        swept = set(zip(jobs["notebook"], jobs["job"]))
    if (base / "timings.csv").exists():  # the runs no sweep task of the table counts already
        times = pd.read_csv(base / "timings.csv", keep_default_na=False)
        seconds += float(
            times.loc[[(n, j) not in swept for n, j in zip(times["notebook"], times["job"])], "seconds"].sum()
        )
    dates = sorted(d[:10] for d in dates if d)
    return {
        "dates": (dates[0], dates[-1]) if dates else None,
        "pythons": sorted(p for p in pythons if p),
        "core_hours": seconds / 3600,
    }


def summary(table: pd.DataFrame, base: Path | None, root: Path | None = None) -> str:
    """The provenance block: where and when the report was written (date, commit, engine hash, CPU, Python,
    torch), and what computed its results (commits, CPUs, Python, dates, core-hours)."""
    import datetime
    import platform

    from ..util.provenance import cpu_kind, git_commit, package_versions

    root = root or repo_root()
    commit = git_commit(root)
    today = datetime.datetime.now(datetime.timezone.utc).date().isoformat()
    lines = [
        f"- **This report**: written {today} in a checkout of commit {commit[:10] if commit else 'unknown'} "
        f"(hash of `paperlib/` {engine_hash(root)}) on {cpu_kind()}, Python {platform.python_version()}, torch "
        f"{package_versions(['torch'])['torch']}.",
    ]

    def recorded(column: str) -> str:
        values = sorted(set(table[column])) if len(table) else []
        known = [v for v in values if v != "not recorded"]
        return (
            ", ".join(known) + (" (some rows record none)" if len(known) < len(values) else "")
            if known
            else "not recorded"
        )

    lines.append(f"- **Its results**: computed by commit {recorded('commit')} on {recorded('cpu')}.")
    if base is not None:
        c = computed(base)
        when = f"between {c['dates'][0]} and {c['dates'][1]}" if c["dates"] else "on no recorded date"
        python = ", ".join(c["pythons"]) or "not recorded"
        lines.append(
            f"- **When and how long**: {when}; Python {python}; {c['core_hours']:.1f} core-hours "
            "(notebook runs from `timings.csv`, sweep tasks from `sweep/tasks.csv`)."
        )
    return "\n".join(lines)


def markdown(table: pd.DataFrame, root: Path | None = None, base: Path | None = None) -> str:
    """REPORT.md's account of what computed its results (``preset_provenance``) under ``base``, between its
    markers: the provenance block (``summary``) and a row per notebook, job and engine."""
    root = root or repo_root()
    here = summary(table, base, root)
    older = int((table["today"] == "older").sum())
    verdict = (
        "Every result was computed by today's engine."
        if not older
        else f"{older} of {len(table)} rows were computed by an older engine: *changed since* lists the engine "
        "modules that differ between the commit that computed them and today's (figures aside for sweep blocks); "
        "an older result stays a result of the code of its commit, and `make paper-check` re-executes a committed "
        "block to show whether today's engine still computes its bytes."
    )
    rows = "\n".join("| " + " | ".join(str(v) for v in r) + " |" for r in table.itertuples(index=False))
    head = "| " + " | ".join(COLUMNS) + " |\n|" + "---|" * len(COLUMNS)
    return f"{BEGIN}\n## What computed these results\n\n{here}\n\n{verdict}\n\n{head}\n{rows}\n{END}"


def with_section(report: str, section: str) -> str:
    """``report`` with its provenance section replaced by ``section`` (inserted before the claims if absent)."""
    if BEGIN in report:
        head, rest = report.split(BEGIN, 1)
        return head + section + rest.split(END, 1)[1]
    head, claims_part = report.split("\n\n## Claims\n\n", 1)
    return f"{head}\n\n{section}\n\n## Claims\n\n{claims_part}"


def write_section(report_path: Path, table: pd.DataFrame, root: Path | None = None) -> Path:
    """Rewrite the provenance section of a REPORT.md (``markdown`` of ``table``), atomically."""
    from ..util.results import atomic_write

    text = with_section(Path(report_path).read_text(), markdown(table, root, Path(report_path).parent))
    return atomic_write(Path(report_path), lambda tmp: tmp.write_text(text))
