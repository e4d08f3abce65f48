"""The notebooks nbval checks: notebooks/ without outputs, a reference copy of each in
tests/notebooks with the same cells and stored outputs for the tagged cells only, and a changed
number in a stored output fails the nbval run that `make test` makes."""
import json
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest

from lain.nbrefs import CHECK_TAG, cell_differences, is_checked

pytestmark = pytest.mark.no_kernels        # runs none of lain's numba kernels (tests/conftest.py)

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
REFS = ROOT / "tests" / "notebooks"
SANITIZE = ROOT / "tests" / "nbval_sanitize.cfg"
# Cells whose printed output does not depend on the machine (fixed seeds, CPU): Table II, the
# heuristics on fixed episodes, the tutorial's comparisons, the calibration table.
CHECKED = {"table2", "baselines", "your_policy", "explore"}


def read(path: Path):
    return nbformat.read(path, as_version=4)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebooks_are_committed_without_outputs(path):
    for i, cell in enumerate(read(path).cells):
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, f"{path.name} cell {i}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_each_notebook_has_a_reference_copy_with_the_same_cells(path):
    copy = REFS / path.name
    assert copy.exists(), f"no {copy.relative_to(ROOT)}: run `make nbval-refs`"
    assert cell_differences(read(path), read(copy)) == [], \
        f"{copy.relative_to(ROOT)} has drifted from {path.name}: run `make nbval-refs`"


def test_no_copy_without_its_notebook():
    assert {p.name for p in REFS.glob("*.ipynb")} == {p.name for p in NOTEBOOKS}


@pytest.mark.parametrize("path", sorted(REFS.glob("*.ipynb")), ids=lambda p: p.stem)
def test_copies_store_outputs_for_the_checked_cells_only(path):
    for i, cell in enumerate(read(path).cells):
        if cell.cell_type != "code":
            continue
        if is_checked(cell):
            assert cell.outputs, f"{path.name} cell {i} is checked but stores no output"
            assert all("image/png" not in o.get("data", {}) for o in cell.outputs)
        else:
            assert cell.outputs == [], f"{path.name} cell {i} stores an unchecked output"


def test_the_deterministic_cells_are_checked():
    checked = {p.stem for p in NOTEBOOKS if any(is_checked(c) for c in read(p).cells)}
    assert checked == CHECKED


def test_the_sanitiser_blanks_timings_and_paths_only():
    from nbval.plugin import get_sanitize_patterns
    import re
    patterns = get_sanitize_patterns(SANITIZE.read_text())

    def clean(s):
        for regex, replace in patterns:
            s = re.sub(regex, replace, s)
        return s
    assert clean("evaluate fig5: 100%|##| 8/8 [00:03<00:00,  2.41it/s]") == \
        clean("evaluate fig5: 100%|##| 8/8 [01:13<00:00, 12.00s/it]")
    assert clean("/home/a/lain/notebooks/x.ipynb") == clean("/work/b/c/notebooks/x.ipynb")
    assert clean("took 12.5 ms") == clean("took 3 ms")
    assert clean("completion_ratio 0.702") != clean("completion_ratio 0.703")
    assert clean("1.25 s") == "1.25 s"                 # a latency is data, not a timing


def _changed(copy: dict) -> dict:
    """The copy with one number of Table II's stored output changed (-114 dBm -> -115)."""
    for cell in copy["cells"]:
        if CHECK_TAG in cell["metadata"].get("tags", []):
            for out in cell["outputs"]:
                for mime, text in out.get("data", {}).items():
                    joined = "".join(text) if isinstance(text, list) else text
                    assert "-114" in joined
                    out["data"][mime] = joined.replace("-114", "-115")
            return copy
    raise AssertionError("table2's copy has no checked cell")


def test_a_changed_number_fails_the_nbval_run():
    """table2's copy as stored passes; the same copy with -114 changed to -115 in its stored
    output fails on that cell, with the command `make test` runs."""
    work = ROOT / "runs" / "nbval" / "changed-number"
    for name in ("stored", "changed"):
        (work / name).mkdir(parents=True, exist_ok=True)
    stored = json.loads((REFS / "table2.ipynb").read_text())
    (work / "stored" / "table2.ipynb").write_text(json.dumps(stored))
    (work / "changed" / "table2.ipynb").write_text(json.dumps(_changed(stored)))
    run = subprocess.run(
        [sys.executable, "-m", "pytest", "--nbval-lax", "--nbval-current-env", "-p",
         "no:cacheprovider", "--nbval-sanitize-with", str(SANITIZE), "-q", "-rf",
         str(work / "stored"), str(work / "changed")],
        cwd=ROOT, capture_output=True, text=True, timeout=600)
    said = run.stdout + run.stderr
    assert run.returncode == 1, said[-3000:]
    failed = [line for line in said.splitlines() if line.startswith("FAILED")]
    assert len(failed) == 1 and "changed/table2.ipynb::Cell 1" in failed[0], said[-3000:]
    assert "-115" in said and "-114" in said                 # the stored vs the computed value
