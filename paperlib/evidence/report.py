"""The reproduction report: reads what the notebooks wrote for a preset, tests every claim, writes REPORT.md."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Mapping

import pandas as pd

from ..config import PRESETS, NotebookSpec
from ..domains import DOMAINS, label
from ..util.provenance import package_versions
from ..util.results import atomic_write, read_meta, save_csv
from . import claims, previous_rules, stats

# The per-unit summaries each notebook writes (in its folder, or in each domain's subfolder), by table name.
SUMMARIES: dict[str, dict[str, str]] = {
    "00_theory": {
        name: f"{name}.csv"
        for name in ("composition_summary", "compounding_error", "bootstrap_fixed_points", "termination")
    },
    "01_accuracy": {"auc_runs": "auc_runs.csv"},
    # auc_runs_per_learner: the robustness protocol's learners (each its own tuned step size); control_runs:
    # the n = 1 control's variants
    "02_planning": {
        "auc_runs": "auc_runs.csv",
        "auc_runs_per_learner": "auc_runs_per_learner.csv",
        "control_runs": "control_runs.csv",
    },
    "03_breakout": {"episode_errors": "episode_errors.csv"},
    "05_beyond": {"auc_runs": "auc_runs.csv", "planning_auc_runs": "planning_auc_runs.csv"},
}
# (notebook, our figure, the paper's figure it corresponds to). The paper's source holds no images.
FIGURES: tuple[tuple[str, str, str], ...] = (
    ("00_theory", "compounding_error.png", "(no figure in the paper) composed one-step error against the bound"),
    (
        "01_accuracy",
        "accuracy.png",
        "Fig. 3: error of the one-step (column 1) and multi-step model (column 2) "
        "by episode and horizon, and AUC against horizon (column 3)",
    ),
    ("01_accuracy", "accuracy_by_stage.png", "(not in the paper) the long-horizon comparison by stage of training"),
    ("02_planning", "returns.png", "Fig. 4, columns 1-2: return of actor-critic planning with each model"),
    ("02_planning", "auc.png", "Fig. 4, column 3: return AUC against horizon"),
    ("02_planning", "step_sizes.png", "(not in the paper) return AUC against critic step size on the tuning seeds"),
    ("03_breakout", "breakout_error_by_horizon.png", "Fig. 5: held-out frame error against horizon"),
    ("03_breakout", "breakout_examples.png", "Fig. 6: input, true frame, one-step and multi-step 10-step predictions"),
    (
        "03_breakout",
        "breakout_objects.png",
        "(Fig. 6 as numbers, not in the paper) where the predictions put the paddle and the ball",
    ),
    ("05_beyond", "accuracy.png", "(beyond the paper) every model's error against horizon, full and positions"),
    ("05_beyond", "long_horizon.png", "(beyond the paper) every model's long-horizon error under both settings"),
    ("05_beyond", "auc.png", "(beyond the paper) return AUC against horizon, with the oracle's ceiling"),
)
TUNING_FIGURES = {"step_sizes.png"}  # drawn from the tuning sweeps: their sizes are in the panels, not the run's
VERSIONS = ("torch", "numpy", "scipy", "pandas", "gymnasium", "ale-py", "papermill", "matplotlib")


# The columns that name one unit's row of a summary: no two rows, in one file or in two, may share them.
KEYS: dict[tuple[str, str], list[str]] = {
    ("01_accuracy", "auc_runs"): ["env_id", "scope", "model", "horizon", "run"],
    ("02_planning", "auc_runs"): ["env_id", "critic", "horizon", "run"],
    ("02_planning", "auc_runs_per_learner"): ["env_id", "critic", "horizon", "run"],
    ("02_planning", "control_runs"): ["env_id", "real", "run"],
    ("03_breakout", "episode_errors"): ["seed", "episode", "model", "horizon"],
    ("05_beyond", "auc_runs"): ["env_id", "observe", "scope", "model", "horizon", "run"],
    ("05_beyond", "planning_auc_runs"): ["env_id", "critic", "horizon", "run"],
}


def load_summaries(base: Path) -> dict[str, dict[str, pd.DataFrame]]:
    """notebook -> table name -> the table under ``base`` (outputs/<preset>/), concatenated over its domain
    subfolders; a table no run of the notebook wrote is absent (and its claims are reported as missing).
    Two rows of one unit (``KEYS``), in one file or in two, are refused with both files named."""
    out: dict[str, dict[str, pd.DataFrame]] = {}
    for notebook, tables in SUMMARIES.items():
        out[notebook] = {}
        for name, filename in tables.items():
            files = sorted((Path(base) / notebook).glob(f"**/{filename}"))
            if files:
                parts = [pd.read_csv(f).assign(_file=str(f.relative_to(base))) for f in files]
                table = pd.concat(parts, ignore_index=True)
                _refuse_duplicates(table, KEYS.get((notebook, name)), f"{notebook} {filename}")
                out[notebook][name] = table.drop(columns="_file")
    return out


def _refuse_duplicates(table: pd.DataFrame, keys: list[str] | None, what: str) -> None:
    if not keys:
        return
    twice = table[table.duplicated(keys, keep=False)]
    if len(twice):
        first = twice.groupby(keys, sort=False)["_file"].unique().iloc[0]
        raise ValueError(
            f"{what}: {len(twice)} rows share their {keys} with another row, e.g. "
            f"{twice[keys].iloc[0].tolist()} in {' and '.join(first) if len(first) > 1 else f'{first[0]} twice'}: "
            "two runs of the same results were mixed; remove the stray file or rerun into a clean folder"
        )


def format_claims(table: pd.DataFrame, numbers: bool = True) -> str:
    """One line per claim row. ``numbers=False`` leaves out the estimates: stable text for nbval."""
    lines = []
    for r in table.itertuples():
        where = f"[{r.env_id}] " if r.env_id else ""
        scope = f" ({r.scope})" if r.rule == "bootstrap" else ""
        line = f"{r.verdict.upper():<13} {where}{r.description}{scope}"
        if numbers and r.verdict not in ("not testable", "missing"):
            if r.rule == "exact":
                line += f": {r.statistic} = {r.estimate:.3g} ({r.direction} {r.threshold:g})"
            else:
                line += (
                    f": {r.statistic} = {r.estimate:.3g}, {r.level:.1%} CI [{r.low:.3g}, {r.high:.3g}] over "
                    f"{r.runs} {r.unit}s"
                )
        elif numbers:
            line += f": {r.runs} {r.unit}s{'; ' + r.detail if r.detail else ''}"
        lines.append(line)
    return "\n".join(lines)


def check(notebook: str, numbers: bool = False, **tables: pd.DataFrame) -> str:
    """The formatted verdicts of the claims of ``notebook`` that read only the given tables."""
    return format_claims(claims.evaluate(notebook, tables, available_only=True), numbers=numbers)


def claims_table(summaries: Mapping[str, Mapping[str, pd.DataFrame]]) -> pd.DataFrame:
    """Every claim of the paper, one row per (claim, domain), from the notebooks' summaries."""
    return pd.concat([claims.evaluate(nb, summaries.get(nb, {})) for nb in claims.NOTEBOOKS], ignore_index=True)


def robustness_table(summaries: Mapping[str, Mapping[str, pd.DataFrame]]) -> pd.DataFrame:
    """Every planning claim under the robustness protocol (each learner its own tuned step size), from
    ``auc_runs_per_learner``; empty where no notebook run computed it."""
    tables = summaries.get("02_planning", {})
    if "auc_runs_per_learner" not in tables:
        return pd.DataFrame(columns=claims.COLUMNS)
    return claims.evaluate("02_planning", {**tables, "auc_runs": tables["auc_runs_per_learner"]})


def protocols_side_by_side(table: pd.DataFrame, robust: pd.DataFrame) -> pd.DataFrame:
    """Each planning claim row's verdict under the primary protocol (one step size per domain) beside
    its verdict with a step size per (critic, n)."""
    if robust.empty:
        return pd.DataFrame()
    cols = ["claim_id", "env_id", "estimate", "verdict"]
    primary = table[table["notebook"] == "02_planning"][cols]
    return primary.merge(robust[cols], on=["claim_id", "env_id"], how="left", suffixes=(" (domain)", " (per learner)"))


def rule_changes(summaries: Mapping[str, Mapping[str, pd.DataFrame]], table: pd.DataFrame) -> pd.DataFrame:
    """The verdicts of the rules the claims replaced, beside today's verdict for the same claim and
    domain, and why each rule was replaced."""
    parts = [previous_rules.previous_verdicts(nb, summaries.get(nb, {})) for nb in claims.NOTEBOOKS]
    parts = [p for p in [*parts, previous_rules.before_equivalence(table)] if len(p)]
    if not parts:
        return pd.DataFrame()
    old = pd.concat(parts, ignore_index=True)
    now = table[["claim_id", "env_id", "verdict"]].rename(columns={"verdict": "verdict now"})
    old = old.rename(columns={"verdict": "verdict then"}).merge(now, on=["claim_id", "env_id"], how="left")
    return old[["claim_id", "env_id", "rule", "verdict then", "verdict now", "why"]]


# The claims a notebook's headline speaks of, in order (the others are in the table).
HEADLINE_CLAIMS: dict[str, tuple[str, ...]] = {
    "01_accuracy": ("accuracy.long_horizon.all", "accuracy.acrobot_short.all"),
    "02_planning": (
        "planning.multi_beats_td0",
        "planning.multi_beats_nstep",
        "planning.multi_beats_one_step",
        "planning.inverted_u",
    ),
    "03_breakout": ("breakout.one_step_degrades", "breakout.multi_step_lower", "breakout.paddle_multi_closer"),
    "05_beyond": (
        "beyond.unrolled_beats_one_step",
        "beyond.multi_beats_unrolled",
        "beyond.positions_widen_gap",
        "beyond.oracle_beats_td0",
    ),
}


def headlines(table: pd.DataFrame) -> dict[str, str]:
    """One plain sentence per notebook, written from the claims table: what holds, where."""
    out = {}
    theory = table[table["notebook"] == "00_theory"]
    if len(theory):
        ok = int((theory["verdict"] == "holds").sum())
        out["00_theory"] = f"{ok} of {len(theory)} exact checks of the derivations hold."
    for notebook, ids in HEADLINE_CLAIMS.items():
        t = table[table["notebook"] == notebook]
        if t.empty or set(t["verdict"]) == {"missing"}:
            out[notebook] = "no results yet."
            continue
        parts = []
        for claim_id in ids:
            rows = t[t["claim_id"] == claim_id]
            if rows.empty:
                continue
            by: dict[str, list[str]] = {}
            for r in rows.itertuples():
                by.setdefault(r.verdict, []).append(label(r.env_id) if r.env_id in DOMAINS else "")
            where = "; ".join(f"{v} on {', '.join(ds)}" if all(ds) else v for v, ds in by.items())
            text = rows.iloc[0]["description"]
            parts.append(f"{text[0].upper()}{text[1:]} — {where}")
        units, unit = int(t["runs"].max()), t["unit"].iloc[0]
        grid = t["detail"].fillna("").str.extract(r"(\d+) seeds x (\d+) episodes").dropna()
        size = (
            f"{units} runs per learner"
            if unit == "run"
            else f"{grid.iloc[0, 0]} training seeds x {grid.iloc[0, 1]} held-out episodes"
            if len(grid)
            else f"{units} units"
        )
        out[notebook] = ". ".join(parts) + f". ({size}.)"
    return out


# A claim's other scopes or readings: the same claim, its rows side by side.
_VARIANT = re.compile(r"\.(all|second_half|reading_b)$")
# A claim beaten by a stronger comparison on the same data: (the weaker claim, the stronger one).
_STRONGER = (
    ("planning.multi_beats_td0", "planning.multi_beats_best_model_free"),
    ("planning.one_step_best_beats_td0", "planning.one_step_best_beats_best_model_free"),
)


def _number(x: float) -> str:
    return "−∞" if x == float("-inf") else "∞" if x == float("inf") else f"{x:.3g}".replace("-", "−")


def _verdict_cell(r) -> str:
    """A claim row's verdict with its estimate and interval (and the interval's level where not 95%)."""
    if r.verdict in ("not testable", "missing") or pd.isna(r.estimate):
        return f"*{r.verdict}*"
    if r.rule == "exact":
        return f"**{r.verdict}** {_number(r.estimate)}"
    level = "" if abs(r.level - stats.LEVEL) < 1e-9 else f" ({r.level:.1%})"
    return f"**{r.verdict}** {_number(r.estimate)} [{_number(r.low)}, {_number(r.high)}]{level}"


def _short(text: str, width: int = 90) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= width else text[: width - 1].rsplit(" ", 1)[0] + " …"


def primary(table: pd.DataFrame) -> pd.DataFrame:
    """The paper's claims in their primary scope: the all-episodes AUC, reading A; none marked as not the paper's."""
    return table[
        ~table["claim_id"].str.contains(r"\.(?:second_half|reading_b)$")
        & ~table["paper"].fillna("").str.startswith(claims.BEYOND_NOTE)
    ]


def results_markdown(table: pd.DataFrame, notebook: str, primary_only: bool = False) -> str:
    """One notebook's results table: a row per claim (and scope; with ``primary_only``, the primary scope
    alone) with the paper's sentence, the units of its statistic and, per domain, the verdict with its
    estimate and interval; then the caveats its data raise (``caveats``, over every scope)."""
    everything = table[table["notebook"] == notebook]
    t = primary(everything) if primary_only else everything
    if t.empty:
        return ""
    if (t["rule"] == "exact").all():
        ok = int((t["verdict"] == "holds").sum())
        return f"{ok} of {len(t)} exact checks of the derivations hold."
    domains = list(dict.fromkeys(t["env_id"]))
    head = ["claim (as tested)", "the paper", "units", *[label(d) if d else "" for d in domains]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for _, rows in t.groupby("claim_id", sort=False):
        first = rows.iloc[0]
        scope, description = first["scope"], first["description"]
        named = scope in ("all episodes", "held-out episodes") or scope.split()[0] in description
        scope = "" if named else f" ({scope})"
        by = {r.env_id: _verdict_cell(r) for r in rows.itertuples()}
        cells = [f"{first['description']}{scope}", _short(first["paper"]), str(first.get("units", "") or "")]
        row = [c.replace("|", "\\|").replace("\n", " ") for c in [*cells, *(by.get(d, "") for d in domains)]]
        lines.append("| " + " | ".join(row) + " |")
    notes = caveats(everything)
    return "\n".join(lines) + ("\n\n" + "\n".join(f"*Caveat:* {c}" for c in notes) if notes else "")


def caveats(table: pd.DataFrame) -> list[str]:
    """What a reader could misread in a claims table, found in its data: a claim whose scopes or readings
    disagree on a domain; a model-based verdict whose n = 1 control failed there; a win over TD(0) that a
    stronger comparison on the same data does not confirm."""
    out = []
    t = table.assign(base=table["claim_id"].str.replace(_VARIANT, "", regex=True))
    for (_, env_id), rows in t.groupby(["base", "env_id"], sort=False):
        if rows["verdict"].nunique() > 1:
            where = ", ".join(f"*{r.verdict}* ({r.scope})" for r in rows.itertuples())
            out.append(f"{label(env_id)}, {rows.iloc[0]['description']}: {where}.")
    failed = t[t["detail"].fillna("").str.contains("n = 1 control fails")]
    for env_id, rows in failed.groupby("env_id", sort=False):
        part = rows.iloc[0]["detail"].split("costliest learned part: ")[-1]
        out.append(
            f"{label(env_id)}: the n = 1 control fails (costliest learned part: {part}), so its comparisons of a "
            "model-based critic with model-free learning measure the learned parts as well as the model."
        )
    for weaker, stronger in _STRONGER:
        for env_id, rows in t[t["claim_id"].isin([weaker, stronger])].groupby("env_id", sort=False):
            v = dict(zip(rows["claim_id"], rows["verdict"]))
            if v.get(weaker) == "holds" and v.get(stronger) not in (None, "holds"):
                w = rows.set_index("claim_id")
                out.append(
                    f"{label(env_id)}: {w.loc[weaker, 'description']} holds, but {w.loc[stronger, 'description']} is "
                    f"*{v[stronger]}*: the win is not shown against the best model-free learner."
                )
    return out


INFINITE_TEXT = (
    "An interval's bound of −∞ or ∞: in more than a tail's share of the bootstrap resamples the units had no "
    "spread (at 5 runs, or where many runs score alike), so the interval is unbounded on that side and the claim "
    "cannot hold, or be contradicted, on that side. A level other than 95% is printed beside its interval: a best "
    "of several learners, its bounds Bonferroni-corrected for the choice."
)


def results_sections(table: pd.DataFrame) -> list[str]:
    """Each notebook of the paper with a results table: a heading line, then its table."""
    out = []
    for notebook in claims.PAPER_NOTEBOOKS:
        text = results_markdown(table, notebook)
        if text:
            out += [f"**{notebook}**", text]
    return out


def summary_sentences(table: pd.DataFrame) -> str:
    """Three sentences: what reproduces (holds), what does not (contradicted, or equivalent: no difference of
    the margin's size either way), what this preset cannot tell
    (undecided, confounded, not testable), each of the paper's claims with its domains, in its primary
    scope (the all-episodes AUC, reading A)."""

    rows_of = primary(table)
    rows_of = rows_of[rows_of["rule"] == "bootstrap"]

    def listed(verdicts: tuple[str, ...]) -> str:
        rows = rows_of[rows_of["verdict"].isin(verdicts)]
        parts = []
        for _, g in rows.groupby("claim_id", sort=False):
            where = ", ".join(label(d) for d in g["env_id"] if d)
            parts.append(g.iloc[0]["description"] + (f" ({where})" if where else ""))
        return "; ".join(parts) if parts else "none"

    return (
        f"**Reproduces:** {listed(('holds',))}. **Does not:** {listed(('contradicted',))}; equal within the "
        f"claim's margin: {listed(('equivalent',))}. "
        f"**Cannot be told at this preset:** {listed(('undecided', 'confounded', 'not testable'))}."
    )


def summary_counts(table: pd.DataFrame) -> str:
    """``summary_sentences`` as counts: how many of the paper's claims, by domain and in their primary
    scope, reproduce, do not, and cannot be told (for the README; REPORT.md names each)."""
    rows = primary(table)
    verdicts = rows.loc[rows["rule"] == "bootstrap", "verdict"]
    n = verdicts.value_counts()
    cannot = sum(n.get(v, 0) for v in ("undecided", "confounded", "not testable"))
    return (
        f"Of {len(verdicts)} verdicts (a claim on a domain, in its primary scope), {n.get('holds', 0)} reproduce the "
        f"paper, {n.get('contradicted', 0)} do not, {n.get('equivalent', 0)} are equal within the claim's margin, and "
        f"{cannot} cannot be told at this preset."
    )


def headline_markdown(table: pd.DataFrame, preset: str) -> str:
    """The headlines as a markdown list, one line per notebook."""
    marks = {
        nb: "" if nb in claims.PAPER_NOTEBOOKS else ", beyond the paper: not its claims" for nb in claims.NOTEBOOKS
    }
    return "\n".join(f"- **{nb}** ({preset} preset{marks[nb]}): {text}" for nb, text in headlines(table).items())


def figure_sizes(path: Path, preset: str) -> str:
    """A caption's sizes, read from the parameters recorded beside the summary next to a figure, with
    the paper's beside them (it states 50 runs for Figs. 3-4 and 100 training episodes for Breakout)."""
    for name in ("auc_runs.csv", "episode_errors.csv"):
        params = read_meta(path.parent / name).get("params", {})
        if params:
            break
    else:
        return ""
    if "observations" in params:  # 05_beyond
        hs = ", ".join(map(str, params["horizons"]))
        ours = f"{params['runs']} runs, {params['episodes']} episodes, h = 1..{params['max_horizon']}, n = {hs}"
        paper = "not in the paper"
    elif "max_horizon" in params and "runs" in params:  # 01_accuracy
        ours = f"{params['runs']} runs, {params['episodes']} episodes, h = 1..{params['max_horizon']}"
        paper = "the paper: 50 runs; episodes and horizons not stated"
    elif "horizons" in params:  # 02_planning
        hs = ", ".join(map(str, params["horizons"]))
        ours = f"{params['runs']} runs, {params['episodes']} episodes, n = {hs}"
        paper = "the paper: 50 runs; episodes and horizons not stated"
    elif "train_steps" in params:  # 03_breakout
        ours = (
            f"{params['seeds']} seeds, {params['episodes']} training and {params['test_episodes']} held-out "
            f"episodes, {params['frame_size']} frames, {params['train_steps']} updates, h = 1..{params['max_horizon']}"
        )
        paper = "the paper: 100 training episodes at 210x160; held-out size and updates not stated"
    else:
        return ""
    return f"{preset} preset: {ours} ({paper})"


def timings(base: Path) -> pd.DataFrame:
    """The wall time of each notebook run, as `paperlib reproduce` recorded it in ``base``/timings.csv."""
    path = Path(base) / "timings.csv"
    if not path.exists():
        return pd.DataFrame(columns=["notebook", "job", "seconds", "workers"])
    return pd.read_csv(path, keep_default_na=False)  # job "" (a notebook with one job) stays "", not NaN


SWEEP_TABLE = Path("sweep") / "tasks.csv"  # `paperlib sweep`'s status of every task of a preset


def sweep_jobs(base: Path) -> pd.DataFrame | None:
    """Per job of the preset under ``base`` (its notebook, its domain or ""), from the status table of the
    sweep that computed it (``base``/sweep/tasks.csv): its tasks done, its tasks, and the core-hours the
    finished ones took (each task's own seconds on its worker). None where no sweep ran."""
    path = Path(base) / SWEEP_TABLE
    if not path.exists():
        return None
    tasks = pd.read_csv(path, keep_default_na=False)  # job "" (a notebook with one job) stays "", not NaN
    done = tasks["status"].str.startswith("done")
    tasks = tasks.assign(done=done.astype(float), seconds=pd.to_numeric(tasks["seconds"].where(done)))
    jobs = tasks.groupby(["notebook", "job"], sort=False)
    counts = {"tasks done": jobs["done"].sum(), "tasks": jobs.size().astype(float)}
    return pd.DataFrame({**counts, "core-hours": jobs["seconds"].sum() / 3600}).reset_index()


def run_times(notebook: str, root: Path | None = None) -> pd.DataFrame:
    """How long the committed runs of ``notebook`` took, per preset and job: the wall minutes and workers
    `paperlib reproduce` recorded in outputs/<preset>/timings.csv and, where `paperlib sweep` computed the
    preset, how many of the job's tasks are done and the core-hours they took (``sweep_jobs``)."""
    from ..config import repo_root

    outputs = (root or repo_root()) / "outputs"
    rows = []
    for preset in PRESETS:
        for r in timings(outputs / preset).query("notebook == @notebook").itertuples():
            rows.append({"preset": preset, "job": r.job, "wall minutes": r.seconds / 60, "workers": r.workers})
        swept = sweep_jobs(outputs / preset)
        for r in swept.to_dict("records") if swept is not None else ():
            if r["notebook"] == notebook and r["tasks done"] > 0:
                done = f"{r['tasks done']:.0f} of {r['tasks']:.0f}"
                rows.append(
                    {"preset": preset, "job": r["job"], "sweep tasks done": done, "sweep core-hours": r["core-hours"]}
                )
    out = pd.DataFrame(
        rows, columns=["preset", "job", "wall minutes", "workers", "sweep tasks done", "sweep core-hours"]
    )
    out = out.groupby(["preset", "job"], sort=False).first().reset_index()
    return out.round({"wall minutes": 1, "sweep core-hours": 2}).astype({"workers": "Int64"})


def versions() -> dict[str, str]:
    return package_versions(VERSIONS)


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


HEADLINES_BEGIN, HEADLINES_END = "<!-- headlines:begin -->", "<!-- headlines:end -->"


RULE_TEXT = (
    "A statistical claim *holds* when the 95% interval of its statistic (the `method` column: a "
    "studentized bootstrap over runs; an intersection-union of such bounds where the best of several "
    "learners is compared, Bonferroni-corrected for that choice; a two-factor bootstrap over training "
    "seeds and held-out episodes for Breakout) lies on the paper's side of zero, is *contradicted* when it "
    "lies on the other side, is *equivalent* when it lies within the claim's margin around zero (the `margin` "
    "column: error AUCs within 10% of each other, return AUCs within 5% of |TD(0)'s|), and is *undecided* "
    "otherwise; it is *not testable* with fewer than "
    f"{claims.MIN_UNITS} units, no spread, or a failed gate (Breakout's comparisons need both models "
    "trained), and *missing* where the notebook's results are absent. The theory notebook's claims are "
    "exact checks: the largest or smallest value against a tolerance (estimate = interval = that value)."
)


def markdown(
    preset: str,
    table: pd.DataFrame,
    changes: pd.DataFrame,
    times: pd.DataFrame,
    base: Path,
    robust: pd.DataFrame | None = None,
) -> str:
    """REPORT.md: headlines, the claims table, the robustness protocol, the rule changes, our figures beside
    the paper's captions, timings, versions."""
    beyond = table[~table["notebook"].isin(claims.PAPER_NOTEBOOKS)]
    table = table[table["notebook"].isin(claims.PAPER_NOTEBOOKS)]
    counts = table["verdict"].value_counts()
    parts = [
        f"# Reproduction report, preset `{preset}`",
        "Asadi, Cater, Misra & Littman (2018), *Towards a Simple Approach to Multi-step Model-based RL*. "
        "Written by `notebooks/04_report.ipynb` from the summaries the other notebooks wrote; "
        "every claim's statistic and rule are in `paperlib/evidence/claims/`.",
        "## Results",
        *results_sections(table),
        "**In short.** " + summary_sentences(table),
        "Verdicts: "
        + ", ".join(f"{v} {counts.get(v, 0)}" for v in claims.VERDICTS)
        + ". "
        + RULE_TEXT
        + " "
        + INFINITE_TEXT,
        "## Claims",
        _md_table(verdict_table(table)),
    ]
    if len(beyond):
        counts = beyond["verdict"].value_counts()
        parts += [
            "## Beyond the paper (not its claims)",
            "Questions the paper's readers ask next, measured by `notebooks/05_beyond.ipynb` in the same engine and "
            "under the same rules, each stated before its data was computed: is it the model or the training loss "
            "(a one-step model trained through its rollouts), what a perfect model would gain (the simulator as "
            "Algorithm 1's model), and whether partial observability changes the answer. Verdicts: "
            + ", ".join(f"{v} {counts.get(v, 0)}" for v in claims.VERDICTS)
            + ".",
            results_markdown(beyond, "05_beyond"),
            _md_table(verdict_table(beyond)),
        ]
    side = protocols_side_by_side(table, robust if robust is not None else pd.DataFrame())
    if not side.empty:
        parts += [
            "## Planning verdicts with a step size per learner (robustness)",
            "The primary protocol gives every critic at every horizon its domain's one critic step size (the paper "
            "varied only the type of update). Here each (critic, n) has its own best step size on tuning seeds "
            "(`paperlib.control.tuning`, committed in `outputs/tuning/planning/`); a verdict that differs between "
            "the two columns depends on the step size.",
            _md_table(side),
        ]
    if not changes.empty:
        parts += [
            "## Verdicts under the rules these replaced",
            "Kept beside today's verdicts because the rules changed after earlier results were seen "
            "(`paperlib.evidence.previous_rules` states each old rule; `why` says why it was replaced).",
            _md_table(changes),
        ]
    parts.append("## Figures: ours, with the paper's captions (its source holds no images)")
    for notebook, caption, found in figure_paths(base):
        parts.append(f"**{notebook} · {caption}**")
        for f in found:
            sizes = figure_sizes(f, preset) if f.name not in TUNING_FIGURES else ""
            parts.append(f"![{notebook} {f.parent.name}]({f.relative_to(base).as_posix()})")
            if sizes:
                parts.append(f"*{f.parent.name if f.parent.name != notebook else notebook}: {sizes}*")
        if not found:
            parts.append("*missing: the notebook has not written this figure for this preset.*")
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
    robust = robustness_table(summaries)
    text = markdown(preset, table, rule_changes(summaries, table), timings(base), base, robust)
    save_csv(table, base / "claims.csv", {"preset": preset})
    if not robust.empty:
        save_csv(robust, base / "claims_per_learner_lr.csv", {"preset": preset, "protocol": "per learner"})
    path = atomic_write(base / "REPORT.md", lambda tmp: tmp.write_text(text))
    return table, path


SPEC = NotebookSpec(
    name="04_report",
    title="The reproduction report: every claim with its evidence and verdict (reads, never reruns)",
    params=(),
    presets={preset: {"seed": 0} for preset in PRESETS},
)
