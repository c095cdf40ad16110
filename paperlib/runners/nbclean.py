"""Keep notebook sources diff-friendly: strip outputs except the text of nbval-checked cells.

A cell whose source contains ``# NBVAL_CHECK_OUTPUT`` keeps its text outputs (nbval --nbval-lax
compares exactly those); every other cell is stored with no output and a null execution count.
Run as ``python -m paperlib.runners.nbclean notebooks/*.ipynb`` (``--check`` only reports).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import nbformat

CHECK_MARK = "# NBVAL_CHECK_OUTPUT"
KERNELSPEC = {"display_name": "Python 3", "language": "python", "name": "python3"}
_TEXT_MIME = "text/plain"


def _clean_output(out: dict) -> dict | None:
    if out.get("output_type") == "stream":
        if out.get("name") == "stderr":  # warnings, tqdm bars
            return None
        return nbformat.v4.new_output("stream", name=out["name"], text=out["text"])
    if out.get("output_type") in ("execute_result", "display_data"):
        data = out.get("data", {})
        if _TEXT_MIME not in data or any(k.startswith("image/") for k in data):
            return None
        text = data[_TEXT_MIME]
        if isinstance(text, list):
            text = "".join(text)
        if " at 0x" in text:  # object addresses never compare
            return None
        if out["output_type"] == "execute_result":
            return nbformat.v4.new_output("execute_result", data={_TEXT_MIME: text}, execution_count=None)
        return nbformat.v4.new_output("display_data", data={_TEXT_MIME: text})
    return None


def clean(nb: nbformat.NotebookNode) -> nbformat.NotebookNode:
    """Return the notebook with outputs stripped as described in the module docstring."""
    nb.metadata = {"kernelspec": dict(KERNELSPEC), "language_info": {"name": "python"}}
    count = 0
    for cell in nb.cells:
        cell.metadata = {k: v for k, v in cell.metadata.items() if k == "tags" and v}
        cell.pop("id", None)
        if cell.cell_type != "code":
            continue
        keep = CHECK_MARK in cell.source and cell.get("outputs")
        outputs = [o for o in (_clean_output(o) for o in cell.get("outputs", [])) if o] if keep else []
        if outputs:
            count += 1
            cell.execution_count = count
            for o in outputs:
                if o.output_type == "execute_result":
                    o.execution_count = count
        else:
            cell.execution_count = None
        cell.outputs = outputs
    nb.nbformat, nb.nbformat_minor = 4, 4
    return nb


def _serialise(nb: nbformat.NotebookNode) -> str:
    return nbformat.writes(nb, version=4) + ("" if nbformat.writes(nb).endswith("\n") else "\n")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("paths", nargs="+", type=Path)
    parser.add_argument("--check", action="store_true", help="exit 1 if any notebook is not clean")
    args = parser.parse_args(argv)
    dirty = []
    for path in args.paths:
        original = path.read_text()
        cleaned = _serialise(clean(nbformat.reads(original, as_version=4)))
        if cleaned != original:
            dirty.append(path)
            if not args.check:
                path.write_text(cleaned)
    for path in dirty:
        print(f"{'not clean' if args.check else 'cleaned'}: {path}")
    return 1 if (dirty and args.check) else 0


if __name__ == "__main__":
    sys.exit(main())
