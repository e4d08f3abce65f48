"""DVC used directly, in scratch copies of the project (as tests/test_pipeline.py does):

- trained models pushed to a remote are pulled into a fresh clone, and nothing retrains there;
- an interrupted train stage resumes from its last checkpoint when `dvc repro` runs again, to
  the weights an uninterrupted run reaches;
- after a sweep edit, plain `dvc repro` (without `make repro`, which rewrites profile.yaml)
  stops at its first stage, saying what changed, with profile.yaml rewritten; a second
  `dvc repro` builds the edited grid.
"""
import hashlib
import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
import torch
import yaml

from conftest import BIN, _dvc, copy_project, scratch_copy

STAGE = "train@happo-default-0"          # the smallest train stage of the smoke profile


def _env() -> dict:
    return {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ['PATH']}"}


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _same_weights(a: Path, b: Path) -> None:
    wa = torch.load(a, weights_only=True)["algo"]["actors"]
    wb = torch.load(b, weights_only=True)["algo"]["actors"]
    for x, y in zip(wa, wb):
        for k in x:
            assert torch.equal(x[k], y[k]), k


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    work = scratch_copy(tmp_path_factory.mktemp("workflow"))
    run = _dvc(work, "repro")
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    return work


def test_pushed_models_pull_into_a_fresh_clone_and_nothing_retrains(smoke, tmp_path):
    remote = tmp_path / "remote"
    assert _dvc(smoke, "remote", "add", "-d", "shared", str(remote)).returncode == 0
    push = _dvc(smoke, "push")
    assert push.returncode == 0, push.stdout[-2000:] + push.stderr[-2000:]
    # what a fresh git clone of A has: the tracked files (dvc.lock, the figures and .dvc/config,
    # the remote included), no cache, models, results or executed notebooks
    clone = copy_project(tmp_path / "clone", src=smoke)
    assert (clone / "dvc.lock").read_text() == (smoke / "dvc.lock").read_text()
    assert "shared" in (clone / ".dvc" / "config").read_text()
    for absent in (".dvc/cache", "models", "runs/resolved", "results/fig7", "runs/fig7.ipynb"):
        assert not (clone / absent).exists(), absent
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
    assert _sha(clone / ckpt) == _sha(smoke / ckpt)


def test_interrupted_train_stage_resumes_from_its_checkpoint(tmp_path):
    # 10 updates of the smoke profile's 400 env-steps (~5 s each, validation included): long
    # enough that Ctrl-C lands mid-run (on SIGINT papermill shuts the kernel down, gracefully
    # first: a run with only seconds left may finish meanwhile)
    steps = 4000
    # the stage trains the six-UAV policy, over several settings: experiments.shared_env_steps
    edit = "    experiments.shared_env_steps: 800\n"
    work = scratch_copy(tmp_path / "work", edit=lambda text: (
        text.replace(edit, f"    experiments.shared_env_steps: {steps}\n", 1) if edit in text
        else pytest.fail(f"params.yaml's smoke profile has no line {edit!r}")))
    assert STAGE in _dvc(work, "stage", "list").stdout
    from lain.config import load_params
    from lain.experiments import policy_params, training_scenarios
    from lain.marl.checkpoint import CheckpointError, read_checkpoint
    smoke = load_params(work / "params.yaml", profile="smoke")
    params, scenarios = policy_params(smoke, "default"), training_scenarios(smoke, "default")
    assert params.training.total_env_steps == steps
    n_updates = steps // (params.training.n_envs * params.scenario.slots)
    assert n_updates == 10 and params.training.checkpoint_every_updates == 1

    ckpt = work / "models" / "happo" / "default" / "0" / "checkpoint.pt"
    log = open(tmp_path / "first.log", "w")
    first = subprocess.Popen([str(BIN / "dvc"), "repro", STAGE], cwd=work, env=_env(),
                             stdout=log, stderr=subprocess.STDOUT, start_new_session=True)

    def update() -> int:
        try:
            return int(read_checkpoint(ckpt)["update"])
        except CheckpointError:
            return 0
    deadline = time.monotonic() + 600
    while update() < 2:
        assert first.poll() is None, (tmp_path / "first.log").read_text()[-3000:]
        assert time.monotonic() < deadline, "no checkpoint at update 2 in time"
        time.sleep(0.5)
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
    stopped = update()
    time.sleep(3)
    assert update() == stopped, "training went on after dvc was interrupted"
    assert 2 <= stopped < n_updates

    again = _dvc(work, "repro", STAGE)
    assert again.returncode == 0, again.stdout[-3000:] + again.stderr[-3000:]
    assert f"Running stage '{STAGE}'" in again.stdout
    nb = json.loads((work / "runs" / "train" / "happo-default-0.ipynb").read_text())
    printed = "".join("".join(o.get("text", "")) for c in nb["cells"] if c["cell_type"] == "code"
                      for o in c.get("outputs", []))
    assert f"resuming from update {stopped} of {n_updates}" in printed, printed[-2000:]
    final = read_checkpoint(ckpt)
    # the curve: the untrained policy's validation, then one row per update
    assert final["update"] == n_updates and len(final["curve"]) == n_updates + 1

    from lain.marl import train
    ref = train("happo", params, 0, tmp_path / "uninterrupted", progress=False,
                scenarios=scenarios)                           # as the stage trains it
    assert ref.updates == n_updates
    _same_weights(ckpt, ref.checkpoint)
    assert (work / "models/happo/default/0/curve.csv").read_text() == ref.curve_csv.read_text()


def test_a_sweep_edit_stops_plain_dvc_repro_until_profile_yaml_is_updated(smoke):
    params, profile = smoke / "params.yaml", smoke / "profile.yaml"
    good, good_profile = params.read_text(), profile.read_text()
    fig7 = _sha(smoke / "figures" / "fig7.png")
    try:
        assert "    sweeps.fig7.values: [1.8e7]\n" in good
        params.write_text(good.replace("    sweeps.fig7.values: [1.8e7]\n",
                                       "    sweeps.fig7.values: [1.4e7, 1.8e7]\n"))
        start = time.monotonic()
        run = _dvc(smoke, "repro")
        said = run.stdout + run.stderr
        assert run.returncode != 0, said[-3000:]
        assert "settings added: fig7_14000000" in run.stderr, said[-3000:]
        assert ("profile.yaml has been updated; run `dvc repro` again (or `make repro`"
                in run.stderr), said[-3000:]
        assert "Running stage 'params'" in run.stdout and run.stdout.count("Running stage") == 1
        assert time.monotonic() - start < 120                          # it stops at once
        from lain.experiments import profile_content
        assert yaml.safe_load(profile.read_text()) == profile_content("smoke", params)
        assert "fig7_14000000" in yaml.safe_load(profile.read_text())["settings"]
        assert _sha(smoke / "figures" / "fig7.png") == fig7           # nothing redrawn

        second = _dvc(smoke, "repro")
        assert second.returncode == 0, second.stdout[-3000:] + second.stderr[-3000:]
        # one policy per UAV count: the six-UAV policy is retrained over the new bandwidth too
        for stage in ("train@happo-default-0", "train@dhappo-default-0",
                      "evaluate@fig7-14000000", "fig@fig7"):
            assert f"Running stage '{stage}'" in second.stdout, stage
        assert (smoke / "results" / "fig7" / "fig7_14000000.csv").exists()
        assert _dvc(smoke, "repro").stdout.count("Running stage") == 0
    finally:
        params.write_text(good)
        profile.write_text(good_profile)
