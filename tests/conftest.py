import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from filelock import FileLock
from hypothesis import settings

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
settings.register_profile("ci", max_examples=25, deadline=None)
settings.load_profile("ci")
# The tests' processes use one thread each in torch and BLAS (OpenMP pools), as train() runs
# (params.yaml training.torch_threads): the two xdist workers and the stages they start already
# take both cores, and a pool's second thread beside them only spins. Set before the workers
# start, so that they and every process they start inherit it.
os.environ.setdefault("OMP_NUM_THREADS", "1")


@pytest.fixture(scope="session")
def params():
    from lain.config import load_params
    return load_params(ROOT / "params.yaml")


@pytest.fixture(autouse=True, scope="session")
def _repo_cwd():
    os.chdir(ROOT)


# --- scheduling over the cores (pytest-xdist, `make test`) ------------------------------------
# `make test` runs `pytest -n JOBS --dist loadgroup --no-loadscope-reorder`: a test is a unit of
# its own unless it carries an xdist_group mark; a notebook's nbval cells share one kernel, so
# they form one group. Units start in the order below: the first test that needs the smoke
# build (its worker builds it, with both cores, once lain's kernels are compiled), then the
# tests that run none of the kernels (`no_kernels`: the other worker meanwhile, beside the
# compiling), then the other tests that do not need the build, then the rest of the build's
# tests, on both workers once it is there, those marked `slow` (a minute or more of work: they
# rerun stages) first, the most stages first (a long one started last would run alone).
def _stages_rerun(item) -> int:
    slow = item.get_closest_marker("slow")
    return slow.kwargs["stages"] if slow else 0


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.nodeid.split("::")[0].endswith(".ipynb"):
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))
    builds = [i for i in items if "smoke_build" in getattr(i, "fixturenames", ())]
    rest = [i for i in items if "smoke_build" not in getattr(i, "fixturenames", ())]
    free = [i for i in rest if i.get_closest_marker("no_kernels")]
    others = [i for i in rest if not i.get_closest_marker("no_kernels")]
    later = sorted(builds[1:], key=_stages_rerun, reverse=True)
    items[:] = builds[:1] + free + others + later


# --- lain's numba kernels, compiled once before the tests that run them -----------------------
WARM_GROUPS = ("learners", "heuristics")
_WARMING = []                                            # the warm-up's processes (controller)


@pytest.hookimpl(tryfirst=True)                          # before xdist starts the workers
def pytest_sessionstart(session):
    """Compile lain's numba kernels into lain/__pycache__ once, before the tests that run them
    (each process that finds no cache compiles them again: ~40 s of a core for the learners'),
    in two processes that share few kernels; the scratch copies below start with that cache
    (copy_project). Not waited for here: the xdist workers collect meanwhile and then run the
    `no_kernels` tests; pytest_runtest_setup holds back every other test until it has ended.
    Each process's exit status is written to LAIN_WARMUP/GROUP.exit (its output beside it) by a
    thread of this, the controller, process, for the workers to read."""
    if hasattr(session.config, "workerinput"):           # an xdist worker: the controller did
        return
    where = Path(tempfile.mkdtemp(prefix="lain-warmup-"))
    os.environ["LAIN_WARMUP"] = str(where)               # inherited by the workers
    for group in WARM_GROUPS:
        with open(where / f"{group}.log", "w") as log:
            run = subprocess.Popen([sys.executable, str(ROOT / "tests" / "warm_kernels.py"), group],
                                   cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
        _WARMING.append(run)
        threading.Thread(target=_record_exit, args=(run, where / f"{group}.exit"),
                         daemon=True).start()


def _record_exit(run: subprocess.Popen, exit_file: Path) -> None:
    code = run.wait()
    part = exit_file.with_suffix(".part")
    try:
        part.write_text(str(code))
        part.replace(exit_file)                          # whole or absent for a reader
    except OSError:                                      # the session ended first (its folder gone)
        pass


_KERNELS = {}                                            # this process: "compiled", or why not


def wait_for_kernels() -> None:
    """Return once the session's warm-up has compiled lain's kernels; fail the test that needs
    them with the warm-up's output if it did not (the next ones in this process, briefly)."""
    if "LAIN_WARMUP" not in os.environ or _KERNELS.get("state") == "compiled":
        return
    if "state" in _KERNELS:
        pytest.fail(f"{_KERNELS['state']} (the output: the first test that failed so)",
                    pytrace=False)
    where = Path(os.environ["LAIN_WARMUP"])
    deadline = time.monotonic() + 900
    for group in WARM_GROUPS:
        exit_file = where / f"{group}.exit"
        while not exit_file.exists():
            if time.monotonic() > deadline:
                _KERNELS["state"] = f"compiling lain's kernels ({group}) did not end in 900 s"
                pytest.fail(_KERNELS["state"], pytrace=False)
            time.sleep(0.2)
        if exit_file.read_text() != "0":
            _KERNELS["state"] = f"compiling lain's kernels failed ({group}, exit " \
                                f"{exit_file.read_text()})"
            out = (where / f"{group}.log").read_text()
            pytest.fail(f"{_KERNELS['state']}:\n{out[-3000:]}", pytrace=False)
    _KERNELS["state"] = "compiled"


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    """Before any of a test's fixtures (a module's or the session's too, set up with the first
    test that uses them): the kernels compiled, unless the test is marked `no_kernels`."""
    if item.get_closest_marker("no_kernels") is None:
        wait_for_kernels()


def pytest_sessionfinish(session):
    for run in _WARMING:                                 # a session stopped before its end
        run.kill()
    if _WARMING:
        shutil.rmtree(os.environ.pop("LAIN_WARMUP"), ignore_errors=True)


# --- the smoke pipeline in a scratch copy -----------------------------------------------------
def _project_files() -> list[str]:
    out = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout.split()
    return [f for f in out if (ROOT / f).is_file()]


def _env() -> dict:
    return {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ['PATH']}"}


def _dvc(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / "dvc"), *args], cwd=cwd, env=_env(), capture_output=True,
                          text=True, timeout=1800)


def dispatch(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    """`python -m lain.dispatch ARGS` in `cwd`: what `make repro JOBS=N` runs."""
    return subprocess.run([sys.executable, "-m", "lain.dispatch", *args], cwd=cwd, env=_env(),
                          capture_output=True, text=True, timeout=1800)


def copy_project(work: Path, src: Path = ROOT) -> Path:
    """The project's tracked and new files (as listed in ROOT) copied from `src` into `work`,
    with their times (DVC and numba's cache index go by them), and numba's compiled kernels
    (valid for sources of the same size and time: see pytest_sessionstart). From a build
    (`src` not ROOT), its results/ too: git tracks them as it does the figures, so a clone of
    a commit holding that run has them."""
    kernels = [str(p.relative_to(src)) for p in (src / "lain").rglob("__pycache__/*.nb[ic]")]
    results = ([str(p.relative_to(src)) for p in (src / "results").rglob("*") if p.is_file()]
               if src != ROOT else [])
    for f in dict.fromkeys(_project_files() + kernels + results):
        if (src / f).is_file():
            (work / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src / f, work / f)
    return work


def scratch_copy(work: Path, edit=None) -> Path:
    """The project's files in `work`, set up for the smoke profile, nothing built; `edit` (text
    -> text) rewrites params.yaml first."""
    copy_project(work)
    shutil.rmtree(work / "figures", ignore_errors=True)
    shutil.rmtree(work / "results", ignore_errors=True)    # the committed run's, like figures/
    (work / "dvc.lock").unlink(missing_ok=True)          # the committed lock is the default run's
    if edit:
        params = work / "params.yaml"
        params.write_text(edit(params.read_text()))
    subprocess.run([sys.executable, "-m", "lain.experiments", "smoke"], cwd=work, check=True)
    for args in (["config", "core.no_scm", "true"], ["config", "core.analytics", "false"]):
        assert _dvc(work, *args).returncode == 0
    return work


@dataclass(frozen=True)
class SmokeBuild:
    """The whole smoke pipeline, built once per test session by `python -m lain.dispatch --jobs
    2` (what `make repro` runs). Shared by every worker: never run dvc in it or change it (two
    workers would contend for its lock); `copy` gives a private copy to work in."""
    path: Path
    log: str                                      # the dispatcher's stdout

    def copy(self, dest: Path) -> Path:
        """A copy of the build (workspace, cache, lock, models), independent of it; DVC rehashes
        the copied files on its first command there (new inodes), so nothing is trusted blind."""
        shutil.copytree(self.path, dest, symlinks=True)
        return dest


@pytest.fixture(scope="session")
def smoke_build(tmp_path_factory) -> SmokeBuild:
    # Under xdist every worker has its own basetemp; their parent is shared: the first worker
    # to get the lock builds there and the others wait for it and reuse it.
    base = tmp_path_factory.getbasetemp()
    shared = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    work, log, failed = shared / "smoke-build", shared / "smoke-build.log", \
        shared / "smoke-build.failed"
    with FileLock(str(shared / "smoke-build.lock")):
        if failed.exists():
            pytest.fail(f"the smoke build failed (on another worker):\n{failed.read_text()}")
        if not log.exists():
            shutil.rmtree(work, ignore_errors=True)
            scratch_copy(work)
            run = dispatch(work, "--jobs", "2")
            if run.returncode != 0:
                failed.write_text(run.stdout[-3000:] + run.stderr[-3000:])
                pytest.fail(f"the smoke build failed:\n{failed.read_text()}")
            log.write_text(run.stdout)
    return SmokeBuild(work, log.read_text())


@pytest.fixture
def smoke(smoke_build, tmp_path) -> Path:
    """A private copy of the smoke build, for a test that runs dvc in it or changes it."""
    return smoke_build.copy(tmp_path / "smoke")


def lock_outs(work: Path) -> dict[str, dict[str, str]]:
    """dvc.lock's out hashes per stage, but for the executed notebooks (runs/*.ipynb): no two
    runs give the same bytes (papermill's start times and durations, random cell ids, tqdm
    widget ids and rates in their outputs); what they compute is compared as the figures,
    results and models."""
    import yaml
    lock = yaml.safe_load((work / "dvc.lock").read_text())["stages"]
    return {name: {o["path"]: o.get("md5") for o in stage.get("outs", [])
                   if not o["path"].endswith(".ipynb")}
            for name, stage in lock.items()}


def sha(path: Path) -> str:
    import hashlib
    return hashlib.sha256(path.read_bytes()).hexdigest()


def dvc_object(root: Path, md5: str) -> Path:
    """Where a DVC cache (`.dvc/cache`) or a local remote keeps the object of this md5."""
    return root / "files" / "md5" / md5[:2] / md5[2:]


def lock_md5(work: Path, stage: str, path: str) -> str:
    """The md5 dvc.lock records for one output of one stage."""
    import yaml
    outs = yaml.safe_load((work / "dvc.lock").read_text())["stages"][stage]["outs"]
    return next(o["md5"] for o in outs if o["path"] == path)


def printed(notebook: Path) -> str:
    """What an executed notebook's code cells printed (stream outputs)."""
    nb = json.loads(notebook.read_text())
    return "".join("".join(o.get("text", "")) for c in nb["cells"] if c["cell_type"] == "code"
                   for o in c.get("outputs", []))


def changed_stages(cwd: Path) -> set[str]:
    """The stages `dvc status` lists."""
    status = _dvc(cwd, "status", "--json")
    assert status.returncode == 0, status.stderr[-2000:]
    return set(json.loads(status.stdout or "{}"))


def ran_stages(stdout: str) -> set[str]:
    """The stages a plain `dvc repro` ran (its "Running stage 'NAME':" lines)."""
    return {line.split("'")[1] for line in stdout.splitlines() if line.startswith("Running stage")}


# --- a small real file system, to fill (tests/test_atomic.py, tests/test_faults.py) ----------
@pytest.fixture
def tmpfs(tmp_path):
    """`tmpfs(size)` mounts a tmpfs of `size` ("4m", "64m") in tmp_path and returns its folder:
    a real file system that a test can fill. Mounting needs root (CI runs as root); elsewhere
    the test is skipped, and the tests that make writes raise ENOSPC still run."""
    mounted = []

    def mount(size: str) -> Path:
        where = tmp_path / f"fs{len(mounted)}"
        where.mkdir()
        run = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
                             capture_output=True, text=True)
        if run.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here ({run.stderr.strip() or run.returncode})")
        mounted.append(where)
        return where

    yield mount
    for where in mounted:
        subprocess.run(["umount", "-l", str(where)], check=False)


def fill(fs: Path, leave: int) -> Path:
    """A file that takes all of `fs`'s free space but `leave` bytes; returns its path."""
    filler = fs / "filler"
    free = shutil.disk_usage(fs).free
    with open(filler, "wb") as f:
        os.posix_fallocate(f.fileno(), 0, max(free - leave, 0))
    return filler


# --- one train stage of the smoke profile, long enough to stop part way ----------------------
# (tests/test_dvc_workflow.py interrupts it, tests/test_faults.py fills the disk under it; both
# compare with one uninterrupted run, so they share an xdist group and this fixture)
STAGE = "train@happo-default-0"          # the smallest train stage of the smoke profile
STAGE_UPDATES = 4
UPDATE_STEPS = 200                       # env-steps of one update: training.n_envs x scenario.slots
_SHARED_STEPS = f"    experiments.shared_env_steps: {UPDATE_STEPS}\n"


def longer_stage(text: str) -> str:
    """params.yaml's text with the smoke profile's six-UAV policy (what STAGE trains) trained
    for STAGE_UPDATES updates (~1-2 s each, validation included)."""
    if _SHARED_STEPS not in text:
        pytest.fail(f"params.yaml's smoke profile has no line {_SHARED_STEPS!r}")
    return text.replace(_SHARED_STEPS,
                        f"    experiments.shared_env_steps: {STAGE_UPDATES * UPDATE_STEPS}\n", 1)


@pytest.fixture(scope="session")
def stage_reference(tmp_path_factory):
    """STAGE's run trained in-process, uninterrupted, as the stage trains it: (params,
    TrainResult)."""
    from lain.config import load_params
    from lain.experiments import policy_params, training_scenarios
    from lain.marl import train
    folder = tmp_path_factory.mktemp("stage-reference")
    (folder / "params.yaml").write_text(longer_stage((ROOT / "params.yaml").read_text()))
    smoke = load_params(folder / "params.yaml", profile="smoke")
    params = policy_params(smoke, "default", "happo")
    scenarios = training_scenarios(smoke, "default")
    assert params.training.total_env_steps == STAGE_UPDATES * UPDATE_STEPS
    assert params.training.total_env_steps // (params.training.n_envs * params.scenario.slots) \
        == STAGE_UPDATES and params.training.checkpoint_every_updates == 1
    return params, train("happo", params, 0, folder / "run", progress=False, scenarios=scenarios)


def same_weights(a: Path, b: Path) -> None:
    from lain.marl.checkpoint import read_checkpoint
    wa, wb = read_checkpoint(a)["algo"]["actors"], read_checkpoint(b)["algo"]["actors"]
    for x, y in zip(wa, wb):
        for k in x:
            assert x[k].equal(y[k]), k


def checkpoint_update(path: Path) -> int:
    """The update a checkpoint was saved at; 0 while there is none (or it is being replaced)."""
    from lain.marl.checkpoint import CheckpointError, read_checkpoint
    try:
        return int(read_checkpoint(path)["update"])
    except CheckpointError:
        return 0
