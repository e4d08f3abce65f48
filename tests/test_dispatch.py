"""python -m lain.dispatch: the plan on a tiny hand-made dvc.yaml (stale stages and what is
downstream of them, the order given to Dask, a failure stopping only its descendants), then the
smoke pipeline built once by plain `dvc repro` and once by a 2-worker LocalCluster in two
scratch copies: the same stages, the same out hashes, byte-identical figures and results."""
import hashlib
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from lain import dispatch
from conftest import _dvc, scratch_copy

BIN = Path(sys.executable).parent


def _env() -> dict:
    return {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ['PATH']}"}


def _dispatch(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "lain.dispatch", *args], cwd=cwd, env=_env(),
                          capture_output=True, text=True, timeout=1800)


# --- a tiny hand-made pipeline --------------------------------------------------------------

TINY = {"stages": {
    "a": {"cmd": "echo a > a.txt", "outs": ["a.txt"]},
    "b": {"cmd": "cat a.txt > b.txt", "deps": ["a.txt"], "outs": ["b.txt"]},
    "c": {"foreach": ["x", "y"],
          "do": {"cmd": "cat b.txt > c_${item}.txt", "deps": ["b.txt"],
                 "outs": ["c_${item}.txt"]}},
    "d": {"cmd": "cat c_x.txt c_y.txt > d.txt", "deps": ["c_x.txt", "c_y.txt"],
          "outs": ["d.txt"]},
    "e": {"cmd": "echo e > e.txt", "outs": ["e.txt"]},
}}


@pytest.fixture
def tiny(tmp_path):
    assert _dvc(tmp_path, "init", "--no-scm", "-q").returncode == 0
    assert _dvc(tmp_path, "config", "core.analytics", "false").returncode == 0
    (tmp_path / "dvc.yaml").write_text(yaml.safe_dump(TINY, sort_keys=False))
    run = _dvc(tmp_path, "repro")
    assert run.returncode == 0, run.stdout + run.stderr
    return tmp_path


def _edit_cmd(repo: Path, stage: str, cmd: str):
    spec = yaml.safe_load((repo / "dvc.yaml").read_text())
    spec["stages"][stage].get("do", spec["stages"][stage])["cmd"] = cmd
    (repo / "dvc.yaml").write_text(yaml.safe_dump(spec, sort_keys=False))


def test_plan_is_stale_stages_and_their_descendants_upstream_first(tiny):
    deps, stale = dispatch.read_graph(tiny)
    assert deps == {"a": [], "b": ["a"], "c@x": ["b"], "c@y": ["b"], "d": ["c@x", "c@y"],
                    "e": []}
    assert stale == set() and dispatch.plan(deps, stale).order == []
    _edit_cmd(tiny, "b", "cat a.txt a.txt > b.txt")
    deps, stale = dispatch.read_graph(tiny)
    assert stale == {"b"}            # dvc status lists the changed stage, not what is downstream
    p = dispatch.plan(deps, stale)
    assert p.order == ["b", "c@x", "c@y", "d"]
    assert p.upstream == {"b": [], "c@x": ["b"], "c@y": ["b"], "d": ["c@x", "c@y"]}
    # targets: only they and their upstream, as `dvc repro TARGETS`
    deps, stale = dispatch.read_graph(tiny, ["c@x"])
    assert set(deps) == {"a", "b", "c@x"}
    assert dispatch.plan(deps, stale).order == ["b", "c@x"]


def test_failure_stops_only_its_descendants(tiny):
    _edit_cmd(tiny, "c", "exit 3")                    # both c@x and c@y fail
    _edit_cmd(tiny, "e", "echo ee > e.txt")
    run = _dispatch(tiny, "--jobs", "2")
    assert run.returncode == 1, run.stdout + run.stderr
    assert "failed stages: c@x, c@y" in run.stderr or "failed stages: c@y, c@x" in run.stderr
    assert "not run (downstream of a failure): d" in run.stderr
    assert (tiny / "e.txt").read_text() == "ee\n"   # the independent stage finished
    _edit_cmd(tiny, "c", "cat b.txt > c_${item}.txt")
    run = _dispatch(tiny, "--jobs", "2")
    assert run.returncode == 0 and "dvc status: up to date" in run.stdout, run.stdout + run.stderr


def test_prune_lock_drops_only_the_records_of_stages_gone_from_dvc_yaml(tiny):
    before = yaml.safe_load((tiny / "dvc.lock").read_text())["stages"]
    assert set(before) == {"a", "b", "c@x", "c@y", "d", "e"}
    spec = yaml.safe_load((tiny / "dvc.yaml").read_text())
    del spec["stages"]["e"]                                       # a stage removed
    spec["stages"]["c"]["foreach"] = ["x"]                        # a matrix entry dropped
    spec["stages"]["d"]["deps"] = ["c_x.txt"]
    spec["stages"]["d"]["cmd"] = "cat c_x.txt > d.txt"
    (tiny / "dvc.yaml").write_text(yaml.safe_dump(spec, sort_keys=False))
    assert sorted(dispatch.prune_lock(tiny)) == ["c@y", "e"]
    after = yaml.safe_load((tiny / "dvc.lock").read_text())["stages"]
    assert after == {k: v for k, v in before.items() if k not in ("c@y", "e")}
    assert dispatch.prune_lock(tiny) == []                        # nothing more to remove
    deps, stale = dispatch.read_graph(tiny)
    assert stale == {"d"}                 # only the stage whose command changed; the kept
    run = _dispatch(tiny, "--jobs", "2", "--prune-lock")          # records still match
    assert run.returncode == 0, run.stdout + run.stderr
    assert "dvc.lock: 0 records" in run.stdout and "dvc status: up to date" in run.stdout


# --- the smoke pipeline: sequential vs 2 workers ----------------------------------------------

def _digests(work: Path) -> dict[str, str]:
    files = [p for p in (work / "figures").rglob("*") if p.suffix in (".pdf", ".png", ".md")]
    files += [p for p in (work / "results").rglob("*.csv")]
    return {str(p.relative_to(work)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(files)}


def _out_hashes(work: Path) -> dict[str, dict[str, str]]:
    """dvc.lock's out hashes per stage, but for the executed notebooks (runs/*.ipynb): no two
    runs, sequential or not, give the same bytes (papermill's start times and durations, random
    cell ids, tqdm widget ids and rates in their outputs); what they compute is compared as the
    figures and results."""
    lock = yaml.safe_load((work / "dvc.lock").read_text())["stages"]
    return {name: {o["path"]: o.get("md5") for o in stage.get("outs", [])
                   if not o["path"].endswith(".ipynb")}
            for name, stage in lock.items()}


@pytest.fixture(scope="module")
def builds(smoke_build, tmp_path_factory):
    seq, run = smoke_build                             # plain `dvc repro` (tests/test_pipeline.py)
    par = scratch_copy(tmp_path_factory.mktemp("dispatch"))
    t1 = time.perf_counter()
    disp = _dispatch(par, "--jobs", "2")
    t2 = time.perf_counter()
    assert disp.returncode == 0, disp.stdout[-3000:] + disp.stderr[-3000:]
    print(f"\nsmoke: lain.dispatch --jobs 2 {t2 - t1:.1f} s")
    print(disp.stdout)
    return seq, par, run, disp


def test_dispatch_runs_the_same_stages(builds):
    seq, par, run, disp = builds
    ran = {line.split("'")[1] for line in run.stdout.splitlines()
           if line.startswith("Running stage")}
    dispatched = {line.split("] ", 1)[1].split()[0] for line in disp.stdout.splitlines()
                  if line.startswith("[") and "(up to date)" not in line}
    assert ran == dispatched == set(_out_hashes(seq))
    assert "dvc status: up to date" in disp.stdout


def test_dispatch_gives_the_same_outputs_byte_for_byte(builds):
    seq, par, _, _ = builds
    assert _out_hashes(par) == _out_hashes(seq)
    digests = _digests(seq)
    assert any(f.endswith(".pdf") for f in digests) and any(f.endswith(".csv") for f in digests)
    assert _digests(par) == digests


def test_second_dispatch_does_nothing(builds):
    _, par, _, _ = builds
    again = _dispatch(par, "--jobs", "2")
    assert again.returncode == 0, again.stdout + again.stderr
    assert again.stdout.startswith("0 of "), again.stdout
