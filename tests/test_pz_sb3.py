"""lain.pz down PettingZoo's tutorial path: SuperSuit's vector env, Stable-Baselines3's PPO and
sb3-contrib's MaskablePPO with parameter sharing, and such a policy played by lain.evaluate."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import supersuit as ss
from sb3_contrib import MaskablePPO
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import set_random_seed

from lain.evaluate import evaluate
from lain.pz import ModelOffloader, parallel_env, vec_action_masks

SMOKE = dict(scenario__n_uavs=2, scenario__k_pull=4, scenario__slots=20)
EPISODES, SEED = 3, 1000


def vec(env, copies=2):
    return ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(env), copies, num_cpus=1,
                                 base_class="stable_baselines3")


class Record(BaseCallback):
    """Per rollout step: the replacements the env reported and the mask entries that forbid."""

    def __init__(self):
        super().__init__()
        self.replaced = self.forbidden = self.steps = 0

    def _on_step(self) -> bool:
        self.steps += 1
        self.replaced += sum(i["masked_replaced"] for i in self.locals["infos"])
        self.forbidden += int((self.locals["new_obs"]["action_mask"] == 0).sum())
        return True


@pytest.fixture(scope="module")
def masked_model():
    set_random_seed(0)          # SuperSuit's vector env takes no seed= (SB3's VecEnv.seed)
    rec = Record()
    model = MaskablePPO("MultiInputPolicy", vec_action_masks(vec(parallel_env(**SMOKE))),
                        n_steps=32, batch_size=64, n_epochs=2).learn(256, callback=rec)
    return model, rec


def test_tutorial_snippet_trains_as_written():
    # The snippet of PettingZoo's SB3 tutorial, as a user writes it (cwd: the repo's params.yaml).
    env = parallel_env(scenario__n_uavs=2, scenario__k_pull=4, scenario__slots=20)
    venv = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(env), 2, num_cpus=1,
                                 base_class="stable_baselines3")
    model = PPO("MultiInputPolicy", venv, n_steps=64, batch_size=64).learn(512)
    assert model.num_timesteps >= 512
    assert venv.num_envs == 2 * len(env.possible_agents)
    assert model.observation_space["action_mask"].shape == (4 * env.n_dest,)


def test_maskable_ppo_never_chooses_a_forbidden_destination(masked_model):
    model, rec = masked_model
    # Training samples its actions: none was forbidden, though the masks forbid many.
    assert rec.steps >= 64 and rec.forbidden > 0 and rec.replaced == 0
    # One episode played deterministically through the ParallelEnv, handed the masks.
    env = parallel_env(**SMOKE)
    obs, _ = env.reset(seed=3)
    forbidden = 0
    while env.agents:
        acts = {}
        for a in env.agents:
            acts[a], _ = model.predict(obs[a], deterministic=True,
                                       action_masks=obs[a]["action_mask"].astype(bool))
            forbidden += int((obs[a]["action_mask"] == 0).sum())
        obs, _, _, _, infos = env.step(acts)
        assert all(infos[a]["masked_replaced"] == 0 for a in env.possible_agents)
    assert forbidden > 0


def play_parallel_env(model, stream: int):
    """The model with parameter sharing over one ParallelEnv episode: its metrics row and the
    replacements the env counted."""
    env = parallel_env(stream=stream, **SMOKE)
    obs, _ = env.reset(seed=SEED)
    kw, replaced = {}, 0
    while env.agents:
        batch = {k: np.stack([obs[a][k] for a in env.agents]) for k in ("observation",
                                                                        "action_mask")}
        if isinstance(model, MaskablePPO):
            kw = {"action_masks": batch["action_mask"].astype(bool)}
        act, _ = model.predict(batch, deterministic=True, **kw)
        obs, _, _, _, infos = env.step(dict(zip(env.agents, act)))
        replaced += sum(i["masked_replaced"] for i in infos.values())
    return env.batched.metrics().iloc[0], replaced


@pytest.mark.parametrize("kind", ["maskable", "plain"])
def test_evaluate_plays_the_model_as_the_parallel_env_does(masked_model, kind):
    # An untrained PPO picks forbidden destinations: both sides play them as local.
    model = masked_model[0] if kind == "maskable" else \
        PPO("MultiInputPolicy", vec(parallel_env(**SMOKE)))
    off = ModelOffloader(model)
    params = parallel_env(**SMOKE).params
    df = evaluate(off, params, episodes=EPISODES, seed=SEED)
    assert list(df["method"].unique()) == [type(model).__name__]
    played = [play_parallel_env(model, i) for i in range(EPISODES)]
    pz_rows = pd.DataFrame([row for row, _ in played])
    cols = [c for c in df.columns if c not in ("env", "method")]
    pd.testing.assert_frame_equal(df[cols].reset_index(drop=True),
                                  pz_rows[cols].reset_index(drop=True), check_dtype=False)
    assert off.masked_replaced == sum(n for _, n in played)
    assert (off.masked_replaced == 0) == (kind == "maskable")
    # Beside the paper's methods, on the same test episodes.
    base = evaluate("lb-rbo", params, episodes=EPISODES, seed=SEED)
    np.testing.assert_array_equal(base["n_tasks"], df["n_tasks"])
