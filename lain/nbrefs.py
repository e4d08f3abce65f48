"""`python -m lain.nbrefs [NAME ...]`: the reference copies that nbval checks (tests/notebooks).

notebooks/ is kept without outputs. Each reference copy has its notebook's cells, unchanged; a
notebook with cells tagged `nbval-check-output` (nbval's NBVAL_CHECK_OUTPUT) is run here as
nbval runs it (default parameters, from notebooks/), and its copy keeps those cells' outputs
only (text: images are never compared). `make test` runs the copies with `pytest --nbval-lax`,
which compares the tagged cells' outputs with the stored ones and checks that every other cell
runs. Tag only cells whose output is the same on every machine (fixed seeds, CPU).
"""
from __future__ import annotations

import sys
from pathlib import Path

import nbformat

from lain.atomic import write_text

CHECK_TAG = "nbval-check-output"
NOTEBOOKS = Path("notebooks")
REFS = Path("tests/notebooks")
# Output data nbval does not compare, left out of the copies.
UNCOMPARED = ("image/png", "image/jpeg", "image/svg+xml",
              "application/vnd.jupyter.widget-view+json")


def is_checked(cell) -> bool:
    return cell.cell_type == "code" and CHECK_TAG in cell.get("metadata", {}).get("tags", [])


def cell_differences(notebook, copy) -> list[str]:
    """Where `copy`'s cells differ from `notebook`'s (type, source, tags); [] if nowhere."""
    if len(notebook.cells) != len(copy.cells):
        return [f"{len(notebook.cells)} cells in the notebook, {len(copy.cells)} in the copy"]
    out = []
    for i, (a, b) in enumerate(zip(notebook.cells, copy.cells)):
        for what in ("cell_type", "source"):
            if a[what] != b[what]:
                out.append(f"cell {i}: {what} differs")
        if a.get("metadata", {}).get("tags", []) != b.get("metadata", {}).get("tags", []):
            out.append(f"cell {i}: tags differ")
    return out


def _kept(output):
    """An output as the copy stores it: without the data nbval does not compare."""
    if "data" in output:
        output["data"] = {k: v for k, v in output["data"].items() if k not in UNCOMPARED}
    return output


def reference_copy(path: Path, timeout: int = 1800):
    """The copy of one notebook: run if it has a tagged cell, outputs kept for those only."""
    nb = nbformat.read(path, as_version=4)
    if any(is_checked(c) for c in nb.cells):
        from nbclient import NotebookClient
        NotebookClient(nb, kernel_name="python3", timeout=timeout,
                       resources={"metadata": {"path": str(path.parent)}}).execute()
    nb.metadata.pop("widgets", None)
    for cell in nb.cells:
        cell.get("metadata", {}).pop("execution", None)
        if cell.cell_type != "code":
            continue
        if is_checked(cell):
            cell.outputs = [_kept(o) for o in cell.outputs]
        else:
            cell.outputs, cell.execution_count = [], None
    return nb


def write_refs(names: list[str] | None = None, notebooks: Path = NOTEBOOKS,
               refs: Path = REFS) -> list[Path]:
    """Write the copies of `names` (default: every notebook) into refs/; returns the paths."""
    paths = ([notebooks / f"{n.removesuffix('.ipynb')}.ipynb" for n in names] if names
             else sorted(notebooks.glob("*.ipynb")))
    missing = [str(p) for p in paths if not p.exists()]
    if missing:
        raise FileNotFoundError(f"no notebook {', '.join(missing)}")
    refs.mkdir(parents=True, exist_ok=True)
    out = []
    for p in paths:
        target = refs / p.name
        write_text(target, nbformat.writes(reference_copy(p)) + "\n")   # as nbformat.write
        print(f"{target}: {sum(is_checked(c) for c in nbformat.read(target, 4).cells)} "
              "checked cells")
        out.append(target)
    return out


def main(argv: list[str] | None = None) -> int:
    from lain.config import project_root
    import os
    os.chdir(project_root())
    try:
        write_refs((argv if argv is not None else sys.argv[1:]) or None)
    except FileNotFoundError as exc:
        print(exc, file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
