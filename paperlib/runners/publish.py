"""The executed notebooks readers browse: the stamp of the code that ran them, their copies, the HTML site."""

from __future__ import annotations

import hashlib
import html
import json
from pathlib import Path

import nbformat

from ..config import repo_root, results_dir
from ..util.results import atomic_write

STAMP = "paperlib"  # the executed notebook's metadata key


def source_stamp() -> str:
    """A hash of every paperlib module outside ``runners/``: the code whose change can change an output.
    The runners decide how a notebook is started, never what it computes or draws, so a change to them
    leaves the executed notebooks current."""
    h = hashlib.sha256()
    package = repo_root() / "paperlib"
    for path in sorted(package.rglob("*.py")):
        rel = path.relative_to(package)
        if rel.parts[0] == Path(__file__).parent.name:
            continue
        h.update(rel.as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def notebook_stamp(notebook: Path) -> str:
    """A hash of a notebook's cells (their kinds and sources), whatever outputs it holds."""
    nb = nbformat.read(notebook, as_version=4)
    h = hashlib.sha256()
    for cell in nb.cells:
        h.update(cell.cell_type.encode() + b"\0" + cell.source.encode() + b"\0")
    return h.hexdigest()[:16]


def stamp(executed: Path, source_notebook: Path, preset: str, job: str) -> None:
    """Record in an executed notebook's metadata the code and the notebook source that produced it."""
    nb = nbformat.read(executed, as_version=4)
    nb.metadata[STAMP] = {
        "sources": source_stamp(),
        "notebook": notebook_stamp(source_notebook),
        "preset": preset,
        "job": job,
    }
    nbformat.write(nb, executed)


def stale(notebooks: list[Path]) -> list[str]:
    """The executed notebooks whose stamp is not the committed code's and notebook's (names)."""
    now, out = source_stamp(), []
    for path in notebooks:
        meta = nbformat.read(path, as_version=4).metadata.get(STAMP, {})
        source = repo_root() / "notebooks" / f"{path.stem.split('--')[0]}.ipynb"
        if meta.get("sources") != now or meta.get("notebook") != notebook_stamp(source):
            out.append(path.name)
    return out


def _for_readers(nb: nbformat.NotebookNode) -> nbformat.NotebookNode:
    """An executed notebook as readers get it: no stderr (progress bars, warnings), no widget state."""
    for cell in nb.cells:
        if cell.cell_type == "code":
            cell.outputs = [
                o for o in cell.outputs if not (o.get("output_type") == "stream" and o.get("name") == "stderr")
            ]
    nb.metadata.pop("widgets", None)
    return nb


def collect(base: Path) -> list[Path]:
    """Copy every executed notebook under ``base`` (outputs/<preset>/) into ``base``/notebooks/, named
    <notebook>.ipynb or <notebook>--<env_id>.ipynb, for readers."""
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


def build_site(notebooks: Path, site: Path, title: str = "paperlib: the executed notebooks") -> Path:
    """A static HTML site of the executed notebooks in ``notebooks`` (nbconvert's lab template, figures
    embedded), with an index page; returns the index's path."""
    from nbconvert import HTMLExporter

    site.mkdir(parents=True, exist_ok=True)
    exporter = HTMLExporter(template_name="lab", embed_images=True)  # figures linked from markdown, embedded
    pages = []
    for path in sorted(Path(notebooks).glob("*.ipynb")):
        resources = {"metadata": {"path": str(path.parent)}}
        body, _ = exporter.from_notebook_node(nbformat.read(path, as_version=4), resources=resources)
        page = site / f"{path.stem}.html"
        atomic_write(page, lambda tmp, body=body: tmp.write_text(body, encoding="utf-8"))
        pages.append(page)
    items = "\n".join(f'<li><a href="{p.name}">{html.escape(p.stem.replace("--", " · "))}</a></li>' for p in pages)
    index = site / "index.html"
    text = (
        f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title></head>"
        f"<body><h1>{html.escape(title)}</h1><p>Asadi, Cater, Misra &amp; Littman (2018), reproduced: "
        f"each notebook as it ran at the quick preset.</p><ul>\n{items}\n</ul></body></html>\n"
    )
    atomic_write(index, lambda tmp: tmp.write_text(text, encoding="utf-8"))
    return index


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
