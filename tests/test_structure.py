"""The package's shape: no import cycles, and no hidden global state on import."""
import subprocess
import sys
from pathlib import Path

import pytest

from lain import deps

pytestmark = pytest.mark.no_kernels        # runs none of lain's numba kernels (tests/conftest.py)

ROOT = Path(__file__).resolve().parents[1]


def test_no_import_cycles():
    files = {".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__"): p
             for p in (ROOT / "lain").rglob("*.py")}
    # lain modules a file imports anywhere (module level or inside functions), except under
    # `if TYPE_CHECKING:` (annotations only): the walk dvc.yaml's code deps come from
    graph = {m: {i for i in deps.imports(p) if i in files and i != m} for m, p in files.items()}
    # a package imports its own submodules; that is not a cycle between modules
    graph = {m: {i for i in found if not m.startswith(i + ".") and not i.startswith(m + ".")}
             for m, found in graph.items()}
    seen, stack, cycles = set(), [], []

    def visit(m):
        if m in stack:
            cycles.append(stack[stack.index(m):] + [m])
            return
        if m in seen:
            return
        seen.add(m)
        stack.append(m)
        for d in sorted(graph[m]):
            visit(d)
        stack.pop()

    for m in sorted(graph):
        visit(m)
    assert not cycles, cycles


def test_importing_lain_changes_no_global_state():
    code = ("import matplotlib, numpy, torch, random; b = matplotlib.get_backend(); "
            "t = torch.get_num_threads(); s = torch.initial_seed(); r = random.getstate(); "
            "n = numpy.random.get_state()[1].copy(); "
            "import lain.env, lain.evaluate, lain.plots, lain.marl, lain.methods, lain.pz; "
            "assert matplotlib.get_backend() == b, 'backend'; "
            "assert torch.get_num_threads() == t, 'threads'; "
            "assert random.getstate() == r, 'random'; "
            "assert (numpy.random.get_state()[1] == n).all(), 'numpy'")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)
