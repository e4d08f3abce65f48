"""python -m lain.dispatch: the plan on a tiny hand-made dvc.yaml (stale stages and what is
downstream of them, the order given to Dask, a failure stopping only its descendants), then the
smoke pipeline as the session's build made it (a 2-worker LocalCluster, tests/conftest.py):
every stage run once, and plain `dvc repro` (JOBS=1) rebuilding a train -> evaluate -> figure
chain of it to the same out hashes and byte-identical figures and results."""
import hashlib
import json
import shutil
from pathlib import Path

import pytest
import yaml

from lain import dispatch
from conftest import _dvc, changed_stages, lock_outs, ran_stages
from conftest import dispatch as _dispatch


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


# --- the smoke pipeline: the dispatcher's build, and plain `dvc repro` on part of it ---------

def _digests(work: Path) -> dict[str, str]:
    files = [p for p in (work / "figures").rglob("*") if p.suffix in (".pdf", ".png", ".md")]
    files += [p for p in (work / "results").rglob("*.csv")]
    return {str(p.relative_to(work)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(files)}


def test_dispatch_runs_every_stage_once(smoke_build):
    lock = yaml.safe_load((smoke_build.path / "dvc.lock").read_text())["stages"]
    lines = [line.split("] ", 1)[1].split()[0] for line in smoke_build.log.splitlines()
             if line.startswith("[")]
    assert sorted(lines) == sorted(set(lines)) == sorted(lock)        # each once, all recorded
    assert not any("(up to date)" in line for line in smoke_build.log.splitlines())
    assert smoke_build.log.startswith(f"{len(lock)} of {len(lock)} stages to run")
    assert "dvc status: up to date" in smoke_build.log
    record = json.loads((smoke_build.path / "figures" / "run.json").read_text())
    assert [sorted(s["stages"]) for s in record["sittings"]] == [sorted(lock)]  # the run record
    # has each stage, in one sitting
    assert record["profile"] == "smoke" and record["sittings"][0]["jobs"] == 2


# The smallest chain with each kind of stage the dispatcher runs on a worker: the two-UAV HAPPO
# policy's train stage, the evaluate point that plays it, its figure. (D-HAPPO's train stage is
# rebuilt by plain `dvc repro` in tests/test_faults.py, test_a_truncated_checkpoint_...; the
# heuristics' figures in tests/test_pipeline.py, test_figures_and_results_are_byte_...)
CHAIN = {"train@happo-fig5_2-0", "evaluate@fig5-2", "fig@fig5"}
CHAIN_OUTS = ("models/happo/fig5_2", "results/fig5/fig5_2.csv", "figures/fig5.pdf",
              "figures/fig5.png")


@pytest.mark.slow(stages=3)
def test_plain_dvc_repro_gives_the_dispatchers_outputs_byte_for_byte(smoke, smoke_build):
    """JOBS=1 against the dispatcher: the chain's outputs removed, with the cached copy of its
    results and DVC's run cache (from either dvc would restore them instead of running the
    stages; the models are persistent outputs, never restored), plain `dvc repro` reruns
    exactly the chain, and every out hash of dvc.lock and every figure and result is the
    dispatcher's again. A chain is enough: each stage computes alone from its deps, the
    dispatcher only orders them (test_plan_is_stale_stages_and_their_descendants_upstream_first)."""
    for out in CHAIN_OUTS:
        path = smoke / out
        shutil.rmtree(path) if path.is_dir() else path.unlink()
    shutil.rmtree(smoke / ".dvc" / "cache" / "runs")      # results are not cached: no object
    # report and curves read results/ and models/happo: unchanged once the chain is rebuilt
    assert changed_stages(smoke) == CHAIN | {"report", "curves"}
    #                                                      once the chain is rebuilt
    run = _dvc(smoke, "repro")
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert ran_stages(run.stdout) == CHAIN
    assert lock_outs(smoke) == lock_outs(smoke_build.path)
    digests = _digests(smoke_build.path)
    assert any(f.endswith(".pdf") for f in digests) and any(f.endswith(".csv") for f in digests)
    assert _digests(smoke) == digests


def test_second_dispatch_does_nothing(smoke):
    again = _dispatch(smoke, "--jobs", "2")
    assert again.returncode == 0, again.stdout + again.stderr
    assert again.stdout.startswith("0 of "), again.stdout
