"""The budget study: train(keep=...) and its kept checkpoints, the study's grid
(lain.experiments.budget_keep, budget_params) and its claims rows (lain.claims.budget_claims).

A kept checkpoint is what a run of that budget would have ended with: every update's training
episodes come from (seed, update) alone and validation draws no random number of the run, so
the first k updates of a longer run are the k updates of a shorter one. Same tiny settings on the
real simulator as tests/test_marl.py.
"""
from __future__ import annotations

import shutil

import pandas as pd
import pytest
import torch

from lain import claims as cl
from lain.config import learner_params, load_params, with_overrides
from lain.experiments import (FIG4_DEFAULT, budget_base_updates, budget_keep, budget_params,
                              variant_params)
from lain.marl import CheckpointError, train, train_seeds
from lain.marl.checkpoint import read_checkpoint
from lain.marl.train import default_env_factory, kept_checkpoint, run_identity
from lain.verdicts import CONFIRMED, NOT_COMPARABLE, NOT_CONFIRMED, TIE
from test_marl import base_params, tiny  # noqa: F401 (fixture)

STEPS = 4 * 6                     # tiny(): one update = 4 episodes of 6 slots


def _params(base, updates, **extra):
    """tiny() to `updates` updates, validated every 3 updates (and at the end) on 2 episodes:
    the longer run validates at other updates than the shorter, which must not matter."""
    return tiny(base, **{"training.total_env_steps": updates * STEPS,
                         "training.eval_every_updates": 3, "evaluation.episodes": 2, **extra})


def _same_weights(a, b):
    x, y = read_checkpoint(a)["algo"], read_checkpoint(b)["algo"]
    for part in ("actors", "critic"):
        ta, tb = x[part], y[part]
        for i, (da, db) in enumerate(zip(ta if isinstance(ta, list) else [ta],
                                         tb if isinstance(tb, list) else [tb])):
            assert da.keys() == db.keys()
            for k in da:
                assert torch.equal(da[k], db[k]), (part, i, k)


def _same_state(a, b):
    """Two checkpoints of the same update of the same run: weights, optimisers, RNG, curve."""
    x, y = read_checkpoint(a), read_checkpoint(b)
    assert x["update"] == y["update"] and x["env_steps"] == y["env_steps"]
    assert x["rng"]["numpy"] == y["rng"]["numpy"]
    assert torch.equal(x["rng"]["torch"], y["rng"]["torch"])
    pd.testing.assert_frame_equal(pd.DataFrame(x["curve"]), pd.DataFrame(y["curve"]))
    _same_weights(a, b)


def _interrupted(method, params, seed, out, at_update, keep):
    """A run stopped during update `at_update`, keeping `keep`."""
    def flaky(update):
        if update == at_update:
            raise KeyboardInterrupt
        return default_env_factory(params, seed)(update)
    with pytest.raises(KeyboardInterrupt):
        train(method, params, seed, out, progress=False, make_env=flaky, foreign="restart",
              keep=keep)


@pytest.mark.parametrize("method", ["happo", "dhappo"])
def test_kept_checkpoints_are_the_shorter_runs_ends(base_params, method, tmp_path):
    """1x, 2x and 4x of one run (2, 4 and 8 updates): each kept checkpoint has the weights a run
    trained to that budget ended with, the last is the run's own checkpoint, and the curve is
    the whole run's."""
    keep = (2, 4, 8)
    long = train(method, _params(base_params, 8), 5, tmp_path / "long", progress=False,
                 keep=keep)
    assert sorted(p.name for p in long.out_dir.glob("checkpoint_*.pt")) == \
        ["checkpoint_2.pt", "checkpoint_4.pt", "checkpoint_8.pt"]
    for u in (2, 4):
        short = train(method, _params(base_params, u), 5, tmp_path / f"short{u}", progress=False)
        _same_weights(kept_checkpoint(long.out_dir, u), short.checkpoint)
        assert read_checkpoint(kept_checkpoint(long.out_dir, u))["update"] == u
    _same_state(kept_checkpoint(long.out_dir, 8), long.checkpoint)
    curve = long.curve()
    assert list(curve["update"]) == list(range(9)) and curve.env_steps.iloc[-1] == 8 * STEPS
    # keep is not the run's identity: a run without it is the same run
    assert read_checkpoint(long.checkpoint)["identity"] == run_identity(
        method, learner_params(_params(base_params, 8), method), 5)


@pytest.mark.parametrize("at_update", [3, 6])
def test_a_resumed_run_keeps_the_same_checkpoints(base_params, at_update, tmp_path, capsys):
    """Interrupted before the 2x (update 3: resumed from 2) or after it (update 6: resumed from
    4), the run resumed keeps exactly the checkpoints and the curve of the uninterrupted run."""
    keep, params = (2, 4, 8), _params(base_params, 8)
    full = train("dhappo", params, 1, tmp_path / "full", progress=False, keep=keep)
    _interrupted("dhappo", params, 1, tmp_path / "cut", at_update, keep)
    capsys.readouterr()
    resumed = train("dhappo", params, 1, tmp_path / "cut", progress=False, foreign="restart",
                    keep=keep)
    assert "resuming from update" in capsys.readouterr().out
    for u in keep:
        _same_state(kept_checkpoint(full.out_dir, u), kept_checkpoint(resumed.out_dir, u))
    pd.testing.assert_frame_equal(full.curve(), resumed.curve())


def test_a_finished_run_continued_keeps_its_end_as_the_first(base_params, tmp_path):
    """A finished 1x run (the Fig. 4 default run's case) continued to 4x with foreign="raise":
    its checkpoint is kept as the 1x, and the 2x and 4x are the uninterrupted run's."""
    keep = (2, 4, 8)
    full = train("dhappo", _params(base_params, 8), 2, tmp_path / "full", progress=False,
                 keep=keep)
    short = train("dhappo", _params(base_params, 2), 2, tmp_path / "short", progress=False)
    (tmp_path / "go").mkdir()
    shutil.copy(short.checkpoint, tmp_path / "go" / "checkpoint.pt")
    cont = train("dhappo", _params(base_params, 8), 2, tmp_path / "go", progress=False,
                 keep=keep)
    _same_weights(kept_checkpoint(cont.out_dir, 2), short.checkpoint)
    for u in (4, 8):
        _same_weights(kept_checkpoint(cont.out_dir, u), kept_checkpoint(full.out_dir, u))


def test_a_kept_update_behind_the_checkpoint_and_absent(base_params, tmp_path, capsys):
    """Resumed past a kept update whose file is absent (keep changed since): "raise" refuses,
    "restart" starts over and then keeps it."""
    params = _params(base_params, 4)
    _interrupted("happo", params, 0, tmp_path / "run", 3, ())
    with pytest.raises(CheckpointError, match="kept"):
        train("happo", params, 0, tmp_path / "run", progress=False, keep=(1, 4))
    capsys.readouterr()
    train("happo", params, 0, tmp_path / "run", progress=False, foreign="restart", keep=(1, 4))
    assert "training starts over" in capsys.readouterr().out
    assert kept_checkpoint(tmp_path / "run", 1).exists()
    with pytest.raises(ValueError, match="keep"):
        train("happo", params, 0, tmp_path / "other", progress=False, keep=(5,))


def test_train_seeds_passes_keep_through(base_params, tmp_path):
    runs = train_seeds("happo", _params(base_params, 2), [0, 1], tmp_path, progress=False,
                       keep=(1, 2))
    for s in (0, 1):
        assert kept_checkpoint(runs[s].out_dir, 1).exists()


# --- the study's grid ------------------------------------------------------------------------
def test_the_default_profile_keeps_1x_to_8x_of_the_fig4_default_run():
    params = load_params("params.yaml")
    assert params.experiments.budget_study.factors == (1, 2, 4, 8)
    for m in ("happo", "dhappo"):
        base = budget_base_updates(params, m)
        assert base * 300 == params.training.total_env_steps == 10500   # 35 updates of 300
        assert budget_keep(params, m) == {35: 10500, 70: 21000, 140: 42000, 280: 84000}
        p = budget_params(params, m)
        assert p.training.total_env_steps == 84000
        # the Fig. 4 default run's identity: only the budget (a resumable key) differs
        assert run_identity(m, p, 0) == run_identity(m, variant_params(params, FIG4_DEFAULT), 0)


def test_smoke_runs_the_study_at_smoke_size():
    params = load_params("params.yaml", profile="smoke")
    assert budget_keep(params, "dhappo") == {1: 200, 2: 400}


def test_factors_must_increase():
    from lain.config import ConfigError
    with pytest.raises(ConfigError, match="factors"):
        with_overrides(load_params("params.yaml"), {"experiments.budget_study.factors": [2, 1]})


# --- the claims rows -------------------------------------------------------------------------
def _budget(values: dict[str, dict[int, list[float]]], episodes: int = 4) -> pd.DataFrame:
    """results/budget.csv made up: method -> factor -> one completion per seed (every episode
    e adds 0.001 e, which pairing removes)."""
    rows = []
    for m, by_factor in values.items():
        for f, per_seed in by_factor.items():
            for s, v in enumerate(per_seed):
                rows += [{"method": m, "factor": f, "env_steps": 10500 * f, "train_seed": s,
                          "env": e, "episode": 0, "completion_ratio": v + 0.001 * e}
                         for e in range(episodes)]
    rows += [{"method": "obs-rule", "env": e, "episode": 0, "completion_ratio": 0.9}
             for e in range(episodes)]
    return pd.DataFrame(rows)


def _verdicts(df):
    return [c.verdict for c in cl.budget_claims(df)]


def test_budget_rows_confirmed_tie_not_confirmed():
    flat = [0.80, 0.82, 0.78]
    df = _budget({"happo": {1: flat, 8: [v + 0.001 for v in flat]},            # within the band
                  "dhappo": {1: flat, 8: [v + d for v, d in zip(flat, (0.002, 0.006, 0.010))]}})
    happo, dhappo, standing = cl.budget_claims(df)
    assert happo.claim == "The default budget suffices: HAPPO at 8x minus 1x"
    assert happo.verdict == CONFIRMED and "inside" in happo.reason
    assert dhappo.verdict == TIE and "crosses an end" in dhappo.reason      # +0.6 +- 1.0
    assert standing.claim == "D-HAPPO above HAPPO at 8x the default budget"
    assert standing.verdict == TIE                                         # +0.5 +- 1.0 pts
    far = _budget({"happo": {1: flat, 8: [v + 0.03 for v in flat]},
                   "dhappo": {1: flat, 8: [v + 0.05 + d for v, d in zip(flat, (0, .001, .002))]}})
    h, d, s = cl.budget_claims(far)
    assert (h.verdict, d.verdict, s.verdict) == (NOT_CONFIRMED, NOT_CONFIRMED, CONFIRMED)
    assert "outside" in h.reason and h.ours.startswith("+3.0 ± 0.0 pts")


def test_budget_rows_pair_by_seed():
    """Seed offsets that a comparison over unpaired seeds could not see through."""
    df = _budget({"happo": {1: [0.6, 0.8, 0.95], 8: [0.601, 0.801, 0.951]},
                  "dhappo": {1: [0.6, 0.8, 0.95], 8: [0.62, 0.82, 0.97]}})
    h, _, s = cl.budget_claims(df)
    assert h.verdict == CONFIRMED and s.verdict == CONFIRMED


def test_budget_rows_missing_read_as_not_comparable():
    assert set(_verdicts(None)) == {NOT_COMPARABLE}
    for c in cl.budget_claims(None):
        assert c.reason.startswith("missing:") and "results/budget.csv" in c.reason
    one = _budget({"happo": {1: [0.8, 0.8, 0.8]}, "dhappo": {1: [0.8, 0.8, 0.8]}})
    assert set(_verdicts(one)) == {NOT_COMPARABLE}                 # no factor past 1x
    half = _budget({"happo": {1: [0.8] * 3, 2: [0.8] * 3}})
    assert _verdicts(half) == [CONFIRMED, NOT_COMPARABLE, NOT_COMPARABLE]
    assert cl.budget_claims(half)[0].claim.endswith("at 2x minus 1x")


def test_one_seed_is_not_comparable():
    df = _budget({"happo": {1: [0.8], 8: [0.8]}, "dhappo": {1: [0.8], 8: [0.81]}})
    assert set(_verdicts(df)) == {NOT_COMPARABLE}


def test_the_readme_line_says_what_the_rows_say():
    from lain import readme
    from lain.tables import claims_table
    table = claims_table(cl.budget_claims(_budget(
        {"happo": {1: [0.8, 0.82, 0.78], 8: [0.801, 0.821, 0.781]},
         "dhappo": {1: [0.8, 0.82, 0.78], 8: [0.801, 0.821, 0.781]}})))
    line = readme._budget_line(table)
    assert line.startswith("**Does more training change the standing?**")
    assert "HAPPO at 8x minus 1x: +0.1 ± 0.0 pts" in line and "confirmed" in line
    assert "no results" in readme._budget_line(claims_table(cl.budget_claims(None)))
