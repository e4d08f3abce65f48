"""HAPPO and D-HAPPO learn, on the real simulator: a tiny scenario where one destination is
obviously best (local CPUs, the other UAV and the TBS are far too slow for any deadline; the
ABS is fast and nearly free), so a learner must move from the random policy's reward towards
the all-ABS reward within a small budget."""
from __future__ import annotations

import pytest

from lain.config import load_params, with_overrides
from lain.evaluate import evaluate
from lain.marl import train

SCENARIO = {
    "scenario.n_uavs": 2, "scenario.k_pull": 4, "scenario.slots": 20, "scenario.epoch_slots": 10,
    "scenario.region_m": 300.0,
    "scenario.areas": [{"x": 150.0, "y": 150.0, "radius": 150.0, "backlog": 4,
                        "arrival_rate": 6.0}],
    "scenario.tbs": [{"x": 150.0, "y": 150.0, "height": 25.0}],
    "scenario.abs": {"x": 150.0, "y": 150.0, "altitude": 300.0},
    "scenario.cpu.uav_hz": 5.0e7, "scenario.cpu.tbs_hz": 5.0e7, "scenario.cpu.abs_hz": 4.0e10,
    "scenario.cpu.kappa_abs": 1.0e-31,
}
TRAINING = {"training.n_envs": 8, "training.total_env_steps": 30 * 8 * 20,
            "training.hidden": 32, "training.latent_dim": 8, "training.minibatch_size": 64,
            "training.checkpoint_every_updates": 100, "training.torch_threads": 1,
            "training.device": "cpu"}


@pytest.fixture(scope="module")
def tiny_params():
    return with_overrides(load_params("params.yaml"), {**SCENARIO, **TRAINING})


@pytest.fixture(scope="module")
def references(tiny_params):
    ev = lambda m: evaluate(m, tiny_params, episodes=8, seed=99)["episode_reward"].mean()  # noqa
    return {"random": ev("random"), "all-abs": ev("all-abs")}


def test_the_scenario_has_an_obvious_best_destination(references):
    assert references["all-abs"] > 2.5 * references["random"]


@pytest.mark.parametrize("method", ["happo", "dhappo"])
def test_learner_beats_random_clearly_within_a_small_budget(tiny_params, references, method,
                                                            tmp_path):
    res = train(method, tiny_params, 0, tmp_path, progress=False)
    curve = res.curve()
    rand, best = references["random"], references["all-abs"]
    trained = curve["episode_reward"].tail(3).mean()
    assert curve["episode_reward"].head(3).mean() < rand + 0.2 * (best - rand)  # starts random
    assert trained > rand + 0.4 * (best - rand)
    # the checkpoint as an offloader, evaluated beside the baselines on unseen episodes
    greedy = evaluate(method, tiny_params, episodes=8, seed=99, checkpoint=res.checkpoint)
    assert greedy["episode_reward"].mean() > rand + 0.5 * (best - rand)
