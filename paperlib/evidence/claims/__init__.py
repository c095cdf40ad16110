"""Every claim the notebooks test, one module per notebook, and ``evaluate``: a notebook's claims on its summaries.

How a claim is stated and decided is in ``paperlib.evidence.verdicts``; ``report.format_claims`` prints
the rows ``evaluate`` returns.
"""

from __future__ import annotations

import pandas as pd

from ..stats import RESAMPLES
from ..verdicts import COLUMNS, MIN_UNITS, VERDICTS, BestOf, Claim, Crossed, Sample, Summaries, Tables
from .accuracy import ACCURACY, SCOPES, long_horizons, short_horizons
from .beyond import BEYOND, BEYOND_NOTE
from .breakout import BREAKOUT, BREAKOUT_ENV, TRAINED, trained_table
from .planning import PLANNING, confound, control_results
from .theory import EXACT_TOL, THEORY

__all__ = [
    "ACCURACY",
    "BEYOND",
    "BEYOND_NOTE",
    "BREAKOUT",
    "BREAKOUT_ENV",
    "CLAIMS",
    "COLUMNS",
    "EXACT_TOL",
    "MIN_UNITS",
    "NOTEBOOKS",
    "PAPER_NOTEBOOKS",
    "PLANNING",
    "SCOPES",
    "THEORY",
    "TRAINED",
    "VERDICTS",
    "BestOf",
    "Claim",
    "Crossed",
    "Sample",
    "claims_for",
    "control_results",
    "evaluate",
    "long_horizons",
    "short_horizons",
    "trained_table",
]

CLAIMS: tuple[Claim, ...] = THEORY + ACCURACY + PLANNING + BREAKOUT + BEYOND
NOTEBOOKS = ("00_theory", "01_accuracy", "02_planning", "03_breakout", "05_beyond")
PAPER_NOTEBOOKS = NOTEBOOKS[:4]  # the notebooks whose claims are the paper's


def claims_for(notebook: str) -> tuple[Claim, ...]:
    if notebook not in NOTEBOOKS:
        raise ValueError(f"parameter 'notebook' = {notebook!r} is not allowed: expected one of {NOTEBOOKS}")
    return tuple(c for c in CLAIMS if c.notebook == notebook)


def evaluate(notebook: str, tables: Tables, available_only: bool = False, resamples: int = RESAMPLES) -> pd.DataFrame:
    """Every claim of ``notebook`` on its summaries: one row per (claim, domain). A claim whose tables
    are absent gets a "missing" row, or is left out with ``available_only`` (a notebook's section
    that has computed only some of its tables so far). ``resamples``: bootstrap resamples per interval."""
    tables = Summaries(tables)
    frames = [
        c.evaluate(tables, resamples)
        for c in claims_for(notebook)
        if not available_only or all(name in tables for name in c.reads)
    ]
    frames = [f for f in frames if len(f)]  # a claim with no row here (reading B on Acrobot alone)
    table = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=COLUMNS)
    return confound(table, tables) if notebook == "02_planning" else table
