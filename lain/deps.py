"""Which of lain's files each dvc stage runs: its code deps in dvc.yaml, and train's fingerprint.

A stage runs a notebook (`papermill notebooks/X.ipynb ...`) or a module (`python -m lain.X`).
The lain code it runs is every module the notebook's code cells (or lain/X.py) import, followed
through lain's own imports, those inside functions included: lain imports lazily in places
(lain.methods loads the offloaders only when a method is made), and a lazy import still runs
when the stage calls it. Imports under `if TYPE_CHECKING:` are left out (annotations only). A
module's packages come with it (importing lain.marl.train runs lain/marl/__init__.py, which
imports more). Read with `ast`, nothing imported. Not followed: papermill's engine
(lain/papermill_engine.py, which only stops the kernel), like papermill itself.

`python -m lain.deps` prints every stage's code deps, to paste into dvc.yaml;
`python -m lain.deps --check` lists where dvc.yaml differs (tests/test_deps.py).
"""
from __future__ import annotations

import argparse
import ast
import json
import re
import sys
from functools import lru_cache
from pathlib import Path

import yaml

__all__ = ["ROOT", "TRAIN_NOTEBOOK", "imports", "reach", "entry_points", "stage_code",
           "listed_code", "check", "training_code"]

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "lain"
TRAIN_NOTEBOOK = "notebooks/train.ipynb"

_PAPERMILL = re.compile(r"\bpapermill\s+(\S+\.ipynb)")
_MODULE = re.compile(r"\bpython3?\s+-m\s+(" + PACKAGE + r"(?:\.\w+)*)")


def module_file(name: str, root: Path = ROOT) -> str | None:
    """lain/x/y.py or lain/x/y/__init__.py of the module `lain.x.y` (relative to root), or None
    when `name` is no lain module (a function or class imported by name)."""
    if name != PACKAGE and not name.startswith(PACKAGE + "."):
        return None
    base = root.joinpath(*name.split("."))
    for f in (base.with_suffix(".py"), base / "__init__.py"):
        if f.is_file():
            return f.relative_to(root).as_posix()
    return None


def _module_name(rel: str) -> str:
    return ".".join(Path(rel).with_suffix("").parts).removesuffix(".__init__")


def _import_nodes(body: list) -> list:
    """Every import statement in a block of statements, nested blocks (functions, classes, if,
    try, with, loops, match) included; an `if TYPE_CHECKING:` body skipped (annotations only)."""
    out = []
    for node in body:
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            out.append(node)
            continue
        blocks = [getattr(node, f, []) for f in ("body", "orelse", "finalbody")]
        if isinstance(node, ast.If) and "TYPE_CHECKING" in (getattr(node.test, "id", None),
                                                            getattr(node.test, "attr", None)):
            blocks = [node.orelse]                           # its else does run
        blocks += [h.body for h in getattr(node, "handlers", [])]
        blocks += [c.body for c in getattr(node, "cases", [])]
        for b in blocks:
            out += _import_nodes(b)
    return out


def _code_imports(tree: ast.Module, current: str | None, is_package: bool,
                  root: Path = ROOT) -> set[str]:
    """lain modules imported anywhere in `tree` (module `current`, None for a notebook)."""
    found = set()
    for node in _import_nodes(tree.body):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
            continue
        base = node.module or ""
        if node.level:                                  # from . import x, from ..y import z
            parts = (current or "").split(".")
            keep = len(parts) - node.level + (1 if is_package else 0)
            base = ".".join(parts[:max(keep, 0)] + ([base] if base else []))
        found.add(base)
        found.update(f"{base}.{a.name}" for a in node.names)   # a submodule imported by name
    return {m for m in found if module_file(m, root)}


def imports(path: str | Path, root: Path = ROOT) -> frozenset[str]:
    """The lain modules one file imports directly: a .py file or a notebook's code cells."""
    path = Path(path).resolve()
    st = path.stat()
    return _imports(path, Path(root).resolve(), st.st_mtime_ns, st.st_size)


@lru_cache(maxsize=None)
def _imports(path: Path, root: Path, mtime_ns: int, size: int) -> frozenset[str]:
    """imports(), parsed once per version of a file (its time and size in the key)."""
    if path.suffix == ".ipynb":
        return frozenset(_code_imports(ast.parse(notebook_code(path)), None, False, root))
    return frozenset(_code_imports(ast.parse(path.read_text(), str(path)),
                                   _module_name(path.relative_to(root).as_posix()),
                                   path.name == "__init__.py", root))


def notebook_code(path: str | Path) -> str:
    """A notebook's code cells as one Python source; IPython's magics and shell lines (%, !)
    blanked, which ast cannot read and which import nothing of lain."""
    cells = json.loads(Path(path).read_text())["cells"]
    lines = [ln for c in cells if c["cell_type"] == "code"
             for ln in "".join(c["source"]).splitlines()]
    return "\n".join("" if ln.lstrip().startswith(("%", "!")) else ln for ln in lines) + "\n"


def _with_packages(module: str) -> list[str]:
    """lain.marl.train -> lain, lain.marl, lain.marl.train: importing it runs each of them."""
    parts = module.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts) + 1)]


def reach(entries, root: Path = ROOT) -> list[str]:
    """Every lain file (relative to root, sorted) that importing the given entries runs: each
    entry a notebook or .py path (its imports followed) or a module name (itself included)."""
    root = Path(root)
    todo, files = [], set()
    for e in entries:
        if isinstance(e, Path) or str(e).endswith((".ipynb", ".py")):
            todo.extend(imports(root / e, root))
        else:
            todo.append(str(e))
    while todo:
        for m in _with_packages(todo.pop()):
            f = module_file(m, root)
            if f and f not in files:
                files.add(f)
                todo.extend(imports(root / f, root))
    return sorted(files)


# --- dvc.yaml ------------------------------------------------------------------------------------
def _stages(root: Path = ROOT) -> dict:
    return yaml.safe_load((Path(root) / "dvc.yaml").read_text())["stages"]


def _body(stage: dict) -> dict:
    """cmd and deps of a stage, a foreach stage's from its `do`."""
    return stage["do"] if "foreach" in stage else stage


def entry_points(name: str, stage: dict) -> list[list[str]]:
    """What a stage's cmd runs of the project: per expanded item (one for most stages) the
    notebooks and lain modules it names. A literal foreach list is expanded (`${item}`); any
    other interpolation left in such a path is an error (this walk does not read profile.yaml)."""
    body = _body(stage)
    items = stage["foreach"] if isinstance(stage.get("foreach"), list) else [None]
    out = []
    for item in items:
        cmd = " ".join(str(body["cmd"]).split())
        if item is not None:
            cmd = cmd.replace("${item}", str(item))
        found = _PAPERMILL.findall(cmd) + _MODULE.findall(cmd)
        bad = [f for f in found if "${" in f]
        if bad:
            raise ValueError(f"stage {name}: cannot tell which code {bad[0]} is "
                             "(an interpolation this walk does not expand)")
        out.append(found)
    return out


def stage_code(root: Path = ROOT) -> dict[str, list[str]]:
    """{stage: the lain files it runs}, for every stage of dvc.yaml whose cmd runs a notebook or
    a lain module. A foreach stage's items must run the same code (one deps list serves them)."""
    out = {}
    for name, stage in _stages(root).items():
        per_item = [reach(e, Path(root)) for e in entry_points(name, stage)]
        if not any(per_item):
            continue
        if any(p != per_item[0] for p in per_item):
            raise ValueError(f"stage {name}: its foreach items run different lain code; "
                             "one deps list cannot serve them")
        out[name] = per_item[0]
    return out


def listed_code(stage: dict) -> list[str]:
    """The deps of a stage (dvc.yaml as written) that are lain's code."""
    return [d for d in _body(stage).get("deps", [])
            if isinstance(d, str) and (d == PACKAGE or d.startswith(PACKAGE + "/"))]


def check(root: Path = ROOT) -> list[str]:
    """Where dvc.yaml's code deps differ from the code each stage runs, one line per stage."""
    stages, problems = _stages(root), []
    expected = stage_code(root)
    for name, stage in stages.items():
        want, listed = set(expected.get(name, [])), set(listed_code(stage))
        missing, extra = sorted(want - listed), sorted(listed - want)
        if missing or extra:
            problems.append(f"stage {name}: "
                            + "; ".join(f"{what}: {', '.join(fs)}" for what, fs in
                                        (("missing", missing), ("extra", extra)) if fs))
    return problems


def training_code(root: str | Path = ROOT) -> tuple[str, ...]:
    """The lain files the train notebook runs (the train stages' code deps): what a training
    checkpoint's code fingerprint hashes (lain.marl.train.code_fingerprint). Walked afresh
    each call (each file parsed once per version), so an import added meanwhile counts."""
    nb = Path(root) / TRAIN_NOTEBOOK
    if not nb.is_file():
        raise FileNotFoundError(f"{nb}: the train notebook, whose imports define the training "
                                "code, is not there (lain is used from its repository: "
                                "pip install -e .)")
    return tuple(reach([TRAIN_NOTEBOOK], root))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lain.deps", description=__doc__.split("\n")[0])
    ap.add_argument("--check", action="store_true",
                    help="list the stages whose code deps in dvc.yaml differ; exit 1 if any")
    args = ap.parse_args(argv)
    if args.check:
        problems = check()
        print("\n".join(problems) or "dvc.yaml lists every stage's code deps")
        return 1 if problems else 0
    for name, files in stage_code().items():
        print(f"{name}:")
        print("".join(f"  - {f}\n" for f in files), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
