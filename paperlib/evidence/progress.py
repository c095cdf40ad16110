"""What a preset has computed: its notebooks' summaries by domain and its sweep's tasks, for REPORT.md and README."""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import pandas as pd

from ..domains import CONTROL_ENV_IDS, label
from ..util.results import atomic_write
from . import report

# The notebooks that write their summaries once per control domain, each in its domain's subfolder.
DOMAIN_NOTEBOOKS = ("01_accuracy", "02_planning", "05_beyond")
# The notebooks `paperlib sweep` computes at the paper preset, whose paper-scale lines the README gives.
PAPER_SCALE = ("00_theory", "01_accuracy", "02_planning")
SECTION = "## What this preset has computed"
PAPER_BEGIN, PAPER_END = "<!-- paper-headlines:begin -->", "<!-- paper-headlines:end -->"


def completeness(base: Path) -> pd.DataFrame:
    """One row per notebook and domain: whether its summaries are written under ``base``
    (outputs/<preset>/); where `paperlib sweep` computed the preset (``base``/sweep/tasks.csv), also
    that job's tasks done, its tasks in all, and the core-hours its finished tasks took (each task's
    own seconds on its worker)."""
    rows = []
    for notebook, tables in report.SUMMARIES.items():
        first = next(iter(tables.values()))  # the table every run of the notebook writes
        for domain in CONTROL_ENV_IDS if notebook in DOMAIN_NOTEBOOKS else ("",):
            written = (Path(base) / notebook / domain / first).exists()
            rows.append({"notebook": notebook, "domain": domain, "summaries": "written" if written else "missing"})
    out = pd.DataFrame(rows)
    sweep = report.sweep_jobs(Path(base))
    if sweep is not None:
        out = out.merge(sweep.rename(columns={"job": "domain"}), on=["notebook", "domain"], how="left")
    return out


def missing_domains(done: pd.DataFrame) -> dict[str, list[str]]:
    """notebook -> the domains whose summaries are missing, for the notebooks that wrote some (``completeness``)."""
    out = {}
    for notebook, rows in done.groupby("notebook", sort=False):
        absent = rows.loc[rows["summaries"] == "missing", "domain"].tolist()
        if absent and len(absent) < len(rows):
            out[notebook] = absent
    return out


def section_markdown(done: pd.DataFrame) -> str:
    """REPORT.md's account of what is missing: a sentence if nothing is, else the ``completeness``
    table, with the domains a notebook has results for but not all of named."""
    if (done["summaries"] == "written").all() and "tasks" not in done:
        return f"{SECTION}\n\nEvery notebook's summaries are written, for every domain."
    partial = "".join(
        f" **{notebook}** has no results yet for {', '.join(label(d) for d in absent)}: its "
        "headline and claims speak only of the others."
        for notebook, absent in missing_domains(done).items()
    )
    sweep = "; the sweep's tasks done, of all, and the core-hours they took, from `sweep/tasks.csv`" * ("tasks" in done)
    return (
        f"{SECTION}\n\nEach notebook's summaries by domain (*missing*: its claims and figures are not in this report "
        f"yet){sweep}.{partial}\n\n{report._md_table(done)}"
    )


def write_report(base: str | Path, preset: str) -> tuple[pd.DataFrame, Path]:
    """``report.write_report`` (claims.csv and REPORT.md under ``base``), REPORT.md with the account of
    what the preset has computed after its headlines (``section_markdown``), written atomically."""
    table, path = report.write_report(base, preset)
    text = path.read_text()
    head, claims_part = text.split("\n\n## Claims\n\n", 1)
    text = f"{head}\n\n{section_markdown(completeness(Path(base)))}\n\n## Claims\n\n{claims_part}"
    return table, atomic_write(path, lambda tmp: tmp.write_text(text))


def paper_scale_markdown(table: pd.DataFrame, done: pd.DataFrame) -> str:
    """The README's paper-preset results: a notebook's results table (``report.results_markdown``) once its
    summaries are written for every domain, else how much of its sweep is done, and the three-sentence
    summary of the complete ones (``table``, ``done``: the claims and ``completeness`` of outputs/paper/)."""
    lines = []
    complete = []
    for notebook in PAPER_SCALE:
        rows = done[done["notebook"] == notebook]
        if (rows["summaries"] == "written").all():
            t = table[table["notebook"] == notebook]
            runs = f", {int(t['runs'].max())} runs per learner" if (t["rule"] == "bootstrap").any() else ""
            results = report.results_markdown(table, notebook, primary_only=True)
            lines.append(f"- **{notebook}** (paper preset{runs})" + (f": {results}" if "\n" not in results else ""))
            if "\n" in results:
                lines += ["", results, ""]
            complete.append(notebook)
            continue
        written = [label(d) for d in rows.loc[rows["summaries"] == "written", "domain"]]
        progress = (
            f"{rows['tasks done'].sum():.0f} of {rows['tasks'].sum():.0f} tasks done, "
            f"{rows['core-hours'].sum():.1f} core-hours so far"
            if "tasks" in rows and rows["tasks"].notna().any()
            else "no sweep of it yet"
        )
        where = f"; results for {', '.join(written)} in outputs/paper/REPORT.md" if written else ""
        lines.append(f"- **{notebook}** (paper preset): not complete: {progress}{where}.")
    if complete:
        lines += ["**In short.** " + report.summary_counts(table[table["notebook"].isin(complete)])]
    if "core-hours" in done and done["core-hours"].notna().any():
        lines += [
            "",
            f"Computed with `paperlib sweep`: {done['core-hours'].sum():.0f} core-hours of tasks "
            "(`outputs/paper/sweep/tasks.csv`), every block committed ([docs/sweep.md](docs/sweep.md)).",
        ]
    return "\n".join(lines)


def with_notes(lines: str, notes: Mapping[str, str]) -> str:
    """Headline lines ("- **<notebook>** ...") with each notebook's note appended to its line."""
    out = []
    for line in lines.splitlines():
        notebook = line[4:].split("**", 1)[0] if line.startswith("- **") else ""
        out.append(f"{line} {notes[notebook]}" if notebook in notes else line)
    return "\n".join(out)


def with_readme_lines(readme: str, outputs: Path, notes: Mapping[str, Mapping[str, str]] | None = None) -> str:
    """``readme`` with its quick-preset headlines and its paper-preset lines written from ``outputs``
    (outputs/: each preset's summaries, claims recomputed from them), each notebook's line with its
    preset's note where ``notes`` (preset -> notebook -> sentence) has one (results of an older engine)."""
    notes = notes or {}
    quick = report.claims_table(report.load_summaries(Path(outputs) / "quick"))
    lines = with_notes(report.headline_markdown(quick, "quick"), notes.get("quick", {}))
    head, rest = readme.split(report.HEADLINES_BEGIN, 1)
    _, tail = rest.split(report.HEADLINES_END, 1)
    readme = f"{head}{report.HEADLINES_BEGIN}\n{lines}\n{report.HEADLINES_END}{tail}"
    paper = Path(outputs) / "paper"
    text = paper_scale_markdown(report.claims_table(report.load_summaries(paper)), completeness(paper))
    head, rest = readme.split(PAPER_BEGIN, 1)
    _, tail = rest.split(PAPER_END, 1)
    return f"{head}{PAPER_BEGIN}\n{with_notes(text, notes.get('paper', {}))}\n{PAPER_END}{tail}"
