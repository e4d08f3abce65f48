"""DVC used directly, in copies of the session's smoke build (tests/conftest.py):

- trained models pushed to a remote are pulled into a fresh clone, and nothing retrains there;
- from a partly pushed remote (a push cut off part way), a fresh clone pulls what is there and
  `dvc repro` reruns only the stages whose outputs were missing, to the same figures;
- an interrupted train stage resumes from its last checkpoint when `dvc repro` runs again, to
  the weights an uninterrupted run reaches;
- after a sweep edit, plain `dvc repro` (without `make repro`, which rewrites profile.yaml)
  stops at its first stage, saying what changed, with profile.yaml rewritten; a second
  `dvc repro` builds the edited grid.
"""
import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
import yaml

from lain.runstatus import RECORD

from conftest import (BIN, STAGE, STAGE_UPDATES, _dvc, _env, checkpoint_update, copy_project,
                      dvc_object, lock_md5, lock_outs, longer_stage, printed, ran_stages,
                      same_weights, scratch_copy, sha)


def _figures(work: Path) -> dict[str, str]:
    """The figures the stages write, by name; not the dispatcher's run record (plain `dvc
    repro` writes none, and it carries the times of the run)."""
    return {p.name: sha(p) for p in sorted((work / "figures").iterdir())
            if p.name != RECORD.name}


def _push(work: Path, remote: Path) -> None:
    assert _dvc(work, "remote", "add", "-d", "shared", str(remote)).returncode == 0
    push = _dvc(work, "push")
    assert push.returncode == 0, push.stdout[-2000:] + push.stderr[-2000:]


def test_pushed_models_pull_into_a_fresh_clone_and_nothing_retrains(smoke, tmp_path):
    _push(smoke, tmp_path / "remote")
    # what a fresh git clone of A has: the tracked files (dvc.lock, the figures, the results
    # and curves, .dvc/config with the remote), no cache, models or executed notebooks
    clone = copy_project(tmp_path / "clone", src=smoke)
    assert (clone / "dvc.lock").read_text() == (smoke / "dvc.lock").read_text()
    assert "shared" in (clone / ".dvc" / "config").read_text()
    for absent in (".dvc/cache", "models", "runs/resolved", "runs/fig7.ipynb"):
        assert not (clone / absent).exists(), absent
    assert (clone / "results" / "fig7").is_dir() and (clone / "results" / "curves").is_dir()
    assert "changed outs" in _dvc(clone, "status").stdout
    pull = _dvc(clone, "pull")
    assert pull.returncode == 0, pull.stdout[-2000:] + pull.stderr[-2000:]
    status = _dvc(clone, "status")
    assert status.returncode == 0 and "up to date" in status.stdout.lower(), status.stdout
    repro = _dvc(clone, "repro")
    assert repro.returncode == 0, repro.stdout[-2000:] + repro.stderr[-2000:]
    assert "Running stage" not in repro.stdout and "up to date" in repro.stdout.lower(), \
        repro.stdout
    ckpt = Path("models/dhappo/default/0/checkpoint.pt")
    assert sha(clone / ckpt) == sha(smoke / ckpt)


@pytest.mark.slow(stages=2)
def test_a_partly_pushed_remote_pulls_what_it_has_and_repro_reruns_only_the_rest(
        smoke, smoke_build, tmp_path):
    """A `dvc push` cut off part way leaves some objects out of the remote: here the checkpoint
    of one train stage's model folder (its curve.csv and folder listing did arrive) and one
    evaluate point's executed notebook (its results are in git). A fresh clone's `dvc pull` fetches the rest and says what failed
    (and, failing, checks nothing out); `dvc checkout` puts what arrived in place and names the
    outputs it lacks; `dvc repro` then reruns exactly those two stages (training is
    deterministic, so the model and results come back byte for byte and nothing downstream
    reruns) and the figures are the full run's."""
    remote = tmp_path / "remote"
    _push(smoke, remote)
    model = lock_md5(smoke, "train@happo-fig5_2-0", "models/happo/fig5_2/0")
    assert model.endswith(".dir")                             # the folder's listing
    listing = json.loads(dvc_object(remote, model).read_text())
    ckpt = next(e["md5"] for e in listing if e["relpath"] == "checkpoint.pt")
    for md5 in (ckpt, lock_md5(smoke, "evaluate@fig6-1.1", "runs/evaluate/fig6-1.1.ipynb")):
        dvc_object(remote, md5).unlink()

    clone = copy_project(tmp_path / "clone", src=smoke)
    pull = _dvc(clone, "pull")
    said = pull.stdout + pull.stderr
    assert pull.returncode != 0, said[-3000:]
    assert "failed to pull data from the cloud" in said and "2 files failed" in said, said[-3000:]
    assert not (clone / "models").exists()      # a failed pull checks nothing out (DVC's way)
    checkout = _dvc(clone, "checkout")          # everything that did arrive; names the rest
    said = checkout.stdout + checkout.stderr
    assert "Checkout failed for following targets:\n" in said, said[-3000:]
    named = said.split("Checkout failed for following targets:\n")[1].split("Is your cache")[0]
    assert set(named.split()) == {"models/happo/fig5_2/0", "runs/evaluate/fig6-1.1.ipynb"}, said
    assert (clone / "models/dhappo/fig5_2/0/checkpoint.pt").is_file()
    assert not (clone / "runs/evaluate/fig6-1.1.ipynb").exists()

    repro = _dvc(clone, "repro")
    assert repro.returncode == 0, repro.stdout[-3000:] + repro.stderr[-3000:]
    assert ran_stages(repro.stdout) == {"train@happo-fig5_2-0", "evaluate@fig6-1.1"}
    assert lock_outs(clone) == lock_outs(smoke_build.path)
    assert _figures(clone) == _figures(smoke_build.path)
    assert _dvc(clone, "status").stdout.strip() == "Data and pipelines are up to date."


# Loaded by the first run's processes (PYTHONPATH): once lain.marl.train is imported, a run that
# has saved its checkpoint of update HELD waits there until it is stopped. The interrupt then
# lands at that update, however loaded the machine: a run is never finished by the time the
# signal arrives, and the test waits on no clock.
_HOLD = """
import os, sys, time
import importlib.util

HELD = int(os.environ["LAIN_TEST_HOLD_AFTER_UPDATE"])


class HoldAfterUpdate:
    def find_spec(self, name, path, target=None):
        if name != "lain.marl.train":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        run_module = spec.loader.exec_module

        def exec_module(module):
            run_module(module)
            save = module.Runner.save

            def save_then_hold(runner, path):
                out = save(runner, path)
                while runner.update_idx == HELD:
                    time.sleep(0.5)
                return out
            module.Runner.save = save_then_hold
        spec.loader.exec_module = exec_module
        return spec


sys.meta_path.insert(0, HoldAfterUpdate())
"""


@pytest.mark.xdist_group("train-stage")            # shares stage_reference with test_faults.py
def test_interrupted_train_stage_resumes_from_its_checkpoint(tmp_path, stage_reference):
    # The first run holds after update 2's checkpoint (_HOLD) until Ctrl-C stops it; the second
    # runs as any `dvc repro` does.
    work = scratch_copy(tmp_path / "work", edit=longer_stage)
    assert STAGE in _dvc(work, "stage", "list").stdout
    n_updates = STAGE_UPDATES
    hook = tmp_path / "hold"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(_HOLD)
    held = {**_env(), "PYTHONPATH": str(hook), "LAIN_TEST_HOLD_AFTER_UPDATE": "2"}

    ckpt = work / "models" / "happo" / "default" / "0" / "checkpoint.pt"
    log = open(tmp_path / "first.log", "w")
    first = subprocess.Popen([str(BIN / "dvc"), "repro", STAGE], cwd=work, env=held,
                             stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    deadline = time.monotonic() + 600
    while checkpoint_update(ckpt) < 2:
        assert first.poll() is None, (tmp_path / "first.log").read_text()[-3000:]
        assert time.monotonic() < deadline, "no checkpoint at update 2 in time"
        time.sleep(0.2)
    os.killpg(first.pid, signal.SIGINT)                  # Ctrl-C in the terminal
    # On SIGINT papermill asks its kernel (in a session of its own) to shut down gracefully,
    # which a busy kernel may honour only after the cell: kill it too, as a crash would.
    for pid in os.listdir("/proc"):
        try:
            if (pid.isdigit() and b"ipykernel_launcher" in Path(f"/proc/{pid}/cmdline").read_bytes()
                    and Path(os.readlink(f"/proc/{pid}/cwd")).resolve() == work.resolve()):
                os.kill(int(pid), signal.SIGKILL)
        except OSError:
            pass
    try:
        assert first.wait(timeout=120) != 0
    finally:
        if first.poll() is None:
            os.killpg(first.pid, signal.SIGKILL)
        log.close()
    stopped = checkpoint_update(ckpt)
    assert stopped == 2 < n_updates

    again = _dvc(work, "repro", STAGE)
    assert again.returncode == 0, again.stdout[-3000:] + again.stderr[-3000:]
    assert f"Running stage '{STAGE}'" in again.stdout
    said = printed(work / "runs" / "train" / "happo-default-0.ipynb")
    assert f"resuming from update {stopped} of {n_updates}" in said, said[-2000:]
    from lain.marl.checkpoint import read_checkpoint
    final = read_checkpoint(ckpt)
    # the curve: the untrained policy's validation, then one row per update
    assert final["update"] == n_updates and len(final["curve"]) == n_updates + 1
    _, ref = stage_reference
    assert ref.updates == n_updates
    same_weights(ckpt, ref.checkpoint)
    assert (work / "models/happo/default/0/curve.csv").read_text() == ref.curve_csv.read_text()


@pytest.mark.slow(stages=8)
def test_a_sweep_edit_stops_plain_dvc_repro_until_profile_yaml_is_updated(smoke):
    """A UAV count added to Fig. 5: the cheapest edit that adds stages (a policy of its own, of
    four UAVs; a task size or bandwidth would retrain the six-UAV policy over it, which
    test_pipeline.py's test_one_changed_sweep_value_reruns_only_what_depends_on_it checks from
    `dvc status`, the plan dvc then follows)."""
    params, profile = smoke / "params.yaml", smoke / "profile.yaml"
    good, good_profile = params.read_text(), profile.read_text()
    fig5 = sha(smoke / "figures" / "fig5.png")
    try:
        assert "    sweeps.fig5.values: [2, 6]\n" in good
        params.write_text(good.replace("    sweeps.fig5.values: [2, 6]\n",
                                       "    sweeps.fig5.values: [2, 4, 6]\n"))
        start = time.monotonic()
        run = _dvc(smoke, "repro")
        said = run.stdout + run.stderr
        assert run.returncode != 0, said[-3000:]
        assert "settings added: fig5_4" in run.stderr, said[-3000:]
        assert ("profile.yaml has been updated; run `dvc repro` again (or `make repro`"
                in run.stderr), said[-3000:]
        assert "Running stage 'params'" in run.stdout and run.stdout.count("Running stage") == 1
        assert time.monotonic() - start < 120                          # it stops at once
        from lain.experiments import profile_content
        assert yaml.safe_load(profile.read_text()) == profile_content("smoke", params)
        assert "fig5_4" in yaml.safe_load(profile.read_text())["settings"]
        assert sha(smoke / "figures" / "fig5.png") == fig5           # nothing redrawn

        second = _dvc(smoke, "repro")
        assert second.returncode == 0, second.stdout[-3000:] + second.stderr[-3000:]
        ran = ran_stages(second.stdout)
        # one policy per UAV count: the new count's own, and no other policy, is trained
        assert {"train@happo-fig5_4-0", "train@dhappo-fig5_4-0", "evaluate@fig5-4",
                "fig@fig5"} <= ran, sorted(ran)
        assert not {s for s in ran if s.startswith("train") and "fig5_4" not in s}, sorted(ran)
        assert (smoke / "results" / "fig5" / "fig5_4.csv").exists()
        assert _dvc(smoke, "repro").stdout.count("Running stage") == 0
    finally:
        params.write_text(good)
        profile.write_text(good_profile)
