"""Executed notebooks for readers: current with the code, agreeing with the claims, their site in a browser."""

import shutil
import subprocess

import nbformat
import pandas as pd
import pytest

from paperlib.config import repo_root
from paperlib.runners import publish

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
    notebooks = _committed(preset)
    claims = pd.read_csv(OUTPUTS / preset / "claims.csv", keep_default_na=False, na_values=[""])
    claims["env_id"] = claims["env_id"].fillna("")
    for path in notebooks:
        name, _, env_id = path.stem.partition("--")
        text = _text(nbformat.read(path, as_version=4))
        rows = claims if name == "04_report" else claims[claims["notebook"] == name]
        rows = rows[rows["env_id"] == env_id] if env_id else rows  # a per-domain notebook: its domain's rows
        assert len(rows), path.name
        for r in rows.itertuples():
            where = f"[{r.env_id}] " if r.env_id else ""
            line = f"{r.verdict.upper():<13} {where}{r.description}"
            assert line in text, f"{path.name} does not print the committed verdict: {line!r}"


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


def test_the_site_of_executed_notebooks_opens_in_a_browser(smoke_reproduce, tmp_path):
    """make docs builds the site from the committed executed notebooks (where there are none yet, from the
    smoke run's, whose figures are not inline); a headless Chromium renders a page, figures included."""
    if BROWSER is None:
        pytest.skip("no Chromium here (.ci/run installs Debian's)")
    committed = sorted((OUTPUTS / "quick" / "notebooks").glob("*.ipynb"))
    notebooks = OUTPUTS / "quick" / "notebooks" if committed else smoke_reproduce / "smoke" / "notebooks"
    assert {p.name for p in notebooks.glob("*.ipynb")} >= {"00_theory.ipynb", "03_breakout.ipynb"}
    index = publish.build_site(notebooks, tmp_path / "site")
    page = tmp_path / "site" / "03_breakout.html"
    assert page.name in index.read_text()
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run"]
    flags += ["--disable-background-networking", "--disable-component-update", "--disable-sync"]
    flags += [f"--user-data-dir={tmp_path / 'profile'}"]
    shot = tmp_path / "site.png"
    run = lambda *a: subprocess.run([BROWSER, *flags, *a], capture_output=True, text=True, timeout=120)  # noqa: E731
    run(f"--screenshot={shot}", "--window-size=1200,1600", page.as_uri())
    assert shot.exists() and shot.stat().st_size > 20_000  # a rendered page, not a blank one
    dom = run("--dump-dom", page.as_uri()).stdout
    assert "Atari Breakout" in dom
    assert dom.count("data:image/png;base64") >= (4 if committed else 1)  # the notebook's figures
