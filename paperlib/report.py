"""The reproduction report: reads what the notebooks wrote for a preset, tests every claim, writes REPORT.md."""

from __future__ import annotations

import importlib.metadata
from pathlib import Path
from typing import Mapping

import pandas as pd

from . import claims
from .config import PRESETS, NotebookSpec
from .results import atomic_write, save_csv

# The per-unit summaries each notebook writes (in its folder, or in each domain's subfolder), by table name.
SUMMARIES: dict[str, dict[str, str]] = {
    "00_theory": {
        name: f"{name}.csv"
        for name in ("composition_summary", "compounding_error", "bootstrap_fixed_points", "termination")
    },
    "01_accuracy": {"auc_runs": "auc_runs.csv"},
    "02_planning": {"auc_runs": "auc_runs.csv"},
    "03_breakout": {"episode_errors": "episode_errors.csv"},
}
# (notebook, our figure, the paper's figure it corresponds to). The paper's source holds no images.
FIGURES: tuple[tuple[str, str, str], ...] = (
    ("00_theory", "compounding_error.png", "(no figure in the paper) composed one-step error against the bound"),
    (
        "01_accuracy",
        "accuracy.png",
        "Fig. 3: error of the one-step (column 1) and multi-step model (column 2) "
        "by episode and horizon, and AUC against horizon (column 3); 50 runs",
    ),
    ("01_accuracy", "accuracy_by_stage.png", "(not in the paper) the long-horizon comparison by stage of training"),
    ("02_planning", "returns.png", "Fig. 4, columns 1-2: return of actor-critic planning with each model"),
    ("02_planning", "auc.png", "Fig. 4, column 3: return AUC against horizon; 50 runs"),
    ("03_breakout", "breakout_error_by_horizon.png", "Fig. 5: held-out frame error against horizon"),
    ("03_breakout", "breakout_examples.png", "Fig. 6: input, true frame, one-step and multi-step 10-step predictions"),
    (
        "03_breakout",
        "breakout_objects.png",
        "(Fig. 6 as numbers, not in the paper) where the predictions put the paddle and the ball",
    ),
)
VERSIONS = ("torch", "numpy", "scipy", "pandas", "gymnasium", "ale-py", "papermill", "matplotlib")


def load_summaries(base: Path) -> dict[str, dict[str, pd.DataFrame]]:
    """notebook -> table name -> the table under ``base`` (outputs/<preset>/), concatenated over its domain
    subfolders; a table no run of the notebook wrote is absent (and its claims are reported as missing)."""
    out: dict[str, dict[str, pd.DataFrame]] = {}
    for notebook, tables in SUMMARIES.items():
        out[notebook] = {}
        for name, filename in tables.items():
            files = sorted((Path(base) / notebook).glob(f"**/{filename}"))
            if files:
                out[notebook][name] = pd.concat([pd.read_csv(f) for f in files], ignore_index=True)
    return out


def claims_table(summaries: Mapping[str, Mapping[str, pd.DataFrame]]) -> pd.DataFrame:
    """Every claim of the paper, one row per (claim, domain), from the notebooks' summaries."""
    return pd.concat([claims.evaluate(nb, summaries.get(nb, {})) for nb in claims.NOTEBOOKS], ignore_index=True)


def rule_changes(summaries: Mapping[str, Mapping[str, pd.DataFrame]], table: pd.DataFrame) -> pd.DataFrame:
    """The verdicts of the rules the claims replaced, beside today's verdict for the same claim and domain."""
    parts = [
        claims.previous_verdicts(nb, summaries[nb])
        for nb in ("01_accuracy", "02_planning")
        if "auc_runs" in summaries.get(nb, {})
    ]
    old = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()
    if old.empty:
        return old
    now = table[["claim_id", "env_id", "verdict"]].rename(columns={"verdict": "verdict now"})
    return old.rename(columns={"verdict": "verdict then"}).merge(now, on=["claim_id", "env_id"], how="left")


def timings(base: Path) -> pd.DataFrame:
    """The wall time of each notebook run, as `paperlib reproduce` recorded it in ``base``/timings.csv."""
    path = Path(base) / "timings.csv"
    if not path.exists():
        return pd.DataFrame(columns=["notebook", "job", "seconds", "workers"])
    return pd.read_csv(path, keep_default_na=False)  # job "" (a notebook with one job) stays "", not NaN


def versions() -> dict[str, str]:
    out = {}
    for name in VERSIONS:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def figure_paths(base: Path) -> list[tuple[str, str, list[Path]]]:
    """(notebook, the paper's caption, our PNGs of that figure under ``base``, one per domain) per FIGURES row."""
    return [(nb, caption, sorted((Path(base) / nb).glob(f"**/{figure}"))) for nb, figure, caption in FIGURES]


def _md_table(df: pd.DataFrame) -> str:
    cols = list(df.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in df.itertuples(index=False):
        lines.append("| " + " | ".join(_cell(v) for v in row) + " |")
    return "\n".join(lines)


def _cell(v) -> str:
    if isinstance(v, float):
        return "" if pd.isna(v) else f"{v:.3g}"
    return str(v).replace("|", "\\|")


def verdict_table(table: pd.DataFrame) -> pd.DataFrame:
    """The columns a reader scans: claim, domain, scope, statistic with its interval, verdict, runs."""
    t = table.copy()
    t["interval"] = [("" if pd.isna(lo) else f"[{lo:.3g}, {hi:.3g}]") for lo, hi in zip(t["low"], t["high"])]
    return t[["claim_id", "env_id", "scope", "description", "estimate", "interval", "verdict", "runs", "unit"]]


def summary_table(table: pd.DataFrame) -> str:
    """The README's verdict table: one line per claim row with its interval and verdict (markdown)."""
    t = verdict_table(table)
    t["estimate [95% CI]"] = [f"{e:.3g} {i}" if pd.notna(e) else "" for e, i in zip(t["estimate"], t["interval"])]
    t["domain"] = t["env_id"].fillna("").replace("", "—")
    return _md_table(t[["claim_id", "domain", "scope", "estimate [95% CI]", "verdict", "runs", "unit"]])


README_BEGIN, README_END = "<!-- claims:begin -->", "<!-- claims:end -->"


def with_readme_table(readme: str, table: pd.DataFrame) -> str:
    """``readme`` with the text between its claims markers replaced by ``summary_table(table)``."""
    head, rest = readme.split(README_BEGIN, 1)
    _, tail = rest.split(README_END, 1)
    return f"{head}{README_BEGIN}\n{summary_table(table)}\n{README_END}{tail}"


def markdown(preset: str, table: pd.DataFrame, changes: pd.DataFrame, times: pd.DataFrame, base: Path) -> str:
    """REPORT.md: the claims table, the rule changes, our figures beside the paper's captions, timings, versions."""
    counts = table["verdict"].value_counts()
    parts = [
        f"# Reproduction report, preset `{preset}`",
        "Asadi, Cater, Misra & Littman (2018), *Towards a Simple Approach to Multi-step Model-based RL*. "
        "Written by `notebooks/04_report.ipynb` from the summaries the other notebooks wrote; "
        "every claim's statistic and rule are in `paperlib/claims.py`.",
        "Verdicts: " + ", ".join(f"{v} {counts.get(v, 0)}" for v in claims.VERDICTS) + ". "
        "A statistical claim *holds* when the bootstrap interval of its statistic (95%, or wider where a "
        "best horizon was selected: the `level` column of claims.csv) lies on the paper's side of zero, is "
        "*contradicted* when it lies on the other side, and is *undecided* otherwise; with fewer than "
        f"{claims.MIN_UNITS} units it is *not testable*, and *missing* where the notebook's results are "
        "absent. The theory notebook's claims are exact checks: the largest or smallest value against a "
        "tolerance (estimate = interval = that value).",
        "## Claims",
        _md_table(verdict_table(table)),
    ]
    if not changes.empty:
        parts += [
            "## Verdicts under the rules these replaced",
            "Kept beside today's verdicts because the rules changed after earlier results were seen "
            "(`paperlib.claims.previous_verdicts` states each old rule).",
            _md_table(changes),
        ]
    parts.append("## Figures: ours, with the paper's captions (its source holds no images)")
    for notebook, caption, found in figure_paths(base):
        parts.append(f"**{notebook} · {caption}**")
        parts += [f"![{notebook} {f.parent.name}]({f.relative_to(base).as_posix()})" for f in found] or [
            "*missing: the notebook has not written this figure for this preset.*"
        ]
    parts += [
        "## Time per notebook run",
        _md_table(times) if len(times) else "*no timings recorded*",
        "## Package versions",
        _md_table(pd.DataFrame(versions().items(), columns=["package", "version"])),
    ]
    return "\n\n".join(parts) + "\n"


def write_report(base: str | Path, preset: str) -> tuple[pd.DataFrame, Path]:
    """Evaluate every claim on what the notebooks wrote under ``base`` (outputs/<preset>/); write
    claims.csv and REPORT.md there (atomically). Returns the claims table and the report's path."""
    base = Path(base)
    summaries = load_summaries(base)
    table = claims_table(summaries)
    text = markdown(preset, table, rule_changes(summaries, table), timings(base), base)
    save_csv(table, base / "claims.csv", {"preset": preset})
    path = atomic_write(base / "REPORT.md", lambda tmp: tmp.write_text(text))
    return table, path


SPEC = NotebookSpec(
    name="04_report",
    title="The reproduction report: every claim with its evidence and verdict (reads, never reruns)",
    params=(),
    presets={preset: {"seed": 0} for preset in PRESETS},
)
