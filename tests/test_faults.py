"""Faults a user meets, on the smoke pipeline (tests/conftest.py): the disk filling up under a
train stage, and a damaged file in the workspace or in DVC's cache. (A partly pushed remote:
tests/test_dvc_workflow.py; each writer on a full disk: tests/test_atomic.py.)"""
import json
import os
import shutil
import subprocess
import time
from pathlib import Path

import pytest

from conftest import (BIN, STAGE, STAGE_UPDATES, _dvc, _env, changed_stages, checkpoint_update,
                      dvc_object, fill, lock_md5, lock_outs, longer_stage, printed, ran_stages,
                      same_weights, scratch_copy, sha)


def _outputs(work: Path) -> dict[str, str]:
    """The figures and results, by path: what a damaged input must never reach."""
    files = sorted([*(work / "figures").iterdir(), *(work / "results").rglob("*.csv")])
    return {str(p.relative_to(work)): sha(p) for p in files}


# --- a full disk ------------------------------------------------------------------------------

@pytest.mark.xdist_group("train-stage")   # shares stage_reference with test_dvc_workflow.py
def test_a_full_disk_stops_the_train_stage_naming_it_and_the_rerun_continues(
        tmpfs, tmp_path, stage_reference):
    """The project on a real, small file system; once the stage has saved update 2, the rest of
    the file system is taken. The stage fails saying so (the disk, the file, how much), leaves
    no temporary behind and its last checkpoint readable; with the space freed, `dvc repro`
    resumes from that checkpoint and ends with exactly the uninterrupted run's weights and
    curve."""
    fs = tmpfs("64m")
    work = scratch_copy(fs / "work", edit=longer_stage)
    ckpt = work / "models" / "happo" / "default" / "0" / "checkpoint.pt"
    log = tmp_path / "first.log"
    with open(log, "w") as out:
        first = subprocess.Popen([str(BIN / "dvc"), "repro", STAGE], cwd=work, env=_env(),
                                 stdout=out, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 600
        while checkpoint_update(ckpt) < 2:
            assert first.poll() is None, log.read_text()[-3000:]
            assert time.monotonic() < deadline, "no checkpoint at update 2 in time"
            time.sleep(0.05)
        filler = fill(fs, leave=64 * 1024)                  # less than one checkpoint
        assert first.wait(timeout=600) != 0, log.read_text()[-3000:]
    said = log.read_text()
    assert f"failed to reproduce '{STAGE}'" in said, said[-3000:]
    rel = "models/happo/default/0/checkpoint.pt"
    assert f"stage {STAGE}: disk full: could not write {rel} (" in said, said[-3000:]
    assert " bytes; " in said and " bytes free" in said
    stopped = checkpoint_update(ckpt)
    assert 2 <= stopped < STAGE_UPDATES
    assert not [p for p in work.rglob("*") if p.name.endswith(".tmp")]

    filler.unlink()
    again = _dvc(work, "repro", STAGE)
    assert again.returncode == 0, again.stdout[-3000:] + again.stderr[-3000:]
    said = printed(work / "runs" / "train" / "happo-default-0.ipynb")
    assert f"resuming from update {stopped} of {STAGE_UPDATES}" in said, said[-2000:]
    _, ref = stage_reference
    same_weights(ckpt, ref.checkpoint)
    assert (ckpt.parent / "curve.csv").read_text() == ref.curve_csv.read_text()


# --- a damaged file ---------------------------------------------------------------------------

def _flip_a_byte(path: Path, keep_mtime: bool = False) -> None:
    st = path.stat()
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.chmod(0o644)                                    # DVC's cache files are read-only
    path.write_bytes(bytes(data))
    if keep_mtime:                                       # as bit rot would: DVC can't see it
        os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))


def test_a_results_file_with_a_changed_byte_is_restored_before_a_figure_reads_it(
        smoke, smoke_build):
    csv = "results/fig6/fig6_1.1.csv"
    _flip_a_byte(smoke / csv)
    assert {"evaluate@fig6-1.1", "fig@fig6"} <= changed_stages(smoke)     # DVC's checksums
    run = _dvc(smoke, "repro")
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert "fig@fig6" not in ran_stages(run.stdout)      # nothing drawn from the damaged file
    assert _outputs(smoke) == _outputs(smoke_build.path)
    assert lock_outs(smoke) == lock_outs(smoke_build.path)


def test_a_damaged_file_in_the_cache_is_not_checked_out_into_a_figure(smoke, smoke_build):
    """The cache's copy of a cached output damaged and the workspace's removed (here a file of
    the params stage's runs/resolved, which every stage reads; the results are in git, not the
    cache): DVC checks the object against its name before using it (to restore the stage from
    its run cache), finds it damaged, reruns the stage and stores a good copy; what reads it
    is unchanged and does not rerun."""
    rel = "runs/resolved/points/fig7-18000000.json"
    listing = json.loads(dvc_object(smoke / ".dvc" / "cache",
                                    lock_md5(smoke, "params", "runs/resolved")).read_text())
    md5 = next(e["md5"] for e in listing if e["relpath"] == "points/fig7-18000000.json")
    obj = dvc_object(smoke / ".dvc" / "cache", md5)
    _flip_a_byte(obj)
    shutil.rmtree(smoke / "runs" / "resolved")
    assert "params" in changed_stages(smoke)
    run = _dvc(smoke, "repro")
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert "params" in ran_stages(run.stdout)
    assert "evaluate@fig7-18000000" not in ran_stages(run.stdout)
    assert _outputs(smoke) == _outputs(smoke_build.path)
    assert sha(obj) == sha(smoke_build.path / rel)


def test_a_truncated_checkpoint_reruns_its_train_stage(smoke, smoke_build):
    """DVC sees the changed size; the train stage reruns, the checkpoint's own check finds it
    unreadable, and the run starts over, to the same bytes (nothing downstream reruns): plain
    `dvc repro` retrains D-HAPPO to what the dispatcher's worker trained."""
    rel = "models/dhappo/fig5_2/0/checkpoint.pt"
    data = (smoke / rel).read_bytes()
    (smoke / rel).write_bytes(data[:len(data) // 2])
    assert "train@dhappo-fig5_2-0" in changed_stages(smoke)
    run = _dvc(smoke, "repro")                 # plain dvc: the dispatcher made the build
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert ran_stages(run.stdout) == {"train@dhappo-fig5_2-0"}
    said = printed(smoke / "runs/train/dhappo-fig5_2-0.ipynb")
    assert "not a readable checkpoint" in said and "starts over" in said, said[-2000:]
    assert sha(smoke / rel) == sha(smoke_build.path / rel)
    assert _outputs(smoke) == _outputs(smoke_build.path)


def test_a_checkpoint_damaged_unseen_by_dvc_stops_the_stage_that_reads_it(smoke, smoke_build):
    """A byte of a checkpoint changed with its time stamp kept (bit rot): DVC, which knows a
    file by its size and time, sees nothing; the evaluate stage that plays it stops at the
    checkpoint's own digest, naming the file, and writes no results."""
    rel = "models/happo/default/0/checkpoint.pt"
    assert changed_stages(smoke) == set()       # DVC has hashed the copy's files (new inodes)
    _flip_a_byte(smoke / rel, keep_mtime=True)
    assert changed_stages(smoke) == set()
    csv = "results/fig7/fig7_18000000.csv"
    run = _dvc(smoke, "repro", "--single-item", "--force", "evaluate@fig7-18000000")
    said = run.stdout + run.stderr
    assert run.returncode != 0, said[-3000:]
    assert "failed to reproduce 'evaluate@fig7-18000000'" in said, said[-3000:]
    assert f"{rel}: damaged" in said, said[-3000:]
    assert not (smoke / csv).exists()           # dvc removed the stale output before the run
