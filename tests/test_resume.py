"""train(foreign=...): what a checkpoint already in out_dir does to a run.

"raise" (interactive use, the default) refuses another run's checkpoint and warns about one
written by other training code; "restart" (the pipeline, whose model outputs persist between
`dvc repro` runs) resumes only an interrupted run of the same run and code and starts over from
anything else. Same tiny FakeEnv settings as tests/test_marl.py.
"""
from __future__ import annotations

import importlib
import shutil
import warnings
from pathlib import Path

import pandas as pd
import pytest
import torch
import yaml

from lain.config import with_overrides
from lain.marl import CheckpointError, train, train_seeds
from lain.marl.checkpoint import read_checkpoint, save_checkpoint
from lain.marl.train import TRAINING_CODE, code_fingerprint, default_env_factory
from test_marl import base_params, tiny, weights  # noqa: F401 (fixture)

ROOT = Path(__file__).resolve().parents[1]


def _same_weights(a, b):
    for x, y in zip(weights(a), weights(b)):
        for k in x:
            assert torch.equal(x[k], y[k]), k


def _interrupted(method, params, seed, out, at_update=3):
    """A run stopped during update `at_update` (after the checkpoint of the update before)."""
    def flaky(update):
        if update == at_update:
            raise KeyboardInterrupt
        return default_env_factory(params, seed)(update)
    with pytest.raises(KeyboardInterrupt):
        train(method, params, seed, out, progress=False, make_env=flaky, foreign="restart")
    assert read_checkpoint(out / "checkpoint.pt")["update"] == at_update - 1


@pytest.mark.parametrize("method", ["happo", "dhappo"])
def test_restart_resumes_an_interrupted_run_to_the_same_weights(base_params, method, tmp_path,
                                                                capsys):
    params = tiny(base_params)
    full = train(method, params, 3, tmp_path / "full", progress=False)
    _interrupted(method, params, 3, tmp_path / "cut")
    capsys.readouterr()
    resumed = train(method, params, 3, tmp_path / "cut", progress=False,
                    foreign="restart")
    assert "resuming from update 2 of 4" in capsys.readouterr().out
    pd.testing.assert_frame_equal(full.curve(), resumed.curve())
    _same_weights(full.checkpoint, resumed.checkpoint)


def test_restart_discards_a_checkpoint_of_another_run(base_params, tmp_path, capsys):
    params = tiny(base_params)
    other = with_overrides(params, {"training.clip": 0.1})
    train("happo", other, 0, tmp_path / "r", progress=False)
    (tmp_path / "r" / "curve.csv").write_text("update\n1\n2\n3\n4\n5\n6\n7\n8\n9\n")
    capsys.readouterr()
    res = train("happo", params, 0, tmp_path / "r", progress=False,
                foreign="restart")
    note = capsys.readouterr().out.strip().splitlines()
    assert len(note) == 1 and "belongs to another run" in note[0] and "training.clip" in note[0]
    assert "starts over" in note[0]
    ref = train("happo", params, 0, tmp_path / "ref", progress=False)
    pd.testing.assert_frame_equal(res.curve(), ref.curve())    # its curve.csv went with it
    _same_weights(res.checkpoint, ref.checkpoint)
    # another method or seed in the same folder: the same
    train("dhappo", params, 0, tmp_path / "r", progress=False,
          foreign="restart")
    assert "method" in capsys.readouterr().out


def test_restart_discards_a_complete_or_longer_run(base_params, tmp_path, capsys):
    params = tiny(base_params)                                  # 4 updates
    ref = train("happo", params, 0, tmp_path / "ref", progress=False)
    # complete: dvc reruns a stage only when a dependency changed, so this one is stale
    train("happo", params, 0, tmp_path / "done", progress=False)
    capsys.readouterr()
    res = train("happo", params, 0, tmp_path / "done", progress=False,
                foreign="restart")
    assert "already at update 4 of the 4 asked for" in capsys.readouterr().out
    assert res.updates == 4
    pd.testing.assert_frame_equal(res.curve(), ref.curve())
    _same_weights(res.checkpoint, ref.checkpoint)
    # past the updates asked for
    train("happo", tiny(base_params, **{"training.total_env_steps": 6 * 4 * 6}), 0,
          tmp_path / "long", progress=False)
    res = train("happo", params, 0, tmp_path / "long", progress=False,
                foreign="restart")
    assert "already at update 6 of the 4 asked for" in capsys.readouterr().out
    assert res.updates == 4 and len(res.curve()) == 4
    _same_weights(res.checkpoint, ref.checkpoint)
    # finished at a shorter budget: not an interrupted run either (raise mode would extend it)
    train("happo", tiny(base_params, **{"training.total_env_steps": 48}), 0, tmp_path / "short",
          progress=False)
    res = train("happo", params, 0, tmp_path / "short", progress=False,
                foreign="restart")
    assert "a finished run (update 2 of its 2)" in capsys.readouterr().out
    pd.testing.assert_frame_equal(res.curve(), ref.curve())


def test_restart_discards_an_unreadable_checkpoint(base_params, tmp_path, capsys):
    (tmp_path / "checkpoint.pt").write_bytes(b"not a checkpoint")
    res = train("happo", tiny(base_params), 0, tmp_path, progress=False,
                foreign="restart")
    assert "not a readable checkpoint" in capsys.readouterr().out and res.updates == 4


def _with_other_code(path: Path) -> None:
    ck = read_checkpoint(path)
    ck.pop("format")
    save_checkpoint(path, {**ck, "code": "0" * 64})


def test_code_change_restarts_in_restart_mode_and_warns_in_raise_mode(base_params, tmp_path,
                                                                      capsys):
    params = tiny(base_params)
    full = train("happo", params, 0, tmp_path / "full", progress=False)
    assert read_checkpoint(full.checkpoint)["code"] == code_fingerprint()
    for mode in ("restart", "raise"):
        _interrupted("happo", params, 0, tmp_path / mode)
        _with_other_code(tmp_path / mode / "checkpoint.pt")
    capsys.readouterr()
    res = train("happo", params, 0, tmp_path / "restart", progress=False,
                foreign="restart")
    assert "written by other training code" in capsys.readouterr().out
    pd.testing.assert_frame_equal(res.curve(), full.curve())
    with pytest.warns(UserWarning, match="other training code"):
        res = train("happo", params, 0, tmp_path / "raise", progress=False,
                    foreign="raise")
    assert "resuming from update 2 of 4" in capsys.readouterr().out
    _same_weights(res.checkpoint, full.checkpoint)     # resumed: the code did not really change
    assert read_checkpoint(res.checkpoint)["code"] == code_fingerprint()


def test_raise_mode_is_unchanged(base_params, tmp_path):
    params = tiny(base_params, **{"training.total_env_steps": 24})
    train("happo", params, 0, tmp_path, progress=False)
    with pytest.raises(CheckpointError, match=r"training\.clip"):
        train("happo", with_overrides(params, {"training.clip": 0.1}), 0, tmp_path,
              progress=False)
    with pytest.raises(CheckpointError, match="method"):
        train("dhappo", params, 0, tmp_path, progress=False,
              foreign="raise")
    with warnings.catch_warnings():
        warnings.simplefilter("error")                 # same code: no warning
        res = train("happo", params, 0, tmp_path, progress=False)
    assert res.updates == 1
    with pytest.raises(ValueError, match="foreign"):
        train("happo", params, 0, tmp_path, progress=False, foreign="ignore")


def test_train_seeds_passes_foreign_through(base_params, tmp_path, monkeypatch):
    seen = []
    monkeypatch.setattr(importlib.import_module("lain.marl.train"), "train",
                        lambda *a, **k: seen.append(k.get("foreign")) or a[3])
    train_seeds("happo", tiny(base_params), [0, 1], tmp_path, workers=1, progress=False,
                foreign="restart")
    assert seen == ["restart", "restart"]


def test_train_seeds_side_by_side_restarts_over_a_foreign_checkpoint(base_params, tmp_path):
    params = with_overrides(tiny(base_params), {   # test_marl's side-by-side settings
        "scenario.n_uavs": 2, "scenario.slots": 4, "scenario.epoch_slots": 2,
        "training.n_envs": 2, "training.total_env_steps": 16})
    train("dhappo", with_overrides(params, {"training.clip": 0.1}), 0, tmp_path / "0",
          progress=False)
    with pytest.raises(CheckpointError, match=r"training\.clip"):
        train_seeds("dhappo", params, [0], tmp_path, workers=1, progress=False)
    side = train_seeds("dhappo", params, [0, 1], tmp_path, workers=2, progress=False,
                       foreign="restart")
    alone = train("dhappo", params, 0, tmp_path / "alone", progress=False)
    _same_weights(side[0].checkpoint, alone.checkpoint)


def test_the_pipeline_restarts_and_the_fingerprint_covers_what_dvc_tracks():
    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    assert "lain/marl/train.py" in TRAINING_CODE and "lain/env.py" in TRAINING_CODE
    for name in ("train", "train_fig4", "train_derived"):
        st = stages[name]
        assert "-p foreign restart" in " ".join(st["cmd"].split()), name
        code = sorted(d for d in st["deps"] if d == "lain" or d.startswith("lain/"))
        assert code == sorted(TRAINING_CODE), name
        model = [o for o in st["outs"] if isinstance(o, dict)]
        assert [next(iter(o.values())) for o in model] == [{"persist": True}], name


def _copy_repo(dst: Path) -> Path:
    """lain/ and the train notebook, what the fingerprint reads, in a folder of their own."""
    shutil.copytree(ROOT / "lain", dst / "lain", ignore=shutil.ignore_patterns("__pycache__"))
    (dst / "notebooks").mkdir()
    shutil.copy(ROOT / "notebooks" / "train.ipynb", dst / "notebooks")
    return dst


def test_the_fingerprint_moves_with_the_training_code_only(tmp_path):
    """A line added to a module training runs changes it; one added to a tool beside the
    learners that the train notebook does not import (lain/tools/study.py), or to lain/readme.py,
    does not."""
    root = _copy_repo(tmp_path)
    before = code_fingerprint(root)
    assert before == code_fingerprint(ROOT)
    for tool in ("lain/tools/study.py", "lain/readme.py"):
        assert tool not in TRAINING_CODE
        with open(root / tool, "a") as f:
            f.write("# a comment\n")
        assert code_fingerprint(root) == before, tool
    for used in ("lain/env.py", "lain/marl/happo.py"):
        text = (root / used).read_text()
        (root / used).write_text(text + "# a comment\n")
        assert code_fingerprint(root) != before, used
        (root / used).write_text(text)
    assert code_fingerprint(root) == before


def test_the_fingerprint_covers_every_lain_module_training_imports():
    """One update and a validation, as a run does them, in a fresh process; on a 10-slot
    scenario with small networks: which modules a run imports does not depend on its sizes."""
    import subprocess
    import sys
    code = ("import sys\n"
            "from lain.config import load_params, with_overrides\n"
            "from lain.experiments import setting_params, training_scenarios\n"
            "from lain.marl.train import Runner\n"
            "s = with_overrides(load_params('params.yaml', profile='smoke'), {\n"
            "    'scenario.slots': 10, 'scenario.epoch_slots': 5, 'training.n_envs': 1,\n"
            "    'training.hidden': 16, 'training.latent_dim': 4, 'training.minibatch_size': 8})\n"
            "p = setting_params(s, 'default')\n"
            "r = Runner('dhappo', p, 0, scenarios=training_scenarios(s, 'default'))\n"
            "ro, _ = r.collect(); r.learn(ro); r.validate()\n"
            "print(' '.join(sorted(m for m in sys.modules if m.startswith('lain'))))\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         check=True, timeout=300).stdout.split()
    covered = {".".join(Path(rel).with_suffix("").parts).removesuffix(".__init__")
               for rel in TRAINING_CODE}
    assert {"lain.marl.train", "lain.env", "lain.decisions"} <= set(out)
    assert set(out) <= covered, sorted(set(out) - covered)
