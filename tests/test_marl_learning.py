"""HAPPO and D-HAPPO learn, on the real simulator: a tiny scenario where one destination is
obviously best (local CPUs, the other UAV and the TBS are far too slow for any deadline; the
ABS is fast and nearly free), so a learner must move from the random policy's reward towards
the all-ABS reward within a small budget."""
from __future__ import annotations

import numpy as np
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


@pytest.mark.parametrize("method", ["happo", "dhappo"])
def test_validation_curve_is_fixed_and_changes_no_weight(tiny_params, method, tmp_path):
    """The validation columns are deterministic for a seed, equal the checkpoint's own
    evaluation on the validation episodes, and a run that validates after every update trains
    exactly the same weights as one that never does."""
    import pandas as pd
    import torch
    budget = {"training.total_env_steps": 4 * 8 * 20}
    every = with_overrides(tiny_params, {**budget, "training.eval_every_updates": 1})
    never = with_overrides(tiny_params, {**budget, "training.eval_every_updates": 0})
    a = train(method, every, 1, tmp_path / "a", progress=False)
    b = train(method, every, 1, tmp_path / "b", progress=False)
    c = train(method, never, 1, tmp_path / "c", progress=False)
    ca, cb, cc = a.curve(), b.curve(), c.curve()
    pd.testing.assert_frame_equal(ca, cb)
    val = [k for k in ca if k.startswith("val_")]
    assert set(val) == {"val_episode_reward", "val_completion_ratio", "val_avg_latency_s",
                        "val_energy_efficiency_bit_per_j"} and ca[val].notna().all().all()
    assert not any(k.startswith("val_") for k in cc)
    # the curve starts with the untrained policy's validation (update 0), then one per update
    assert ca["update"].tolist() == list(range(len(cc) + 1)) and np.isnan(ca.episodes[0])
    trained = ca[ca["update"] > 0].reset_index(drop=True)
    pd.testing.assert_frame_equal(trained.drop(columns=val), cc, check_dtype=False)
    wa, wc = torch.load(a.checkpoint)["algo"], torch.load(c.checkpoint)["algo"]
    for sa, sc in zip(wa["actors"], wc["actors"]):
        for k in sa:
            assert torch.equal(sa[k], sc[k]), k
    ev = every.evaluation
    final = evaluate(method, every, episodes=ev.episodes, seed=ev.validation_seed,
                     checkpoint=a.checkpoint)
    assert ca.val_completion_ratio.iloc[-1] == pytest.approx(final.completion_ratio.mean())


def test_learn_benchmark_reports_time_to_quality(tiny_params):
    from lain.tools.learn_bench import bench_learn, steps_to
    out = bench_learn(methods=("happo",), seeds=(0,), workers=1, params=tiny_params,
                      steps=3 * 8 * 20)
    assert out["bench"] == "learn"
    assert set(out["references"]) == {"lb-rbo", "random-mix", "obs-rule", "coord-greedy",
                                      "target"}
    row = out["rows"][0]
    for k in ("env_steps", "wall_s", "plateau_completion", "final_completion",
              "steps_to_lb-rbo", "wall_s_to_lb-rbo", "steps_to_coord-greedy",
              "wall_s_to_coord-greedy"):
        assert k in row and k in out["medians"][0]
    assert row["env_steps"] == 3 * 8 * 20 and 0 <= row["plateau_completion"] <= 1
    import pandas as pd
    curve = pd.DataFrame({"env_steps": [10, 20, 30], "val_completion_ratio": [0.2, 0.6, 0.5]})
    assert steps_to(curve, 0.5) == 20 and np.isnan(steps_to(curve, 0.7))


def test_learn_benchmark_trains_a_named_policy_as_the_pipeline_does(tiny_params):
    """--policy: the policy's own settings apply (a by_policy budget_scale here), `steps` is
    the run's length whatever its budget, and an unknown policy is refused by name."""
    from lain.config import ConfigError
    from lain.tools.learn_bench import bench_learn
    per_update = tiny_params.training.n_envs * tiny_params.scenario.slots
    # the tiny scenario has 2 UAVs: a 4-UAV policy is one of its own
    own = with_overrides(tiny_params, {"experiments.by_policy": {
        "fig5_4": {"happo": {"budget_scale": 3.0}}}, "sweeps.fig5.values": [4, 6],
        "training.total_env_steps": per_update})
    out = bench_learn(methods=("happo",), seeds=(0,), workers=1, params=own, policy="fig5_4")
    assert out["rows"][0]["env_steps"] == 3 * per_update and "policy fig5_4" in out["settings"]
    short = bench_learn(methods=("happo",), seeds=(0,), workers=1, params=own, policy="fig5_4",
                        steps=2 * per_update)
    assert short["rows"][0]["env_steps"] == 2 * per_update
    with pytest.raises(ConfigError, match="'fig5_9' is not a trained setting"):
        bench_learn(methods=("happo",), seeds=(0,), workers=1, params=own, policy="fig5_9")
    with pytest.raises(ConfigError, match="alone trains the default setting"):
        bench_learn(methods=("happo",), seeds=(0,), workers=1, params=own, policy="fig5_4",
                    alone=True)


def test_train_benchmark_keeps_its_keys():
    """`python -m lain.bench train --json` is read by outside checks: `rows` (one per method,
    the fast path) keep their keys; the reference path and the speed-up come beside them."""
    from lain.tools.train_bench import bench_train
    out = bench_train(methods=("happo",), updates=1, reference=True,
                      overrides={**SCENARIO, **TRAINING, "training.n_envs": 2})
    assert [r["method"] for r in out["rows"]] == ["happo"]
    for r in out["rows"] + out["reference_rows"]:
        for k in ("method", "env_steps_per_s", "decisions_per_s", "rollout_s_per_update",
                  "env_steps_per_update", "update_s_per_update"):
            assert k in r
        assert r["env_steps_per_update"] == 2 * 20 and r["decisions_per_s"] > 0
    assert out["rows"][0]["path"] == "fast" and out["reference_rows"][0]["path"] == "reference"
    assert out["speedup"][0]["rollout_per_env_step"] > 0
