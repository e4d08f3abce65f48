"""dvc.yaml's code deps are the code each stage runs (lain.deps's walk of the imports)."""
import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from lain import deps

pytestmark = pytest.mark.no_kernels        # runs none of lain's numba kernels (tests/conftest.py)

ROOT = Path(__file__).resolve().parents[1]


def test_dvc_yaml_lists_the_code_each_stage_runs():
    problems = deps.check()
    assert not problems, ("dvc.yaml's code deps differ from what the stages import "
                          "(`python -m lain.deps` prints the lists to paste):\n"
                          + "\n".join(problems))


def test_every_stage_that_runs_code_is_walked():
    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    walked = deps.stage_code()
    assert set(walked) == set(stages)          # every stage runs a notebook or a lain module
    assert "lain/resolve.py" in walked["params"]                       # python -m lain.resolve
    assert "lain/marl/train.py" in walked["train"]
    # lain.methods imports the offloaders inside functions: the evaluate stages run them; the
    # figures read the registry's names and looks alone (lain.method_info)
    assert {"lain/methods.py", "lain/baselines.py", "lain/config.py"} <= set(walked["evaluate"])
    assert "lain/method_info.py" in walked["fig"] and "lain/methods.py" not in walked["fig"]


def test_tools_no_stage_imports_are_nobodys_dep():
    walked = deps.stage_code()
    for tool in ("lain/tools/study.py", "lain/tools/train_bench.py", "lain/tools/learn_bench.py",
                 "lain/bench.py"):
        assert not [s for s, files in walked.items() if tool in files], tool
    assert [s for s, files in walked.items() if "lain/readme.py" in files] == ["report"]
    # the latent's measure and the shifted conditions: the two stages of D-HAPPO's qualitative
    # claims' runs only (and the shifts' check in the params stage), not every evaluate stage
    assert sorted(s for s, files in walked.items() if "lain/tools/latent.py" in files) == \
        ["diversity", "evaluate_shifted"]
    assert sorted(s for s, files in walked.items() if "lain/robustness.py" in files) == \
        ["diversity", "evaluate_shifted", "params"]


def test_training_runs_none_of_the_evaluation():
    """The train notebook reads the grid (lain.experiments) and draws its curve with the theme
    alone (lain.theme): the registry, the baselines, the evaluation and the figure helpers are
    no training code, so a change to them retrains nothing and keeps the fingerprint."""
    walked = deps.stage_code()
    for f in ("lain/methods.py", "lain/obs_rule.py", "lain/baselines.py", "lain/evaluate.py",
              "lain/bounds.py", "lain/results.py", "lain/plots.py"):
        assert not [s for s in ("train", "train_fig4", "train_derived") if f in walked[s]], f
        assert f not in deps.training_code(), f
    # the shifted conditions and the diversity measure: evaluation only, no training
    for f in ("lain/claim_runs.py", "lain/robustness.py", "lain/tools/latent.py"):
        assert not [s for s in ("train", "train_fig4", "train_derived") if f in walked[s]], f
        assert f not in deps.training_code(), f
    assert "lain/evaluate_runs.py" in walked["evaluate"] and "lain/methods.py" in walked["evaluate"]
    assert "lain/results.py" in walked["fig"] and "lain/evaluate.py" not in walked["fig"]


def test_no_stage_depends_on_a_folder_git_tracks_other_files_in():
    """A folder dep may hold tracked files only where they are what a stage wrote (the
    published results, tracked as the figures are: outs dvc.lock records); any other tracked
    file in it (say a .gitignore) is not, and a fresh clone's `dvc status` would count the
    folder as changed."""
    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True)
    if tracked.returncode:
        pytest.skip("not a git checkout")
    files = tracked.stdout.split()
    lock = ROOT / "dvc.lock"
    stages = yaml.safe_load(lock.read_text()).get("stages", {}) if lock.exists() else {}
    written = [o["path"].rstrip("/") for st in stages.values() for o in st.get("outs", [])]

    def stage_wrote(f):
        return any(f == o or f.startswith(o + "/") for o in written)
    for name, stage in yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"].items():
        for d in stage.get("do", stage).get("deps", []):
            inside = [f for f in files if f.startswith(d.rstrip("/") + "/") and not stage_wrote(f)]
            assert not inside, f"stage {name}: dep {d} holds tracked files ({inside[:3]})"


# --- the walk, on a made-up package --------------------------------------------------------------
def _write(root: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)


def _notebook(*cells: str) -> str:
    return json.dumps({"cells": [{"cell_type": "code", "source": c, "metadata": {},
                                  "outputs": [], "execution_count": None} for c in cells]
                      + [{"cell_type": "markdown", "source": "import lain.tool", "metadata": {}}],
                      "metadata": {}, "nbformat": 4, "nbformat_minor": 5})


@pytest.fixture
def made_up(tmp_path):
    _write(tmp_path, {
        "lain/__init__.py": "",
        "lain/a.py": "import os\n\ndef f():\n    from lain import b   # lazy: still run\n",
        "lain/b.py": "from typing import TYPE_CHECKING\nfrom lain.sub.c import thing\n"
                     "if TYPE_CHECKING:\n    from lain import hint\nelse:\n    import lain.other\n",
        "lain/sub/__init__.py": "from . import d\n",
        "lain/sub/c.py": "from .e import x\nthing = 1\n",
        "lain/sub/d.py": "", "lain/sub/e.py": "x = 1\n",
        "lain/hint.py": "", "lain/other.py": "", "lain/tool.py": "import lain.a\n",
        "lain/main.py": "import lain.other\n",
        "notebooks/one.ipynb": _notebook("%matplotlib inline\nimport numpy",
                                         "from lain.a import f"),
        "notebooks/two.ipynb": _notebook("import lain.a"),
    })
    return tmp_path


def test_the_walk_follows_lazy_relative_and_package_imports(made_up):
    assert deps.reach(["notebooks/one.ipynb"], made_up) == [
        "lain/__init__.py", "lain/a.py", "lain/b.py", "lain/other.py", "lain/sub/__init__.py",
        "lain/sub/c.py", "lain/sub/d.py", "lain/sub/e.py"]       # not hint (TYPE_CHECKING), tool
    assert deps.reach(["lain.main"], made_up) == ["lain/__init__.py", "lain/main.py",
                                                  "lain/other.py"]


def _dvc_yaml(root: Path, stages: dict) -> None:
    (root / "dvc.yaml").write_text(yaml.safe_dump({"stages": stages}, sort_keys=False))


def test_check_names_the_stage_and_the_missing_and_extra_files(made_up):
    walked = deps.reach(["notebooks/one.ipynb"], made_up)
    _dvc_yaml(made_up, {
        "fine": {"cmd": "papermill notebooks/one.ipynb out.ipynb -p x 1",
                 "deps": ["notebooks/one.ipynb", *walked]},
        "short": {"cmd": "papermill notebooks/one.ipynb out.ipynb",
                  "deps": [f for f in walked if f != "lain/sub/e.py"] + ["lain/tool.py"]},
        "folder": {"foreach": ["one", "two"],
                   "do": {"cmd": "papermill notebooks/${item}.ipynb runs/${item}.ipynb",
                          "deps": ["lain"]}},
        "module": {"cmd": "python -m lain.main arg", "deps": ["lain/main.py"]},
        "shell": {"cmd": "echo hi", "deps": ["lain/a.py"]},
    })
    problems = deps.check(made_up)
    assert problems == [
        "stage short: missing: lain/sub/e.py; extra: lain/tool.py",
        "stage folder: missing: " + ", ".join(walked) + "; extra: lain",
        "stage module: missing: lain/__init__.py, lain/other.py",
        "stage shell: extra: lain/a.py"]


def test_foreach_items_that_run_different_code_are_an_error(made_up):
    _write(made_up, {"notebooks/two.ipynb": _notebook("import lain.main")})
    _dvc_yaml(made_up, {"fig": {"foreach": ["one", "two"],
                                "do": {"cmd": "papermill notebooks/${item}.ipynb x", "deps": []}}})
    with pytest.raises(ValueError, match="stage fig: its foreach items run different"):
        deps.stage_code(made_up)


def test_main_prints_lists_to_paste_and_checks(capsys):
    assert deps.main([]) == 0
    printed = capsys.readouterr().out
    assert "report:\n  - lain/__init__.py\n" in printed and "  - lain/readme.py\n" in printed
    assert deps.main(["--check"]) == 0
    out = subprocess.run([sys.executable, "-m", "lain.deps", "--check"], cwd=ROOT,
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
