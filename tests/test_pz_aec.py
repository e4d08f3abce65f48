"""Tests for lain.pz_aec: the per-task PettingZoo AECEnv, its single-agent gymnasium view for
sb3-contrib's MaskablePPO, and such a model played by lain.evaluate."""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from pettingzoo.test import api_test

from lain.decisions import decide_slot
from lain.env import BatchedEnv
from lain.evaluate import evaluate
from lain.pz import aec_env as aec_env_from_pz
from lain.pz_aec import AECModelOffloader, SingleAgentAEC, aec_env

PARAMS = Path(__file__).resolve().parents[1] / "params.yaml"
SMALL = dict(scenario__n_uavs=2, scenario__k_pull=3, scenario__slots=6, scenario__epoch_slots=3)
MID = dict(scenario__n_uavs=3, scenario__k_pull=4, scenario__slots=16, scenario__epoch_slots=4)
SMOKE = dict(scenario__n_uavs=2, scenario__k_pull=4, scenario__slots=20)
SEED = 1000
METRICS = ["completion_ratio", "avg_latency_s", "energy_j", "episode_reward",
           "energy_efficiency_bit_per_j"]


def first_remote(mask: np.ndarray) -> int:
    """The fixed rule: the first allowed remote destination, else local."""
    remote = np.flatnonzero(mask[1:])
    return int(remote[0] + 1) if remote.size else 0


def first_remote_slot(env, step):
    """The same rule as an offloader deciding in sub-steps (lain.decisions.decide_slot)."""
    def choose(j, obs, allowed, active, decisions):
        rem = allowed[..., 1:]
        return np.where(rem.any(-1), rem.argmax(-1) + 1, 0)
    return decide_slot(env, choose, "paper")


def play(env, policy, seed=None):
    """One episode of the AEC env: per turn (agent, observation dict, action); the rewards
    last() gave each agent, summed; the replacements the infos reported."""
    env.reset(seed=seed)
    turns, rewards, replaced = [], dict.fromkeys(env.possible_agents, 0.0), 0
    for agent in env.agent_iter():
        obs, rew, term, trunc, info = env.last()
        rewards[agent] += rew
        if term or trunc:
            env.step(None)
            continue
        act = policy(obs, agent)
        turns.append((agent, obs, act))
        env.step(act)
        replaced += env.infos[agent]["masked_replaced"] if agent in env.infos else 0
    return turns, rewards, replaced


def test_api_small():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")        # "observation is all zeros" and the like
        api_test(aec_env(PARAMS, **SMALL), num_cycles=200, verbose_progress=False)


def test_reexported_and_spaces():
    assert aec_env_from_pz is aec_env
    env = aec_env(PARAMS, **MID)
    assert env.possible_agents == ["uav_0", "uav_1", "uav_2"]
    assert env.observation == "paper"            # params.yaml's training.observation
    env.reset(seed=0)
    obs = env.observe(env.agent_selection)
    assert obs["observation"].dtype == np.float32 and obs["action_mask"].dtype == np.int8
    assert obs["action_mask"].shape == (env.n_dest,) and obs["action_mask"][0] == 1
    assert env.action_space("uav_0").n == env.n_dest
    assert env.observation_space("uav_0").contains(obs)
    derived = aec_env(PARAMS, observation="derived", **MID)
    assert derived.obs_dim != env.obs_dim


def test_turns_are_lains_substeps_with_their_observations():
    """Every turn, in order, is (sub-step j, UAV u) of lain's sub-steps, and sees exactly what
    SlotDecisions.observe_paper(j) shows that UAV: played side by side with decide_slot on a
    twin simulator."""
    env = aec_env(PARAMS, stream=1, **MID)
    turns, _, _ = play(env, lambda o, a: first_remote(o["action_mask"]), seed=SEED)
    twin = BatchedEnv(env.scenario, n_envs=1, seed=SEED, episode_ids=[1])
    twin.reset()
    expected = []

    def choose(j, obs, allowed, active, decisions):
        out = np.zeros(active.shape, np.int64)
        for u in np.flatnonzero(active[0]):
            expected.append((f"uav_{u}", obs[0, u], allowed[0, u]))
            out[0, u] = first_remote(allowed[0, u])
        return out
    for _ in range(env.scenario.slots):
        twin.step(decide_slot(twin, choose, "paper"))
    assert len(turns) == len(expected) > 50
    for (agent, obs, _), (want_agent, want_obs, want_mask) in zip(turns, expected):
        assert agent == want_agent
        np.testing.assert_array_equal(obs["observation"], want_obs)
        np.testing.assert_array_equal(obs["action_mask"], want_mask.astype(np.int8))
    pd.testing.assert_frame_equal(env.batched.metrics()[METRICS], twin.metrics()[METRICS])


def test_fixed_rule_matches_evaluate_episode_by_episode():
    env = aec_env(PARAMS, **MID)
    ref = evaluate(first_remote_slot, env.params, episodes=3, seed=SEED)
    for i in range(3):
        e = aec_env(PARAMS, stream=i, **MID)
        _, rewards, replaced = play(e, lambda o, a: first_remote(o["action_mask"]), seed=SEED)
        got = e.batched.metrics().iloc[0]
        assert replaced == 0 and e.masked_replaced == 0
        for col in METRICS:
            assert got[col] == pytest.approx(ref[col].iloc[i], rel=1e-12, abs=1e-12), col
        # The rewards handed out, per agent, average to the episode's reward.
        assert np.mean(list(rewards.values())) == pytest.approx(got["episode_reward"], rel=1e-5)


def test_reset_without_a_seed_goes_on_to_the_next_episode():
    from lain.env import run
    env = aec_env(PARAMS, stream=2, **MID)
    rule = lambda o, a: first_remote(o["action_mask"])  # noqa: E731
    play(env, rule, seed=SEED)
    play(env, rule)
    twin = BatchedEnv(env.scenario, n_envs=1, seed=SEED, episode_ids=[2])
    want = pd.concat([run(twin, first_remote_slot, episode=k) for k in (0, 1)])
    got = env.batched.metrics()
    assert list(got["episode"]) == [0, 1]
    np.testing.assert_allclose(got[METRICS].to_numpy(float), want[METRICS].to_numpy(float),
                               rtol=1e-12)


def test_rewards_arrive_with_the_slots_last_decision():
    env = aec_env(PARAMS, **MID)
    env.reset(seed=SEED)
    slot_t, seen = env.batched.t, []
    for agent in env.agent_iter():
        obs, rew, term, trunc, info = env.last()
        if term:
            env.step(None)
            continue
        env.step(first_remote(obs["action_mask"]))
        handed = {a: r for a, r in env.rewards.items() if r != 0}
        if env.batched.t == slot_t:                  # still deciding the same slot
            assert not handed and all(not i["task_rewards"] for i in env.infos.values())
        else:
            seen.append(handed)
            for a in env.agents:                     # the per-task rewards sum to the reward
                assert sum(env.infos[a]["task_rewards"]) == pytest.approx(env.rewards[a],
                                                                          abs=1e-4)
            slot_t = env.batched.t
    assert sum(bool(h) for h in seen) >= 3


def test_forbidden_destinations_play_local_and_bad_actions_raise():
    def forbidden(obs, agent):
        no = np.flatnonzero(obs["action_mask"] == 0)
        return int(no[-1]) if no.size else 0
    local = aec_env(PARAMS, **MID)
    play(local, lambda o, a: 0, seed=SEED)
    env = aec_env(PARAMS, **MID)
    turns, _, replaced = play(env, forbidden, seed=SEED)
    n_forbidden = sum(act != 0 for _, _, act in turns)
    assert n_forbidden > 10 and replaced == env.masked_replaced == n_forbidden
    pd.testing.assert_frame_equal(env.batched.metrics(), local.batched.metrics())
    env.reset(seed=SEED)
    for bad in (env.n_dest, -1, 1.5, [0, 1]):
        with pytest.raises(ValueError):
            env.step(bad)
    env.step(np.int32(0))                            # a NumPy integer is an action


def test_an_episode_without_tasks_has_one_placeholder_turn():
    env = aec_env(PARAMS, **SMALL)                   # seed 0's first episode pulls no task
    turns, rewards, _ = play(env, lambda o, a: 0, seed=0)
    assert [a for a, _, _ in turns] == ["uav_0"]
    assert turns[0][1]["action_mask"].tolist() == [1] + [0] * (env.n_dest - 1)
    assert not env.agents and len(env.batched.metrics()) == 1
    assert all(r == 0 for r in rewards.values())


# --- the tutorial path: MaskablePPO with parameter sharing ------------------------------------
@pytest.fixture(scope="module")
def masked_model():
    from sb3_contrib import MaskablePPO
    gym_env = SingleAgentAEC(aec_env(PARAMS, **SMOKE))
    model = MaskablePPO("MlpPolicy", gym_env, n_steps=64, batch_size=64, n_epochs=2, seed=0)
    return model.learn(256)


def predict(model):
    def policy(obs, agent):
        act, _ = model.predict(obs["observation"], deterministic=True,
                               action_masks=obs["action_mask"].astype(bool))
        return int(act)
    return policy


def test_single_agent_view(masked_model):
    env = SingleAgentAEC(aec_env(PARAMS, **SMOKE))
    obs, info = env.reset(seed=SEED)
    assert obs.shape == env.observation_space.shape and info["agent"] == env.env.agent_selection
    assert masked_model.num_timesteps >= 256
    total, n, done = 0.0, 0, False
    while not done:
        mask = env.action_masks()
        obs, r, done, trunc, info = env.step(int(np.flatnonzero(mask)[-1]))
        total, n = total + r, n + 1
    assert n > 50 and not trunc
    row = env.env.batched.metrics().iloc[0]
    assert total == pytest.approx(row["episode_reward"] * env.env.n_uavs, rel=1e-5)
    with pytest.raises(RuntimeError):
        env.step(0)


def test_masked_learner_never_picks_a_forbidden_destination(masked_model):
    env = aec_env(PARAMS, **SMOKE)
    turns, _, replaced = play(env, predict(masked_model), seed=SEED)
    forbidden = sum(int((o["action_mask"] == 0).sum()) for _, o, _ in turns)
    assert forbidden > 0 and replaced == 0 and env.masked_replaced == 0


def test_trained_model_plays_through_evaluate_as_in_the_aec_env(masked_model):
    params = aec_env(PARAMS, **SMOKE).params
    off = AECModelOffloader(masked_model, "maskable-ppo-aec")
    df = evaluate(off, params, episodes=2, seed=SEED)
    assert set(df["method"]) == {"maskable-ppo-aec"} and off.masked_replaced == 0
    for i in range(2):
        env = aec_env(PARAMS, stream=i, **SMOKE)
        play(env, predict(masked_model), seed=SEED)
        got = env.batched.metrics().iloc[0]
        for col in METRICS:
            assert got[col] == pytest.approx(df[col].iloc[i], rel=1e-12, abs=1e-12), col
