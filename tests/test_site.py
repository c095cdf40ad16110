"""Executed notebooks for readers: current with the code, agreeing with the claims, their site in a browser."""

import shutil
import subprocess

import nbformat
import pandas as pd
import pytest

from paperlib.config import repo_root
from paperlib.runners import beside, publish

OUTPUTS = repo_root() / "outputs"
BROWSER = shutil.which("chromium") or shutil.which("chromium-browser")
PRESETS = ["quick", "paper"]  # the presets whose executed notebooks are committed


def _committed(preset: str) -> list:
    notebooks = sorted((OUTPUTS / preset / "notebooks").glob("*.ipynb"))
    if not notebooks:
        pytest.skip(f"no committed executed notebooks of the {preset} preset")
    return notebooks


def _text(nb: nbformat.NotebookNode) -> str:
    parts = []
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            if out.get("output_type") == "stream":
                parts.append(out["text"])
            elif "text/plain" in out.get("data", {}):
                parts.append(out["data"]["text/plain"])
    return "\n".join(parts)


@pytest.mark.parametrize("preset", PRESETS)
def test_committed_notebooks_ran_on_todays_code_or_say_they_did_not(preset):
    """An executed notebook computed by an older engine is no failure: its preset's account of what computed
    it (``provenance.preset_provenance``, which REPORT.md prints) names it older, and only those are."""
    from paperlib.runners.provenance import preset_provenance

    notebooks = _committed(preset)
    origin = preset_provenance(OUTPUTS / preset)
    runs = origin[origin["computed by"] == "notebook run"]
    older = {f"{r.notebook}--{r.job}" if r.job else r.notebook for r in runs.itertuples() if r.today == "older"}
    assert {name.removesuffix(".ipynb") for name in publish.stale(notebooks)} == older
    if preset == "quick":
        names = {p.stem.split("--")[0] for p in notebooks}
        assert names == {"00_theory", "01_accuracy", "02_planning", "03_breakout", "04_report", "05_beyond"}


@pytest.mark.parametrize("preset", PRESETS)
def test_committed_notebooks_print_the_committed_verdicts(preset):
    """Each executed notebook prints its claims' committed verdicts; one run by an older engine than its
    claims.csv's report may print instead the verdict of the rule a later rule replaced
    (``previous_rules.before_equivalence``), and only where its stamp says it is older."""
    from paperlib.evidence.previous_rules import before_equivalence
    from paperlib.runners import provenance

    notebooks = _committed(preset)
    claims = pd.read_csv(OUTPUTS / preset / "claims.csv", keep_default_na=False, na_values=[""])
    claims["env_id"] = claims["env_id"].fillna("")
    before = before_equivalence(claims).set_index(["claim_id", "env_id"])["verdict"]
    runs = provenance.preset_provenance(OUTPUTS / preset)
    older = set(runs.loc[(runs["computed by"] == "notebook run") & (runs["today"] == "older"), "notebook"])
    for path in notebooks:
        name, _, env_id = path.stem.partition("--")
        text = _text(nbformat.read(path, as_version=4))
        rows = claims if name == "04_report" else claims[claims["notebook"] == name]
        rows = rows[rows["env_id"] == env_id] if env_id else rows  # a per-domain notebook: its domain's rows
        assert len(rows), path.name
        for r in rows.itertuples():
            where = f"[{r.env_id}] " if r.env_id else ""
            verdicts = [r.verdict] + [before.get((r.claim_id, r.env_id))] * (name in older)
            lines = [f"{v.upper():<13} {where}{r.description}" for v in verdicts if v]
            assert any(line in text for line in lines), (
                f"{path.name} does not print the committed verdict: {lines[0]!r}"
            )


def test_a_notebooks_stamp_covers_the_engine_it_runs_and_nothing_else(tmp_path):
    """Its imports, followed through the package (imports inside functions too), runners excluded."""
    accuracy, breakout = (repo_root() / "notebooks" / f"{n}.ipynb" for n in ("01_accuracy", "03_breakout"))
    names = {
        n: {p.relative_to(repo_root() / "paperlib").as_posix() for p in publish.engine_modules(nb)}
        for n, nb in (("01", accuracy), ("03", breakout))
    }
    engine = {"control/models.py", "control/nets.py", "evidence/claims/__init__.py", "evidence/verdicts.py"}
    assert engine | {"plots/accuracy.py"} <= names["01"]
    assert not any(n.startswith(("breakout/", "runners/")) for n in names["01"])
    assert {"breakout/models.py", "breakout/objects.py"} <= names["03"]
    assert not any(n.startswith(("control/", "runners/")) for n in names["03"])
    shutil.copytree(repo_root() / "paperlib", tmp_path / "paperlib", ignore=shutil.ignore_patterns("__pycache__"))
    before = {nb: publish.source_stamp(nb, tmp_path) for nb in (accuracy, breakout)}
    with open(tmp_path / "paperlib" / "breakout" / "models.py", "a") as f:
        f.write("\n# a change\n")
    assert publish.source_stamp(accuracy, tmp_path) == before[accuracy]
    assert publish.source_stamp(breakout, tmp_path) != before[breakout]
    with open(tmp_path / "paperlib" / "control" / "nets.py", "a") as f:  # reached only through other modules
        f.write("\n# a change\n")
    assert publish.source_stamp(accuracy, tmp_path) != before[accuracy]


def test_the_site_opens_in_a_browser_with_its_verdicts_figures_and_equations(smoke_reproduce, tmp_path):
    """make docs builds the site from the committed executed notebooks of both presets (where there are
    none yet, from the smoke run's); a headless Chromium renders the landing page with every claim's
    verdict and the forest plot, a notebook's figures, and the theory notebook's equations typeset with
    no network (no raw TeX left in the page's text)."""
    import html
    import re

    if BROWSER is None:
        pytest.skip("no Chromium here (.ci/run installs Debian's)")
    committed = sorted((OUTPUTS / "quick" / "notebooks").glob("*.ipynb"))
    root, presets = (OUTPUTS, PRESETS) if committed else (smoke_reproduce, ["smoke"])
    site = tmp_path / "site"
    index = publish.build_site(root, site, presets)
    landing = index.read_text()
    claims = pd.read_csv(root / presets[0] / "claims.csv")
    assert all(f"The {p} preset" in landing for p in presets)
    assert all(html.escape(d) in landing for d in claims["description"])
    assert 'src="forest.png"' in landing and (site / "forest.png").stat().st_size > 20_000
    if (root / beside.PAGE).exists():  # the paper beside the reproduction: a figure of each and a verdict table
        assert 'href="paper.html"' in landing
        page = (site / "paper.html").read_text()
        assert all(f.name in page for f in beside.FIGURES) and page.count("<table>") >= 3
        assert all((site / src).exists() for src in re.findall(r'<img src="([^"]+)"', page))
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run"]
    flags += ["--disable-background-networking", "--disable-component-update", "--disable-sync"]
    flags += [f"--user-data-dir={tmp_path / 'profile'}"]
    run = lambda *a: subprocess.run([BROWSER, *flags, *a], capture_output=True, text=True, timeout=120)  # noqa: E731
    shot = tmp_path / "site.png"
    run(f"--screenshot={shot}", "--window-size=1200,1600", index.as_uri())
    assert shot.exists() and shot.stat().st_size > 20_000  # a rendered page, not a blank one
    dom = run("--dump-dom", (site / presets[0] / "03_breakout.html").as_uri()).stdout
    assert "Atari Breakout" in dom
    assert dom.count("data:image/png;base64") >= (4 if committed else 1)  # the notebook's figures
    theory = run("--virtual-time-budget=30000", "--dump-dom", (site / presets[0] / "00_theory.html").as_uri()).stdout
    text = re.sub(r"<[^>]+>", "", re.sub(r"(?s)<script.*?</script>", "", theory))
    assert "MathJax" in theory and "$$" not in text and "\\frac" not in text  # typeset, not raw TeX
    assert "Math Processing Error" not in text and theory.count('class="MathJax"') >= 10


def test_the_forest_plot_draws_a_panel_per_claim_with_an_interval():
    import matplotlib.pyplot as plt

    from paperlib.plots.forest import forest, forest_rows

    tables = publish.preset_claims(OUTPUTS)
    assert set(tables) == set(PRESETS)
    rows = forest_rows(tables)
    assert set(rows["rule"]) == {"bootstrap"} and rows["estimate"].notna().all() and set(rows["preset"]) == set(PRESETS)
    fig = forest(tables)
    panels = [ax for ax in fig.axes if ax.get_visible()]
    assert len(panels) == rows["claim_id"].nunique()
    assert sum(len(ax.get_yticks()) for ax in panels) == len(rows)  # a row per (claim, domain, preset)
    plt.close(fig)


def test_the_page_beside_the_paper_shows_each_figure_and_names_real_parameters():
    """Each paper figure's caption and sentences with our figures (files that exist) and a verdict table; every
    departure of a known kind, its parameters ones its notebook declares."""
    import re

    from paperlib.runners.execution import notebook_specs

    text = beside.markdown(OUTPUTS)
    for fig in beside.FIGURES:
        assert fig.caption in text and fig.sentences in text
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert images and all((OUTPUTS / rel).exists() for rel in images)
    assert {f.figures[0] for f in beside.FIGURES} <= {rel.rsplit("/", 1)[-1] for rel in images}
    assert text.count("| claim (as tested) |") == len(beside.FIGURES)
    declared = {s.name: {p.name for p in s.all_params} for s in notebook_specs()}
    for d in beside.DEPARTURES:
        assert d.kind in beside.KINDS and d.what in text
        assert set(d.params) <= declared.get(d.notebook, set()), d
    assert {d.kind for d in beside.DEPARTURES} == set(beside.KINDS)
