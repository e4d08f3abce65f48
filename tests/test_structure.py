"""The package's shape: no import cycles, and no hidden global state on import."""
import ast
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.no_kernels        # runs none of lain's numba kernels (tests/conftest.py)

ROOT = Path(__file__).resolve().parents[1]


def _imports(path: Path, package: str) -> set[str]:
    """lain modules a file imports anywhere (module level or inside functions), except under
    `if TYPE_CHECKING:` (annotations only)."""
    tree = ast.parse(path.read_text())
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and getattr(node.test, "id", "") == "TYPE_CHECKING":
            skip.update(id(n) for n in ast.walk(node))
    out = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            mods = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            mods = [a.name for a in node.names]
        else:
            continue
        out.update(m for m in mods if m.startswith("lain"))
    return out


def test_no_import_cycles():
    files = {".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__"): p
             for p in (ROOT / "lain").rglob("*.py")}
    graph = {m: {i for i in _imports(p, m) if i in files and i != m} for m, p in files.items()}
    # a package imports its own submodules; that is not a cycle between modules
    graph = {m: {i for i in deps if not m.startswith(i + ".") and not i.startswith(m + ".")}
             for m, deps in graph.items()}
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
