"""The executed notebooks readers browse: the stamp of the code that ran them, their copies, the HTML site."""

from __future__ import annotations

import ast
import hashlib
import html
import json
import re
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

from ..config import repo_root, results_dir
from ..util import provenance
from ..util.results import atomic_write

# nbformat is imported where it is used: it loads jsonschema's format checkers, slow to import, which a
# notebook's kernel, importing this module through runners.provenance, never needs.
if TYPE_CHECKING:
    import nbformat

STAMP = "paperlib"  # the executed notebook's metadata key
PAGE = "BESIDE_THE_PAPER.md"  # under outputs/: the paper beside the reproduction (`runners.beside`)


def _imported(tree: ast.AST, package: tuple[str, ...]) -> set[tuple[str, ...]]:
    """The dotted names (as tuples) every import in ``tree`` names, relative ones resolved against
    ``package`` (the importing module's package); for ``from m import x`` both m and m.x."""
    out: set[tuple[str, ...]] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {tuple(a.name.split(".")) for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else ()
            module = base + tuple(node.module.split(".") if node.module else ())
            out |= {module} | {module + (a.name,) for a in node.names}
    return out


def engine_modules(notebook: Path, root: Path | None = None) -> list[Path]:
    """The paperlib modules a notebook can run: those its code cells import, the modules they import
    in turn (imports inside functions included) and their packages' ``__init__``, but ``runners/``,
    which decides how a notebook is started, never what it computes or draws."""
    import nbformat

    package = (root or repo_root()) / "paperlib"
    nb = nbformat.read(notebook, as_version=4)
    code = "\n".join(
        "\n".join(line for line in c.source.splitlines() if not line.lstrip().startswith(("%", "!")))
        for c in nb.cells
        if c.cell_type == "code"
    )
    return _closure(_imported(ast.parse(code), ()), package)


def experiment_modules(module: str, root: Path | None = None) -> list[Path]:
    """The paperlib modules one module can run (``engine_modules``' walk from its import alone): for a
    notebook's experiment module (that of its ``SPEC``), what computes the raw tables of its runs."""
    return _closure({tuple(module.split("."))}, (root or repo_root()) / "paperlib")


def _closure(names: set[tuple[str, ...]], package: Path) -> list[Path]:
    todo, seen = [names], set()
    while todo:
        for name in todo.pop():
            if not name or name[0] != "paperlib" or (len(name) > 1 and name[1] == "runners"):
                continue
            for k in range(1, len(name) + 1):  # every package on the way runs its __init__
                folder = package.joinpath(*name[1:k])
                for path in (folder / "__init__.py", folder.with_suffix(".py")):
                    if path.is_file() and path not in seen:
                        seen.add(path)
                        parts = ("paperlib", *path.relative_to(package).with_suffix("").parts)
                        todo.append(_module_imports(path.read_text(), parts[:-1]))  # its package
    return sorted(seen)


@lru_cache(maxsize=None)
def _module_imports(source: str, package: tuple[str, ...]) -> frozenset[tuple[str, ...]]:
    """``_imported`` of a module's source, parsed once per process for each text it has had: a
    provenance table or a sweep asks for the same closures many times."""
    return frozenset(_imported(ast.parse(source), package))


def source_stamp(notebook: Path, root: Path | None = None, figures: bool = True) -> str:
    """A hash of the engine a notebook runs (``engine_modules``): a change to any of them can change
    its outputs, a change to any other module cannot. ``figures=False`` leaves out ``plots/``, which
    draws the numbers and never computes one (a sweep task's code version)."""
    return modules_stamp(engine_modules(notebook, root), root, figures)


def modules_stamp(modules: list[Path], root: Path | None = None, figures: bool = True) -> str:
    """A hash of the named modules' paths (in the package) and sources, ``plots/`` left out unless ``figures``."""
    package = (root or repo_root()) / "paperlib"
    h = hashlib.sha256()
    for path in modules:
        name = path.relative_to(package).as_posix()
        if figures or not name.startswith("plots/"):
            h.update(name.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def notebook_stamp(notebook: Path) -> str:
    """A hash of a notebook's cells (their kinds and sources), whatever outputs it holds."""
    import nbformat

    nb = nbformat.read(notebook, as_version=4)
    h = hashlib.sha256()
    for cell in nb.cells:
        h.update(cell.cell_type.encode() + b"\0" + cell.source.encode() + b"\0")
    return h.hexdigest()[:16]


def stamp(executed: Path, source_notebook: Path, preset: str, job: str) -> None:
    """Record in an executed notebook's metadata the code and the notebook source that produced it."""
    import nbformat

    nb = nbformat.read(executed, as_version=4)
    nb.metadata[STAMP] = {
        "sources": source_stamp(source_notebook),
        "notebook": notebook_stamp(source_notebook),
        "preset": preset,
        "job": job,
        **provenance.record(repo_root()),
    }
    nbformat.write(nb, executed)


def stale(notebooks: list[Path]) -> list[str]:
    """The executed notebooks whose stamp is not the committed code's and notebook's (names)."""
    import nbformat

    out = []
    for path in notebooks:
        meta = nbformat.read(path, as_version=4).metadata.get(STAMP, {})
        source = repo_root() / "notebooks" / f"{path.stem.split('--')[0]}.ipynb"
        if meta.get("sources") != source_stamp(source) or meta.get("notebook") != notebook_stamp(source):
            out.append(path.name)
    return out


def _for_readers(nb: nbformat.NotebookNode) -> nbformat.NotebookNode:
    """An executed notebook as readers get it: no stderr (progress bars, warnings), no widget state, and
    every path relative to the repository that ran it (``relative_paths``)."""
    for cell in nb.cells:
        if cell.cell_type == "code":
            cell.outputs = [
                o for o in cell.outputs if not (o.get("output_type") == "stream" and o.get("name") == "stderr")
            ]
    nb.metadata.pop("widgets", None)
    return relative_paths(nb)


def relative_paths(nb: nbformat.NotebookNode) -> nbformat.NotebookNode:
    """``nb`` with the checkout that ran it (papermill's ``input_path`` up to ``notebooks/``) cut from every
    string: its parameters, outputs and metadata name repository paths, never the machine's."""
    import nbformat

    source = str(nb.metadata.get("papermill", {}).get("input_path") or "")
    head, found, _ = source.rpartition("notebooks/")
    if not found or not head.startswith("/"):
        return nb

    def cut(node):
        if isinstance(node, str):
            return node.replace(head, "")
        if isinstance(node, list):
            return [cut(v) for v in node]
        if isinstance(node, dict):
            return type(node)({k: cut(v) for k, v in node.items()})
        return node

    return nbformat.from_dict(cut(nb))


def collect(base: Path) -> list[Path]:
    """Copy every executed notebook under ``base`` (outputs/<preset>/) into ``base``/notebooks/, named
    <notebook>.ipynb or <notebook>--<env_id>.ipynb, for readers."""
    import nbformat

    base = Path(base)
    out = []
    for executed in sorted(base.glob("[0-9][0-9]_*/**/[0-9][0-9]_*.ipynb")):
        name, folder = executed.stem, executed.parent
        if name.startswith(".") or executed.name.endswith(".failed.ipynb") or folder.name == "notebooks":
            continue
        job = folder.name if folder.name != name else ""
        target = base / "notebooks" / (f"{name}--{job}.ipynb" if job else f"{name}.ipynb")
        target.parent.mkdir(parents=True, exist_ok=True)
        nb = _for_readers(nbformat.read(executed, as_version=4))
        atomic_write(target, lambda tmp, nb=nb: nbformat.write(nb, tmp))
        out.append(target)
    return out


# MathJax 2 from the jupyter-server-mathjax package, copied beside the pages: equations render offline. The
# package ships the STIX-Web fonts alone, so the output is told to use them (MathJax's default is its TeX fonts).
MATHJAX_CONFIG = "TeX-AMS-MML_HTMLorMML-full,Safe"
MATHJAX_FONTS = (
    '<script type="text/x-mathjax-config">MathJax.Hub.Config({"HTML-CSS": {availableFonts: ["STIX-Web"], '
    'preferredFont: "STIX-Web", webFont: "STIX-Web", imageFont: null}});</script>'
)


# The site's pages: one style, with a colour per verdict.
PAGE_STYLE = (
    "<style>body{font-family:sans-serif;max-width:70em;margin:auto;padding:1em}"
    "table{border-collapse:collapse;font-size:0.9em}td,th{border:1px solid #ccc;padding:0.2em 0.5em}"
    "img{max-width:100%}.holds{color:#00734d}.equivalent{color:#005a8c}.contradicted{color:#b04500}"
    ".undecided{color:#555}</style>"
)


def build_site(outputs: Path, site: Path, presets: Sequence[str] = ("quick", "paper")) -> Path:
    """A static HTML site of what readers see: a landing page (each preset's verdicts from its claims.csv,
    the forest plot of every claim, links to the notebooks), and each preset's executed notebooks
    (``outputs/<preset>/notebooks/``, nbconvert's lab template, figures embedded) under ``<preset>/``,
    their equations typeset by a MathJax shipped with the site. Returns the landing page's path."""
    import shutil

    import jupyter_server_mathjax
    import nbformat
    from nbconvert import HTMLExporter

    site = Path(site)
    site.mkdir(parents=True, exist_ok=True)
    static = Path(jupyter_server_mathjax.__file__).parent / "static"
    shutil.copytree(static, site / "mathjax", dirs_exist_ok=True)
    exporter = HTMLExporter(
        template_name="lab", embed_images=True, mathjax_url=f"../mathjax/MathJax.js?config={MATHJAX_CONFIG}"
    )
    sections, built = [], []
    claims = preset_claims(outputs, presets)
    for preset in presets:
        notebooks = sorted((Path(outputs) / preset / "notebooks").glob("*.ipynb"))
        if not notebooks:
            continue
        pages = []
        for path in notebooks:
            resources = {"metadata": {"path": str(path.parent)}}
            body, _ = exporter.from_notebook_node(nbformat.read(path, as_version=4), resources=resources)
            body = re.sub(r'<script src="https?://[^"]*require[^"]*"></script>', "", body)  # widgets only: none here
            loader = '<script src="../mathjax/MathJax.js'
            body = body.replace(loader, MATHJAX_FONTS + loader, 1)
            page = site / preset / f"{path.stem}.html"
            page.parent.mkdir(exist_ok=True)
            atomic_write(page, lambda tmp, body=body: tmp.write_text(body, encoding="utf-8"))
            pages.append(page)
        built.append(preset)
        sections.append(_preset_section(preset, pages, claims.get(preset)))
    figure = write_forest({p: t for p, t in claims.items() if p in built}, site / "forest.png")
    paper_page = _beside_page(Path(outputs), site)
    index = site / "index.html"
    text = (
        f"<!doctype html><html><head><meta charset='utf-8'><title>paperlib</title>{PAGE_STYLE}</head><body>"
        "<h1>paperlib</h1><p>A reproduction of Asadi, Cater, Misra &amp; Littman (2018), <i>Towards a Simple "
        "Approach to Multi-step Model-based Reinforcement Learning</i>: every claim of the paper tested at two "
        "presets, with the executed notebooks that computed it. A claim <b>holds</b> when the interval of its "
        "statistic lies on the paper's side of the threshold, is <b>contradicted</b> on the other side, is "
        "<b>equivalent</b> when it lies inside the claim's stated margin around it (a difference too small to "
        "matter), and <b>undecided</b> otherwise.</p>"
        + (
            f'<p><a href="{paper_page.name}">The paper beside the reproduction</a>: each paper figure, its caption '
            "and sentences, our figure and verdicts, and every departure from the paper.</p>"
            if paper_page
            else ""
        )
        + (
            '<h2>Every claim, both presets</h2><p><img src="forest.png" alt="forest plot" style="width:100%"></p>'
            if figure
            else ""
        )
        + "".join(sections)
        + "</body></html>\n"
    )
    atomic_write(index, lambda tmp: tmp.write_text(text, encoding="utf-8"))
    return index


def _beside_page(outputs: Path, site: Path) -> Path | None:
    """outputs/BESIDE_THE_PAPER.md (``beside``) as site/paper.html, with the figures it shows copied beside it;
    None where it has not been written."""
    import shutil

    import mistune

    source = outputs / PAGE
    if not source.exists():
        return None
    text = source.read_text(encoding="utf-8")
    for rel in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text):
        (site / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(outputs / rel, site / rel)
    body = mistune.create_markdown(plugins=["table"])(text)
    page = site / "paper.html"
    html_text = (
        "<!doctype html><html><head><meta charset='utf-8'><title>paperlib: the paper beside the reproduction</title>"
        f"{PAGE_STYLE}</head><body>{body}</body></html>\n"
    )
    return atomic_write(page, lambda tmp: tmp.write_text(html_text, encoding="utf-8"))


def _preset_section(preset: str, pages: list[Path], claims) -> str:
    links = " · ".join(f'<a href="{preset}/{p.name}">{html.escape(p.stem.replace("--", " · "))}</a>' for p in pages)
    out = f"<h2>The {html.escape(preset)} preset</h2><p>Notebooks: {links}</p>"
    if claims is None:
        return out
    rows = []
    for r in claims.itertuples():
        interval = (
            f"{r.estimate:.3g} [{r.low:.3g}, {r.high:.3g}] ({r.level:.1%})"
            if r.rule == "bootstrap" and r.verdict not in ("not testable", "missing") and r.estimate == r.estimate
            else ""
        )
        domain = r.env_id if isinstance(r.env_id, str) else ""
        cells = "".join(f"<td>{html.escape(str(c))}</td>" for c in (r.notebook, r.description, domain))
        verdict = f'<td class="{html.escape(r.verdict)}">{html.escape(r.verdict)}</td>'
        rows.append(f"<tr>{cells}{verdict}<td>{html.escape(interval)}</td></tr>")
    head = "<tr><th>notebook</th><th>claim</th><th>domain</th><th>verdict</th><th>estimate [interval] (level)</th></tr>"
    return out + f"<table>{head}{''.join(rows)}</table>"


def write_forest(tables, path: Path) -> Path | None:
    """The forest plot of the paper's claims at every preset of ``tables`` (preset -> claims table), written
    atomically to ``path`` (a PNG); None where no preset has claims."""
    if not tables:
        return None
    import matplotlib.pyplot as plt

    from ..evidence.claims import PAPER_NOTEBOOKS
    from ..plots.forest import forest

    fig = forest({p: t[t["notebook"].isin(PAPER_NOTEBOOKS)] for p, t in tables.items()})
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=90, format="png"))
    plt.close(fig)
    return Path(path)


def preset_claims(outputs: Path, presets: Sequence[str] = ("quick", "paper")) -> dict:
    """preset -> its committed claims.csv, for the presets that have one."""
    import pandas as pd

    paths = {p: Path(outputs) / p / "claims.csv" for p in presets}
    return {p: pd.read_csv(f, keep_default_na=False, na_values=[""]) for p, f in paths.items() if f.exists()}


def parameter_drift(base: Path, specs) -> list[str]:
    """Where a result under ``base`` (outputs/<preset>/) was computed with other parameters than its
    notebook's preset gives that (notebook, domain) today: one line per differing parameter, naming the
    table. ``output_dir`` is where the run wrote, not what it computed, and is not compared."""
    base = Path(base)
    preset, out = base.name, []
    for spec in specs:
        if preset not in spec.presets:
            continue
        for job in spec.jobs(preset):
            folder = results_dir(base.parent, spec, preset, job["subdir"] or None)
            given = {k: v for k, v in job.items() if k != "subdir"}
            want = spec.resolve({**given, "preset": preset, "output_dir": str(folder)}).as_dict()
            for meta in sorted(folder.glob("*.meta.json")):
                recorded = json.loads(meta.read_text()).get("params", {})
                for name in sorted((set(want) | set(recorded)) - {"output_dir"}):
                    if recorded.get(name) != want.get(name):
                        table = meta.relative_to(base).as_posix().removesuffix(".meta.json")
                        out.append(f"{table}: {name} recorded {recorded.get(name)!r}, preset gives {want.get(name)!r}")
    return out
