"""Tests for lain.pz: the PettingZoo ParallelEnv over one BatchedEnv episode."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from lain.config import ConfigError, load_params
from lain.pz import parallel_env

PARAMS = Path(__file__).resolve().parents[1] / "params.yaml"
SMALL = dict(scenario__n_uavs=2, scenario__k_pull=4, scenario__slots=10)


def small(seed: int = 0, **kw):
    return parallel_env(PARAMS, seed=seed, **{**SMALL, **kw})


def masked_sample(env, obs):
    return {a: env.action_space(a).sample(mask=obs[a]["action_mask"]) for a in env.agents}


def last_allowed(obs, k_pull=SMALL["scenario__k_pull"]):
    """A fixed rule: the highest-index allowed destination of every pull slot."""
    out = {}
    for a, o in obs.items():
        m = o["action_mask"].reshape(k_pull, -1)
        out[a] = (m.shape[1] - 1 - np.argmax(m[:, ::-1], axis=1)).astype(np.int64)
    return out


def run_episode(env, seed, rule=last_allowed):
    obs, _ = env.reset(seed=seed)
    obs_log, rew_log = [], []
    while env.agents:
        obs, rew, term, trunc, info = env.step(rule(obs))
        obs_log.append(np.stack([obs[a]["observation"] for a in env.possible_agents]))
        rew_log.append([rew[a] for a in env.possible_agents])
    return np.array(obs_log), np.array(rew_log)


def test_api_small():
    parallel_api_test(small(), num_cycles=30)


def test_api_default():
    parallel_api_test(parallel_env(PARAMS), num_cycles=30)


def test_agents_and_spaces():
    env = small(scenario__slots=3)
    assert env.possible_agents == ["uav_0", "uav_1"]
    assert env.metadata["name"] == "lain_iagcn_v0" and env.render_mode is None
    sp = env.action_space("uav_1")
    assert list(sp.nvec) == [env.scenario.n_dest] * 4
    obs, infos = env.reset(seed=0)
    assert env.agents == env.possible_agents
    for a in env.agents:
        assert env.observation_space(a).contains(obs[a])
        assert infos[a]["active"].shape == (4,)
    assert env.state_space.contains(env.state())
    assert env.render() is None
    env.close()


def test_mask_is_one_flat_array_of_the_simulators_rows():
    from lain.env import BatchedEnv
    env = small()
    obs, _ = env.reset(seed=1)
    step = BatchedEnv(env.scenario, n_envs=1, seed=1).reset()
    K, D = env.k_pull, env.n_dest
    for u, a in enumerate(env.possible_agents):
        m = obs[a]["action_mask"]
        assert m.shape == (K * D,) and m.dtype == np.int8
        np.testing.assert_array_equal(m.reshape(K, D), step.action_mask[0, u])
        # gymnasium's form, a tuple of rows, is still taken by the action space.
        rows = tuple(m.reshape(K, D))
        assert all(m.reshape(K, D)[j, d] for j, d in enumerate(env.action_space(a).sample(rows)))


def test_stream_plays_that_episode_of_an_evaluate_batch():
    from lain.env import BatchedEnv
    # evaluate(..., episodes=3, seed=7) plays env i of this batch.
    first = BatchedEnv(small().scenario, n_envs=3, seed=7).reset().obs
    for i in range(3):
        obs, _ = small(stream=i).reset(seed=7)
        np.testing.assert_array_equal(obs["uav_1"]["observation"], first[i, 1])


def test_masked_sampling_episode():
    env = small()
    T = env.scenario.slots
    obs, _ = env.reset(seed=1)
    for t in range(T):
        agents = list(env.agents)
        obs, rew, term, trunc, info = env.step(masked_sample(env, obs))
        assert set(rew) == set(agents) == set(term) == set(trunc) == set(info)
        assert all(isinstance(r, float) for r in rew.values())
        assert all(info[a]["masked_replaced"] == 0 for a in agents)
        assert all(term[a] == (t == T - 1) for a in agents)
        assert not any(trunc.values())
        for a in agents:
            assert env.observation_space(a).contains(obs[a])
        assert env.state_space.contains(env.state())
    assert env.agents == []
    with pytest.raises(RuntimeError):
        env.step({})


def test_unmasked_actions_are_replaced_not_rejected():
    env = small()
    obs, _ = env.reset(seed=0)
    total = 0
    while env.agents:
        acts = {a: env.action_space(a).sample() for a in env.agents}
        obs, rew, term, trunc, info = env.step(acts)
        total += sum(i["masked_replaced"] for i in info.values())
    assert total > 0
    assert len(env.batched.metrics()) == 1


def test_final_observation_is_last_of_episode_and_reset_goes_on():
    env = small()
    obs, _ = env.reset(seed=2)
    prev = None
    while env.agents:
        prev = {a: o["observation"].copy() for a, o in obs.items()}
        prev_state = env.state()
        obs, *_ = env.step(last_allowed(obs))
    # The final step shows the observation acted on, not the auto-reset next episode's start.
    for a in env.possible_agents:
        np.testing.assert_array_equal(obs[a]["observation"], prev[a])
    np.testing.assert_array_equal(env.state(), prev_state)
    obs, _ = env.reset()                       # no seed: the seed's next episode
    assert env.batched.episode == 1 and env.agents == env.possible_agents
    assert all(o["observation"][3] == 0.0 for o in obs.values())   # time fraction


def test_same_seed_same_episode():
    env = small()
    o1, r1 = run_episode(env, seed=5)
    o2, r2 = run_episode(env, seed=5)
    o3, r3 = run_episode(small(seed=9), seed=5)
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(r1, r2)
    np.testing.assert_array_equal(o1, o3)
    np.testing.assert_array_equal(r1, r3)
    o4, _ = run_episode(env, seed=6)
    assert not np.array_equal(o1, o4)


def test_rewards_sum_to_episode_reward():
    env = small(scenario__slots=25)
    _, rew = run_episode(env, seed=0)
    m = env.batched.metrics()
    assert len(m) == 1
    assert rew.sum(axis=0).mean() == pytest.approx(m["episode_reward"].iloc[0], rel=1e-5,
                                                   abs=1e-6)


def test_params_forms_and_bad_override(monkeypatch):
    monkeypatch.chdir(PARAMS.parent)           # the default: params.yaml in the current dir
    with pytest.raises(ConfigError, match=r"scenario\.n_uavs"):
        parallel_env(scenario__n_uavs=-2)
    assert parallel_env(scenario__k_pull=4).action_space("uav_0").shape == (4,)
    p = load_params(PARAMS)
    assert parallel_env(p, scenario__n_uavs=3).possible_agents == ["uav_0", "uav_1", "uav_2"]
    with pytest.raises(ConfigError, match=r"scenario\.n_uavs"):
        parallel_env(PARAMS, scenario__n_uavs=-2)
    with pytest.raises(ConfigError, match=r"scenario\.n_uavs"):
        parallel_env(p, scenario__n_uavs=-2)
