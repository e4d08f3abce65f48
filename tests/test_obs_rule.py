"""obs-rule (lain.obs_rule): the best fixed linear rule over the derived per-task features, its
weights searched on the validation episodes only; and the cap-blind rule, the same rule seeing
those features without the upload cap."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from lain import obs_rule
from lain.config import ConfigError, with_overrides
from lain.decision_kernels import decide_slot_rule
from lain.decisions import DEST_FEATURES, SlotDecisions, decide_slot, decision_layout
from lain.env import BatchedEnv, run
from lain.evaluate import evaluate
from lain.methods import figure_methods, get, make_method, point_methods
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


def record_seeds(monkeypatch) -> list:
    """The seeds of every BatchedEnv the search makes from here on (its cache emptied)."""
    seeds = []

    class Recording(BatchedEnv):
        def __init__(self, *a, **kw):
            seeds.append(kw["seed"])
            super().__init__(*a, **kw)

    monkeypatch.setattr(obs_rule, "BatchedEnv", Recording)
    monkeypatch.setattr(obs_rule, "_CACHE", {})
    return seeds


def test_the_search_uses_the_validation_episodes_only_and_only_improves(params, monkeypatch):
    p = with_overrides(params, SEARCH)
    seeds = record_seeds(monkeypatch)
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


# --- the cap-blind rule: the same rule, its features seen without the upload cap --------------
WHOLE_REGION = [dict(x=500.0, y=500.0, radius=800.0, backlog=6, arrival_rate=0.0)]
# a setting where the cap binds now and then (2 MHz: the uploads are long)
NARROW = {**SEARCH, "scenario.channel.bandwidth_hz": 2e6}


def cap_binds(params, cap_blind: bool):
    """One UAV, two tasks, TBS 0 (action 1) and TBS 1 (action 2). Task 0's deadline leaves it
    1.5 full-band upload times after its compute at TBS 0: admitted there alone, it caps TBS
    0's uploads at 1.5, so a second upload would make it late. Task 1 is small and due late:
    at TBS 0 it would meet its own deadline, but a second upload breaks the cap."""
    p = with_overrides(params, {"scenario.slots": 8, "scenario.epoch_slots": 4,
                                "scenario.k_pull": 2, "scenario.n_uavs": 1,
                                "scenario.areas": WHOLE_REGION})
    env = BatchedEnv(p.scenario, n_envs=1, seed=1, assigner="nearest")
    env.reset()
    d = SlotDecisions(env, cap_blind=cap_blind)
    v = d.view
    assert v.active.all() and d.t0 == 0.0
    bits0 = v.bits[0, 0, 0]
    serve0, up0 = bits0 * d.cycles_per_bit / d.hz[0, 0, 1], bits0 / d.rate[0, 0, 1]
    v.deadline_s[0, 0] = [serve0 + 1.5 * up0, 3.0 * d.tau]
    return d


def test_the_cap_blind_view_leaves_out_only_the_upload_cap_by_hand(params):
    L = decision_layout(4, 1)
    views = {}
    for blind in (False, True):
        d = cap_binds(params, blind)
        views[blind, 0] = d.observe(0)[0]
        assert d.admit(0, np.array([[1]]))[0, 0]                    # task 0 at TBS 0
        assert d.cap[0, d.node[0, 0, 1]] == pytest.approx(1.5)
        views[blind, 1] = d.observe(1)[0]
        # the admission applies the cap whatever the rule sees: task 1 is refused at TBS 0
        assert not d.admit(1, np.array([[1]]))[0, 0]
    rows = {k: obs[0, 0, L["dest"]].reshape(4, F) for k, obs in views.items()}
    A = DEST_FEATURES.index("admissible")
    # before any upload the cap is infinite: both views alike
    np.testing.assert_array_equal(views[False, 0], views[True, 0])
    # task 1 at TBS 0: its own completion 2 u1 + s0 + s1 meets its deadline ...
    assert rows[False, 1][1, DEST_FEATURES.index("slack")] > 0
    # ... so only the cap refuses it: obs-rule sees 0, the cap-blind rule 1; every other
    # destination and every other feature the same
    assert rows[False, 1][:, A].tolist() == [1.0, 0.0, 1.0, 1.0]
    assert rows[True, 1][:, A].tolist() == [1.0, 1.0, 1.0, 1.0]
    differ = views[False, 1] != views[True, 1]
    assert differ.sum() == 1 and differ[0, 0, L["dest"].start + F + A]


def test_the_cap_blind_rule_sends_a_task_where_the_cap_refuses_it(params):
    """`admissible` first, then a TBS: both rules send task 0 to TBS 0 (ties: the lower index);
    for task 1 obs-rule sees TBS 0 capped and takes TBS 1, the cap-blind rule takes TBS 0,
    where the admission refuses it. The compiled rule and its numpy reference alike."""
    w = w_of(admissible=1.0, is_tbs=0.5)
    for blind, want in ((False, [[[1, 2]]]), (True, [[[1, 1]]])):
        rule = ObsRule(w, cap_blind=blind)
        fast = decide_slot_rule(cap_binds(params, blind), rule.per_env(1))
        ref = decide_slot(cap_binds(params, blind), rule.choose)
        np.testing.assert_array_equal(fast, want)
        np.testing.assert_array_equal(ref, want)


def test_obs_rule_is_cap_aware_by_default(params):
    """ObsRule(w) is ObsRule(w, cap_blind=False), and best_obs_rule's default search is the
    cap-aware one: obs-rule as before."""
    w = hand_weights(HAND_RULES["admissible > slack > energy"])
    assert not ObsRule(w).cap_blind and ObsRule(w, cap_blind=True).cap_blind
    p = with_overrides(params, NARROW)
    env = BatchedEnv(p.scenario, n_envs=2, seed=3, assigner="vcg")
    a, b = (run(env, r) for r in (ObsRule(w), ObsRule(w, cap_blind=False)))
    pd.testing.assert_frame_equal(a, b)


def test_the_cap_blind_search_is_its_own_on_the_validation_episodes(params, monkeypatch):
    p = with_overrides(params, NARROW)
    seeds = record_seeds(monkeypatch)
    w, table = best_obs_rule(p, cap_blind=True)
    assert set(seeds) == {p.evaluation.validation_seed}
    assert len(seeds) == 1 + p.baselines.obs_rule.rounds
    ev = p.evaluation
    hand = np.vstack([hand_weights(r) for r in HAND_RULES.values()])
    # the candidates were scored as the cap-blind rule, which here completes differently
    blind = score_candidates(p, hand, ev.episodes, ev.validation_seed, cap_blind=True)
    aware = score_candidates(p, hand, ev.episodes, ev.validation_seed)
    np.testing.assert_array_equal(table.completion_ratio[:len(HAND_RULES)], blind)
    assert (blind != aware).any(), "the cap never binds here: the test would not see a mix-up"
    # cached apart from obs-rule's search, which is the default
    w_aware, t_aware = best_obs_rule(p)
    np.testing.assert_array_equal(t_aware.completion_ratio[:len(HAND_RULES)], aware)
    n = len(seeds)
    w2, t2 = best_obs_rule(p, cap_blind=True)
    assert len(seeds) == n and (w2 == w).all() and t2.equals(table)
    np.testing.assert_array_equal(best_obs_rule(p, cap_blind=False)[0], w_aware)


def test_the_cap_blind_rule_is_evaluated_at_every_point_but_not_drawn(params, monkeypatch):
    m = get("cap-blind-rule")
    assert m.kind == "sanity" and m.assigner == "vcg" and not m.in_figures
    assert "cap-blind-rule" not in figure_methods()
    points = point_methods()
    assert points.index("cap-blind-rule") == points.index("obs-rule") + 1
    assert [n for n in points if n != "cap-blind-rule"] == figure_methods()
    p = with_overrides(params, NARROW)
    monkeypatch.setattr(obs_rule, "_CACHE", {})
    assigner, off = make_method("cap-blind-rule", p)
    assert assigner == "vcg" and isinstance(off, ObsRule) and off.cap_blind
    np.testing.assert_array_equal(off.weights, best_obs_rule(p, cap_blind=True)[0])
