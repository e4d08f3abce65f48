"""obs-rule (lain.obs_rule): the best fixed linear rule over the derived per-task features, its
weights searched on the validation episodes only."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from lain import obs_rule
from lain.config import ConfigError, with_overrides
from lain.decisions import DEST_FEATURES, decision_layout
from lain.env import BatchedEnv, run
from lain.evaluate import evaluate
from lain.methods import figure_methods, get, make_method
from lain.obs_rule import (HAND_RULES, ObsRule, best_obs_rule, hand_weights, normalise,
                           score_candidates)

F = len(DEST_FEATURES)
# short episodes in which the decision matters (with fewer slots, or k_pull 6, the UAVs are
# still flying to their areas or dispatch binds, and every rule completes the same)
SMALL = {"scenario.slots": 16, "scenario.epoch_slots": 8}
# a search small enough for a test: 3 hand rules + 2 random, three refinement rounds, 2 episodes
SEARCH = {**SMALL, "evaluation.episodes": 2, "baselines.obs_rule.random_candidates": 2,
          "baselines.obs_rule.rounds": 3}


def crafted(rows: dict[str, np.ndarray], E: int, U: int, D: int) -> np.ndarray:
    """A decision observation (E, U, obs_dim) whose destination rows hold `rows` ({feature:
    (E, U, D)}), every other feature 0 and the rest of the observation filled with noise."""
    L = decision_layout(D, U)
    obs = np.random.default_rng(0).normal(size=(E, U, L["agent"].stop)).astype(np.float32) * 50
    f = np.zeros((E, U, D, F), np.float32)
    for name, v in rows.items():
        f[..., DEST_FEATURES.index(name)] = v
    obs[..., L["dest"]] = f.reshape(E, U, -1)
    return obs


def w_of(**kw) -> np.ndarray:
    w = np.zeros(F)
    for k, v in kw.items():
        w[DEST_FEATURES.index(k)] = v
    return w


def test_the_rule_picks_the_best_allowed_score_by_hand():
    """Score = admissible + 0.1 slack (unnormalised weights; the argmax does not care).
    env 0, UAV 0: scores [1.05, 1.2, 0.9, 1.9]; destination 3 is disallowed -> 1.
    env 0, UAV 1: destinations 1 and 2 have the same row (1.3), the best -> the lower, 1.
    env 1, UAV 0: its best is 2 (admissible, slack 4) but it has no task -> 0.
    env 1, UAV 1: only local is admissible, slack -1 -> 0.9; the others -> best remote 3 (0.5)."""
    E, U, D = 2, 2, 4
    adm = np.array([[[1, 1, 0, 1], [0, 1, 1, 0]], [[0, 1, 1, 0], [1, 0, 0, 0]]])
    slack = np.array([[[0.5, 2, 9, 9], [0, 3, 3, 0]], [[0, 1, 4, 0], [-1, 2, 3, 5]]])
    allowed = np.array([[[1, 1, 1, 0], [1, 1, 1, 1]], [[1, 1, 1, 1], [1, 1, 1, 1]]], bool)
    active = np.array([[True, True], [False, True]])
    obs = crafted({"admissible": adm, "slack": slack}, E, U, D)
    c = ObsRule(w_of(admissible=1.0, slack=0.1)).choose(0, obs, allowed, active)
    np.testing.assert_array_equal(c, [[1, 1], [0, 0]])
    # energy weighs in: env 1, UAV 1 pays 2 J locally, so destination 3 (0.5 - 0) now wins
    energy = np.zeros((E, U, D))
    energy[1, 1, 0] = 2.0
    obs = crafted({"admissible": adm, "slack": slack, "energy": energy}, E, U, D)
    c = ObsRule(w_of(admissible=1.0, slack=0.1, energy=-1.0)).choose(0, obs, allowed, active)
    np.testing.assert_array_equal(c, [[1, 1], [0, 3]])
    # per-env weights: env 0 by the first vector, env 1 by the second (least slack wins there)
    two = np.vstack([w_of(admissible=1.0, slack=0.1), w_of(slack=-1.0)])
    c = ObsRule(two).choose(0, obs, allowed, active)
    np.testing.assert_array_equal(c, [[1, 1], [0, 0]])
    active[1, 0] = True
    np.testing.assert_array_equal(ObsRule(two).choose(0, obs, allowed, active)[1], [0, 0])
    np.testing.assert_array_equal(ObsRule(w_of(slack=1.0)).choose(0, obs, allowed, active)[1],
                                  [2, 3])


def test_weights_are_checked_and_normalised():
    with pytest.raises(ValueError, match="must be"):
        ObsRule(np.ones(F + 1))
    with pytest.raises(ValueError, match="do not divide"):
        ObsRule(np.ones((3, F))).per_env(4)
    with pytest.raises(ValueError, match="zero vector"):
        normalise(np.zeros(F))
    w = hand_weights(HAND_RULES["admissible > slack > energy"])
    assert np.linalg.norm(w) == pytest.approx(1.0)
    assert w[DEST_FEATURES.index("admissible")] > 0 > w[DEST_FEATURES.index("energy")]


def test_candidates_side_by_side_play_as_they_would_alone(params):
    """C weight vectors in one batch (episode_ids tiled) give each env the actions and the
    metrics of that vector played alone on the same episodes."""
    p = with_overrides(params, SMALL)
    W = np.vstack([hand_weights(r) for r in HAND_RULES.values()])
    n, seed = 2, 11
    together = BatchedEnv(p.scenario, n_envs=3 * n, seed=seed, assigner="vcg",
                          episode_ids=np.tile(np.arange(n), 3))
    alone = [BatchedEnv(p.scenario, n_envs=n, seed=seed, assigner="vcg") for _ in W]
    s_t = together.reset()
    s_a = [env.reset() for env in alone]
    differ = False
    for _ in range(p.scenario.slots):
        a_t = ObsRule(W)(together, s_t)
        a_a = [ObsRule(w)(env, s) for w, env, s in zip(W, alone, s_a)]
        np.testing.assert_array_equal(a_t, np.concatenate(a_a))
        differ |= not (a_a[0] == a_a[1]).all()
        s_t = together.step(a_t)
        s_a = [env.step(a) for env, a in zip(alone, a_a)]
    assert differ, "the candidates chose alike: the test would not see a mix-up"
    m_t = together.metrics().drop(columns=["env"])
    m_a = pd.concat([env.metrics() for env in alone], ignore_index=True).drop(columns=["env"])
    pd.testing.assert_frame_equal(m_t, m_a)
    np.testing.assert_allclose(score_candidates(p, W, n, seed),
                               m_a.completion_ratio.to_numpy().reshape(3, n).mean(axis=1))


def test_the_search_uses_the_validation_episodes_only_and_only_improves(params, monkeypatch):
    p = with_overrides(params, SEARCH)
    seeds = []

    class Recording(BatchedEnv):
        def __init__(self, *a, **kw):
            seeds.append(kw["seed"])
            super().__init__(*a, **kw)

    monkeypatch.setattr(obs_rule, "BatchedEnv", Recording)
    monkeypatch.setattr(obs_rule, "_CACHE", {})
    w, table = best_obs_rule(p)
    assert seeds and set(seeds) == {p.evaluation.validation_seed}
    assert p.evaluation.seed not in seeds
    # one batch for the starting candidates, one per refinement round
    assert len(seeds) == 1 + p.baselines.obs_rule.rounds
    assert len(table) == len(HAND_RULES) + 2 + 2 * (F - 1) * 3
    assert list(table.candidate[:len(HAND_RULES)]) == list(HAND_RULES)
    assert table.completion_ratio.nunique() > 3, "the candidates tie: nothing to choose"
    # the chosen weights are the best row, and score at least every hand rule, counted anew
    best = table.completion_ratio.max()
    row = table.loc[table.completion_ratio.idxmax(), list(DEST_FEATURES)].to_numpy(float)
    np.testing.assert_allclose(row, w)
    hand = np.vstack([hand_weights(r) for r in HAND_RULES.values()])
    ev = p.evaluation
    s_hand = score_candidates(p, hand, ev.episodes, ev.validation_seed)
    s_w = score_candidates(p, w, ev.episodes, ev.validation_seed)[0]
    assert s_w == pytest.approx(best) and (s_w >= s_hand).all()
    # a round replaces the incumbent only if it completes strictly more; else the step halves
    stage_best = table.groupby("stage").completion_ratio.max()
    step = p.baselines.obs_rule.step
    for r in range(1, p.baselines.obs_rule.rounds + 1):
        assert table[table.stage == r].candidate.str.endswith(f"{step:g}").all()
        if stage_best[r] <= stage_best[:r].max():
            step /= 2
    # cached: the same setting searches once
    n = len(seeds)
    w2, t2 = best_obs_rule(p)
    assert len(seeds) == n and (w2 == w).all() and t2.equals(table)
    # deterministic, and blind to the test seed
    monkeypatch.setattr(obs_rule, "_CACHE", {})
    w3, t3 = best_obs_rule(with_overrides(p, {"evaluation.seed": 7}))
    np.testing.assert_array_equal(w3, w)
    pd.testing.assert_frame_equal(t3, table)
    # a different validation seed is a different search
    _, t4 = best_obs_rule(with_overrides(p, {"evaluation.validation_seed": 77}))
    assert not t4.completion_ratio.equals(table.completion_ratio)


def test_obs_rule_is_a_registered_figure_method(params, monkeypatch):
    m = get("obs-rule")
    assert m.kind == "sanity" and m.assigner == "vcg" and m.marker is None
    assert m.linestyle == ":" and m.color != get("random-mix").color
    fig = figure_methods()
    assert fig.index("obs-rule") == fig.index("random-mix") + 1
    p = with_overrides(params, SEARCH)
    monkeypatch.setattr(obs_rule, "_CACHE", {})
    assigner, off = make_method("obs-rule", p)
    assert assigner == "vcg" and isinstance(off, ObsRule)
    np.testing.assert_array_equal(off.weights, best_obs_rule(p)[0])
    df = evaluate("obs-rule", p, episodes=2, seed=p.evaluation.seed)
    assert len(df) == 2 and set(df.method) == {"obs-rule"}
    assert df.completion_ratio.between(0, 1).all()
    # the rule it plays is the one its registration names: the same rows as the rule itself
    own = run(BatchedEnv(p.scenario, n_envs=2, seed=p.evaluation.seed, assigner="vcg"), off)
    pd.testing.assert_series_equal(df.completion_ratio, own.completion_ratio)


def test_the_search_settings_are_validated(params):
    with pytest.raises(ConfigError, match=r"baselines\.obs_rule\.rounds: must be >= 0"):
        with_overrides(params, {"baselines.obs_rule.rounds": -1})
    with pytest.raises(ConfigError, match=r"baselines\.obs_rule\.step: must be > 0"):
        with_overrides(params, {"baselines.obs_rule.step": 0.0})
    raw = params.model_dump(mode="python")
    raw["baselines"]["obs_rule"]["extra"] = 1
    from lain.config import parse_params
    with pytest.raises(ConfigError, match=r"baselines\.obs_rule\.extra: unknown key"):
        parse_params(raw)
