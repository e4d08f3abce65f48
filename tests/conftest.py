import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import settings

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
settings.register_profile("ci", max_examples=25, deadline=None)
settings.load_profile("ci")


@pytest.fixture(scope="session")
def params():
    from lain.config import load_params
    return load_params(ROOT / "params.yaml")


@pytest.fixture(autouse=True, scope="session")
def _repo_cwd():
    os.chdir(ROOT)


# --- the smoke pipeline in a scratch copy (tests/test_pipeline.py, tests/test_dispatch.py) ----
def _project_files() -> list[str]:
    out = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout.split()
    return [f for f in out if (ROOT / f).is_file()]


def _dvc(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ['PATH']}"}
    return subprocess.run([str(BIN / "dvc"), *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=1800)


def copy_project(work: Path, src: Path = ROOT) -> Path:
    """The project's tracked and new files (as listed in ROOT) copied from `src` into `work`."""
    for f in _project_files():
        if (src / f).is_file():
            (work / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src / f, work / f)
    return work


def scratch_copy(work: Path, edit=None) -> Path:
    """The project's files in `work`, set up for the smoke profile, nothing built; `edit` (text
    -> text) rewrites params.yaml first."""
    copy_project(work)
    shutil.rmtree(work / "figures", ignore_errors=True)
    (work / "dvc.lock").unlink(missing_ok=True)          # the committed lock is the default run's
    if edit:
        params = work / "params.yaml"
        params.write_text(edit(params.read_text()))
    subprocess.run([sys.executable, "-m", "lain.experiments", "smoke"], cwd=work, check=True)
    for args in (["config", "core.no_scm", "true"], ["config", "core.analytics", "false"]):
        assert _dvc(work, *args).returncode == 0
    return work


@pytest.fixture(scope="session")
def smoke_build(tmp_path_factory):
    """One sequential `dvc repro` of the smoke profile, built once for tests/test_pipeline.py
    and tests/test_dispatch.py (which compares a parallel build with it). Tests that change it
    restore it."""
    work = scratch_copy(tmp_path_factory.mktemp("pipeline"))
    run = _dvc(work, "repro")
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    return work, run
